"""Gait measures (forward speed, step frequency) and the interpolation helpers of notebook 05."""

import numpy as np
import pytest

from pdlib.body import character as C
from pdlib.body import motion as M
from pdlib.diffusion import interpolate as I
from pdlib.evaluation import gait

DT = 1.0 / 30.0


def synthetic_walk(speed=1.2, steps_per_s=1.6, seconds=8.0, yaw=0.7):
    """Root moving at ``speed`` along heading ``yaw``; feet swinging past each other at ``steps_per_s``."""
    t = np.arange(int(seconds / DT) + 1) * DT
    h = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    pos = np.zeros((len(t), len(C.BODY_NAMES), 3))
    root = speed * t[:, None] * h + [0.3, -0.2, 0.9] + 0.02 * np.sin(2 * np.pi * steps_per_s * t)[:, None] * side
    pos[:] = root[:, None]
    swing = 0.3 * np.sin(np.pi * steps_per_s * t)  # a stride is two steps
    li, ri = C.BODY_NAMES.index("left_ankle"), C.BODY_NAMES.index("right_ankle")
    pos[:, li] += swing[:, None] * h + 0.1 * side
    pos[:, ri] += -swing[:, None] * h - 0.1 * side
    quat = np.zeros((len(t), len(C.BODY_NAMES), 4))
    quat[..., 0], quat[..., 3] = np.cos(yaw / 2), np.sin(yaw / 2)
    return pos, quat


def test_synthetic_gait_closed_form():
    pos, quat = synthetic_walk(speed=1.2, steps_per_s=1.6)
    assert gait.forward_speed(pos, DT) == pytest.approx(1.2, rel=0.02)
    assert gait.step_frequency(pos, quat, DT) == pytest.approx(1.6, rel=0.01)
    pos, quat = synthetic_walk(speed=0.0, steps_per_s=2.4, yaw=-2.0)
    assert gait.forward_speed(pos, DT) < 0.05  # in place: only the sway
    assert gait.step_frequency(pos, quat, DT) == pytest.approx(2.4, rel=0.01)


def test_time_warped_walk_scales_speed_and_cadence():
    base = gait.clip_gait("walk")
    # the walk clip is one 1.27-s cycle of two steps
    assert base["step_frequency"] == pytest.approx(2 / M.load_clip("walk").duration, rel=0.01)
    for name, k in (("walk_slow", 0.75), ("walk_fast", 1.3)):
        g = gait.clip_gait(name)
        assert g["step_frequency"] / base["step_frequency"] == pytest.approx(k, rel=0.01)
        assert g["forward_speed"] / base["forward_speed"] == pytest.approx(k, rel=0.03)


