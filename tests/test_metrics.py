"""DTW on point clouds, reference realignment, the Fig. 8 protocol and its box plots."""

import numpy as np
import pytest

from pdlib.body import rotations
from pdlib.evaluation import evaluate as E
from pdlib.evaluation import metrics as Mx
from pdlib.body import motion


def _brute_dtw(sim, ref):
    """The recursion of the issue written as plainly as possible (no shared code with pdlib)."""
    n, m = len(sim), len(ref)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = np.mean(np.sqrt(((sim[i - 1] - ref[j - 1]) ** 2).sum(-1)))
            D[i, j] = c + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return D[n, m] / min(n, m)


@pytest.fixture(scope="module")
def walk_pc():
    return motion.point_cloud(motion.load_clip("walk"))  # (39, 120, 3) at 30 Hz


def test_dtw_of_a_cloud_with_itself_is_zero(walk_pc, rng):
    assert Mx.dtw_distance(walk_pc, walk_pc) == 0.0
    a = rng.normal(size=(17, 5, 3))
    assert Mx.dtw_distance(a, a) == 0.0
    assert Mx.dtw_distance(a, a + 0.1) > 0.0


@pytest.mark.parametrize("n,m,p", [(2, 2, 1), (3, 11, 4), (12, 5, 7), (16, 16, 3), (2, 20, 8)])
def test_dtw_equals_brute_force_recursion(rng, n, m, p):
    sim, ref = rng.normal(size=(n, p, 3)), rng.normal(size=(m, p, 3))
    want = _brute_dtw(sim, ref)
    assert Mx.dtw_distance(sim, ref) == pytest.approx(want, rel=1e-9)
    D, path = Mx.dtw_path(Mx.cost_matrix(sim, ref))
    assert D[n, m] / min(n, m) == pytest.approx(want, rel=1e-9)
    assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (n - 1, m - 1)
    assert np.all(np.diff(path, axis=0) >= 0) and np.all(np.diff(path, axis=0).sum(1) >= 1)


def test_dtw_batch_with_ragged_lengths_equals_pairs(rng):
    ref = rng.normal(size=(9, 6, 3))
    sims = [rng.normal(size=(T, 6, 3)) for T in (4, 9, 13, 2)]
    got = Mx.dtw_distance_batch(sims, ref, chunk=3)  # chunks of 3 and 1, padded inside a chunk
    assert got == pytest.approx([_brute_dtw(s, ref) for s in sims], rel=1e-9)
    refs = [rng.normal(size=(T, 6, 3)) for T in (7, 3, 5, 10)]
    got = Mx.dtw_distance_batch(sims, refs)
    assert got == pytest.approx([_brute_dtw(s, r) for s, r in zip(sims, refs)], rel=1e-9)


def test_time_stretched_copy_scores_below_a_millimetre(walk_pc, rng):
    # Half speed by holding each frame for two frames: every frame of the copy *is* a frame of
    # the reference, so DTW can match them at zero cost while frame-by-frame comparison drifts.
    slow = np.repeat(walk_pc, 2, axis=0)  # (78, 120, 3)
    assert Mx.dtw_distance(slow, walk_pc) < 1e-3
    assert Mx.frame_distance(slow, walk_pc) > 1e-2
    # A non-uniform warp (random holds) with 0.2 mm of noise on every point.
    idx = np.sort(np.r_[np.arange(len(walk_pc)), rng.choice(len(walk_pc), 30)])  # every frame, 30 held
    warped = walk_pc[idx] + 2e-4 * rng.normal(size=(len(idx), *walk_pc.shape[1:]))
    assert np.diff(idx).max() == 1 and len(idx) == len(walk_pc) + 30
    assert Mx.dtw_distance(warped, walk_pc) < 1e-3
    assert Mx.frame_distance(warped, walk_pc) > 1e-2
    # time_warp(0.5) interpolates: its odd frames are in-between poses the 30 Hz reference does
    # not contain (half a frame of walking is ~2 cm), so DTW is no longer below 1 mm there --
    # but still far below the frame-by-frame distance.
    tw = motion.point_cloud(motion.time_warp(motion.load_clip("walk"), 0.5))
    assert Mx.dtw_distance(tw, walk_pc) < 0.3 * Mx.frame_distance(tw, walk_pc)


