"""The batched imitation environment: N characters tracking a reference clip in MuJoCo.

Physics (chosen by measurement, see README "Simulation speed"):

* control at 30 Hz; ``substeps = 5`` physics steps of 1/150 s each, ``implicitfast`` integrator
  (PD damping treated implicitly), 0.01 kg m^2 joint armature;
* all N characters are stepped in C by ``mujoco.rollout`` on a thread pool over every core;
  body poses, velocities and ground contacts come back as sensor data, so no per-character
  Python runs between control steps.
* MuJoCo evaluates sensors inside ``mj_step`` *before* it integrates, so the sensor data of the
  last substep describe the state one substep (1/150 s) earlier. After the substeps each step
  therefore makes one more batched ``mujoco.rollout`` call of a *sensing* copy of each model
  (timestep 0, contacts, constraints and forces off): it integrates nothing and returns the sensors of the
  state at the end of the step, so observation, reward and termination all describe that state
  (tested against a fresh ``mj_forward``). It cost about a tenth of the 5 substeps (measured,
  128 walk characters on 2 cores: 1.05 ms against 10.7 ms), a third less since it skips the
  forces and the implicit integrator (:func:`_sensing_model`). Ground contacts are the exception:
  a step ends on a contact seen in any of the states it integrated from (substep starts), so a
  contact made in the very last substep ends the next step.

Observation (paper Sec. 3.2: "the same 223-dimensional state representation as AMP"), all in
the root's *heading frame* (rotated about z so that the root faces +x; which yaw defines it:
``EnvConfig.heading``)::

    [0]          root height above the ground under it                    1
    [1:43]       positions of bodies 1..14 relative to the root          14 x 3
    [43:133]     orientations of the 15 bodies, tangent-normal 6D         15 x 6
    [133:178]    linear velocities of the 15 bodies                       15 x 3
    [178:223]    angular velocities of the 15 bodies                      15 x 3
    [223:225]    (tracking reward only) phase of the clip: sin, cos          2

Action: 28 PD targets, radians, one per hinge (``character.JOINT_NAMES``).

Episodes start at a random frame of the clip (reference state initialisation), end early when a
body other than the feet touches the ground (hands allowed for motions that need them; for the
floor motions crawl, roll and getups no contact ends an episode) or when the root falls more than
``fall_height`` below the reference (and, if ``max_root_drift`` is set, when the root strays that
far from the reference path; if ``max_pose_error`` is set, when the pose strays that far from the
reference's, see :func:`pose_error`; if ``max_trunk_drop`` is set, when the root, chest or neck sinks
that far below the reference's height for it), and are truncated at ``episode_seconds``.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from pdlib.body import character as C
from pdlib.body import motion as M
from pdlib.sim import mjwarn
from pdlib.body import rotations as Rt
from pdlib.body.rotations import hinges_to_quat, quat_to_mat
from pdlib.body.terrain import Terrain

OBS_DIM = 223
OBS_DIM_PHASE = 225
ACT_DIM = C.NUM_DOF
CONTROL_HZ = 30.0
TRUNK_BODIES = [C.BODY_NAMES.index(b) for b in ("root", "chest", "neck")]
"""body indices that ``max_trunk_drop`` watches"""
KEY_BODIES = ("right_wrist", "left_wrist", "right_ankle", "left_ankle")  # end effectors
HEADINGS = {"swing_twist": Rt.heading, "x_axis": Rt.x_axis_yaw}
"""the yaw that defines the heading frame of the observations (:mod:`pdlib.body.rotations`)"""
DEFAULT_HEADING = "swing_twist"
LEGACY_HEADING = "x_axis"
"""the frame of policy files that do not record one (every policy trained before it was recorded)"""

####################################################################################################
# Config
####################################################################################################


@dataclass
class EnvConfig:
    """Settings of :class:`ImitationEnv`. Defaults reproduce the kit's training setup."""

    motion: str = "walk"
    """clip name (``motion.available_clips()``) or ``"tpose"`` (the CNP's standing T-pose)"""
    morph: object = "A"
    """a Morphology, a preset letter, ``"A+X"``, or a list of those, one per environment"""
    terrain: object = "flat"
    """a Terrain, ``"flat"``, ``"SCALE,DEPTH[,SEED]"``, or a list, one per environment"""
    num_envs: int = 64
    """characters simulated together (batch), >= 1"""
    substeps: int = 5
    """physics steps per 30-Hz control step; timestep = 1 / (30 * substeps) seconds"""
    episode_seconds: float = 10.0
    """time limit of an episode, seconds (truncation, not failure)"""
    reward: str = "tracking"
    """``"tracking"`` (DeepMimic-style, observation 225) or ``"amp"`` (discriminator, 223)"""
    pose_reward: str = "hinge"
    """pose term of the tracking reward: ``"hinge"`` (per-hinge angle errors, 28 parts) or
    ``"rotation"`` (per-joint rotation angles, 12 parts, as DeepMimic: blind to how a ball
    joint's rotation splits over its 3 hinges, which near gimbal lock is arbitrary)"""
    fall_height: float = 0.5
    """metres below the reference root height at which an episode ends"""
    early_termination: bool = True
    """end an episode on a forbidden ground contact or a fall"""
    max_root_drift: float | None = None
    """metres of horizontal distance between the root and the reference root beyond which an
    episode also ends (a training curriculum, DeepMimic-style tracking termination: a policy that
    crouches in place while the clip travels is cut off). ``None``: off, as in evaluation, where
    only a fall ends a rollout early"""
    max_pose_error: float | None = None
    """metres of :func:`pose_error` (mean distance of the body points, root-relative, each in its
    heading frame: the evaluation's tracking error) beyond which an episode also ends (a training
    curriculum, as the body-distance terminations of UHC and PHC: a policy that survives in a
    crouch while the clip stands up is cut off). ``None``: off, as in evaluation"""
    max_trunk_drop: float | None = None
    """metres by which the root, chest or neck (``TRUNK_BODIES``) may sink below the reference's
    height for that body (above the ground under the root) before an episode also ends (a training
    curriculum for the cartwheel: a policy that lands on hands and feet and stays there while the
    clip stands up has its neck 0.5-0.9 m below the reference's; the hands-allowed contact rule
    and the root's ``fall_height`` let that crouch live). ``None``: off, as in evaluation"""
    heading: str | None = None
    """the heading frame of the observations (:data:`HEADINGS`): ``"swing_twist"``, the body's
    heading, exact for tilted bodies; or ``"x_axis"``, the yaw of the root's x axis, the frame of
    every policy trained before this setting existed (it spins when the root's x axis points down,
    as in a crawl: 60 deg from the heading at the median crawl frame). ``None``: the CNP's frame
    when training from one (``pdlib.rl.ppo.train``), else ``"swing_twist"``. A policy file records it"""
    init_noise: float = 0.0
    """std of Gaussian noise added to the start pose's hinge angles (radians) and, times 10,
    to its joint velocities (rad/s); evaluation uses it so seeded rollouts differ"""
    start_sampling: str = "uniform"
    """how a training episode's start frame is drawn: ``"uniform"`` (reference state
    initialisation, DeepMimic) or ``"failures"``: half uniform, half in proportion to a running
    mean of how often an episode from each frame fell (the last ~20 episodes per frame; a
    curriculum on the hard starts, as the hard-negative mining of motions in PHC). Measured on
    walk fine-tuned to D: at its 9-18 % plateau of falls sooner (12.9 % at 2.6M samples against
    20.7 %), not below it (docs/training-notes.md, session 25)"""
    nthread: int = field(default_factory=lambda: os.cpu_count() or 1)
    """threads of the rollout pool (default: every core)"""
    seed: int = 0
    """seed of the start frames"""

    @property
    def obs_dim(self) -> int:
        return OBS_DIM_PHASE if self.reward == "tracking" else OBS_DIM

    # the round trip with policy metadata: what a policy file records of its environment -------
    TRAINING_ONLY = ("pose_reward", "fall_height", "max_root_drift", "max_pose_error", "max_trunk_drop",
                     "start_sampling")

    def to_meta(self) -> dict:
        """What a policy file records of the environment it was trained in (its first body and
        terrain when they are lists); :meth:`from_meta` reads it back."""
        first = lambda x: x[0] if isinstance(x, (list, tuple)) else x  # noqa: E731
        meta = dict(motion=self.motion, morphology=dataclasses.asdict(C.get_morphology(first(self.morph))),
                    terrain=Terrain.parse(first(self.terrain)).to_dict(), reward=self.reward, substeps=self.substeps,
                    heading=self.heading or DEFAULT_HEADING)  # fmt: skip
        # start_sampling only when not the default: files from before it (uniform starts) read the same
        meta.update({k: getattr(self, k) for k in self.TRAINING_ONLY
                     if k != "start_sampling" or self.start_sampling != "uniform"})  # fmt: skip
        return meta

    @classmethod
    def from_meta(cls, meta: dict, training: bool = False, **overrides) -> "EnvConfig":
        """The environment a policy was trained in, from its metadata, with ``overrides``
        (``num_envs``, ``seed``, ``morph`` ...). ``training=False`` (evaluation) leaves out the
        training-only terminations and keeps the standard fall rule, so that a fall means the same
        for every policy; ``training=True`` restores them too."""
        kw = dict(motion=meta.get("motion", "walk"),
                  morph=C.Morphology(**meta["morphology"]) if "morphology" in meta else "A",
                  terrain=Terrain(**meta["terrain"]) if meta.get("terrain") else "flat",
                  reward=meta.get("reward", "tracking"), substeps=meta.get("substeps", 5),
                  heading=meta.get("heading", LEGACY_HEADING))  # fmt: skip
        if training:
            kw.update({k: meta[k] for k in cls.TRAINING_ONLY if k in meta})
        kw.update(overrides)
        return cls(**kw)


