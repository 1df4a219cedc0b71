"""Generated policies as files (pdlib.diffusion.generate, `pdlib dm sample --morph`), the two baselines
(pdlib.diffusion.baselines) and the ONNX export (pdlib.rl.export, `pdlib export`).

The "real" set here is made without RL: the shipped walk policy with small perturbations, saved
as policy files with a trained policy's metadata for bodies A..D (two of them on rough ground)
and a manifest of the form pdlib.policyset.builder writes, so that policyset.load reads it like a built set.
"""

import dataclasses
import json

import numpy as np
import pytest
import torch

from pdlib.diffusion import baselines as B
from pdlib.body import character as C
from pdlib import cli
from pdlib.diffusion import dm, generate
from pdlib.policyset import dataset as policyset
from pdlib.rl import policy as P
from pdlib.body.terrain import Terrain

torch.set_num_threads(1)  # small matmuls; more threads only oversubscribe a shared CPU

JOBS = [("A", "flat"), ("B", "flat"), ("C", "flat"), ("D", "flat"), ("A", "0.5,0.4"), ("D", "1.0,0.6")]


def make_set(folder, jobs=JOBS, seed=0):
    """Policy files and a manifest.json as `pdlib set build` leaves them (no training)."""
    folder.mkdir(parents=True, exist_ok=True)
    base = P.load(P.resolve("base/walk"))
    rng = np.random.default_rng(seed)
    man = {"set": "tiny_real", "jobs": {}, "builds": []}
    for i, (body, terrain) in enumerate(jobs):
        name = f"walk-{body}" + ("" if terrain == "flat" else f"-t{terrain.replace(',', '_')}") + f"-s{i}"
        actor = P.CompactActor(225, action_std=0.05)
        actor.set_theta(base.theta + 0.002 * rng.standard_normal(base.theta.shape).astype(np.float32))
        morph, terr = dataclasses.asdict(C.get_morphology(body)), Terrain.parse(terrain).to_dict()
        meta = dict(name=name, motion="walk", morphology=morph, terrain=terr, reward="tracking", substeps=5,
                    pose_reward="hinge", fall_height=0.5, cnp="tpose", cnp_lambda=0.02, seed=i, samples=1000,
                    iterations=1, wall_s=1.0, set=dict(name="tiny_real", job=name, split="train"))  # fmt: skip
        path = P.save(folder / f"{name}.policy", actor, meta)
        man["jobs"][name] = dict(job=name, split="train", file=path.name, sha256=P.file_sha256(path), fall_rate=0.0,
                                 condition=dict(motion="walk", body=body, morphology=morph, terrain=terr))  # fmt: skip
    (folder / "manifest.json").write_text(json.dumps(man, indent=1))
    return folder


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    ps = policyset.load(make_set(root / "set"))
    assert ps.cond_names[-2:] == ["spatial_scale", "depth"] and ps.meta is not None
    run = root / "run"
    dm.train(ps, dm.TrainConfig.for_profile("quick", steps=20, val_every=20), out_dir=run, progress=False, log=None)
    return run


def _sample(model_dir, out, *extra):
    return cli.main(["dm", "sample", str(model_dir), "--out", str(out), "--ddim-steps", "4", "--threads", "1", *extra])


