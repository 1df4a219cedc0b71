"""Paper Fig. 12 (pdlib.figures.terrain): the body + terrain model on two sets, the grid of
unseen terrains x test bodies end to end on a tiny model, the paper's two numbers against a
hand count, the cache, and the config's errors.

The sets are made without RL (as test_morphology_figures): the shipped walk with small
perturbations, saved as policy files with a manifest of the builder's form; the terrain set is
body A on two rough terrains.
"""

import dataclasses
import json

import numpy as np
import pytest
import torch

from pdlib.figures import terrain as TE
from pdlib.rl import policy as P

from test_morphology_figures import make_tiny_set, new_set, write_set_policy

torch.set_num_threads(1)


def make_tiny_terrain_set(root):
    """A set folder (manifest.json + 2 files): walk on A over two rough terrains."""
    _, folder, man = new_set(root, "tiny_terrain")
    base = P.load(P.resolve("base/walk"))
    rng = np.random.default_rng(1)
    for k, terr in enumerate((dict(spatial_scale=0.5, depth=0.1, seed=1), dict(spatial_scale=1.2, depth=0.25, seed=2))):
        theta = base.theta + 0.002 * rng.standard_normal(base.theta.shape).astype(np.float32)
        write_set_policy(folder, man, f"walk-A-t{k}-s0", theta, terrain=terr)
    (folder / "manifest.json").write_text(json.dumps(man, indent=1))
    return folder


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from pdlib.figures import morphology as MO

    root = tmp_path_factory.mktemp("terrain")
    spec = make_tiny_set(root)
    terr = make_tiny_terrain_set(root)
    kw = dict(progress=False, log=None, steps=20, val_every=20)
    models = dict(terrain=TE.terrain_model("quick", out_dir=root / "run_t", sets=(spec, terr), **kw),
                  morph=MO.morphology_model("quick", set_name=spec, out_dir=root / "run_m", **kw))  # fmt: skip
    return root, spec, models


def test_the_terrain_model_reads_both_sets_with_12_conditions(tiny):
    _, _, models = tiny
    ps = models["terrain"].train_set
    names = ps.cond_names + (models["terrain"].val_set.cond_names if models["terrain"].val_set else [])
    assert ps.cond_names[-2:] == ["spatial_scale", "depth"] and len(ps.cond_names) == 12 and names
    labels = ps.labels + (models["terrain"].val_set.labels if models["terrain"].val_set else [])
    assert sorted(labels) == sorted([f"walk-{b}-s0" for b in "ABCD"] + ["walk-A-t0-s0", "walk-A-t1-s0"])
    assert models["morph"].train_set.cond_names == ps.cond_names[:10]


def test_compare_end_to_end_summary_cache_and_figure(tiny, figdir, monkeypatch):
    root, spec, models = tiny
    cfg = TE.TerrainConfig(rollouts=3, seconds=0.5, ddim_steps=4, terrains=("0.875,0.21,104", "1.3,0.14,105"),
                           bodies=("A+D", "A+J"))  # fmt: skip
    logs = []
    res = TE.compare(models, cfg, cache=root / "cache", progress=False, log=logs.append, set_name=spec)
    json.dumps(res, allow_nan=False)
    for t in cfg.terrains:
        assert list(res["results"][t]["A+D"]) == ["generated", "rl", "morph_only", "linear"]
        assert list(res["results"][t]["A+J"]) == ["generated", "morph_only", "linear"]  # no RL test policy for A+J
        for ms in res["results"][t].values():
            for r in ms.values():
                assert len(r["fall"]) == 3 and r["fall_rate"] == pytest.approx(np.mean(r["fall"]))
    assert {s["body"] for s in res["skipped"]} == {"A+J"} and any("A+J" in s and "pdlib set build" in s for s in logs)
    # the generated policy carries its terrain; the flat-trained ones are run on it
    gen = TE.method_policy("generated", TE.MO.set_test_bodies(spec)[0], "0.875,0.21,104", models, cfg, "base/walk")
    assert gen[0].meta["terrain"]["depth"] == pytest.approx(0.21) and gen[1] == {}
    rl = TE.method_policy("rl", TE.MO.set_test_bodies(spec)[0], "0.875,0.21,104", models, cfg, "base/walk")
    assert rl[1] == {"terrain": "0.875,0.21,104"}
    lin = TE.method_policy("linear", TE.MO.set_test_bodies(spec)[0], "0.875,0.21,104", models, cfg, "base/walk")
    assert lin[0].meta["generated"]["method"] == "linear" and lin[0].meta["terrain"]["depth"] == pytest.approx(0.21)

    # the paper's numbers against a hand count over the combinations with both methods
    d = [100 * (res["results"][t]["A+D"]["rl"]["fall_rate"] - res["results"][t]["A+D"]["generated"]["fall_rate"])
         for t in cfg.terrains]  # fmt: skip
    s = TE.summary(res)
    assert s["combinations"] == 2 and s["improved_pct"] == pytest.approx(100 * np.mean(np.array(d) > 0))
    assert s["mean_improvement_pp"] == pytest.approx(np.mean(d))
    assert s["improved_pct"] + s["worse_pct"] + s["ties_pct"] == pytest.approx(100)
    assert "paper 63.73 %" in TE.format_summary(s)
    assert TE.summary(res, "generated", "default")["improved_pct"] is None  # not measured: said, not invented
    g, bodies, terrains = TE.rate_grid(res, "rl")
    assert bodies == ["A+D", "A+J"] and terrains == list(cfg.terrains) and np.isnan(g[1]).all() and np.isfinite(g[0]).all()

    # the cache: a rerun measures nothing; another rollout seed is measured again
    import pdlib.evaluation.evaluate as E

    with monkeypatch.context() as mp:
        mp.setattr(E, "rollouts", lambda *a, **k: pytest.fail("the cached entry was not used"))
        mp.setattr(TE, "method_policy", lambda *a, **k: pytest.fail("a cached entry's policy was made again"))
        again = TE.compare(models, cfg, cache=root / "cache", progress=False, log=None, set_name=spec)
        assert again["results"] == res["results"]
        with pytest.raises(pytest.fail.Exception):
            TE.compare(models, dataclasses.replace(cfg, seed=1), cache=root / "cache", progress=False, log=None,
                       set_name=spec)  # fmt: skip
    fig, path = TE.fig12(res)
    assert path == figdir / "fig12_terrain_morphology.png" and path.stat().st_size > 10_000
    assert TE.best_combination(res)[1] == "A+D"
    # the video: RL (here missing for A+J: the naive policy stands in, labelled) beside the generated one
    mp4 = TE.fig12_video(models, "0.875,0.21,104", "A+J", seconds=0.5, ddim_steps=4, set_name=spec)
    assert mp4 == figdir / "fig12_terrain_morphology.mp4" and mp4.stat().st_size > 1000


def test_terrain_config_errors():
    with pytest.raises(ValueError, match="flat"):
        TE.TerrainConfig(terrains=("1.0,0.0,1",))
    with pytest.raises(ValueError, match="unknown methods"):
        TE.TerrainConfig(methods=("generated", "oracle"))
    with pytest.raises(ValueError, match="include 'generated'"):
        TE.TerrainConfig(methods=("rl",))
    with pytest.raises(ValueError, match="out of range"):
        TE.TerrainConfig(terrains=("3.0,0.2,1",))
    q = TE.TerrainConfig.for_profile("quick")
    assert q.rollouts == 8 and len(q.terrains) == 1 and q.bodies == ("A+D",) and "linear" in q.methods
    assert TE.TerrainConfig.for_profile("full").terrains == TE.TEST_TERRAINS
