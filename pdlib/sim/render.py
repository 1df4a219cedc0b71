"""Offscreen rendering and videos: MuJoCo's renderer, or a matplotlib skeleton without OpenGL.

``import pdlib`` sets ``MUJOCO_GL=egl`` on headless Linux unless you set it yourself (do that
before importing mujoco: the backend is chosen at import). If no OpenGL context can be made,
:func:`make_renderer` says why once and returns a :class:`SkeletonRenderer` that draws the
bodies as a stick figure with matplotlib, so notebooks still run.

Typical use::

    frames = render_qpos(model, clip.qpos)            # (T, H, W, 3) uint8
    write_video("figures/walk.mp4", frames, fps=30)
"""

from __future__ import annotations

import os
import shutil
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

DEFAULT_SIZE = (240, 320)  # (height, width) pixels: small videos, as STYLE.md asks


class RenderUnavailable(RuntimeError):
    """No OpenGL context: set MUJOCO_GL (egl, osmesa or glfw) or install the drivers."""


_GL_ERROR: str | None = None


@lru_cache(maxsize=1)
def _probe_gl() -> str | None:
    """None if MuJoCo can render offscreen here, else the reason."""
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        r = mujoco.Renderer(m, 8, 8)
        r.close()
        return None
    except Exception as e:  # any failure to make a context: report it
        return f"{type(e).__name__}: {e}".strip()


def gl_backend_report() -> str:
    """One line for ``pdlib info``: the backend and whether a context could be made."""
    backend = os.environ.get("MUJOCO_GL", "(default)")
    err = _probe_gl()
    if err is None:
        return f"MUJOCO_GL={backend}: offscreen context OK"
    return (f"MUJOCO_GL={backend}: no OpenGL context ({err}); videos fall back to matplotlib "
            "skeletons. Fix: apt-get install libegl1 libgl1 (EGL) or libosmesa6 with MUJOCO_GL=osmesa")  # fmt: skip


####################################################################################################
# Renderers
####################################################################################################


class MujocoRenderer:
    """Thin wrapper over ``mujoco.Renderer`` with a tracking or free camera."""

    def __init__(self, model, height: int = DEFAULT_SIZE[0], width: int = DEFAULT_SIZE[1], shadows: bool = True):
        import mujoco

        self.model = model
        self.shadows = shadows
        self._r = mujoco.Renderer(model, height, width)

    def render(self, data, camera=None) -> np.ndarray:
        import mujoco

        self._r.update_scene(data, camera=camera if camera is not None else -1)
        if not self.shadows:  # software GL: a third of the time per frame (68 -> 22 ms at 320x240, busy 2-core CPU)
            self._r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self._r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return self._r.render().copy()

    def close(self):
        self._r.close()


class SkeletonRenderer:
    """Fallback without OpenGL: a side view of bodies joined to their parents (matplotlib)."""

    def __init__(self, model, height: int = DEFAULT_SIZE[0], width: int = DEFAULT_SIZE[1]):
        self.model, self.height, self.width = model, height, width

    def render(self, data, camera=None) -> np.ndarray:
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        dpi = 80
        fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi)
        FigureCanvasAgg(fig)
        ax = fig.add_axes([0, 0, 1, 1])
        xpos = data.xpos
        parent = self.model.body_parentid
        roots = [b for b in range(1, self.model.nbody) if parent[b] == 0]
        cx = float(np.mean([xpos[b, 0] for b in roots])) if roots else 0.0
        for b in range(1, self.model.nbody):
            p = parent[b]
            if p > 0:
                ax.plot([xpos[p, 0], xpos[b, 0]], [xpos[p, 2], xpos[b, 2]], "-o", color="#a0522d", lw=3, ms=4)
        ax.axhline(0.0, color="0.5", lw=1)
        ax.set_xlim(cx - 1.6, cx + 1.6)
        ax.set_ylim(-0.2, 2.2)
        ax.set_aspect("equal")
        ax.axis("off")
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        return img

    def close(self):
        pass


def make_renderer(model, height: int = DEFAULT_SIZE[0], width: int = DEFAULT_SIZE[1], strict: bool = False,
                  shadows: bool = True):  # fmt: skip
    """A :class:`MujocoRenderer`, or the skeleton fallback (with one warning) if no OpenGL.

    ``strict=True`` raises :class:`RenderUnavailable` instead of falling back. ``shadows=False``
    leaves out shadows and floor reflections (for interactive views: 3x faster without a GPU).
    """
    err = _probe_gl()
    if err is None:
        try:
            return MujocoRenderer(model, height, width, shadows=shadows)
        except Exception as e:  # e.g. a size above the model's offscreen buffer
            err = f"{type(e).__name__}: {e}"
    msg = f"MuJoCo cannot render here ({err}); using the matplotlib skeleton fallback. {gl_backend_report()}"
    if strict:
        raise RenderUnavailable(msg)
    warnings.warn(msg, RuntimeWarning, stacklevel=2)
    return SkeletonRenderer(model, height, width)


####################################################################################################
# Rendering motions
####################################################################################################


def render_qpos(model, qpos: np.ndarray, height: int = DEFAULT_SIZE[0], width: int = DEFAULT_SIZE[1],
                camera="track", renderer=None, progress: bool = False) -> np.ndarray:
    """Frames (T, H, W, 3) uint8 of the model posed at each row of ``qpos`` (T, nq), kinematically."""
    import mujoco

    qpos = np.atleast_2d(qpos)
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos has {qpos.shape[1]} columns, the model has nq={model.nq}")
    data = mujoco.MjData(model)
    own = renderer is None
    r = renderer or make_renderer(model, height, width)
    if isinstance(camera, str) and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        camera = None
    frames = []
    it = qpos
    if progress:
        from pdlib.config import progress_bar as tqdm

        it = tqdm(qpos, desc="render", unit="frame")
    for q in it:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        frames.append(r.render(data, camera))
    if own:
        r.close()
    return np.stack(frames)