####################################################################################################
# Quaternion and heading helpers (batched, wxyz)
####################################################################################################


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi): a hinge turned by 2 pi is the same configuration."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def mean_pose(joints: np.ndarray) -> np.ndarray:
    """(28,) mean hinge angles of a clip's (T, 28) joints, on the branch of its first frame.

    The circular mean, so that a hinge that winds a full turn per cycle (dance_a's right
    shoulder: its Euler chain passes near the singularity) does not average to tens of radians;
    for the other hinges it is within a few mrad of the plain mean."""
    c = np.angle(np.exp(1j * joints).mean(0))
    return c + 2 * np.pi * np.round((joints[0] - c) / (2 * np.pi))


@lru_cache(maxsize=1)
def _joint_layout() -> tuple[tuple[list[int], str], ...]:
    """(hinge indices, intrinsic Euler order) of each of the 12 joints, in ``JOINT_NAMES`` order."""
    out, i = [], 0
    for b in C.BODY_NAMES:
        if b in C.BALL_ORDER:
            out.append((list(range(i, i + 3)), C.BALL_ORDER[b]))
            i += 3
        elif any(n == b for n in C.JOINT_NAMES):
            out.append(([i], ""))
            i += 1
    assert i == C.NUM_DOF
    return tuple(out)


def joint_rotation_errors(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """(N, 12) angles, radians, between the joint rotations of hinge angles ``q`` and ``q_ref``
    (both (N, 28)): for a ball joint the angle of R(q)^T R(q_ref), R the chain of its 3 hinges;
    for a knee or elbow the wrapped angle difference."""
    cols = []
    for ids, order in _joint_layout():
        if order:
            a, b = hinges_to_quat(q[:, ids], order), hinges_to_quat(q_ref[:, ids], order)
            cols.append(2 * np.arccos(np.abs(np.sum(a * b, axis=1)).clip(0, 1)))
        else:
            cols.append(np.abs(wrap_angle(q[:, ids[0]] - q_ref[:, ids[0]])))
    return np.stack(cols, axis=1)


def pose_error(pos: np.ndarray, quat: np.ndarray, ref_pos: np.ndarray, ref_quat: np.ndarray,
               heading: str = "swing_twist") -> np.ndarray:
    """(N,) mean distance in metres between body points relative to the root, each in its heading
    frame (``heading``: a key of :data:`HEADINGS`)."""
    a = np.einsum("nij,nbj->nbi", heading_inverse(quat[:, 0], heading), pos - pos[:, :1])
    b = np.einsum("nij,nbj->nbi", heading_inverse(ref_quat[:, 0], heading), ref_pos - ref_pos[:, :1])
    return np.linalg.norm(a - b, axis=-1).mean(axis=1)


def heading_inverse(q_root: np.ndarray, heading: str = "swing_twist") -> np.ndarray:
    """(N, 3, 3): rotations that undo the root's heading (world -> heading frame); ``heading``:
    which yaw (:data:`HEADINGS`)."""
    yaw = HEADINGS[heading](q_root)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, s, -s, c, 1.0
    return R


def observe(pos, quat, linvel, angvel, ground, heading: str = "swing_twist") -> np.ndarray:
    """The 223 numbers from body states (N, 15, 3|4) and the ground height under the root (N,),
    in the heading frame ``heading`` (:data:`HEADINGS`)."""
    RhT = heading_inverse(quat[:, 0], heading).transpose(0, 2, 1)  # (N, 3, 3): row vectors times Rh^T
    rel = (pos[:, 1:] - pos[:, :1]) @ RhT  # (N, 14, 3)
    mats = quat_to_mat(quat)  # (N, 15, 3, 3)
    # tangent (x axis) and normal (z axis) columns of each body's rotation, in the heading frame
    tan_norm = np.concatenate([mats[..., :, 0] @ RhT, mats[..., :, 2] @ RhT], axis=-1)  # (N, 15, 6)
    lv = linvel @ RhT  # (N, 15, 3)
    av = angvel @ RhT  # (N, 15, 3)
    n = len(pos)
    height = (pos[:, 0, 2] - ground)[:, None]  # (N, 1)
    return np.concatenate(
        [height, rel.reshape(n, -1), tan_norm.reshape(n, -1), lv.reshape(n, -1), av.reshape(n, -1)], axis=1
    )  # (N, 223)


####################################################################################################
# Reference tables: the clip on the 30-Hz grid, for each distinct body
####################################################################################################


@dataclass
class Reference:
    """The clip sampled at the control rate, with FK, for one morphology (J grid points)."""

    qpos: np.ndarray  # (J, 35)
    qvel: np.ndarray  # (J, 34)
    pos: np.ndarray  # (J, 15, 3) body positions, metres
    quat: np.ndarray  # (J, 15, 4)
    linvel: np.ndarray  # (J, 15, 3)
    angvel: np.ndarray  # (J, 15, 3)
    obs: np.ndarray  # (J, 223): what a character exactly on the reference would observe
    phase: np.ndarray  # (J,) in [0, 1)
    num_starts: int  # start indices are 0 .. num_starts - 1


def tpose_clip(morph="A") -> M.MotionClip:
    """A still T-pose (arms out sideways, standing): the common neighbour policy's motion."""
    q = np.zeros(C.NUM_DOF)
    J = {n: i for i, n in enumerate(C.JOINT_NAMES)}
    q[J["right_shoulder_x"]], q[J["left_shoulder_x"]] = -np.pi / 2, np.pi / 2
    z = C.get_morphology(morph).leg_length() + 0.001
    return M.MotionClip(name="tpose", fps=30.0, root_pos=np.array([[0, 0, z], [0, 0, z]], float),
                        root_quat=np.array([[1.0, 0, 0, 0]] * 2), joints=np.stack([q, q]), loop=True)  # fmt: skip


def load_reference_clip(motion: str, morph) -> M.MotionClip:
    """The clip for ``motion`` retargeted to ``morph`` (``"tpose"`` is built, not loaded)."""
    if motion == "tpose":
        return tpose_clip(morph)
    return M.retarget(M.load_clip(motion), morph)


def build_reference(clip: M.MotionClip, morph, episode_steps: int, heading: str = "swing_twist") -> Reference:
    """Tables of the clip at 30 Hz long enough for any start plus ``episode_steps`` steps."""
    dt = 1.0 / CONTROL_HZ
    if clip.loop:
        num_starts = max(1, int(np.floor(clip.duration / dt)))
        J = num_starts + episode_steps + 2
    else:  # start anywhere but the last half second; the episode ends with the clip
        J = int(np.floor(clip.duration / dt)) + 1
        num_starts = max(1, J - int(0.5 * CONTROL_HZ))
    t = np.arange(J) * dt
    qpos = clip.sample(t)
    qvel = M.qvel_from_qpos(qpos, dt)
    if not clip.loop:
        qvel[-1] = 0.0
    m, d = M._kin_model(C.get_morphology(morph))
    import mujoco

    pos, quat = np.empty((J, 15, 3)), np.empty((J, 15, 4))
    lin, ang = np.empty((J, 15, 3)), np.empty((J, 15, 3))
    res = np.empty(6)
    for j in range(J):
        d.qpos[:], d.qvel[:] = qpos[j], qvel[j]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        pos[j], quat[j] = d.xpos[1:], d.xquat[1:]
        for b in range(1, 16):
            # at the body frame's origin (mjOBJ_XBODY), as the framelinvel sensors of the
            # simulator: the reference goes through the same observation function
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, b, res, 0)
            ang[j, b - 1], lin[j, b - 1] = res[:3], res[3:]
    obs = observe(pos, quat, lin, ang, np.zeros(J), heading)
    phase = (t % clip.duration) / clip.duration if clip.duration > 0 else np.zeros(J)
    return Reference(qpos, qvel, pos, quat, lin, ang, obs, phase, num_starts)


