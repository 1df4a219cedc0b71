"""Reference motions: the 15 DeepMimic humanoid clips, kinematics, retargeting, point clouds.

The paper's Ground-Truth-set is LaFan1 (Harvey et al. 2020), which cannot be downloaded here;
pdlib uses the 15 DeepMimic clips that ship inside the ``pybullet`` wheel instead
(``pybullet_data/data/motions/humanoid3d_*.txt``). A clip file is JSON::

    {"Loop": "wrap" | "none", "Frames": [[dt, root_pos(3), root_quat(4), chest(4), neck(4),
      r_hip(4), r_knee(1), r_ankle(4), r_shoulder(4), r_elbow(1), l_hip(4), l_knee(1),
      l_ankle(4), l_shoulder(4), l_elbow(1)], ...]}          # 44 numbers a frame

with quaternions (w, x, y, z) in the URDF's y-up frame. :func:`load_clip` converts them to
MuJoCo's z-up frame, ``(x, y, z) -> (x, -z, y)``, and each ball joint to the three hinge angles
of :mod:`pdlib.body.character` (``BALL_ORDER``), so that ``clip.qpos`` drives the model directly.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from pdlib.body import character as C

# Order of the DeepMimic frame after dt and the root: (name, number of values).
_DM_LAYOUT = (
    ("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
    ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1),
    ("left_ankle", 4), ("left_shoulder", 4), ("left_elbow", 1),
)  # fmt: skip
FRAME_SIZE = 44
# Motions whose character lies on, or rolls over, the floor: a fall is not a failure there.
FLOOR_MOTIONS = ("crawl", "roll", "getup_facedown", "getup_faceup")
# Motions that need the hands on the ground (early termination allows hand contacts).
HAND_CONTACT_MOTIONS = ("cartwheel", "crawl", "roll", "getup_facedown", "getup_faceup", "backflip")

####################################################################################################
# Finding and loading clips
####################################################################################################


def motions_dir() -> Path:
    """The folder of the DeepMimic clips inside the installed ``pybullet_data``."""
    try:
        import pybullet_data
    except ImportError as e:
        raise ImportError(
            "the motion clips come from the pybullet wheel, which is not installed: "
            "run `pip install pybullet` (or `pip install -e .` in the pdlib checkout)"
        ) from e
    d = Path(pybullet_data.getDataPath()) / "data" / "motions"
    if not d.is_dir():
        raise FileNotFoundError(f"pybullet_data has no data/motions folder at {d}; reinstall pybullet")
    return d


def available_clips() -> list[str]:
    """Names of the humanoid clips found (``"walk"``, ``"dance_a"``, ...), sorted."""
    return sorted(p.stem.removeprefix("humanoid3d_") for p in motions_dir().glob("humanoid3d_*.txt"))


DERIVED_MOTIONS: dict[str, tuple[str, float]] = {"walk_slow": ("walk", 0.75), "walk_fast": ("walk", 1.3)}
"""Motions made from a clip by :func:`time_warp`: ``name -> (clip, speed)``. Each is a motion type
of its own (the slow and fast walks of paper Sec. 5.3, neighbours of the walk in policy space)."""


def known_motions() -> list[str]:
    """Every motion name a policy may imitate: the clips found, the :data:`DERIVED_MOTIONS` and
    ``"tpose"`` (the CNP's). Any of them but ``tpose`` may also be time-warped by name
    (:func:`warp_of`)."""
    return available_clips() + sorted(DERIVED_MOTIONS) + ["tpose"]


def warp_of(name: str) -> tuple[str, float] | None:
    """``(base, speed)`` of a time-warped motion name ``"BASE@SPEEDx"`` (``"walk@1.15x"``: the
    walk played 1.15x faster; the clock an interpolated policy between the walk and the fast
    walk runs on, notebook 05), else None. ValueError for a malformed or unknown one."""
    if not isinstance(name, str) or "@" not in name:
        return None
    base, _, rest = name.partition("@")
    try:
        if not rest.endswith("x"):
            raise ValueError
        speed = float(rest[:-1])
    except ValueError:
        raise ValueError(f"a time-warped motion is named BASE@SPEEDx (walk@1.15x), got {name!r}") from None
    if base not in available_clips() and base not in DERIVED_MOTIONS:
        raise ValueError(f"{name!r}: {base!r} is not a clip or derived motion ({', '.join(known_motions()[:-1])})")
    if not (np.isfinite(speed) and 0.1 <= speed <= 10.0):
        raise ValueError(f"{name!r}: the speed must be in [0.1, 10]")
    return base, speed


def is_known_motion(name) -> bool:
    """True for a name of :func:`known_motions` or a valid time warp of one (:func:`warp_of`)."""
    if name in known_motions():
        return True
    try:
        return warp_of(name) is not None
    except ValueError:
        return False


def _quat_yup_to_zup(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz: conjugate by the +90 deg rotation about x: (w, x, y, z) -> (w, x, -z, y)."""
    return np.stack([q[..., 0], q[..., 1], -q[..., 3], q[..., 2]], axis=-1)


def _quat_to_hinges(q_wxyz: np.ndarray, order: str) -> np.ndarray:
    """(T, 4) unit quaternions -> (T, 3) intrinsic Euler angles for hinges ``order``, unwrapped."""
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]])  # scipy takes xyzw
    ang = rot.as_euler(order.upper())  # upper case = intrinsic, as MuJoCo chains hinges
    return np.unwrap(ang, axis=0)


