"""The motion-combination model (pdlib.figures.motion_model, paper Figs. 13-16) end to end on a
tiny model: cluster centres, condition interpolation on the interpolated clock, both paths
measured, their curvature (a direct path is straight in PCA space: closed form), the report's
check and the figures.

The set is made without RL (as test_morphology_figures): the shipped walk plus a per-motion
offset (so the clusters separate) and small per-seed noise, saved as policy files with a spec and
a manifest of the builder's form.
"""

import json

import numpy as np
import pytest
import torch

from pdlib.figures import interpolation as IP
from pdlib.figures import motion_model as MM
from pdlib.rl import policy as P

from test_morphology_figures import new_set, write_set_policy

torch.set_num_threads(1)

MOTIONS = ("walk", "walk_fast", "punch")
SPEC = """name = "tiny_motions"
cnp = "base/tpose"
samples = 1000
""" + "".join(f'\n[[group]]\nmotion = "{m}"\nseeds = [0, 1]\n' for m in MOTIONS)


def make_tiny_motion_set(root):
    spec, folder, man = new_set(root, "tiny_motions", SPEC)
    base = P.load(P.resolve("base/walk"))
    rng = np.random.default_rng(0)
    for motion in MOTIONS:
        offset = 0.01 * rng.standard_normal(base.theta.shape).astype(np.float32)
        for seed in (0, 1):
            theta = base.theta + offset + 0.001 * rng.standard_normal(base.theta.shape).astype(np.float32)
            write_set_policy(folder, man, f"{motion}-A-s{seed}", theta, motion=motion, seed=seed)
    (folder / "manifest.json").write_text(json.dumps(man, indent=1))
    return spec


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("motions")
    spec = make_tiny_motion_set(root)
    model = MM.motion_model("quick", set_name=spec, out_dir=root / "run", progress=False, log=None, steps=20, val_every=20)
    return root, spec, model


def test_the_model_is_conditioned_on_pca_scores_and_knows_the_cluster_centres(tiny):
    _, _, model = tiny
    assert model.condition.kind == "pca" and 1 <= model.condition.k <= 12
    # every policy trains it (paper Table 1: validation N/A): k = N - 1 components of 6 policies
    assert len(model.train_set) == 6 and model.val_set is None and model.condition.k == 5
    # each seed at its motion's centre, all components on one scale, per-number normalisation and a
    # schedule that reaches noise (MM.TRAIN; docs/diffusion-notes.md)
    assert model.condition.by == "motion" and model.condition.scale == "common"
    assert model.cfg.normalization == "param" and model.cfg.diffusion.beta_end == 0.1
    from pdlib.policyset.pca import motion_labels

    labels = motion_labels(model.train_set)
    for m in set(labels):
        idx = [i for i, x in enumerate(labels) if x == m]
        want = (model.train_set.theta[idx].astype(np.float64) - model.condition.mean) @ model.condition.components.T
        np.testing.assert_allclose(MM.cluster_scores(model, m), want.mean(0), rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="no training policy of 'cartwheel'"):
        MM.cluster_scores(model, "cartwheel")


def test_condition_policy_runs_on_the_interpolated_clock(tiny):
    _, _, model = tiny
    mid = MM.condition_policy(model, "walk", "walk_fast", 0.5, ddim_steps=4)
    assert mid.motion == "walk@1.15x" and mid.meta["generated"]["s"] == 0.5
    assert mid.meta["generated"]["method"] == "condition_interpolation" and np.isfinite(mid.theta).all()
    assert MM.condition_policy(model, "walk", "walk_fast", 1.0, ddim_steps=4).motion == "walk_fast"
    # the same seed: the same policy; the ends are the model's samples at the cluster centres
    again = MM.condition_policy(model, "walk", "walk_fast", 0.5, ddim_steps=4)
    np.testing.assert_array_equal(mid.theta, again.theta)