def test_dm_sample_writes_a_policy_that_eval_and_render_run(model_dir, tmp_path, capsys):
    out = tmp_path / "x.policy"
    assert _sample(model_dir, out, "--morph", "A+3D", "--seed", "3") == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    pol = P.load(out)
    m, g = pol.meta, pol.meta["generated"]
    assert m["morphology"] == dataclasses.asdict(C.get_morphology("A+3D"))
    assert m["terrain"] == Terrain.flat().to_dict() and m["motion"] == "walk" and m["reward"] == "tracking"
    assert m["obs_dim"] == 225 and m["action_std"] == 0.05 and m["name"] == "x"
    sha = P.file_sha256(model_dir / "checkpoint.pt")  # the same hex SHA-256 of the whole file
    assert g["model_sha256"] == sha == printed["model_sha256"]
    assert g["ddim_steps"] == 4 and g["seed"] == 3 and g["method"] == "diffusion" and g["body"] == "A+3D"
    assert g["condition"]["height"] == pytest.approx(C.get_morphology("A+3D").height)
    assert g["condition"]["depth"] == 0.0 and g["template"]["job"]
    assert m["made_with"]["code"].startswith("pdlib ") and m["made_with"]["torch"]  # the sampler's, not the template's
    # the same call gives the same policy; another seed another
    again = generate.sample_policy(model_dir, "A+3D", seed=3, ddim_steps=4)
    np.testing.assert_array_equal(again.theta, pol.theta)
    assert not np.array_equal(generate.sample_policy(model_dir, "A+3D", seed=4, ddim_steps=4).theta, pol.theta)

    assert cli.main(["eval", str(out), "--rollouts", "2", "--seconds", "0.5", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["rollouts"] == 2 and res["motion"] == "walk" and np.isfinite(res["tracking_error"])
    # eval --morph takes the same body syntax
    assert cli.main(["eval", str(out), "--rollouts", "2", "--seconds", "0.5", "--json", "--no-motion-metrics",
                     "--morph", "height=1.75,thigh=0.28"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rollouts"] == 2
    from pdlib.sim import render

    sim, ref, _ = render.policy_rollout_qpos(pol, seconds=0.2)
    assert sim.shape[1] == ref.shape[1] and np.isfinite(sim).all()


def test_body_by_values_terrain_and_baselines(model_dir, tmp_path, capsys):
    out = tmp_path / "v.policy"
    assert _sample(model_dir, out, "--morph", "height=1.75,thigh=0.28", "--terrain", "0.5,0.8,7") == 0
    m = P.load(out).meta
    assert m["morphology"] == dataclasses.asdict(C.get_morphology("height=1.75,thigh=0.28"))
    assert m["morphology"]["height"] == 1.75 and m["morphology"]["thigh"] == 0.28
    assert m["terrain"] == {"spatial_scale": 0.5, "depth": 0.8, "seed": 7}
    assert m["generated"]["condition"]["spatial_scale"] == 0.5 and m["generated"]["condition"]["depth"] == 0.8
    assert cli.main(["eval", str(out), "--rollouts", "2", "--seconds", "0.3", "--json", "--no-motion-metrics"]) == 0
    capsys.readouterr()

    # the baselines through the same path: the nearest one is the nearest training policy itself
    near = tmp_path / "near.policy"
    assert _sample(model_dir, near, "--morph", "A+3D", "--method", "nearest") == 0
    pd = generate.load_model(model_dir)
    i, theta = B.nearest(pd.train_set, B.condition_row(pd.train_set.cond_names, "A+3D"))
    pol = P.load(near)
    assert pol.meta["generated"]["nearest"] == pd.train_set.labels[i] == pol.meta["generated"]["template"]["job"]
    np.testing.assert_array_equal(pol.theta, theta)
    lin = generate.sample_policy(pd, "A+3D", method="linear")
    np.testing.assert_allclose(lin.theta, B.LinearRegression.fit(pd.train_set).predict(
        B.condition_row(pd.train_set.cond_names, "A+3D")), rtol=0, atol=1e-6)  # fmt: skip
    g = lin.meta["generated"]  # fitted on the model's training set: it names the model, but sampled nothing
    assert g["method"] == "linear" and g["model_sha256"] == pd.checkpoint_sha256 and "ddim_steps" not in g


@pytest.mark.parametrize("body,why", [("height=1.75,knee=0.3", "not NAME=VALUE"), ("height=2.5", "out of range"),
                                      ("head=0.3,torso=0.4,thigh=0.36", "cannot be renormalised"),
                                      ("A+Z", "not a preset")])  # fmt: skip
def test_bad_bodies_are_one_line_errors(tmp_path, capsys, body, why):
    for argv in (["dm", "sample", str(tmp_path), "--morph", body, "--out", str(tmp_path / "x.policy")],
                 ["eval", "base/walk", "--morph", body]):  # fmt: skip
        rc = cli.main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and why in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.policy").exists()


def test_models_that_cannot_make_a_runnable_policy_are_clear_errors(model_dir, tmp_path, capsys):
    syn = tmp_path / "syn"
    assert cli.main(["dm", "train", "--profile", "quick", "--out", str(syn), "--steps", "2", "--n", "4", "--threads",
                     "1", "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    cases = [(syn, ["--morph", "A"], "SYNTHETIC"), (model_dir, ["--morph", "A"], "FILE.policy"),
             (tmp_path / "none", ["--morph", "A"], "no checkpoint"), (model_dir, ["--terrain", "0.5,0.5"], "--morph"),
             (model_dir, ["--morph", "A", "--n", "3"], "--n and --at")]  # fmt: skip
    for model, extra, why in cases:
        out = tmp_path / ("x.npz" if why == "FILE.policy" else "x.policy")
        assert _sample(model, out, *extra) == 2, why
        err = capsys.readouterr().err.strip()
        assert why in err and len(err.splitlines()) == 1, err
    assert not list(tmp_path.glob("x.*"))
    # a body-only model (flat ground) cannot be asked for a rough terrain
    with pytest.raises(ValueError, match="flat"):
        B.condition_row([n for n, _, _ in policyset.morph_scalars()], "A", "0.5,0.8")
    with pytest.raises(ValueError, match="not the 10 body parameters"):
        B.condition_row(["walk", "run"], "A")


def test_template_metadata_without_the_files_and_for_big_actors(tmp_path):
    ps = policyset.load(make_set(tmp_path / "set", jobs=[("A", "flat"), ("D", "flat")]))
    gone = dataclasses.replace(ps, meta=[dict(e, folder=str(tmp_path / "moved")) for e in ps.meta])
    with pytest.warns(UserWarning, match="not there"):
        pol = B.runnable_policy(gone, ps.theta[1], "A+3D", generated={"method": "test"})
    assert pol.meta["motion"] == "walk" and pol.meta["generated"]["template"]["read"].startswith("manifest")
    assert pol.meta["generated"]["template"]["job"] == ps.labels[1] and pol.actor.action_std == 0.05
    # the big actor's input normalisation is not in theta: it comes from the template's file
    big = tmp_path / "big"
    big.mkdir()
    man = {"set": "big", "jobs": {}, "builds": []}
    for k, body in enumerate("AB"):
        actor = P.BigActor(225, action_std=0.05)
        with torch.no_grad():
            actor.norm.mean.fill_(k + 1.0)
            actor.norm.var.fill_(k + 2.0)
        f = P.save(big / f"b{k}.policy", actor, dict(motion="walk", reward="tracking",
                                                     morphology=dataclasses.asdict(C.get_morphology(body))))
        man["jobs"][f"b{k}"] = dict(job=f"b{k}", split="train", file=f.name, sha256=P.file_sha256(f), fall_rate=0.0,
                                    condition=dict(motion="walk", body=body))  # fmt: skip
    (big / "manifest.json").write_text(json.dumps(man))
    bps = policyset.load(big)
    pol = B.runnable_policy(bps, bps.theta[0], "B")  # the nearest training body is B: its statistics
    assert pol.actor.norm is not None and float(pol.actor.norm.mean[0]) == 2.0 and float(pol.actor.norm.var[0]) == 3.0
    np.testing.assert_array_equal(pol.theta, bps.theta[0])
    with pytest.raises(FileNotFoundError, match="input normalisation"):
        B.runnable_policy(dataclasses.replace(bps, meta=[dict(e, folder="/nowhere") for e in bps.meta]),
                          bps.theta[0], "B")


def test_old_sample_mode_still_writes_samples_npz(model_dir, capsys):
    assert cli.main(["dm", "sample", "--out", str(model_dir), "--n", "2", "--ddim-steps", "2"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["n"] == 2 and res["samples"] == str(model_dir / "samples.npz") and res["synthetic"] is False


####################################################################################################
# ONNX
####################################################################################################


@pytest.mark.parametrize("arch", ["compact", "big"])
def test_onnx_actions_equal_torch(tmp_path, arch):
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from pdlib.rl import export

    torch.manual_seed(0)
    actor = P.make_actor(arch, 225)
    with torch.no_grad():  # weights and input statistics far from the defaults
        for p in actor.parameters():
            p.add_(0.05 * torch.randn(p.shape))
        if actor.norm is not None:
            actor.norm.mean.copy_(torch.randn(225))
            actor.norm.var.copy_(torch.rand(225) * 4 + 0.01)
    f = P.save(tmp_path / f"{arch}.policy", actor, {"motion": "walk", "reward": "tracking"})
    out = tmp_path / f"{arch}.onnx"
    assert cli.main(["export", str(f), "--onnx", str(out), "--check"]) == 0
    pol = P.load(f)
    obs = np.random.default_rng(1).standard_normal((37, 225)).astype(np.float32) * 3  # some inputs clipped
    with torch.no_grad():
        want = pol.actor(torch.from_numpy(obs)).numpy()
    got = export.onnx_actions(out, obs)
    assert got.shape == (37, 28)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    np.testing.assert_allclose(export.onnx_actions(out, obs[:1]), want[:1], rtol=0, atol=1e-5)  # batch is dynamic
    import onnx

    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert props["policy_sha256"] == P.file_sha256(f) and props["motion"] == "walk"
    assert json.loads(props["input_normalization"]) is (arch == "big")


def test_export_errors_are_one_line(tmp_path, capsys):
    assert cli.main(["export", str(tmp_path / "nope.policy"), "--onnx", str(tmp_path / "x.onnx")]) == 2
    assert "no policy file" in capsys.readouterr().err
    assert cli.main(["export", "base/walk", "--onnx", str(tmp_path / "x.bin")]) == 2
    assert "ends in .onnx" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing left behind


####################################################################################################
# Baselines
####################################################################################################


def test_linear_regression_equals_plain_least_squares():
    ps = policyset.synthetic_policy_set(30, "morph", seed=2, layout=[("w", (6, 3)), ("b", (6,))])
    lr = B.LinearRegression.fit(ps)
    x = np.hstack([np.ones((len(ps), 1)), ps.cond.astype(np.float64)])  # raw units: the same affine model
    w = np.linalg.lstsq(x, ps.theta.astype(np.float64), rcond=None)[0]
    query = policyset.synthetic_policy_set(5, "morph", seed=9, layout=ps.layout).cond
    want = np.hstack([np.ones((5, 1)), query]) @ w
    np.testing.assert_allclose(lr.predict(query), want, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(lr.predict(query[0]), want[0], rtol=1e-5, atol=1e-6)
    # ridge: the normal equations with the intercept unpenalised, in the normalised coordinates
    lam = 3.0
    r = B.LinearRegression.fit(ps, ridge=lam)
    lo, hi = B.cond_bounds(ps)
    xn = np.hstack([np.ones((len(ps), 1)), 2 * (ps.cond - lo) / (hi - lo) - 1])
    pen = lam * np.diag([0.0] + [1.0] * ps.cond.shape[1])
    wr = np.linalg.solve(xn.T @ xn + pen, xn.T @ ps.theta.astype(np.float64))
    np.testing.assert_allclose(r.W, wr, rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="ridge"):
        B.LinearRegression(ridge=-1)
    with pytest.raises(ValueError, match="10 columns"):
        lr.predict(np.zeros(3))


def test_nearest_uses_the_normalised_condition_space():
    cond = np.array([[0.0, 0.0], [10.0, 1.0], [100.0, 0.5]])
    ps = policyset.PolicySet.from_arrays(np.arange(6, dtype=np.float32).reshape(3, 2), cond, ["a", "b"],
                                         layout=[("w", (2,))], cond_ranges=[(0, 100), (0, 1)])  # fmt: skip
    # in raw units (9, 0.05) is nearest to row 1; with both ranges mapped alike, to row 0
    i, theta = B.nearest(ps, [9.0, 0.05])
    assert i == 0 and theta.tolist() == [0.0, 1.0]
    assert B.nearest(ps, [95.0, 0.6])[0] == 2 and B.nearest(ps, [12.0, 0.9])[0] == 1
    # without cond_ranges: the set's own min and max
    ps2 = policyset.PolicySet.from_arrays(ps.theta, cond, ["a", "b"], layout=[("w", (2,))])
    assert B.nearest(ps2, [9.0, 0.05])[0] == 0
    # a set of real bodies: each preset's nearest is itself
    real = policyset.PolicySet.from_arrays(np.eye(4, dtype=np.float32),
                                           np.stack([C.get_morphology(k).to_array() for k in "ABCD"]),
                                           [n for n, _, _ in policyset.morph_scalars()], layout=[("w", (4,))],
                                           cond_ranges=[(lo, hi) for _, lo, hi in policyset.morph_scalars()])  # fmt: skip
    for k, name in enumerate("ABCD"):
        assert B.nearest(real, B.condition_row(real.cond_names, name))[0] == k