UNWIND_SMOOTHNESS = 0.1
"""weight of the frame-to-frame smoothness term in :func:`unwind_hinges` (radians^2 of
orientation error per radian^2 of hinge step)"""


def unwind_hinges(ang: np.ndarray, q_wxyz: np.ndarray, order: str, mu: float = UNWIND_SMOOTHNESS) -> np.ndarray:
    """(T, 3) hinge angles of one cycle of a ball joint, re-fitted so that they do not wind.

    Near the middle hinge's singularity (gimbal lock) the exact Euler angles of a cyclic clip can
    gain whole turns over a cycle (dance_a's right shoulder: x -1 turn, y +1 turn). A policy sees
    body orientations, not turn counts, so it cannot follow a reference that drifts by 2 pi every
    cycle. This fits angles to the same orientations by least squares,

        sum_t |log(R(a_t)^T R_t)|^2 + mu * sum_t |a_{t+1} - a_t|^2    (cyclic: a_T = a_0)

    starting from the exact angles minus a linear ramp of their winding. The orientation error of
    the result is reported by :func:`hinge_orientation_error` (dance_a: 1.5 deg mean, 24 deg at
    worst; no step between frames above 0.93 rad, against 0.54 for the exact angles).
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix
    from scipy.spatial.transform import Rotation

    T = len(ang)
    target = Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]])
    turns = 2 * np.pi * np.round((ang[-1] - ang[0]) / (2 * np.pi))
    closure = ang[-1] - ang[0] - turns  # the file's own mismatch between last and first frame

    def residuals(x):
        a = x.reshape(T, 3)
        err = (Rotation.from_euler(order.upper(), a).inv() * target).as_rotvec()
        step = np.diff(np.vstack([a, a[:1] + closure]), axis=0)
        return np.concatenate([err.ravel(), np.sqrt(mu) * step.ravel()])

    sparsity = lil_matrix((6 * T, 3 * T), dtype=int)
    for t in range(T):
        sparsity[3 * t : 3 * t + 3, 3 * t : 3 * t + 3] = 1
        for u in (t, (t + 1) % T):
            sparsity[3 * T + 3 * t : 3 * T + 3 * t + 3, 3 * u : 3 * u + 3] = 1
    x0 = ang - turns * np.linspace(0.0, 1.0, T)[:, None]
    return least_squares(residuals, x0.ravel(), jac_sparsity=sparsity).x.reshape(T, 3)


def hinge_orientation_error(ang: np.ndarray, q_wxyz: np.ndarray, order: str) -> np.ndarray:
    """(T,) angle in radians between the rotation of hinge angles ``ang`` and quaternions ``q``."""
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_euler(order.upper(), ang)
    return (rot.inv() * Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]])).magnitude()


@dataclass
class MotionClip:
    """A reference motion in MuJoCo's frame, ready for ``qpos``.

    Attributes:
        name: clip name (``"walk"``).
        fps: frames per second.
        root_pos: (T, 3) root (pelvis) position, metres.
        root_quat: (T, 4) root orientation, quaternion w, x, y, z.
        joints: (T, 28) hinge angles, radians, in ``character.JOINT_NAMES`` order.
        loop: True for cyclic clips (the file's ``"Loop": "wrap"``).
    """

    name: str
    fps: float
    root_pos: np.ndarray
    root_quat: np.ndarray
    joints: np.ndarray
    loop: bool

    def __post_init__(self):
        T = len(self.root_pos)
        if T < 2:
            raise ValueError(f"clip {self.name!r} has {T} frames; a clip needs at least 2")
        for nm, a, shape in (("root_pos", self.root_pos, (T, 3)), ("root_quat", self.root_quat, (T, 4)),
                             ("joints", self.joints, (T, C.NUM_DOF))):  # fmt: skip
            if a.shape != shape:
                raise ValueError(f"clip {self.name!r}: {nm} has shape {a.shape}, expected {shape}")
            if not np.isfinite(a).all():
                raise ValueError(f"clip {self.name!r}: {nm} has non-finite values")

    @property
    def num_frames(self) -> int:
        return len(self.root_pos)

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    @property
    def qpos(self) -> np.ndarray:
        """(T, 35): root position, root quaternion, 28 hinges -- MuJoCo's qpos layout."""
        return np.concatenate([self.root_pos, self.root_quat, self.joints], axis=1)

    def replace(self, **kw) -> "MotionClip":
        return dataclasses.replace(self, **kw)

    # Sampling at arbitrary times --------------------------------------------------------------
    def cycle_offset(self) -> np.ndarray:
        """(2,) horizontal root translation from the first to the last frame of a cycle.

        As in DeepMimic, a cyclic clip repeats by translating each new cycle by this offset;
        the heading is not accumulated (so a walk stays straight; the small heading mismatch
        of the file shows as a step at the wrap).
        """
        return self.root_pos[-1, :2] - self.root_pos[0, :2]

    def winding(self) -> np.ndarray:
        """(28,) whole turns (2 pi k) a hinge gains over one cycle of a cyclic clip.

        Near the middle hinge's singularity an Euler chain can wind by a full turn within a
        cycle (dance_a's shoulder does). :meth:`sample` adds the winding on every cycle so
        that targets stay continuous; an unlimited hinge can follow them.
        """
        return 2 * np.pi * np.round((self.joints[-1] - self.joints[0]) / (2 * np.pi))

    def sample(self, times) -> np.ndarray:
        """qpos (len(times), 35) at ``times`` seconds; cyclic clips repeat, moving on each cycle."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        T, dur = self.num_frames, self.duration
        if self.loop:
            k, tc = np.divmod(times, dur)
        else:
            k, tc = np.zeros_like(times), np.clip(times, 0.0, dur)
        f = tc * self.fps
        i0 = np.clip(np.floor(f).astype(int), 0, T - 2)
        a = (f - i0)[:, None]
        pos = (1 - a) * self.root_pos[i0] + a * self.root_pos[i0 + 1]
        quat = _slerp(self.root_quat[i0], self.root_quat[i0 + 1], a[:, 0])
        joints = (1 - a) * self.joints[i0] + a * self.joints[i0 + 1]
        if self.loop:
            joints = joints + k[:, None] * self.winding()
            pos[:, :2] += k[:, None] * self.cycle_offset()
        return np.concatenate([pos, quat, joints], axis=1)

    def qvel(self) -> np.ndarray:
        """(T, 34) generalised velocities by central differences (MuJoCo's qvel layout)."""
        return qvel_from_qpos(self.qpos, self.dt)


def _slerp(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6
    w0 = np.where(small, 1 - a, np.sin((1 - a) * theta) / np.where(small, 1, s))
    w1 = np.where(small, a, np.sin(a * theta) / np.where(small, 1, s))
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@lru_cache(maxsize=32)
def _load_raw(name: str) -> tuple[np.ndarray, bool]:
    path = motions_dir() / f"humanoid3d_{name}.txt"
    if not path.is_file():
        raise ValueError(f"unknown clip {name!r}: available clips are {available_clips()} and the time-warped "
                         f"{sorted(DERIVED_MOTIONS)}")
    try:
        d = json.loads(path.read_text())
        frames = np.asarray(d["Frames"], dtype=np.float64)
    except (json.JSONDecodeError, KeyError, ValueError) as e:
        raise ValueError(f"clip file {path} is not a DeepMimic motion (JSON with Loop and Frames): {e}") from e
    if frames.ndim != 2 or frames.shape[1] != FRAME_SIZE:
        raise ValueError(f"clip file {path}: frames have shape {frames.shape}, expected (T, {FRAME_SIZE})")
    return frames, str(d.get("Loop", "none")).lower() == "wrap"


def load_clip(name: str) -> MotionClip:
    """Load a DeepMimic clip by name (see :func:`available_clips`) in MuJoCo's frame.

    A ball joint of a cyclic clip whose Euler angles wind by whole turns over a cycle is re-fitted
    not to wind (:func:`unwind_hinges`); of the 15 clips only dance_a's right shoulder does. A name
    of :data:`DERIVED_MOTIONS` gives its clip time-warped (``"walk_fast"``: the walk at 1.3x), and
``"walk@1.15x"`` any such warp (:func:`warp_of`)."""
    if name in DERIVED_MOTIONS:
        base, speed = DERIVED_MOTIONS[name]
        return time_warp(load_clip(base), speed).replace(name=name)
    warp = warp_of(name)
    if warp is not None:
        return time_warp(load_clip(warp[0]), warp[1]).replace(name=name)
    frames, loop = _load_raw(str(name).removeprefix("humanoid3d_"))
    dt = float(np.median(frames[:, 0]))
    root_pos = frames[:, 1:4][:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])  # (x, -z, y)
    root_quat = _quat_yup_to_zup(frames[:, 4:8])
    root_quat /= np.linalg.norm(root_quat, axis=1, keepdims=True)
    parts: dict[str, np.ndarray] = {}
    i = 8
    for joint, n in _DM_LAYOUT:
        v = frames[:, i : i + n]
        i += n
        if n == 4:
            q = _quat_yup_to_zup(v)
            q /= np.linalg.norm(q, axis=1, keepdims=True)
            parts[joint] = _quat_to_hinges(q, C.BALL_ORDER[joint])
            if loop and np.any(np.abs(parts[joint][-1] - parts[joint][0]) > np.pi):  # winds: re-fit
                parts[joint] = unwind_hinges(parts[joint], q, C.BALL_ORDER[joint])
        else:
            parts[joint] = v  # rotation about the URDF's z = the model's -y hinge axis
    joints = np.concatenate([parts[b] for b in C.BODY_NAMES if b in parts], axis=1)
    return MotionClip(name=name, fps=1.0 / dt, root_pos=root_pos, root_quat=root_quat, joints=joints, loop=loop)


####################################################################################################
# Kinematics through MuJoCo
####################################################################################################


@lru_cache(maxsize=64)
def _kin_model(morph: C.Morphology):
    import mujoco

    m = mujoco.MjModel.from_xml_string(C.build_mjcf(morph))
    return m, mujoco.MjData(m)


def forward_kinematics(qpos: np.ndarray, morph: C.Morphology | str = "A") -> tuple[np.ndarray, np.ndarray]:
    """Body positions (T, 15, 3) in metres and orientations (T, 15, 4) wxyz for qpos (T, 35)."""
    import mujoco

    qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    m, d = _kin_model(C.get_morphology(morph))
    if qpos.shape[1] != m.nq:
        raise ValueError(f"qpos has {qpos.shape[1]} columns, the model has nq={m.nq}")
    xpos = np.empty((len(qpos), m.nbody - 1, 3))
    xquat = np.empty((len(qpos), m.nbody - 1, 4))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        xpos[t] = d.xpos[1:]
        xquat[t] = d.xquat[1:]
    return xpos, xquat


def qvel_from_qpos(qpos: np.ndarray, dt: float) -> np.ndarray:
    """(T, nv) velocities from (T, nq) positions: central differences, one-sided at the ends."""
    import mujoco

    m, _ = _kin_model(C.Morphology())
    T = len(qpos)
    fwd = np.empty((T - 1, m.nv))
    for t in range(T - 1):
        mujoco.mj_differentiatePos(m, fwd[t], dt, qpos[t], qpos[t + 1])
    v = np.empty((T, m.nv))
    v[0], v[-1] = fwd[0], fwd[-1]
    v[1:-1] = 0.5 * (fwd[:-1] + fwd[1:])
    return v


def body_velocities(clip: MotionClip, morph: C.Morphology | str = "A") -> tuple[np.ndarray, np.ndarray]:
    """Linear (T, 15, 3) m/s and angular (T, 15, 3) rad/s body velocities, world frame."""
    import mujoco

    m, d = _kin_model(C.get_morphology(morph))
    qpos, qvel = clip.qpos, clip.qvel()
    lin = np.empty((clip.num_frames, m.nbody - 1, 3))
    ang = np.empty_like(lin)
    res = np.empty(6)
    for t in range(clip.num_frames):
        d.qpos[:], d.qvel[:] = qpos[t], qvel[t]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        for b in range(1, m.nbody):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            ang[t, b - 1], lin[t, b - 1] = res[:3], res[3:]
    return lin, ang


def lowest_points(qpos: np.ndarray, morph: C.Morphology | str = "A", bodies=None) -> np.ndarray:
    """(T,) lowest z in metres over the collision geoms of ``bodies`` (default: all)."""
    import mujoco

    qpos = np.atleast_2d(qpos)
    m, d = _kin_model(C.get_morphology(morph))
    names = bodies or C.BODY_NAMES
    gids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    out = np.empty(len(qpos))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        low = np.inf
        for g in gids:
            low = min(low, _geom_bottom(m, d, g))
        out[t] = low
    return out


def _geom_bottom(m, d, g: int) -> float:
    import mujoco

    R = d.geom_xmat[g].reshape(3, 3)
    p, size, typ = d.geom_xpos[g], m.geom_size[g], m.geom_type[g]
    if typ == mujoco.mjtGeom.mjGEOM_SPHERE:
        return p[2] - size[0]
    if typ == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return p[2] - abs(R[2, 2]) * size[1] - size[0]
    if typ == mujoco.mjtGeom.mjGEOM_BOX:
        return p[2] - np.abs(R[2, :]) @ size[:3]
    raise ValueError(f"unsupported geom type {typ}")


####################################################################################################
# Retargeting and time warping
####################################################################################################


def retarget(clip: MotionClip, morph: C.Morphology | str) -> MotionClip:
    """The clip for another body: joint angles kept, root translation scaled by leg length.

    ``k = leg_length(morph) / leg_length(A)`` scales the root's path. The vertical root position
    is then corrected frame by frame so that the lowest point of the new body is ``k`` times the
    lowest point of A in the same frame: planted feet (or hands, for crawl) stay on the ground,
    flight phases keep their proportion.
    """
    morph = C.get_morphology(morph)
    k = morph.leg_length() / C.Morphology().leg_length()
    pos = clip.root_pos.copy()
    pos[:, :2] = clip.root_pos[0, :2] + k * (clip.root_pos[:, :2] - clip.root_pos[0, :2])
    pos[:, 2] = k * clip.root_pos[:, 2]
    low_a = lowest_points(clip.qpos, C.Morphology())
    out = clip.replace(root_pos=pos, name=clip.name)
    low_m = lowest_points(out.qpos, morph)
    pos[:, 2] += k * low_a - low_m
    return clip.replace(root_pos=pos)


def time_warp(clip: MotionClip, speed: float) -> MotionClip:
    """The clip played ``speed`` times faster (0.5: slow, 2: fast), resampled at the same fps."""
    if not (np.isfinite(speed) and 0.1 <= speed <= 10.0):
        raise ValueError(f"time_warp speed must be in [0.1, 10], got {speed}")
    n = max(2, int(round(clip.duration / speed * clip.fps)) + 1)
    src_times = np.linspace(0.0, clip.duration, n)
    q = clip.replace(loop=False).sample(src_times)
    return clip.replace(name=f"{clip.name}@{speed:g}x", root_pos=q[:, :3], root_quat=q[:, 3:7], joints=q[:, 7:])


####################################################################################################
# Point clouds (paper Sec. 4: the DTW representation)
####################################################################################################

CUBE_HALF = 0.05  # metres: half side of the cube attached to each body
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


def cube_centres(morph: C.Morphology | str = "A") -> np.ndarray:
    """(15, 3): where each body's cube sits in the body frame: its collision geom's centre."""
    m, _ = _kin_model(C.get_morphology(morph))
    return np.array(m.geom_pos[m.body_geomadr[1:]])


def point_cloud_from_poses(xpos: np.ndarray, xquat: np.ndarray, centres: np.ndarray,
                           half: float = CUBE_HALF) -> np.ndarray:
    """(T, 15*8, 3) cube corners from body poses xpos (T, 15, 3), xquat (T, 15, 4) wxyz."""
    from scipy.spatial.transform import Rotation

    T, B = xpos.shape[:2]
    R = Rotation.from_quat(xquat.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_matrix().reshape(T, B, 3, 3)
    local = centres[:, None, :] + half * _CORNERS[None]  # (B, 8, 3)
    pts = xpos[:, :, None, :] + np.einsum("tbij,bkj->tbki", R, local)  # (T, B, 8, 3)
    return pts.reshape(T, B * 8, 3)


def point_cloud(clip: MotionClip | np.ndarray, morph: C.Morphology | str = "A", half: float = CUBE_HALF) -> np.ndarray:
    """(T, 15*8, 3): the 8 corners of a cube rigidly attached to each body, metres (paper Sec. 4)."""
    qpos = clip.qpos if isinstance(clip, MotionClip) else np.asarray(clip)
    xpos, xquat = forward_kinematics(qpos, morph)
    return point_cloud_from_poses(xpos, xquat, cube_centres(morph), half)
