import numpy as np
import pytest

from pdlib.body import character as C
from pdlib.body import motion as M
from pdlib.sim import render as R


def test_video_has_expected_frames(tmp_path):
    model = C.load_model("A")
    clip = M.load_clip("walk")
    frames = R.render_qpos(model, clip.qpos[:12], height=120, width=160)
    assert frames.shape == (12, 120, 160, 3) and frames.dtype == np.uint8
    assert frames.std() > 5  # not a blank image
    path = R.write_video(tmp_path / "walk.mp4", frames, fps=30)
    back = R.read_video(path)
    assert back.shape == (12, 120, 160, 3)


def test_side_by_side():
    a = np.zeros((3, 10, 8, 3), np.uint8)
    b = np.full((5, 10, 6, 3), 255, np.uint8)
    out = R.side_by_side(a, b)
    assert out.shape == (5, 10, 14, 3)
    assert (out[4, :, :8] == 0).all()  # the shorter video holds its last frame


def test_skeleton_fallback_without_opengl(monkeypatch):
    monkeypatch.setattr(R, "_probe_gl", lambda: "GLError: no display (simulated)")
    model = C.load_model("A")
    with pytest.raises(R.RenderUnavailable, match="no display"):
        R.make_renderer(model, strict=True)
    with pytest.warns(RuntimeWarning, match="skeleton"):
        r = R.make_renderer(model, 120, 160)
    assert isinstance(r, R.SkeletonRenderer)
    frames = R.render_qpos(model, M.load_clip("walk").qpos[:2], renderer=r)
    assert frames.shape[0] == 2 and frames.shape[-1] == 3 and frames.std() > 1
    assert "no OpenGL context" in R.gl_backend_report()


def test_bad_inputs(tmp_path):
    model = C.load_model("A")
    with pytest.raises(ValueError, match="nq"):
        R.render_qpos(model, np.zeros((2, 10)))
    with pytest.raises(ValueError, match="shape"):
        R.write_video(tmp_path / "x.mp4", np.zeros((4, 4, 3), np.uint8))


def test_policy_video_every_and_terrain():
    from pdlib.rl import policy as P

    pol = P.load(P.resolve("base/walk"))
    full = R.policy_video(pol, seconds=0.3, seed=0, height=64, width=64)
    half = R.policy_video(pol, seconds=0.3, seed=0, height=64, width=64, every=2)
    assert len(half) == (len(full) + 1) // 2 and len(full) >= 8  # every second control step
    np.testing.assert_array_equal(half[0], full[0])
    np.testing.assert_array_equal(half[1], full[2])
    rough = R.policy_video(pol, seconds=0.3, seed=0, height=64, width=64, every=2, terrain="0.5,1.0,3")
    assert rough.shape == half.shape and not np.array_equal(rough[0], half[0])  # the ground is drawn
    with pytest.raises(ValueError, match="every"):
        R.policy_video(pol, seconds=0.3, every=0)