def test_gait_short_and_bad_input():
    pos, quat = synthetic_walk(seconds=0.5)
    assert np.isnan(gait.forward_speed(pos, DT)) and np.isnan(gait.step_frequency(pos, quat, DT))
    with pytest.raises(ValueError, match="body positions"):
        gait.forward_speed(np.zeros((10, 3)))
    bad = synthetic_walk()[0]
    bad[3, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        gait.forward_speed(bad)
    with pytest.raises(ValueError, match="record=True"):
        gait.gait({"fell": np.zeros(2, bool)})


def test_rollouts_gait_against_the_reference_over_the_same_span():
    """gait() of recorded rollouts: the character's and its reference's speed and cadence over the
    same time span (the reference cut to the rollout's length); a diverged rollout gives NaN, and
    the summary's speed ratio compares each rollout with its own reference."""
    from pdlib.evaluation import evaluate as E

    fast, q = synthetic_walk(speed=1.2, steps_per_s=1.6, seconds=4.0)
    slow, _ = synthetic_walk(speed=0.6, steps_per_s=1.6, seconds=8.0)
    bad = fast.copy()
    bad[5, 0, 0] = np.nan
    rec = dict(sim_pos=[slow[:46], fast, bad], sim_quat=[q[:46], q, q], ref_pos=[fast, fast, fast], ref_quat=[q, q, q])
    g = gait.gait(rec)
    assert g["forward_speed"][:2] == pytest.approx([0.6, 1.2], rel=0.03) and np.isnan(g["forward_speed"][2])
    assert g["ref_forward_speed"][:2] == pytest.approx([1.2, 1.2], rel=0.03)
    assert g["step_frequency"][1] == g["ref_step_frequency"][1] == pytest.approx(1.6, rel=0.02)
    assert np.isnan(g["step_frequency"][0]) and np.isnan(g["ref_step_frequency"][0])  # 1.5 s: too short for a cadence
    s = E.gait_summary(dict(g, fell=np.array([False, False, False])))
    assert s["speed_ratio_median"] == pytest.approx(np.median([0.5, 1.0]), rel=0.03)
    assert s["forward_speed_median"] == pytest.approx(0.9, rel=0.03)
    s = E.gait_summary(dict(g, fell=np.array([True, True, True])))
    assert s["speed_ratio_median"] is None and s["forward_speed_median"] is None
    still = dict(g, ref_forward_speed=np.array([0.05, 0.1, 0.0]), fell=np.zeros(3, bool))  # a motion in place
    assert E.gait_summary(still)["speed_ratio_median"] is None


def test_evaluation_reports_the_gait_of_a_walk_against_its_clip():
    from pdlib.evaluation import evaluate as E
    from pdlib.rl import policy as P

    pol = P.load(P.resolve("base/walk"))
    s = E.summary(pol, n=4, seconds=3.0, seed=0, motion_metrics=True)
    clip = gait.clip_gait("walk")
    assert s["ref_forward_speed_median"] == pytest.approx(clip["forward_speed"], rel=0.1)
    assert s["ref_step_frequency_median"] == pytest.approx(clip["step_frequency"], rel=0.1)
    assert 0.5 < s["speed_ratio_median"] < 1.5  # base/walk walks (1.6 % falls over 256 rollouts)
    res = E.rollouts(pol, n=4, seconds=3.0, seed=0, record=True)
    assert s["forward_speed_median"] == pytest.approx(float(np.median(res["forward_speed"][~res["fell"]])), abs=1e-5)


def test_dominant_frequency_refines_between_bins():
    t = np.arange(300) * DT
    for f in (0.83, 1.37, 2.11):
        assert gait.dominant_frequency(np.sin(2 * np.pi * f * t + 0.4), DT) == pytest.approx(f, abs=0.005)
    assert np.isnan(gait.dominant_frequency(np.ones(100), DT))


def test_lerp_closed_form_and_errors():
    a, b = np.array([[1.0, -2.0], [0.0, 4.0]]), np.array([[3.0, 2.0], [1.0, 0.0]])
    s = I.interpolation_grid(11)
    assert s.tolist() == pytest.approx([i / 10 for i in range(11)])
    path = I.lerp(a, b, s)
    assert path.shape == (11, 2, 2)
    np.testing.assert_allclose(path[0], a)
    np.testing.assert_allclose(path[-1], b)
    np.testing.assert_allclose(path[3], 0.7 * a + 0.3 * b)
    np.testing.assert_allclose(I.lerp(a, b, 0.5), (a + b) / 2)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        I.lerp(a, b, [0.0, 1.2])
    with pytest.raises(ValueError, match="shapes"):
        I.lerp(a, b[0], 0.5)
    with pytest.raises(ValueError, match="at least 2"):
        I.interpolation_grid(1)


def test_path_curvature_closed_forms():
    straight = I.lerp(np.zeros(2), np.array([3.0, 4.0]), I.interpolation_grid(6))
    c = I.path_curvature(straight)
    assert c["length_over_chord"] == pytest.approx(1.0) and c["max_deviation"] == pytest.approx(0.0, abs=1e-12)
    # a half circle of radius 1 from (-1, 0) to (1, 0): length pi over chord 2, deviation 1
    ang = np.linspace(np.pi, 0.0, 2001)
    c = I.path_curvature(np.stack([np.cos(ang), np.sin(ang)], 1))
    assert c["length_over_chord"] == pytest.approx(np.pi / 2, rel=1e-5)
    assert c["max_deviation"] == pytest.approx(1.0) and c["max_deviation_rel"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="coincide"):
        I.path_curvature([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
