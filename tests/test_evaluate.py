import json

import numpy as np
import pytest

from pdlib.body import character as C
from pdlib import cli
from pdlib.evaluation import evaluate
from pdlib.rl import ppo
from pdlib.rl import policy as P
from pdlib.sim.env import EnvConfig, ImitationEnv


def test_shipped_tpose_holds_and_fails_on_walk():
    pol = P.load(P.resolve("base/tpose"), expect={"motion": "tpose"})
    still = evaluate.rollouts(pol, n=8, seconds=2.0, seed=0)
    assert still["fall_rate"] == 0.0 and still["mean_tracking_error"] < 0.05
    walk = evaluate.rollouts(pol, n=8, seconds=2.0, seed=0, motion="walk")  # the naive baseline
    assert walk["mean_tracking_error"] > 3 * still["mean_tracking_error"]
    assert walk["seconds"].mean() < still["seconds"].mean()
    assert still["fall_causes"] == {}
    # every fall has at least one cause, each a contact body, the root's height or a blow-up
    falls, causes = int(walk["fell"].sum()), walk["fall_causes"]
    assert falls > 0 and falls <= sum(causes.values()) <= falls * 15  # 13 bodies (not the feet), height, blow-up
    assert set(causes) <= {"root_height", "diverged", *C.BODY_NAMES} and "left_ankle" not in causes


SHIPPED_FROM_TPOSE = ("walk", "run", "dance_a", "cartwheel")  # dance_a: best attempt, not an imitation (README)


def test_shipped_policy_set_descends_from_the_tpose_cnp():
    """The starting policy-set (issue 3): the T-pose CNP and, from it, four motions on A, each
    with its log and a 256-rollout evaluation in its metadata; each falls in fewer than half of
    its rollouts (dance_a: the best attempt, see README; the numbers are stored)."""
    base = P.shipped_policies_dir() / "base"
    tpose = P.load(base / "tpose.policy")
    assert tpose.meta["cnp"] is None and tpose.motion == "tpose"
    for name in SHIPPED_FROM_TPOSE:
        pol = P.load(base / f"{name}.policy", expect={"motion": name})
        assert pol.meta["cnp"] == "tpose" and pol.meta["cnp_lambda"] == 0.02
        assert pol.meta["morphology"] == tpose.meta["morphology"]  # character A
        assert (base / f"{name}.log.csv").is_file()
        ev = pol.meta["metrics"]["eval_256x10s_seed0"]
        assert ev["rollouts"] == 256 and 0.0 <= ev["fall_rate"] < 0.5 and ev["tracking_error"] > 0
        # training started at the (re-centred) T-pose anchor: after one iteration theta is within
        # 0.2 of it (the distance grows with training; dance_a, 40M samples, ends 9.2 away: README)
        first = ppo.load_log(base / f"{name}.log.csv")[0]
        assert first["iteration"] == 1 and 0.0 < first["cnp_dist"] < 0.2


def test_rollouts_are_seeded_and_record_trajectories():
    pol = P.load(P.resolve("base/tpose"))
    a = evaluate.rollouts(pol, n=4, seconds=0.5, seed=3, record=True)
    b = evaluate.rollouts(pol, n=4, seconds=0.5, seed=3)
    assert np.array_equal(a["tracking_error"], b["tracking_error"])
    assert len(a["sim_pos"]) == 4 and a["sim_pos"][0].shape == (15, 15, 3)
    c = evaluate.rollouts(pol, n=4, seconds=0.5, seed=4)
    assert not np.array_equal(a["tracking_error"], c["tracking_error"])  # init noise differs


