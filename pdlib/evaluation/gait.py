"""Gait measures of a trajectory: forward root speed and step frequency (notebook 05, paper Sec. 5.3).

Both read the body positions a rollout records (``sim_pos``: (T, 15, 3), one row per 30-Hz control
step; :func:`pdlib.evaluation.evaluate.rollouts` with ``record=True``) or that
:func:`pdlib.body.motion.forward_kinematics` gives for a clip, so that a policy and its reference
are measured the same way.

* **Forward speed** (m/s): the root's horizontal displacement over windows of ``window_s``
  seconds, averaged over the windows. A window, not a frame difference, so that the sway of
  each step does not count as speed; a walk that turns is measured along its path.
* **Step frequency** (steps/s): the feet pass each other twice per stride, so the signed
  distance between them along the body's heading, ``(p_left - p_right) . h``, oscillates at
  the stride frequency; its dominant frequency (a Hann-windowed, zero-padded FFT between
  ``f_min`` and ``f_max``) times two is the step frequency. No contact threshold, so it does
  not depend on the body's foot size or the terrain.

A trajectory shorter than ``min_seconds`` (a rollout that fell at once) gives NaN.
"""

from __future__ import annotations

import numpy as np

from pdlib.body import character as C
from pdlib.body import rotations
from pdlib.sim.env import CONTROL_HZ

_ROOT = C.BODY_NAMES.index("root")
_RIGHT_FOOT, _LEFT_FOOT = (C.BODY_NAMES.index(b) for b in C.FOOT_BODIES)


def _check_traj(pos, name: str = "sim_pos") -> np.ndarray:
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(C.BODY_NAMES), 3):
        raise ValueError(f"{name} must be (T, {len(C.BODY_NAMES)}, 3) body positions, got shape {pos.shape}")
    if not np.isfinite(pos).all():
        raise ValueError(f"{name} holds non-finite values (a diverged simulation?)")
    return pos


def forward_speed(pos, dt: float = 1.0 / CONTROL_HZ, window_s: float = 1.0, min_seconds: float = 1.0) -> float:
    """Mean horizontal root speed (m/s) of body positions ``pos`` (T, 15, 3) sampled every
    ``dt`` seconds: the root's xy displacement over consecutive windows of ``window_s``."""
    pos = _check_traj(pos)
    if not dt > 0 or not window_s > 0:
        raise ValueError(f"dt and window_s must be positive, got {dt}, {window_s}")
    if (len(pos) - 1) * dt < max(min_seconds, window_s) - 1e-9:
        return float("nan")
    w = max(1, int(round(window_s / dt)))
    xy = pos[:, _ROOT, :2]
    starts = np.arange(0, len(xy) - w, w)
    disp = np.linalg.norm(xy[starts + w] - xy[starts], axis=1)
    return float(disp.mean() / (w * dt))


def dominant_frequency(x, dt: float, f_min: float = 0.3, f_max: float = 5.0, pad: int = 8) -> float:
    """The frequency (Hz) of the largest peak of signal ``x`` (T,) in ``[f_min, f_max]``: the
    mean is removed, a Hann window applied, the FFT zero-padded ``pad`` times and the peak
    refined by a parabola through its log magnitudes. NaN for a flat signal."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or len(x) < 4:
        raise ValueError(f"need a 1-D signal of at least 4 samples, got shape {x.shape}")
    x = x - x.mean()
    if np.ptp(x) < 1e-9:
        return float("nan")
    n = len(x) * pad
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)), n=n))
    freqs = np.fft.rfftfreq(n, d=dt)
    band = np.flatnonzero((freqs >= f_min) & (freqs <= f_max))
    if len(band) < 3:
        raise ValueError(f"the band [{f_min}, {f_max}] Hz holds too few frequencies for {len(x)} samples at dt={dt}")
    k = band[np.argmax(spec[band])]
    if 0 < k < len(spec) - 1:
        a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
        return float((k + np.clip(shift, -0.5, 0.5)) * (freqs[1] - freqs[0]))
    return float(freqs[k])


def feet_signal(pos, quat) -> np.ndarray:
    """(T,) signed distance (m) from the right to the left foot along the root's heading."""
    pos = _check_traj(pos)
    quat = np.asarray(quat, dtype=np.float64)
    if quat.shape != pos.shape[:2] + (4,):
        raise ValueError(f"sim_quat must be {pos.shape[:2] + (4,)}, got {quat.shape}")
    yaw = rotations.heading(quat[:, _ROOT])
    h = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    return np.einsum("ti,ti->t", pos[:, _LEFT_FOOT, :2] - pos[:, _RIGHT_FOOT, :2], h)


