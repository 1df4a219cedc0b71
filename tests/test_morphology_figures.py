"""Paper Figs. 10-11 (pdlib.figures.morphology): the test bodies of a set, the morphology model,
the five-method comparison end to end on a tiny model, the issue's target check, a missing RL
test policy.

The set here is made without RL, as in test_generate: the shipped walk policy with small
perturbations, saved as policy files for four training bodies and one of two test bodies, with a
spec and a manifest of the form pdlib.policyset.builder writes.
"""

import dataclasses
import json

import numpy as np
import pytest
import torch

from pdlib.body import character as C
from pdlib.figures import morphology as MO
from pdlib.rl import policy as P

torch.set_num_threads(1)  # small matmuls; more threads only oversubscribe a shared CPU

SPEC = """name = "tiny_morph"
motion = "walk"
cnp = "base/walk"
samples = 1000

[[group]]
split = "train"
bodies = ["A", "B", "C", "D"]
seeds = [0]

[[group]]
split = "test"
bodies = ["A+D", "A+J"]
seeds = [0]
"""


def make_tiny_set(root, test_built=("A+D",)):
    """A spec file and its folder: train policies for A-D, test policies for ``test_built``."""
    spec, folder, man = new_set(root, "tiny_morph", SPEC)
    base = P.load(P.resolve("base/walk"))
    rng = np.random.default_rng(0)
    jobs = [(b, "train") for b in "ABCD"] + [(b, "test") for b in test_built]
    for body, split in jobs:
        theta = base.theta + 0.002 * rng.standard_normal(base.theta.shape).astype(np.float32)
        write_set_policy(folder, man, f"walk-{body}-s0", theta, body=body, split=split)
    (folder / "manifest.json").write_text(json.dumps(man, indent=1))
    return spec


FLAT = dict(spatial_scale=1.0, depth=0.0, seed=0)


def new_set(root, name, spec_text=None):
    """``(spec file or None, set folder, empty manifest dict)`` of a tiny set under ``root``."""
    spec = None
    if spec_text is not None:
        spec = root / f"{name}.toml"
        spec.write_text(spec_text)
    folder = root / name
    folder.mkdir()
    return spec, folder, {"set": name, "jobs": {}, "builds": []}


def write_set_policy(folder, man, name, theta, body="A", split="train", motion="walk", terrain=FLAT, seed=0):
    """Save ``theta`` as the shipped walk's file under another name, body, motion and terrain into
    a set folder, and add its entry (of the builder's form) to the manifest dict ``man``."""
    base = P.load(P.resolve("base/walk"))
    actor = P.CompactActor(225, action_std=0.05)
    actor.set_theta(np.asarray(theta, np.float32))
    morph = dataclasses.asdict(C.get_morphology(body))
    meta = {k: v for k, v in base.meta.items() if k not in ("format_version", "metrics")}
    meta.update(name=name, motion=motion, morphology=morph, seed=seed, set=dict(name=man["set"], job=name, split=split))
    if terrain is not FLAT:
        meta["terrain"] = terrain
    path = P.save(folder / f"{name}.policy", actor, meta)
    man["jobs"][name] = dict(job=name, split=split, file=path.name, sha256=P.file_sha256(path), fall_rate=0.0,
                             condition=dict(motion=motion, body=body, morphology=morph, terrain=terrain))  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("morph")
    spec = make_tiny_set(root)
    model = MO.morphology_model("quick", set_name=spec, out_dir=root / "run", progress=False, log=None, steps=20,
                                val_every=20)  # fmt: skip
    return root, spec, model


def test_test_bodies_come_from_the_spec_and_say_which_are_built(tiny):
    root, spec, _ = tiny
    tbs = MO.set_test_bodies(spec)
    assert [t.body for t in tbs] == ["A+D", "A+J"] and [t.job for t in tbs] == ["walk-A+D-s0", "walk-A+J-s0"]
    assert tbs[0].file.endswith("walk-A+D-s0.policy") and tbs[0].sha256 and tbs[1].file is None and tbs[1].sha256 is None
    no_test = root / "no_test.toml"
    no_test.write_text(SPEC.split("[[group]]\nsplit = \"test\"")[0].replace("tiny_morph", "no_test"))
    with pytest.raises(ValueError, match="no test split"):
        MO.set_test_bodies(no_test)