def tiny_paths(tiny, monkeypatch, cache: str, **kw):
    """MM.paths on walk -> walk_fast of the tiny set, 3 points x 2 rollouts of 1 s."""
    root, spec, model = tiny
    cfg = IP.PathConfig(points=3, rollouts=2, seconds=1.0)
    monkeypatch.setattr(IP.PathConfig, "for_profile", classmethod(lambda cls, profile=None, **o: cfg))
    return MM.paths(model, "quick", (("walk", "walk_fast"),), set_name=spec, cache=root / cache, progress=False,
                    ddim_steps=4, **kw)  # fmt: skip


def test_paths_report_curvature_and_figures(tiny, figdir, monkeypatch):
    root, spec, model = tiny
    res = tiny_paths(tiny, monkeypatch, "cache")
    assert [r["method"] for r in res] == ["condition", "direct"] and all(r["pair"] == ["walk", "walk_fast"] for r in res)
    assert [p["motion"] for p in res[0]["points"]] == ["walk", "walk@1.15x", "walk_fast"]
    pca, ps, labels = MM.set_pca(spec)
    assert len(ps) == 6 and sorted(set(labels)) == sorted(MOTIONS)
    # direct interpolation is a straight line in weight space, and so in any linear projection of it
    c = MM.curvature(res[1], pca)
    assert c["theta"]["length_over_chord"] == pytest.approx(1.0, abs=1e-6)
    assert c["pca2"]["length_over_chord"] == pytest.approx(1.0, abs=1e-6) and c["pca2"]["max_deviation_rel"] < 1e-6
    own = MM.own_precision(model, ddim_steps=4)
    ts = model.train_set
    assert [r["asked"] for r in own] == ts.labels
    cond = model.cond_of(ts)
    for r in sorted({r["seed"] for r in own}):  # against the distances computed here, one by one
        idx = [i for i, x in enumerate(own) if x["seed"] == r]
        sample = model.sample(cond[idx], ddim_steps=4, seed=r)
        for i, th in zip(idx, sample):
            d = [np.linalg.norm(th.astype(float) - t) for t in ts.theta]
            j = int(np.argmin(d))
            others = [np.linalg.norm(ts.theta[j].astype(float) - ts.theta[k]) for k in range(len(ts)) if k != j]
            assert own[i]["job"] == ts.labels[j] and own[i]["dist"] == pytest.approx(d[j], abs=1e-3)
            assert own[i]["nearest_other"] == pytest.approx(min(others), abs=1e-3)
    # by motion the two seeds of a motion share a condition, and are sampled with DDIM seeds 0 and 1
    assert sorted(r["seed"] for r in own) == [0, 0, 0, 1, 1, 1]
    rep = MM.report(res, pca, own)
    json.dumps(rep)
    assert rep["own_range"]["dist"] == [min(r["dist"] for r in own), max(r["dist"] for r in own)]
    chk = rep["check"]
    assert chk["worst_fall_rate"] == max(p["fall_rate"] for p in res[0]["points"])
    assert chk["ok"] == (chk["worst_fall_rate"] <= 0.2 and chk["spearman"] >= 0.9) or np.isnan(chk["spearman"])
    assert chk["direct"]["worst_fall_rate"] == max(p["fall_rate"] for p in res[1]["points"])
    line = np.stack([ps.theta[0] + s * (ps.theta[-1] - ps.theta[0]) for s in (0.0, 0.5, 1.0)])
    fig, path = MM.fig16(res, pca, ps, labels, extra=[("a straight line", line)])
    assert path == figdir / "fig16_pca_paths.png" and path.stat().st_size > 10_000
    assert any(ln.get_label() == "a straight line" and ln.get_linestyle() == ":" for ln in fig.axes[0].lines)
    assert fig.axes[0].get_title() == "the motion set"  # another set's figure names that set
    assert MM.fig16(res, pca, ps, labels, set_title="motions_fromwalk")[0].axes[0].get_title() == "motions_fromwalk"
    # the right panel: the walks' own 2-D PCA (fitted on the ZOOM motions' policies alone)
    from pdlib.policyset import pca as PCA

    theta = np.asarray(ps.theta, np.float64)
    local = PCA.fit_pca(theta[[i for i, x in enumerate(labels) if x in MM.ZOOM]], 2)
    walk = [c for c in fig.axes[1].collections if c.get_label() == "walk"][0].get_offsets()
    np.testing.assert_allclose(walk, local.project(theta[[i for i, x in enumerate(labels) if x == "walk"]], 2))
    assert "alone" in fig.axes[1].get_title()
    monkeypatch.setattr(IP, "ft_set", lambda: "walk_fast_ft")
    assert MM.ft_lines() == []  # base/walk's fine-tunings are not drawn in the motion set's PCA
    vids = MM.fig14_video(model, s_values=(0.0, 1.0), seconds=0.3, ddim_steps=4)
    assert [p.name for p in vids] == ["fig14_slow_to_fast.png", "fig14_slow_to_fast.mp4"]


