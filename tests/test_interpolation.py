"""Direct weight interpolation between policies, the clocks of a path, and measuring a path."""

import numpy as np
import pytest

from pdlib.figures import interpolation as IP
from pdlib.rl import policy as P

SET = "pdlib/data/policies/walk_morph"


@pytest.fixture(scope="module")
def ends():
    return P.load(P.resolve("base/walk")), P.load(f"{SET}/walk-A-s0.policy")


def test_clock_motion():
    assert IP.clock_motion("walk", "walk_fast", 0.0) == "walk"
    assert IP.clock_motion("walk", "walk_fast", 1.0) == "walk_fast"
    assert IP.clock_motion("walk", "walk_fast", 0.5) == "walk@1.15x"
    assert IP.clock_motion("walk_slow", "walk_fast", 0.5) == "walk@1.025x"
    assert IP.clock_motion("walk@0.5x", "walk@1.5x", 0.5) == "walk"  # speed 1 exactly: the clip itself
    assert IP.clock_motion("walk", "punch", 0.4) == "walk" and IP.clock_motion("walk", "punch", 0.6) == "punch"
    assert IP.base_speed("walk_fast@2x") == ("walk", 2.6)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        IP.clock_motion("walk", "run", 1.5)


def test_weight_policy_ends_are_the_ends_and_midpoint_is_the_mean(ends):
    a, b = ends
    assert np.array_equal(IP.weight_policy(a, b, 0.0).theta, a.theta)
    assert np.array_equal(IP.weight_policy(a, b, 1.0).theta, b.theta)
    mid = IP.weight_policy(a, b, 0.5)
    np.testing.assert_allclose(mid.theta, (a.theta.astype(np.float64) + b.theta) / 2, atol=1e-7)
    assert mid.meta["interpolated"]["s"] == 0.5 and mid.meta["motion"] == "walk"
    assert mid.meta["interpolated"]["a"] == IP.policy_id(a) != IP.policy_id(b)
    assert np.array_equal(a.theta, P.load(P.resolve("base/walk")).theta)  # the ends are not changed


def test_weight_policy_refuses_other_bodies_and_layouts(ends):
    a, _ = ends
    with pytest.raises(ValueError, match="'morph'"):
        IP.weight_policy(a, P.load(f"{SET}/walk-D-s0.policy"), 0.5)
    with pytest.raises(ValueError, match="layouts"):
        IP.weight_policy(a, P.load(P.resolve("base/walk_big")), 0.5)


def test_measure_path_is_seeded_and_cached(ends, tmp_path, monkeypatch):
    a, b = ends
    cfg = IP.PathConfig(points=2, rollouts=2, seconds=1.5)
    key = dict(a=IP.policy_id(a), b=IP.policy_id(b))
    r1 = IP.measure_path(lambda s: IP.weight_policy(a, b, s), "walk", "walk", cfg, label="t", cache=tmp_path, key=key,
                         progress=False)  # fmt: skip
    assert [p["s"] for p in r1["points"]] == [0.0, 1.0] and r1["thetas"].shape == (2, a.theta.size)
    for p in r1["points"]:
        assert 0.0 <= p["fall_rate"] <= 1.0 and len(p["per_rollout"]["dtw"]) == 2
    assert len(list(tmp_path.glob("path_t_*.json"))) == 1
    r2 = IP.measure_path(lambda s: IP.weight_policy(a, b, s), "walk", "walk", cfg, label="t", cache=tmp_path, key=key,
                         progress=False)  # fmt: skip
    assert r2["wall_s"] == r1["wall_s"] and r2["points"] == r1["points"]  # read back, not rerun
    # an interrupted path resumes from its measured points
    next(tmp_path.glob("path_t_*.json")).unlink()
    (point,) = [p for p in tmp_path.glob("path_t_*.points/01.json")]
    point.unlink()
    calls, real = [], IP.measure_point
    monkeypatch.setattr(IP, "measure_point", lambda *a, **k: calls.append(1) or real(*a, **k))
    r3 = IP.measure_path(lambda s: IP.weight_policy(a, b, s), "walk", "walk", cfg, label="t", cache=tmp_path, key=key,
                         progress=False)  # fmt: skip
    assert len(calls) == 1 and [p["per_rollout"] for p in r3["points"]] == [p["per_rollout"] for p in r1["points"]]
    fresh = IP.measure_path(lambda s: IP.weight_policy(a, b, s), "walk", "walk", cfg, label="t", progress=False)
    assert [p["per_rollout"] for p in fresh["points"]] == [p["per_rollout"] for p in r1["points"]]  # same seeds
    summ = IP.path_summary(r1)
    assert summ["worst_s"] in (0.0, 1.0) and np.isnan(summ["speed_spearman"])  # two points: no rank correlation
    # the curves, with the end clip's own speed and cadence dotted beside the policies'
    from pdlib.evaluation import gait

    monkeypatch.setenv("PDLIB_FIGURES", str(tmp_path / "figs"))
    fig, png = IP.plot_paths([r1], "paths_test")
    assert png.is_file() and png.stat().st_size > 10_000
    clip = gait.clip_gait("walk")
    for ax, k in ((fig.axes[1], "forward_speed"), (fig.axes[2], "step_frequency")):
        dotted = [ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == ":"]
        assert dotted == pytest.approx([clip[k]])


def test_the_fine_tuned_set_is_the_first_one_built_in_full():
    """Figs. 22-23 use the fast walks fine-tuned from the motion set's walk once all are built,
    else those fine-tuned from base/walk; each set names its own walk and contrast."""
    from pdlib.policyset.builder import load_spec

    want = next((n for n in IP.FT_SETS if len(IP.set_policies(n)) == len(load_spec(n).jobs)), IP.FT_SET)
    assert IP.ft_set() == want and list(IP.FT_SETS)[-1] == IP.FT_SET
    for name, ends in IP.FT_SETS.items():
        assert {j.cnp for j in load_spec(name).jobs} == {ends["walk"]}  # the walk is the fast walks' CNP
    with pytest.raises(ValueError, match="unknown fine-tuned set 'nope'"):
        IP.ft_paths("quick", set_name="nope")


def test_clip_labels_are_spread_apart_and_stay_in_the_panel():
    # far apart: unchanged; close: pushed to the gap, as little as possible; at the top: pushed back down
    assert IP._spread([0.1, 0.5, 0.9], gap=0.09) == [0.1, 0.5, 0.9]
    got = IP._spread([0.40, 0.42, 0.43], gap=0.1)
    assert np.allclose(got, [0.40, 0.50, 0.60])
    got = IP._spread([0.2, 0.97, 0.99], gap=0.1)
    assert np.allclose(got, [0.2, 0.9, 1.0]) and min(np.diff(got)) >= 0.1 - 1e-12
    assert IP._spread([], gap=0.1) == []