def test_morphology_model_loads_a_matching_checkpoint_and_retrains_a_stale_one(tiny):
    root, spec, model = tiny
    assert model.step == 20 and model.cfg.size == "tiny" and model.train_set.cond_names == list(C.Morphology.names())
    assert len(model.train_set) + len(model.val_set) == 4  # quick: one policy per body, 10 % (>= 1) held out
    sha = model.checkpoint_sha256
    logs = []
    again = MO.morphology_model("quick", set_name=spec, out_dir=root / "run", progress=False, log=logs.append, steps=20,
                                val_every=20)  # fmt: skip
    assert again.checkpoint_sha256 == sha and logs and "loaded" in logs[0]
    assert MO.model_checksum(again) == sha
    logs.clear()
    other = MO.morphology_model("quick", set_name=spec, out_dir=root / "run2", progress=False, log=logs.append, steps=10,
                                val_every=10)  # fmt: skip
    assert other.step == 10
    assert MO.model_checksum(other) != sha


def test_an_interrupted_training_is_resumed_not_loaded_as_finished(tiny):
    """A checkpoint written every ``ckpt_every`` steps is not a finished model: one left by an
    interrupted run (the process killed at step 10 of 20) is trained on to its budget; a
    checkpoint from before the flag existed counts as finished when it reached its budget."""
    import shutil

    import torch

    from pdlib.diffusion.dm import PolicyDiffusion

    root, spec, model = tiny
    assert model.finished
    run = root / "run_cut"
    shutil.copytree(root / "run", run)
    pd, opt = PolicyDiffusion.load(run / "checkpoint.pt")
    pd.step, pd.finished, pd.history = 10, False, pd.history[:0]  # as a kill after the step-10 checkpoint leaves it
    torch.save(dict(pd.state(), optimizer=opt), run / "checkpoint.pt")
    logs = []
    again = MO.morphology_model("quick", set_name=spec, out_dir=run, progress=False, log=logs.append, steps=20,
                                val_every=20)  # fmt: skip
    assert any("stopped at step 10 of 20: resuming" in m for m in logs)
    assert again.step == 20 and again.finished and again.checkpoint_sha256 != model.checkpoint_sha256
    legacy = pd.state()
    legacy.pop("finished")
    legacy["step"] = 20
    torch.save(legacy, run / "checkpoint.pt")
    assert PolicyDiffusion.load(run / "checkpoint.pt")[0].finished
    legacy["step"] = 10
    torch.save(legacy, run / "checkpoint.pt")
    assert not PolicyDiffusion.load(run / "checkpoint.pt")[0].finished


