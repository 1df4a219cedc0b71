import json
import sys

import numpy as np
import pytest

from pdlib.body import rotations
from pdlib.body import character as C
from pdlib.body import motion as M

# frame counts of the clips shipped in pybullet_data (DeepMimic)
FRAMES = dict(backflip=29, cartwheel=164, crawl=177, dance_a=98, dance_b=153, getup_facedown=183,
              getup_faceup=227, jump=107, kick=47, punch=65, roll=121, run=25, spin=107, spinkick=78, walk=39)  # fmt: skip


def test_fifteen_clips_found():
    assert M.available_clips() == sorted(FRAMES)


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_clip_loads_with_frame_count(name):
    clip = M.load_clip(name)
    assert clip.num_frames == FRAMES[name]
    assert clip.qpos.shape == (FRAMES[name], 35)
    assert np.allclose(np.linalg.norm(clip.root_quat, axis=1), 1.0)
    if name not in M.FLOOR_MOTIONS:
        # frame 0 stands on the ground: the lowest point of the body is within 3 cm of z = 0
        assert abs(M.lowest_points(clip.qpos[:1])[0]) < 0.03


def test_hinges_reproduce_the_ball_joints():
    """FK through the 3-hinge chains equals the product of the file's quaternions."""
    frames, _ = M._load_raw("dance_a")
    clip = M.load_clip("dance_a")

    def local(i):
        q = M._quat_yup_to_zup(frames[:, i : i + 4])
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    hip, ankle, knee_angle = local(16), local(21), frames[:, 20]
    knee = np.stack([np.cos(knee_angle / 2), 0 * knee_angle, -np.sin(knee_angle / 2), 0 * knee_angle], 1)
    expect = rotations.quat_mul(rotations.quat_mul(rotations.quat_mul(clip.root_quat, hip), knee), ankle)
    _, xquat = M.forward_kinematics(clip.qpos)
    got = xquat[:, C.BODY_NAMES.index("right_ankle")]
    assert np.abs(np.abs(np.sum(expect * got, axis=1)) - 1).max() < 1e-9


def test_winding_ball_joints_are_refitted():
    """dance_a's right shoulder Euler angles gain -1 / +1 turn a cycle near gimbal lock; the
    loader re-fits them to the same orientations without winding (a policy cannot see turns)."""
    frames, _ = M._load_raw("dance_a")
    q = M._quat_yup_to_zup(frames[:, 25:29])  # right shoulder, after chest, neck, hip, knee, ankle
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    exact = M._quat_to_hinges(q, "xzy")
    assert np.allclose(np.round((exact[-1] - exact[0]) / (2 * np.pi)), [-1, 0, 1])
    clip = M.load_clip("dance_a")
    ids = [C.JOINT_NAMES.index(f"right_shoulder_{a}") for a in "xzy"]
    a = clip.joints[:, ids]
    assert not clip.winding().any()
    err = np.degrees(M.hinge_orientation_error(a, q, "xzy"))
    assert err.mean() < 2.0 and err.max() < 25.0
    assert np.abs(np.diff(a, axis=0)).max() < 1.0  # smooth: no jump of a turn between frames
    assert np.degrees(M.hinge_orientation_error(exact, q, "xzy")).max() < 1e-6
    # the other ball joints keep their exact angles (left shoulder: frame numbers 39-42)
    q_left = M._quat_yup_to_zup(frames[:, 39:43])
    q_left /= np.linalg.norm(q_left, axis=1, keepdims=True)
    left = clip.joints[:, [C.JOINT_NAMES.index(f"left_shoulder_{a}") for a in "xzy"]]
    assert np.allclose(left, M._quat_to_hinges(q_left, "xzy"))
    for name in M.available_clips():
        assert not M.load_clip(name).winding().any()


def test_sample_is_continuous_across_cycles():
    clip = M.load_clip("walk")
    eps = 1e-6
    a, b = clip.sample([clip.duration - eps, clip.duration + eps])
    assert np.abs(a[:3] - b[:3]).max() < 1e-3
    # the DeepMimic clips are not exactly cyclic: the jump at the wrap is the file's own
    # last-to-first mismatch, never a whole turn (dance_a's shoulder winds by 2 pi a cycle)
    for name in ("walk", "dance_a"):
        c = M.load_clip(name)
        a, b = c.sample([c.duration - eps, c.duration + eps])
        mismatch = np.abs(c.joints[-1] - c.joints[0] - c.winding())
        assert np.all(np.abs(a[7:] - b[7:]) <= mismatch + 1e-3)
        assert np.abs(a[7:] - b[7:]).max() < 0.6
    # after two cycles the character has walked twice the cycle's distance
    d = clip.cycle_offset()
    q = clip.sample([0.0, 2 * clip.duration])
    assert np.allclose(q[1, :2] - q[0, :2], 2 * d)
    T = clip.num_frames - 1  # the last frame's time is the next cycle's first
    assert np.allclose(clip.sample(np.arange(T) / clip.fps), clip.qpos[:T], atol=1e-9)


def test_velocities():
    clip = M.load_clip("run")
    lin, ang = M.body_velocities(clip)
    assert lin.shape == ang.shape == (clip.num_frames, 15, 3)
    # root forward speed equals the clip's displacement over its duration
    d = clip.cycle_offset()
    assert lin[:, 0, 0].mean() == pytest.approx(d[0] / clip.duration, rel=0.1)
    assert np.isfinite(ang).all()