def free_camera(lookat=(0.0, 0.0, 0.9), distance: float = 4.0, azimuth: float = 0.0, elevation: float = -10.0):
    """A ``mujoco.MjvCamera`` looking at ``lookat`` (metres) from ``azimuth``/``elevation`` degrees."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def label(frames: np.ndarray, text: str) -> np.ndarray:
    """Frames with ``text`` written in the top-left corner."""
    from PIL import Image, ImageDraw

    out = np.empty_like(frames)
    for i, f in enumerate(frames):
        im = Image.fromarray(f)
        ImageDraw.Draw(im).text((6, 4), text, fill=(20, 20, 20))
        out[i] = np.asarray(im)
    return out


def side_by_side(*videos: np.ndarray, labels: list[str] | None = None) -> np.ndarray:
    """Videos (T_i, H, W, 3) placed left to right; shorter ones hold their last frame."""
    if not videos:
        raise ValueError("side_by_side needs at least one video")
    if labels is not None:
        videos = tuple(label(v, t) for v, t in zip(videos, labels))
    T = max(len(v) for v in videos)
    H = max(v.shape[1] for v in videos)
    padded = []
    for v in videos:
        if len(v) < T:
            v = np.concatenate([v, np.repeat(v[-1:], T - len(v), axis=0)])
        if v.shape[1] < H:
            v = np.pad(v, ((0, 0), (0, H - v.shape[1]), (0, 0), (0, 0)), constant_values=255)
        padded.append(v)
    return np.concatenate(padded, axis=2)


####################################################################################################
# Video files
####################################################################################################


def _ensure_ffmpeg():
    import mediapy

    if shutil.which("ffmpeg") is None:
        try:
            import imageio_ffmpeg
        except ImportError as e:
            raise ImportError("no ffmpeg on PATH: `pip install imageio-ffmpeg` or install ffmpeg") from e
        mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    return mediapy


def write_video(path: str | Path, frames: np.ndarray, fps: float = 30.0) -> Path:
    """Write frames (T, H, W, 3) uint8 as H.264 mp4 (atomically: temp file, then rename)."""
    mediapy = _ensure_ffmpeg()
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"frames must have shape (T, H, W, 3) with T > 0, got {frames.shape}")
    # H.264 wants even sizes
    H, W = frames.shape[1] - frames.shape[1] % 2, frames.shape[2] - frames.shape[2] % 2
    from pdlib.config import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        mediapy.write_video(tmp, frames[:, :H, :W], fps=fps)
    return path


def read_video(path: str | Path) -> np.ndarray:
    """Frames (T, H, W, 3) uint8 of a video file (through imageio-ffmpeg's reader)."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    W, H = meta["size"]
    frames = [np.frombuffer(b, dtype=np.uint8).reshape(H, W, 3) for b in gen]
    return np.stack(frames) if frames else np.zeros((0, H, W, 3), np.uint8)


def show_video(frames: np.ndarray, fps: float = 30.0, **kw):
    """Show frames inline in a notebook (mediapy)."""
    return _ensure_ffmpeg().show_video(frames, fps=fps, **kw)


####################################################################################################
# Policies
####################################################################################################


def policy_rollout_qpos(pol, seconds: float = 4.0, seed: int = 0, **env_overrides):
    """(sim qpos (T, 35), reference qpos (T, 35), fell) of one deterministic rollout of ``pol``
    (:func:`pdlib.sim.rollout.run`, no start noise), up to its fall."""
    from pdlib.sim import rollout

    res = rollout.run(pol, n=1, seconds=seconds, seed=seed, record=("qpos",), **{"nthread": 1, **env_overrides})
    return res["sim_qpos"][0], res["ref_qpos"][0], bool(res["fell"][0])


def policy_video(pol, seconds: float = 4.0, seed: int = 0, height: int = DEFAULT_SIZE[0],
                 width: int = DEFAULT_SIZE[1], every: int = 1, **env_overrides) -> np.ndarray:
    """Frames of a policy rollout (left) beside its reference motion replayed kinematically (right),
    on the rollout's body and terrain. ``every``: render every ``every``-th control step only
    (2: 15 frames per second, half the rendering time; show the video at ``30 / every`` fps)."""
    from pdlib.body import character
    from pdlib.body.terrain import Terrain
    from pdlib.sim import rollout

    if int(every) != every or every < 1:
        raise ValueError(f"every must be a whole number >= 1, got {every}")
    cfg = rollout.env_config(pol, **env_overrides)
    sim, ref, fell = policy_rollout_qpos(pol, seconds, seed, **env_overrides)
    terr = Terrain.parse(cfg.terrain if not isinstance(cfg.terrain, list) else cfg.terrain[0])
    model = character.load_model(cfg.morph, None if terr.is_flat else terr)
    a = render_qpos(model, sim[:: int(every)], height, width)
    b = render_qpos(model, ref[:: int(every)], height, width)
    tag = " (fell)" if fell else ""
    return side_by_side(a, b, labels=[f"simulated: {pol.meta.get('name', pol.motion)}{tag}", "reference (kinematic)"])