def test_compare_methods_end_to_end_with_a_missing_rl_policy(tiny, figdir, monkeypatch):
    root, spec, model = tiny
    cfg = MO.CompareConfig(rollouts=3, seconds=1.5, fmd_stride=4, ddim_steps=4, bodies=("A+D", "A+J"))
    logs = []
    res = MO.compare_methods(model, cfg, set_name=spec, cache=root / "cache", progress=False, log=logs.append)
    json.dumps(res, allow_nan=False)  # plain JSON: NaN stored as None
    assert list(res["bodies"]["A+D"]) == list(MO.METHODS)
    assert list(res["bodies"]["A+J"]) == ["generated", "default", "nearest", "linear"]  # no RL policy for A+J
    (skip,) = res["skipped"]
    assert skip["body"] == "A+J" and skip["method"] == "rl"
    assert "walk-A+J-s0" in skip["reason"] and "not built" in skip["reason"] and "pdlib set build" in skip["reason"]
    assert any("walk-A+J-s0" in s for s in logs)
    for ms in res["bodies"].values():
        for r in ms.values():
            assert len(r["dtw"]) == len(r["fmd"]) == len(r["fall"]) == 3 and set(r["fall"]) <= {0, 1}
            assert r["fall_rate"] == pytest.approx(np.mean(r["fall"]))
    assert res["bodies"]["A+D"]["default"]["policy"]["run_on"] == "A+D"
    assert res["bodies"]["A+D"]["nearest"]["policy"]["nearest"] in model.train_set.labels
    assert res["key"]["model_sha256"] == model.checkpoint_sha256 and res["key"]["settings"]["rollouts"] == 3
    assert res["key"]["rl"] == {"A+D": MO.set_test_bodies(spec)[0].sha256, "A+J": None}

    # the cache: the same settings read the file back without a rollout; another setting is another key
    with monkeypatch.context() as mp:
        mp.setattr(MO, "measure", lambda *a, **k: pytest.fail("the cached result was not used"))
        assert MO.compare_methods(model, cfg, set_name=spec, cache=root / "cache", progress=False, log=None) == res
        assert len(list((root / "cache").glob("fig11_tiny_morph_*.json"))) == 1
        with pytest.raises(pytest.fail.Exception):
            MO.compare_methods(model, dataclasses.replace(cfg, seed=1), set_name=spec, cache=root / "cache",
                               progress=False, log=None)  # fmt: skip
        # another list of bodies is another result, but each (body, method) is read back from its entry
        one = MO.compare_methods(model, dataclasses.replace(cfg, bodies=("A+J",)), set_name=spec, cache=root / "cache",
                                 progress=False, log=None)  # fmt: skip
        assert one["bodies"]["A+J"] == res["bodies"]["A+J"]
    assert len(list((root / "cache" / "fig11_tiny_morph_entries").glob("*.json"))) == 9

    rows = MO.summary_table(res)
    assert len(rows) == 9 + 5  # 5 + 4 (body, method) rows, one "all" row per method
    all_gen = next(r for r in rows if r["body"] == "all" and r["method"] == "generated")
    per = [r["fall_rate_pct"] for r in rows if r["body"] != "all" and r["method"] == "generated"]
    assert all_gen["fall_rate_pct"] == pytest.approx(np.median(per)) and all_gen["bodies"] == 2
    assert "| A+J | linear | 3 |" in MO.format_table(rows)
    check = MO.target_check(MO.fall_rates(res))
    assert check["within_rl"]["bodies"] == ["A+D"]  # only A+D has an RL policy
    rep = MO.report(res)
    assert set(rep["checks"]) == {"generated", "nearest", "linear"} and rep["skipped"] == res["skipped"]
    fig, path = MO.fig11(res)
    assert path == figdir / "fig11_morphology_test.png" and path.stat().st_size > 10_000
    with pytest.raises(ValueError, match="not test bodies"):
        MO.compare_methods(model, dataclasses.replace(cfg, bodies=("A+3D",)), set_name=spec, progress=False, log=None)


def test_a_missing_rl_policy_is_a_clear_error_of_method_policy(tiny):
    _, spec, model = tiny
    missing = MO.set_test_bodies(spec)[1]
    with pytest.raises(MO.MissingPolicy, match=r"walk-A\+J-s0 for A\+J is not built yet \(pdlib set build"):
        MO.method_policy("rl", missing, model, MO.CompareConfig(), "base/walk")
    pol, over = MO.method_policy("default", missing, model, MO.CompareConfig(), "base/walk")
    assert over == {"morph": "A+J"} and pol.meta["name"] == "walk"


def _results(falls: dict, n: int = 100) -> dict:
    """A compare_methods-shaped result with given fall rates (the first k of n rollouts fall)."""
    return {"bodies": {b: {m: {"fall": [1] * round(r * n) + [0] * (n - round(r * n))} for m, r in ms.items()}
                       for b, ms in falls.items()}}  # fmt: skip