def step_frequency(pos, quat, dt: float = 1.0 / CONTROL_HZ, min_seconds: float = 2.0, f_min: float = 0.3,
                   f_max: float = 2.5) -> float:  # fmt: skip
    """Steps per second of body positions/orientations (T, 15, 3|4): twice the dominant
    frequency of :func:`feet_signal` (strides of 0.3-2.5 Hz: 0.6-5 steps/s)."""
    pos = _check_traj(pos)
    if (len(pos) - 1) * dt < min_seconds - 1e-9:
        return float("nan")
    return 2.0 * dominant_frequency(feet_signal(pos, quat), dt, f_min=f_min, f_max=f_max)


def _each(f, *trajs) -> np.ndarray:
    out = []
    for t in zip(*trajs):
        try:
            out.append(f(*t))
        except ValueError:  # non-finite positions: a diverged simulation
            out.append(float("nan"))
    return np.array(out, np.float64)


def gait(rollouts: dict, dt: float = 1.0 / CONTROL_HZ) -> dict[str, np.ndarray]:
    """Per-rollout ``forward_speed`` and ``step_frequency`` (n,) of a recorded
    :func:`~pdlib.evaluation.evaluate.rollouts` result, and ``ref_forward_speed`` and
    ``ref_step_frequency`` of its reference over the *same* time span from the same start (so a
    policy that keeps the clip's cadence but covers less ground shows as slower than its
    reference, which falls and tracking error do not see). NaN for a rollout too short to
    measure or one whose simulation diverged."""
    if "sim_pos" not in rollouts:
        raise ValueError("these rollouts hold no trajectories: run evaluate.rollouts(..., record=True)")
    sim_pos, sim_quat = rollouts["sim_pos"], rollouts["sim_quat"]
    ref_pos = [r[: len(p)] for p, r in zip(sim_pos, rollouts["ref_pos"])]
    ref_quat = [r[: len(p)] for p, r in zip(sim_pos, rollouts["ref_quat"])]
    speed = lambda p: forward_speed(p, dt)  # noqa: E731
    steps = lambda p, q: step_frequency(p, q, dt)  # noqa: E731
    return dict(forward_speed=_each(speed, sim_pos), step_frequency=_each(steps, sim_pos, sim_quat),
                ref_forward_speed=_each(speed, ref_pos), ref_step_frequency=_each(steps, ref_pos, ref_quat))  # fmt: skip


GAIT_KEYS = ("forward_speed", "ref_forward_speed", "step_frequency", "ref_step_frequency")
"""the per-rollout numbers of :func:`gait`"""


def clip_gait(clip, morph="A", seconds: float = 10.0) -> dict[str, float]:
    """Forward speed and step frequency of a motion clip (a name or a MotionClip) played for
    ``seconds`` on body ``morph`` at the control rate: the reference a policy's gait is compared with."""
    from pdlib.body import motion as M

    clip = M.load_clip(clip) if isinstance(clip, str) else clip
    dt = 1.0 / CONTROL_HZ
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    if not clip.loop:
        t = t[t <= clip.duration + 1e-9]
    xpos, xquat = M.forward_kinematics(clip.sample(t), morph)
    return dict(forward_speed=forward_speed(xpos, dt), step_frequency=step_frequency(xpos, xquat, dt))