def test_end_policies_name_the_build_command_when_missing(tiny):
    _, spec, _ = tiny
    a, b = MM.end_policies(spec, "walk", "punch")
    assert a.motion == "walk" and b.motion == "punch"
    with pytest.raises(FileNotFoundError, match="pdlib set build"):
        MM.end_policies(spec, "walk", "punch", seed=3)


def test_the_figures_are_measured_on_the_set_the_model_was_trained_on(tiny):
    _, _, model = tiny
    assert MM.trained_on(model) == "tiny_motions"  # from its policies' metadata, kept in the checkpoint
    assert MM.model_dir("full", "motions_fromwalk").name == "dm_motions_fromwalk_full"
    assert MM.model_dir("full") == MM.model_dir("full", MM.MOTION_SET)
    with pytest.raises(ValueError, match="trained on the set tiny_motions, not motions: pass set_name='tiny_motions'"):
        MM.make_fig13_16("quick", model=model, set_name="motions")


def test_several_ddim_seeds_are_pooled_point_by_point(tiny, monkeypatch):
    """With samples = 2 each seed's condition path is measured, and pooled: at each s the fall
    rate of all their rollouts and the median over all that stood; the check reads the pool and
    reports each seed beside it."""
    root, spec, model = tiny
    res = tiny_paths(tiny, monkeypatch, "cache2", samples=2)
    assert [(r["method"], r.get("seeds")) for r in res] == [("condition", [0, 1]), ("condition_seed", [0]),
                                                            ("condition_seed", [1]), ("direct", None)]
    pooled, a, b = res[0], res[1], res[2]
    assert not np.array_equal(a["thetas"], b["thetas"])  # two DDIM seeds, two paths
    assert pooled["thetas"].shape == (2,) + a["thetas"].shape
    for i, p in enumerate(pooled["points"]):
        fell = a["points"][i]["per_rollout"]["fell"] + b["points"][i]["per_rollout"]["fell"]
        assert p["rollouts"] == 4 and p["fall_rate"] == pytest.approx(np.mean(fell))
        v = [x for q in (a, b) for x, f in zip(q["points"][i]["per_rollout"]["forward_speed"],
                                                q["points"][i]["per_rollout"]["fell"]) if not f and x is not None]
        assert p["forward_speed"] == (pytest.approx(np.median(v), abs=1e-6) if v else None)
    assert pooled["key"]["settings"]["rollouts"] == 4
    pca, _, _ = MM.set_pca(spec)
    c = MM.curvature(pooled, pca)["pca2"]["length_over_chord"]
    assert c == pytest.approx(np.median([MM.curvature(r, pca)["pca2"]["length_over_chord"] for r in (a, b)]))
    rep = MM.report(res, pca)
    lines = MM.summary_lines(rep).splitlines()
    assert len(lines) == len(rep["paths"]) + 1 and "2 DDIM seeds meet it alone" in lines[-1]
    chk = rep["check"]
    assert chk["worst_fall_rate"] == max(p["fall_rate"] for p in pooled["points"])
    assert [x["seed"] for x in chk["seeds"]] == [0, 1]
    assert chk["seeds"][1]["worst_fall_rate"] == max(p["fall_rate"] for p in b["points"])
    with pytest.raises(ValueError, match="samples"):
        MM.paths(model, "quick", (("walk", "walk_fast"),), set_name=spec, samples=0)
    with pytest.raises(ValueError, match="same grid"):
        MM.pool([a, dict(b, s=[0.0, 1.0])], "x")