def test_target_check_on_synthetic_numbers():
    ok = MO.target_check(MO.fall_rates(_results({
        "A+D": {"generated": 0.10, "rl": 0.08, "default": 0.78},
        "A+J": {"generated": 0.05, "rl": 0.06, "default": 0.81},
        "A+H": {"generated": 0.02, "rl": 0.01, "default": 0.10},  # naive below 20 %: not part of part 2
    })))  # fmt: skip
    assert ok["ok"] is True and ok["within_rl"]["ok"] and ok["below_naive"]["ok"]
    assert ok["within_rl"]["method_median_pct"] == pytest.approx(5.0) and ok["within_rl"]["rl_median_pct"] == pytest.approx(6.0)
    assert set(ok["below_naive"]["bodies"]) == {"A+D", "A+J"}

    far = MO.target_check({"X": {"generated": 0.30, "rl": 0.05, "default": 0.90}})
    assert far["within_rl"]["ok"] is False and far["below_naive"]["ok"] is True and far["ok"] is False
    assert far["within_rl"]["diff_pp"] == pytest.approx(25.0)
    worse = MO.target_check({"X": {"generated": 0.40, "rl": 0.38, "default": 0.25}})
    assert worse["within_rl"]["ok"] is True and worse["below_naive"]["ok"] is False and worse["ok"] is False
    edge = MO.target_check({"X": {"generated": 0.15, "rl": 0.10, "default": 0.15}})  # exactly 5 points; naive 15 %
    assert edge["within_rl"]["ok"] is True and edge["below_naive"]["ok"] is None and edge["ok"] is None
    unchecked = MO.target_check({"X": {"generated": 0.5, "default": 0.1}})
    assert unchecked["ok"] is None and "NOT CHECKED" in MO.format_check(unchecked)
    assert "NOT MET" in MO.format_check(far) and "+25.0 pp" in MO.format_check(far)
    base = MO.target_check({"X": {"nearest": 0.2, "rl": 0.18, "default": 0.5}}, method="nearest")
    assert base["ok"] is True and base["method"] == "nearest"


def test_compare_config_profiles_and_slider_body():
    q, f = MO.CompareConfig.for_profile("quick"), MO.CompareConfig.for_profile("full")
    assert (q.rollouts, q.bodies) == (16, ("A+D", "A+J")) and (f.rollouts, f.seconds, f.bodies) == (200, 10.0, None)
    with pytest.raises(ValueError, match="unknown methods"):
        MO.CompareConfig(methods=("generated", "dance"))
    assert MO.slider_body(**dataclasses.asdict(C.get_morphology("A"))) == C.get_morphology("A")
    b = MO.slider_body(height=1.8, thigh=0.36, shin=0.36)  # fractions summing to 1.21: divided by their sum
    assert sum(getattr(b, k) for k in C.FRACTIONS) == pytest.approx(1.0, abs=1e-3) and b.height == 1.8
    assert b.thigh == pytest.approx(b.shin) and b.thigh > C.get_morphology("A").thigh


def test_failure_cases_hull_distance_table_and_figure(tiny, figdir):
    root, spec, model = tiny
    # closed forms: a training body is 0 from itself; a body given by values is as far as its
    # min-max-scaled difference from the nearest training body
    assert MO.hull_distance(model, "A")["distance"] == pytest.approx(0.0, abs=1e-5)
    h = MO.hull_distance(model, "height=2.0")
    assert h["nearest"] in {"A", "B", "C", "D"} and h["distance"] > 0 and h["spacing"] > 0
    d_to_a = abs(2.0 - C.get_morphology("A").height) / (2.0 - 1.4)
    assert h["distance"] <= d_to_a + 1e-6
    cfg = MO.CompareConfig(rollouts=2, seconds=1.0, fmd_stride=4, ddim_steps=4)
    bodies = {"long shins": MO.FAILURE_BODIES["short thighs, long shins"]}
    res = MO.failure_cases(model, bodies, cfg, cache=root / "fig17", progress=False, set_name=spec)
    json.dumps(res, allow_nan=False)
    b = res["bodies"]["long shins"]
    assert b["body"] == "thigh=0.19,shin=0.34" and set(MO.FAILURE_METHODS) <= set(b)
    assert b["default"]["policy"]["run_on"] == "thigh=0.19,shin=0.34"
    (row,) = MO.failure_table(res)
    assert row["generated"]["fall_rate_pct"] == pytest.approx(100 * np.mean(b["generated"]["fall"]))
    assert MO.failure_cases(model, bodies, cfg, cache=root / "fig17", progress=False, set_name=spec) == res  # cached
    fig, path = MO.fig17(res)
    assert path == figdir / "fig17_failure_cases.png" and path.stat().st_size > 10_000