def test_dtw_rejects_bad_input(rng):
    a = rng.normal(size=(5, 4, 3))
    with pytest.raises(ValueError, match=r"\(T, P, 3\)"):
        Mx.dtw_distance(a[..., :2], a[..., :2])
    with pytest.raises(ValueError, match=r"\(T, P, 3\)"):
        Mx.dtw_distance(a[0], a)
    with pytest.raises(ValueError, match="4 points per frame and ref 3"):
        Mx.dtw_distance(a, a[:, :3])
    with pytest.raises(ValueError, match="at least 2"):
        Mx.dtw_distance(a[:1], a)
    b = a.copy()
    b[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        Mx.dtw_distance(a, b)
    with pytest.raises(ValueError, match="one reference or one per rollout"):
        Mx.dtw_distance_batch([a, a], [a])


def _yawed_start(qpos0, yaw, xy):
    start = qpos0.copy()
    start[:2] = xy
    qz = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    start[3:7] = rotations.quat_mul(qz, qpos0[3:7])
    return start


@pytest.mark.parametrize("name", ["walk", "crawl"])
def test_heading_from_the_cloud_matches_the_root_quaternion(name):
    clip = motion.load_clip(name)
    _, heading = Mx.root_frame(motion.point_cloud(clip))
    want = rotations.heading(clip.root_quat)
    assert np.allclose(np.angle(np.exp(1j * (heading - want))), 0.0, atol=1e-9)


def test_align_reference_moves_the_start_and_is_rigid():
    q = motion.load_clip("walk").qpos
    start = _yawed_start(q[0], yaw=2.0, xy=(3.0, -1.5))
    q[:, 3:7] = rotations.quat_mul(np.array([np.cos(0.4), 0, 0, np.sin(0.4)]), q[:, 3:7])  # ref yawed by 0.8
    out = Mx.align_reference(q, start)
    assert np.allclose(out[0, :2], (3.0, -1.5)) and out[0, 2] == q[0, 2]
    assert rotations.heading(out[0, 3:7]) == pytest.approx(rotations.heading(start[3:7]))
    assert np.array_equal(out[:, 7:], q[:, 7:])
    pc, pc_out = motion.point_cloud(q), motion.point_cloud(out)
    # rigid: distances inside each frame, heights and the DTW to itself are unchanged
    assert np.allclose(pc_out[..., 2], pc[..., 2])
    assert np.allclose(np.linalg.norm(pc_out[:, 0] - pc_out[:, 50], axis=-1),
                       np.linalg.norm(pc[:, 0] - pc[:, 50], axis=-1))  # fmt: skip
    # the cloud-only version does the same when the start pose is the reference's own, yawed
    via_pc = Mx.align_point_cloud(pc, motion.point_cloud(start[None]))
    assert np.abs(via_pc - pc_out).max() < 1e-9


def test_compare_policies_and_metric_boxes(figdir, rng):
    import matplotlib

    matplotlib.use("Agg")
    from pdlib.figures import plots

    t = np.arange(60) / 30.0
    ref = Mx.reference_point_cloud("walk", "A", t)  # (60, 120, 3)
    stand = np.repeat(ref[:1], 60, axis=0)  # a policy that stands still
    rollouts = {
        "generated": E.as_rollouts([ref + 0.01 * rng.normal(size=ref.shape) for _ in range(4)], [0, 0, 0, 0]),
        "rl": E.as_rollouts([ref + 0.02 * rng.normal(size=ref.shape) for _ in range(4)], [0, 1, 0, 0]),
        "default": E.as_rollouts([stand] * 4, [1, 1, 1, 0]),
    }
    res = E.compare_policies(rollouts, ref)  # no encoder: DTW and falls only
    assert set(res) == {"generated", "rl", "default"} and res["rl"]["dtw"].shape == (4,)
    assert res["default"]["dtw"].min() > 5 * res["rl"]["dtw"].max() > 5 * res["generated"]["dtw"].min()
    assert E.summarise(res)["default"]["fall"] == 75.0
    assert E.compare_policies(rollouts, ref, floor_motion=True)["default"]["fall"].sum() == 0
    res["generated"]["fmd"] = rng.random(4)
    res["rl"]["fmd"] = np.r_[rng.random(3), np.nan]
    res["default"]["fmd"] = 5 + rng.random(4)
    fig = plots.metric_boxes(res, title="walk on A+B")
    assert len(fig.axes) == 3
    assert [a.get_title() for a in fig.axes] == ["DTW", "FMD", "fall rate"]
    grouped = plots.metric_boxes({"A+B": res, "A+C": res})
    assert len(grouped.axes) == 3 and [t.get_text() for t in grouped.axes[0].get_xticklabels()] == ["A+B", "A+C"]
    assert plots.save_figure(fig, "fig08_test").is_file()