####################################################################################################
# The environment
####################################################################################################


# What a sensing step can skip: the position and velocity sensors depend on qpos and qvel alone,
# so forces, their derivatives and the implicit integrator's factorisation are wasted work there
# (bit for bit the same sensors without them; a third cheaper, measured in session 22).
_SENSING_OFF = ("CONTACT", "CONSTRAINT", "ACTUATION", "SPRING", "DAMPER", "GRAVITY", "CLAMPCTRL", "EULERDAMP")


def _sensing_model(m):
    """A copy of ``m`` whose one rollout step returns the sensors of the state it starts from and
    moves nothing: timestep 0, the explicit Euler integrator, contacts, constraints and every force off."""
    import mujoco

    ms = copy.deepcopy(m)
    ms.opt.timestep = 0.0
    ms.opt.integrator = int(mujoco.mjtIntegrator.mjINT_EULER)
    for name in _SENSING_OFF:
        ms.opt.disableflags |= int(getattr(mujoco.mjtDisableBit, "mjDSBL_" + name))
    return ms


def _as_list(x, n: int) -> list:
    return list(x) if isinstance(x, (list, tuple)) else [x] * n


def _sensor_xml(floor_contacts: list[str]) -> str:
    rows = []
    for b in C.BODY_NAMES:
        rows.append(f'    <framepos objtype="xbody" objname="{b}"/>')
        rows.append(f'    <framequat objtype="xbody" objname="{b}"/>')
        rows.append(f'    <framelinvel objtype="xbody" objname="{b}"/>')
        rows.append(f'    <frameangvel objtype="xbody" objname="{b}"/>')
    for b in floor_contacts:
        rows.append(f'    <contact body1="{b}" geom2="floor" data="found" num="1"/>')
    return "  <sensor>\n" + "\n".join(rows) + "\n  </sensor>\n"