@pytest.mark.parametrize("key", ["J", "I"])  # tall and short
def test_retarget_keeps_feet_on_the_ground(key):
    clip = M.load_clip("walk")
    morph = C.PRESETS[key]
    out = M.retarget(clip, morph)
    assert np.array_equal(out.joints, clip.joints)
    k = morph.leg_length() / C.A.leg_length()
    foot_a = M.lowest_points(clip.qpos, "A", bodies=C.FOOT_BODIES)
    foot = M.lowest_points(out.qpos, morph, bodies=C.FOOT_BODIES)
    assert np.abs(foot - k * foot_a).max() < 0.03  # foot height error below 3 cm
    assert foot.min() > -0.02 and foot.min() < 0.03  # planted, not floating nor sunk
    # the stride scales with leg length
    assert np.ptp(out.root_pos[:, 0]) == pytest.approx(k * np.ptp(clip.root_pos[:, 0]), rel=1e-6)


def test_time_warp():
    clip = M.load_clip("walk")
    slow, fast = M.time_warp(clip, 0.5), M.time_warp(clip, 2.0)
    assert slow.duration == pytest.approx(2 * clip.duration, abs=clip.dt)
    assert fast.duration == pytest.approx(clip.duration / 2, abs=clip.dt)
    assert np.allclose(slow.qpos[0], clip.qpos[0]) and np.allclose(slow.qpos[-1], clip.qpos[-1])
    with pytest.raises(ValueError, match="speed"):
        M.time_warp(clip, 0.0)


def test_point_cloud():
    clip = M.load_clip("walk")
    pc = M.point_cloud(clip)
    assert pc.shape == (clip.num_frames, 15 * 8, 3)
    cube = pc[0, :8]  # the root's cube: 8 corners, edges of 2 * CUBE_HALF
    d = np.linalg.norm(cube[:, None] - cube[None], axis=-1)
    assert np.isclose(np.sort(d[0])[1], 2 * M.CUBE_HALF)
    assert np.isclose(d.max(), 2 * M.CUBE_HALF * np.sqrt(3))
    # the cloud's centroid per body is the body's geom centre in the world
    xpos, xquat = M.forward_kinematics(clip.qpos[:1])
    centres = pc[0].reshape(15, 8, 3).mean(1)
    assert np.allclose(centres[1], xpos[0, 1] + M.cube_centres()[1] @ np.eye(3) * 0 + _rot(xquat[0, 1]) @ M.cube_centres()[1])


def _rot(q):
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix()


def test_errors(monkeypatch):
    with pytest.raises(ValueError, match="unknown clip"):
        M.load_clip("moonwalk")
    M._load_raw.cache_clear()
    monkeypatch.setitem(sys.modules, "pybullet_data", None)  # as if pybullet were not installed
    with pytest.raises(ImportError, match="pip install pybullet"):
        M.load_clip("walk")


def test_corrupt_clip_file(tmp_path, monkeypatch):
    (tmp_path / "humanoid3d_bad.txt").write_text(json.dumps({"Loop": "wrap", "Frames": [[0.1] * 10]}))
    monkeypatch.setattr(M, "motions_dir", lambda: tmp_path)
    M._load_raw.cache_clear()
    with pytest.raises(ValueError, match="expected"):
        M.load_clip("bad")
    M._load_raw.cache_clear()


def test_the_slow_and_fast_walks_are_the_walk_time_warped():
    walk, slow, fast = M.load_clip("walk"), M.load_clip("walk_slow"), M.load_clip("walk_fast")
    assert slow.name == "walk_slow" and fast.name == "walk_fast" and slow.loop == walk.loop
    assert slow.duration == pytest.approx(walk.duration / 0.75, rel=0.02)
    assert fast.duration == pytest.approx(walk.duration / 1.3, rel=0.02)
    # the same poses at the warped times: frame k of the fast walk is the walk ~1.3 k dt in
    k = np.arange(len(fast.qpos))
    assert np.allclose(fast.qpos, walk.replace(loop=False).sample(k * walk.duration / k[-1]), atol=1e-9)
    assert {"walk_slow", "walk_fast", "tpose"} <= set(M.known_motions())
    with pytest.raises(ValueError, match="time-warped"):
        M.load_clip("walk_sideways")


def test_time_warp_by_name_matches_time_warp_and_refuses_bad_names():
    a = M.load_clip("walk@1.15x")
    b = M.time_warp(M.load_clip("walk"), 1.15)
    assert a.name == "walk@1.15x" and a.loop and np.array_equal(a.qpos, b.qpos)
    assert M.warp_of("walk_fast@0.5x") == ("walk_fast", 0.5) and M.warp_of("walk") is None
    assert M.is_known_motion("run@2x") and not M.is_known_motion("moonwalk@2x") and not M.is_known_motion("walk@20x")
    for bad, msg in (("walk@fast", "BASE@SPEEDx"), ("moonwalk@1.1x", "not a clip"), ("walk@0.01x", r"\[0.1, 10\]")):
        with pytest.raises(ValueError, match=msg):
            M.load_clip(bad)