def test_eval_cli_json(capsys):
    assert cli.main(["eval", "base/tpose", "--rollouts", "4", "--seconds", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["rollouts"] == 4 and 0.0 <= out["fall_rate"] <= 1.0 and out["tracking_error"] >= 0
    assert out["dtw_mean"] >= 0 and "fmd" in out
    by_phase = out["fall_rate_by_start_phase"]
    assert len(by_phase) == 10 and all(f is None or 0.0 <= f <= 1.0 for f in by_phase)
    assert isinstance(out["fall_causes"], dict)


def test_fall_rate_by_start_phase_bins_rollouts_by_where_they_started():
    fell, phase = [True, False, True, True], [0.05, 0.07, 0.55, 0.999]
    assert evaluate.fall_rate_by_phase(fell, phase, bins=2) == [0.5, 1.0]
    tenths = evaluate.fall_rate_by_phase(fell, phase)
    assert tenths[0] == 0.5 and tenths[5] == 1.0 and tenths[9] == 1.0 and tenths[1] is None
    with pytest.raises(ValueError, match="same shape"):
        evaluate.fall_rate_by_phase(fell, phase[:3])


def test_rollouts_report_the_clip_phase_each_rollout_started_at():
    res = evaluate.rollouts(P.load(P.resolve("base/walk")), n=8, seconds=0.2, seed=5)
    assert res["start_phase"].shape == (8,) and np.all((0 <= res["start_phase"]) & (res["start_phase"] < 1))
    assert len(np.unique(res["start_phase"])) > 1  # random start frames


def test_standing_policy_scores_worse_dtw_on_walk_than_the_walk_policy():
    """Issue 5: a policy that only holds a pose is far from the walk; the trained walk is near."""
    walk = evaluate.rollouts(P.load(P.resolve("base/walk")), n=4, seconds=2.0, motion_metrics=True)
    still = evaluate.rollouts(P.load(P.resolve("base/tpose")), n=4, seconds=2.0, motion_metrics=True, motion="walk")
    # it falls within about 1 s (what the fall rate counts); its DTW over that second is still worse
    assert still["fell"].all() and np.nanmedian(still["dtw"]) > 1.3 * np.nanmedian(walk["dtw"])  # measured 1.7x
    # kept standing for the whole 2 s (no early termination), it is far from the walk
    held = evaluate.rollouts(P.load(P.resolve("base/tpose")), n=4, seconds=2.0, motion_metrics=True, motion="walk",
                             early_termination=False)  # fmt: skip
    assert np.nanmedian(held["dtw"]) > 2.5 * np.nanmedian(walk["dtw"])  # measured 3.5x (base/walk of session 8)
    assert np.isfinite(walk["fmd"])
    # the standing character usually falls before one 34-frame FMD window: then FMD is undefined
    assert not np.isfinite(still["fmd"]) or walk["fmd"] < still["fmd"]


def test_diverged_simulation_counts_as_a_fall():
    env = ImitationEnv(EnvConfig(motion="tpose", num_envs=2, nthread=1))
    env.reset(seed=0)
    env._state[1, 1 + 35 + 6] = 1e12  # an absurd joint velocity: MuJoCo resets that data
    _, rew, term, _, info = env.step(np.zeros((2, 28)))
    assert term[1] and not term[0] and rew[1] == 0.0
    assert info["diverged"].tolist() == [False, True]  # what `pdlib train` counts in its log


def test_fall_rate_metric():
    r = evaluate.fall_rate("base/tpose", n=4, seconds=1.0)
    assert r["defined"] and r["n"] == 4 and 0 <= r["falls"] <= 4
    still_on_walk = evaluate.fall_rate("base/tpose", n=4, seconds=3.0, motion="walk")
    assert still_on_walk["fall_rate"] == 1.0  # holding a T-pose while the walk moves on: it falls
    crawl = evaluate.fall_rate("base/tpose", n=2, seconds=0.5, motion="crawl")
    assert crawl["fall_rate"] == 0.0 and not crawl["defined"]


def test_dtw_of_a_fallen_rollout_is_taken_over_the_span_it_survived():
    """One fall must not dominate: its DTW compares the frames it lived with the same frames of
    the reference (issue: a fall at 1.8 s scored 21.9 m against the whole 10-s reference)."""
    from pdlib.evaluation import metrics as Mx
    from pdlib.body import motion as M

    pol = P.load(P.resolve("base/walk"))
    res = evaluate.rollouts(pol, n=6, seconds=3.0, seed=0, motion_metrics=True, morph="D")  # the naive baseline falls
    fell = np.flatnonzero(res["fell"])
    assert len(fell) >= 1
    centres = M.cube_centres(evaluate.env_config_for(pol, morph="D").morph)
    for i in fell:
        n = len(res["sim_pos"][i])
        assert n < 90  # it fell before the 3 s
        sim = M.point_cloud_from_poses(res["sim_pos"][i], res["sim_quat"][i], centres)
        ref = M.point_cloud_from_poses(res["ref_pos"][i][:n], res["ref_quat"][i][:n], centres)
        assert res["dtw"][i] == pytest.approx(Mx.dtw_distance_batch([sim], [ref])[0])
        assert np.isnan(res["dtw_no_fall"][i])
    whole = M.point_cloud_from_poses(res["ref_pos"][fell[0]], res["ref_quat"][fell[0]], centres)
    short = M.point_cloud_from_poses(res["sim_pos"][fell[0]], res["sim_quat"][fell[0]], centres)
    assert res["dtw"][fell[0]] < Mx.dtw_distance_batch([short], [whole])[0]  # the old protocol scored it worse


def test_the_rollout_loop_counts_character_steps_and_records_states():
    from pdlib.sim import rollout

    pol = P.load(P.resolve("base/tpose"))
    r = rollout.run(pol, n=3, seconds=0.5, record=("state", "qpos"), keep_going=True, nthread=1)
    assert r["character_steps"] == 3 * 15 and r["states"].shape[:2] == (15, 3) and r["actions"].shape == (15, 3, 28)
    # the start and the 14 steps before the last, which ends the episode at the time limit
    assert 0 < r["loop_s"] <= r["wall_s"] and all(len(q) == 15 for q in r["sim_qpos"])


def test_start_frames_agree_with_noise_free_rollouts_from_random_starts():
    """tools/start_frames.py (one noise-free rollout per start frame, through reset(starts=...))
    gives each frame the outcome that seeded rollouts starting there have."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import start_frames

    pol = P.load(P.resolve("walk_morph/walk-D-s0"))  # a set's policy: falls from 3 of 37 frames in 2.5 s
    fr = start_frames.start_frames(pol, seconds=2.5)
    falls = ~np.isnan(fr["fell_at_s"])
    assert fr["num_starts"] == 37 and 0 < falls.sum() < 37  # frames before a heel strike fall on D
    res = evaluate.rollouts(pol, n=48, seconds=2.5, seed=3, init_noise=0.0)
    frame = np.array([int(np.argmin(np.abs(fr["phase"] - p))) for p in res["start_phase"]])
    assert np.array_equal(res["fell"], falls[frame]) and res["fell"].any()
    lived = res["seconds"][res["fell"]]
    assert np.allclose(lived, fr["fell_at_s"][frame[res["fell"]]], atol=1 / 30 + 1e-9)