class ImitationEnv:
    """N characters imitating one clip; each may have its own morphology and terrain.

    ``reset() -> obs (N, D)``; ``step(act (N, 28)) -> obs, rew, terminated, truncated, info``.
    Finished characters restart at once (auto-reset); ``info["final_obs"]`` holds the last
    observation of an episode that ended at this step, for bootstrapping truncated episodes.
    """

    def __init__(self, cfg: EnvConfig):
        import mujoco
        from mujoco import rollout

        mjwarn.install()  # instability warnings counted and shown once, not one line per step
        if cfg.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {cfg.num_envs}")
        if cfg.reward not in ("tracking", "amp"):
            raise ValueError(f"reward must be 'tracking' or 'amp', got {cfg.reward!r}")
        if cfg.pose_reward not in ("hinge", "rotation"):
            raise ValueError(f"pose_reward must be 'hinge' or 'rotation', got {cfg.pose_reward!r}")
        if not cfg.fall_height > 0:
            raise ValueError(f"fall_height must be > 0 metres, got {cfg.fall_height}")
        for name in ("max_root_drift", "max_pose_error", "max_trunk_drop"):  # training-only limits
            v = getattr(cfg, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be > 0 metres or None (off), got {v}")
        if cfg.start_sampling not in ("uniform", "failures"):
            raise ValueError(f"start_sampling must be 'uniform' or 'failures', got {cfg.start_sampling!r}")
        if cfg.heading is None:
            cfg = dataclasses.replace(cfg, heading=DEFAULT_HEADING)
        if cfg.heading not in HEADINGS:
            raise ValueError(f"heading must be one of {sorted(HEADINGS)}, got {cfg.heading!r}")
        if not 1 <= cfg.substeps <= 40:
            raise ValueError(f"substeps must be in [1, 40], got {cfg.substeps}")
        self.cfg = cfg
        N = self.num_envs = cfg.num_envs
        self.morphs = [C.get_morphology(m) for m in _as_list(cfg.morph, N)]
        self.terrains = [Terrain.parse(t) for t in _as_list(cfg.terrain, N)]
        if len(self.morphs) != N or len(self.terrains) != N:
            raise ValueError("morph and terrain lists must have one entry per environment")
        self.motion = cfg.motion
        floor_motion = cfg.motion in M.FLOOR_MOTIONS
        allowed = set(C.FOOT_BODIES) | (set(C.HAND_BODIES) if cfg.motion in M.HAND_CONTACT_MOTIONS else set())
        self.contact_bodies = [] if floor_motion else [b for b in C.BODY_NAMES if b not in allowed]
        timestep = 1.0 / (CONTROL_HZ * cfg.substeps)
        self.episode_steps = int(round(cfg.episode_seconds * CONTROL_HZ))

        # one model (and reference table) per distinct (morphology, terrain)
        keys = list(dict.fromkeys(zip(self.morphs, self.terrains)))
        self._models, self._refs = {}, {}
        sensors = _sensor_xml(self.contact_bodies)
        for morph, terr in keys:
            xml = C.build_mjcf(morph, None if terr.is_flat else terr, timestep).replace("</mujoco>", sensors + "</mujoco>")
            self._models[(morph, terr)] = mujoco.MjModel.from_xml_string(xml)
            if morph not in self._refs:
                clip = load_reference_clip(cfg.motion, morph)
                self._refs[morph] = build_reference(clip, morph, self.episode_steps, cfg.heading)
        self.models = [self._models[(m, t)] for m, t in zip(self.morphs, self.terrains)]
        # sensing copies: timestep 0 (nothing moves), contacts and constraints off; one rollout
        # step of these returns the sensors of the current state (see the module docstring)
        self._sense_models = {key: _sensing_model(mm) for key, mm in self._models.items()}
        self.sense_models = [self._sense_models[(m, t)] for m, t in zip(self.morphs, self.terrains)]
        sizes = {(mm.nq, mm.nv, mm.nu, mm.nsensordata, mm.nhfielddata, mm.ngeom) for mm in self._models.values()}
        if len(sizes) != 1:
            raise ValueError("all environments must share one model layout: do not mix flat and rough "
                             "terrain, or terrains of different extent/resolution, in one batch")  # fmt: skip
        m0 = self.models[0]
        self.timestep = timestep
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(m0, self._spec)
        if self.nstate != 1 + m0.nq + m0.nv + m0.na:
            raise RuntimeError(f"unexpected MuJoCo state layout (size {self.nstate})")
        self._datas = [mujoco.MjData(m0) for _ in range(max(1, cfg.nthread))]
        self._pool = rollout.Rollout(nthread=max(1, cfg.nthread))
        self._state = np.zeros((N, self.nstate))
        self._out_state = np.zeros((N, cfg.substeps, self.nstate))
        self._out_sens = np.zeros((N, cfg.substeps, m0.nsensordata))
        self._ctrl = np.zeros((N, cfg.substeps, m0.nu))  # zero-order hold over the substeps
        self._sense_state = np.zeros((N, 1, self.nstate))
        self._sense_sens = np.zeros((N, 1, m0.nsensordata))
        self._sense_ctrl = np.zeros((N, 1, m0.nu))
        self._ref_of_env = [self._refs[m] for m in self.morphs]
        self._ref_len = np.array([len(r.qpos) for r in self._ref_of_env])  # grid points of each env's table
        distinct = list(dict.fromkeys(self.terrains))  # the ground under each env: one height lookup per distinct terrain
        self._rough = [(t, k) for k, t in enumerate(distinct) if not t.is_flat]
        self._terrain_of_env = np.array([distinct.index(t) for t in self.terrains])
        self._mean_pose = {m: mean_pose(r.qpos[:, 7:]) for m, r in self._refs.items()}
        self._same_ref = len(self._refs) == 1
        # start_sampling="failures": per reference, a running mean of the falls from each start frame
        self._ref_key = [list(self._refs).index(m) for m in self.morphs]
        self._start_fails = np.zeros((len(self._refs), max(r.num_starts for r in self._refs.values())))
        self.rng = np.random.default_rng(cfg.seed)
        self.start_idx = np.zeros(N, dtype=np.int64)
        self.t_idx = np.zeros(N, dtype=np.int64)  # steps since episode start
        self.origin = np.zeros((N, 3))  # ground offset of each env's reference (terrain)
        self._last_sens = np.zeros((N, m0.nsensordata))
        self.key_idx = [C.BODY_NAMES.index(b) for b in KEY_BODIES]
        self.seconds_physics = 0.0  # wall time inside the substeps' mujoco.rollout calls (pdlib bench train)
        self.seconds_sensing = 0.0  # wall time inside the sensing call of each step

    # ------------------------------------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return self.cfg.obs_dim

    @property
    def act_dim(self) -> int:
        return ACT_DIM

    def close(self):
        self._pool.close() if hasattr(self._pool, "close") else None

    def mean_pose(self, env_id: int = 0) -> np.ndarray:
        """(28,) the clip's mean hinge angles on ``env_id``'s body (see :func:`mean_pose`):
        where a policy trained from scratch starts its output bias."""
        return self._mean_pose[self.morphs[env_id]]

    def reference(self, name: str, idx: np.ndarray | None = None) -> np.ndarray:
        """Reference table ``name`` (a field of :class:`Reference`: ``qpos``, ``pos``, ``quat`` ...)
        of every character at grid indices ``idx`` (N,), default its current time: ``(N, ...)``."""
        return self._ref(name, self.start_idx + self.t_idx if idx is None else np.asarray(idx))

    def reference_of(self, env_id: int) -> Reference:
        """The reference tables of character ``env_id``'s body."""
        return self._ref_of_env[env_id]

    def physics_state(self) -> np.ndarray:
        """(N, nstate) a copy of every character's full MuJoCo state (``mjSTATE_FULLPHYSICS``)."""
        return self._state.copy()

    def _ref(self, name: str, idx: np.ndarray) -> np.ndarray:
        """Reference table ``name`` at per-env grid indices (N,) -> (N, ...)."""
        if self._same_ref:
            return getattr(self._refs[self.morphs[0]], name)[idx]
        return np.stack([getattr(r, name)[i] for r, i in zip(self._ref_of_env, idx)])

    def _ground(self, env_ids, x, y) -> np.ndarray:
        """Ground height under (x, y) of each env in ``env_ids``: one vectorised
        :meth:`Terrain.height_at` per distinct rough terrain (elementwise, so the same numbers as
        one call per env), 0 on flat ground."""
        g = np.zeros(len(env_ids))
        if not self._rough:  # every character on flat ground
            return g
        which = self._terrain_of_env[np.asarray(env_ids, dtype=np.int64)]
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        for t, k in self._rough:
            sel = which == k
            if sel.any():
                g[sel] = t.height_at(x[sel], y[sel])
        return g

    def _reset_envs(self, ids: np.ndarray, starts: np.ndarray | None = None):
        import mujoco

        if len(ids) == 0:
            return
        if starts is None and self.cfg.start_sampling == "failures":
            starts = np.array([self.rng.choice(self._ref_of_env[e].num_starts, p=self._start_probs(e)) for e in ids])
        elif starts is None:
            starts = np.array([self.rng.integers(self._ref_of_env[e].num_starts) for e in ids])
        self.start_idx[ids], self.t_idx[ids] = starts, 0
        qpos = np.stack([self._ref_of_env[e].qpos[s] for e, s in zip(ids, starts)])
        qvel = np.stack([self._ref_of_env[e].qvel[s] for e, s in zip(ids, starts)])
        # a reference that winds (2 pi per cycle) starts within half a turn of the mean pose:
        # the same physical state, and PD targets near the mean pose can reach it
        mp = np.stack([self._mean_pose[self.morphs[e]] for e in ids])
        qpos[:, 7:] -= 2 * np.pi * np.round((qpos[:, 7:] - mp) / (2 * np.pi))
        if self.cfg.init_noise > 0:
            qpos[:, 7:] += self.cfg.init_noise * self.rng.standard_normal(qpos[:, 7:].shape)
            qvel[:, 6:] += 10 * self.cfg.init_noise * self.rng.standard_normal(qvel[:, 6:].shape)
        g = self._ground(ids, qpos[:, 0], qpos[:, 1])
        qpos[:, 2] += g
        self.origin[ids] = 0.0
        self.origin[ids, 2] = g
        nq = self.models[0].nq
        self._state[ids, 0] = 0.0
        self._state[ids, 1 : 1 + nq] = qpos
        self._state[ids, 1 + nq :] = qvel
        # sensors of the new start state: one mj_forward per reset character
        d = self._datas[0]
        for k, e in enumerate(ids):
            m = self.models[e]
            d.qpos[:], d.qvel[:] = qpos[k], qvel[k]
            mujoco.mj_forward(m, d)
            self._last_sens[e] = d.sensordata

    _STATE_ARRAYS = ("_state", "t_idx", "start_idx", "origin", "_last_sens", "_start_fails")
    _FAIL_RATE = 0.05  # weight of an episode's outcome in its start frame's running mean (~20 episodes)

    def _start_probs(self, e: int) -> np.ndarray:
        n = self._ref_of_env[e].num_starts
        f = self._start_fails[self._ref_key[e], :n]
        return np.full(n, 1.0 / n) if not f.sum() > 0 else 0.5 / n + 0.5 * f / f.sum()

    def _record_starts(self, ids: np.ndarray, fell: np.ndarray) -> None:
        """Fold the outcome of the episodes of ``ids`` (that just ended) into their start frames' means."""
        for e in ids:
            row, s = self._ref_key[e], self.start_idx[e]
            self._start_fails[row, s] += self._FAIL_RATE * (float(fell[e]) - self._start_fails[row, s])

    def state_dict(self) -> dict:
        """Everything the next :meth:`step` depends on besides the actions: the physics state of
        every character, its clip time and start, its terrain origin, its last sensors and the
        reset generator's state. :meth:`load_state_dict` of it in a new environment of the same
        config continues bit for bit (what a resumed training run needs). MuJoCo's solver warm
        start is not part of it: each rollout call starts from the state alone (measured: the
        same result from a fresh ``MjData`` and from one that simulated another character)."""
        return {k: getattr(self, k).copy() for k in self._STATE_ARRAYS} | {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, d: dict) -> np.ndarray:
        """Restore :meth:`state_dict`; returns the current observation (as :meth:`reset` does)."""
        for k in self._STATE_ARRAYS:
            if k == "_start_fails" and k not in d:  # a checkpoint from before start_sampling (uniform starts)
                self._start_fails[...] = 0.0
                continue
            cur, new = getattr(self, k), np.asarray(d[k])
            if new.shape != cur.shape:
                raise ValueError(f"environment state {k!r} has shape {new.shape}, this environment {cur.shape}: "
                                 "the same num_envs and model are needed")  # fmt: skip
            cur[...] = new
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = d["rng"]
        return self._observe(self._last_sens)

    def reset(self, seed: int | None = None, starts=None) -> np.ndarray:
        """Every character back to the reference at a start frame: drawn at random (seeded by
        ``seed``), or ``starts`` (N,), one frame per character, each below its reference's
        ``num_starts``. Returns the observations."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        if starts is not None:
            starts = np.asarray(starts)
            limit = np.array([self._ref_of_env[e].num_starts for e in range(self.num_envs)])
            bad = starts.shape != (self.num_envs,) or starts.dtype.kind not in "iu"
            if bad or (starts < 0).any() or (starts >= limit).any():
                raise ValueError(f"starts must be {self.num_envs} integer frames in [0, num_starts) (num_starts "
                                 f"{sorted(set(limit.tolist()))}), got {starts!r}")  # fmt: skip
        self._reset_envs(np.arange(self.num_envs), starts)
        return self._observe(self._last_sens)

    def sense(self) -> np.ndarray:
        """(N, nsensordata) sensors of every character's current state, by one zero-length
        rollout step of the sensing models (no contacts: the contact columns read 0)."""
        self._pool.rollout(self.sense_models, self._datas, self._state, self._sense_ctrl, nstep=1,
                           state=self._sense_state, sensordata=self._sense_sens, skip_checks=True)  # fmt: skip
        return self._sense_sens[:, 0]

    # ------------------------------------------------------------------------------------------
    def _split(self, sens: np.ndarray):
        n = len(sens)
        body = sens[:, : 15 * 13].reshape(n, 15, 13)
        return body[..., 0:3], body[..., 3:7], body[..., 7:10], body[..., 10:13]

    def _ground_under_root(self, sens: np.ndarray) -> np.ndarray:
        return self._ground(range(self.num_envs), sens[:, 0], sens[:, 1])

    def _observe(self, sens: np.ndarray, ground: np.ndarray | None = None, ids: np.ndarray | None = None) -> np.ndarray:
        """Observations of every character from its sensors ``sens`` (N, nsensordata), or of the
        characters ``ids`` only (the rows ``ids`` of the full result, bit for bit)."""
        idx = self.start_idx + self.t_idx
        if ids is not None:
            sens, idx = sens[ids], idx[ids]
        pos, quat, lin, ang = self._split(sens)
        if ground is None:
            ground = self._ground(range(self.num_envs) if ids is None else ids, sens[:, 0], sens[:, 1])
        obs = observe(pos, quat, lin, ang, ground, self.cfg.heading)
        if self.cfg.reward == "tracking":
            ph = self._ref("phase", idx) * 2 * np.pi
            obs = np.concatenate([obs, np.sin(ph)[:, None], np.cos(ph)[:, None]], axis=1)
        return obs.astype(np.float32)

    def sim_state(self):
        """(qpos (N, 35), qvel (N, 34)) of every character now."""
        nq = self.models[0].nq
        return self._state[:, 1 : 1 + nq].copy(), self._state[:, 1 + nq :].copy()

    def body_poses(self):
        """(pos (N, 15, 3), quat (N, 15, 4)) of every character now (for metrics and videos)."""
        pos, quat, _, _ = self._split(self._last_sens)
        return pos.copy(), quat.copy()

    def reference_poses(self):
        """(pos (N, 15, 3), quat (N, 15, 4)) of the reference at each character's current time."""
        idx = self.start_idx + self.t_idx
        return self._ref("pos", idx) + self.origin[:, None, :], self._ref("quat", idx)

    def tracking_reward(self, sens, qpos, qvel, idx, ground, ref: dict | None = None) -> np.ndarray:
        """A DeepMimic-style reward (Peng et al. 2018): 0.65 pose + 0.1 velocity + 0.15 end
        effectors + 0.1 root, each term in [0, 1].

        DeepMimic puts the *sum* of the joints' squared errors inside one exponential. Starting
        from the T-pose CNP that gives almost nothing to learn from: the arms alone are 1.57 rad
        off, so ``exp(-2 * 4.9) ~ 6e-5`` whatever the legs do (measured: 360k samples of PPO on
        walk did not move it). Here each term is the *mean over its parts* of per-part kernels,
        so every hinge that is right earns its share at once; and pose and end effectors use a
        Laplace kernel ``exp(-k |e|)``, whose slope does not vanish far from the target (with
        ``exp(-5 e^2)`` the T-pose arms, 1.57 rad off, got no gradient: measured, 4.8M samples
        later the walk's pose error was still 0.23 m)::

            pose = mean_j exp(-2 * |wrap(q_j - q^_j)|)       28 hinges, radians, wrapped to [-pi, pi)
                   (pose_reward="rotation": mean over the 12 joints of exp(-2 * angle between the
                   simulated and reference joint rotations), see :func:`joint_rotation_errors`)
            vel  = mean_j exp(-0.1 * (w_j - w^_j)^2)         28 hinges, rad/s
            ee   = mean_e exp(-5 * |p_e - p^_e|)             hands and feet rel. to the root, metres
            root = exp(-10 * |root - root^|^2 - 5 * angle(root, root^)^2)

        The root term compares the horizontal position with the reference path and the height
        above the ground under the root with the reference's height above its flat floor.

        ``ref``: the reference tables at ``idx`` if already gathered (``qpos``, ``qvel``, ``pos``,
        ``quat``, and ``pos_world`` = ``pos`` + the terrain origin).
        """
        pos, quat, _, _ = self._split(sens)
        if ref is None:
            ref = dict(qpos=self._ref("qpos", idx), qvel=self._ref("qvel", idx), pos=self._ref("pos", idx),
                       quat=self._ref("quat", idx))  # fmt: skip
            ref["pos_world"] = ref["pos"] + self.origin[:, None, :]
        r_q, r_v, r_pos = ref["qpos"], ref["qvel"], ref["pos_world"]
        if self.cfg.pose_reward == "rotation":
            pose = np.exp(-2.0 * joint_rotation_errors(qpos[:, 7:], r_q[:, 7:])).mean(axis=1)
        else:
            pose = np.exp(-2.0 * np.abs(wrap_angle(qpos[:, 7:] - r_q[:, 7:]))).mean(axis=1)
        vel = np.exp(-0.1 * (qvel[:, 6:] - r_v[:, 6:]) ** 2).mean(axis=1)
        ee = pos[:, self.key_idx] - pos[:, :1]
        r_ee = r_pos[:, self.key_idx] - r_pos[:, :1]
        ee_r = np.exp(-5.0 * np.linalg.norm(ee - r_ee, axis=2)).mean(axis=1)
        root_err = np.sum((pos[:, 0, :2] - r_pos[:, 0, :2]) ** 2, axis=1) \
            + (pos[:, 0, 2] - ground - ref["pos"][:, 0, 2]) ** 2
        dq = np.abs(np.sum(quat[:, 0] * ref["quat"][:, 0], axis=1)).clip(0, 1)
        root_rot_err = (2 * np.arccos(dq)) ** 2
        return 0.65 * pose + 0.10 * vel + 0.15 * ee_r + 0.10 * np.exp(-10.0 * root_err - 5.0 * root_rot_err)

    def step(self, act: np.ndarray):
        act = np.asarray(act, dtype=np.float64)
        if act.shape != (self.num_envs, ACT_DIM):
            raise ValueError(f"act must have shape ({self.num_envs}, {ACT_DIM}), got {act.shape}")
        self._ctrl[:] = act[:, None, :]
        t0 = time.perf_counter()
        self._pool.rollout(self.models, self._datas, self._state, self._ctrl, nstep=self.cfg.substeps,
                           state=self._out_state, sensordata=self._out_sens, skip_checks=True)  # fmt: skip
        t_before = self._state[:, 0].copy()
        self._state[:] = self._out_state[:, -1]
        t1 = time.perf_counter()
        sens = self.sense()
        self.seconds_physics += t1 - t0
        self.seconds_sensing += time.perf_counter() - t1
        # MuJoCo resets a diverged simulation (NaN/huge accelerations) to the model's default
        # state, time 0: a time that did not advance by one control step is such a reset
        diverged = np.abs(self._state[:, 0] - t_before - self.cfg.substeps * self.timestep) > 0.5 * self.timestep
        self.t_idx += 1
        idx = self.start_idx + self.t_idx
        nq = self.models[0].nq
        qpos, qvel = self._state[:, 1 : 1 + nq], self._state[:, 1 + nq :]
        state_finite = np.isfinite(self._state).all(axis=1)
        finite = state_finite & ~diverged
        all_finite = bool(state_finite.all())  # then np.nan_to_num of the state is a plain copy
        # rewards
        info: dict = {"diverged": ~finite}  # (N,) bool: this step's simulation blew up (counts as a fall)
        sens = sens.copy() if np.isfinite(sens).all() else np.nan_to_num(sens)
        ground = self._ground_under_root(sens)
        # the reference tables at this step, gathered once
        ref = dict(qpos=self._ref("qpos", idx), qvel=self._ref("qvel", idx), pos=self._ref("pos", idx),
                   quat=self._ref("quat", idx))  # fmt: skip
        ref["pos_world"] = ref["pos"] + self.origin[:, None, :]
        if self.cfg.reward == "tracking":
            rew = self.tracking_reward(sens, qpos if all_finite else np.nan_to_num(qpos),
                                       qvel if all_finite else np.nan_to_num(qvel), idx, ground, ref)  # fmt: skip
        else:
            rew = np.zeros(self.num_envs)  # the AMP reward comes from the discriminator (pdlib.rl.amp)
        pos, quat, _, _ = self._split(sens)
        # termination
        fell = ~finite
        if self.cfg.early_termination:
            if self.contact_bodies:
                # (N, len(contact_bodies)) bool: that body touched the ground in some substep
                info["touched"] = self._out_sens[:, :, 15 * 13 :].max(axis=1) > 0.5
                fell |= info["touched"].any(axis=1)
            root_z = qpos[:, 2] if all_finite else np.nan_to_num(qpos[:, 2], nan=-1e9)
            height = root_z - ground  # root above the ground under it
            info["low"] = height < ref["pos"][:, 0, 2] - self.cfg.fall_height
            fell |= info["low"]
            if self.cfg.max_root_drift is not None:
                r_xy = ref["pos"][:, 0, :2] + self.origin[:, :2]
                drift = np.linalg.norm((qpos[:, :2] if all_finite else np.nan_to_num(qpos[:, :2])) - r_xy, axis=1)
                info["drifted"] = drift > self.cfg.max_root_drift
                fell |= info["drifted"]
            if self.cfg.max_pose_error is not None:
                err = pose_error(pos, quat, ref["pos"], ref["quat"], self.cfg.heading)
                info["strayed"] = err > self.cfg.max_pose_error
                fell |= info["strayed"]
            if self.cfg.max_trunk_drop is not None:
                drop = ref["pos"][:, TRUNK_BODIES, 2] - (pos[:, TRUNK_BODIES, 2] - ground[:, None])
                info["sank"] = (drop > self.cfg.max_trunk_drop).any(axis=1)
                fell |= info["sank"]
        truncated = ~fell & ((self.t_idx >= self.episode_steps) | (idx >= self._ref_len - 1))
        done = fell | truncated
        rew = np.where(fell, 0.0, rew)
        self._last_sens[:] = sens
        # poses at the end of this step, kept before any auto-reset (for metrics and videos)
        self.step_poses = dict(pos=pos.copy(), quat=quat.copy(), ref_pos=ref["pos_world"], ref_quat=ref["quat"])
        obs = self._observe(self._last_sens, ground)
        if done.any():
            ids = np.flatnonzero(done)
            info["final_obs"] = obs[ids].copy()
            info["final_ids"] = ids
            info["episode_steps"] = self.t_idx[ids].copy()
            if self.cfg.start_sampling == "failures":
                self._record_starts(ids, fell)
            self._reset_envs(ids)
            obs[ids] = self._observe(self._last_sens, ids=ids)
        return obs, rew.astype(np.float32), fell, truncated, info


####################################################################################################
# The Gymnasium interfaces (pdlib/Imitation-v0, ImitationVecEnv) live in pdlib.sim.gym_env
####################################################################################################
