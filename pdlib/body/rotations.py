"""Rotations in one place: quaternion product, quaternion to matrix, hinge chains, heading.

Quaternions are ``(..., 4)`` arrays ``w, x, y, z`` (MuJoCo's order); matrices ``(..., 3, 3)``.

Two yaw angles exist in pdlib, and they are different functions on purpose:

* :func:`heading`, **the** heading of a body: the swing-twist split about the world's up axis
  (``q = twist(z) * swing(horizontal axis)``). It stays exact for a body tilted forward or
  sideways (crawling, lying) and is undefined only upside down. Metrics and realignment use it.
* :func:`x_axis_yaw`: the yaw of the body's rotated x axis. It is the frame of the environment's
  observations (:func:`pdlib.sim.env.observe`) and of every shipped policy, which were trained
  with it. The two agree exactly for a pure pitch or a pure roll and differ at second order in
  the tilt (about ``pitch * roll / 2``: 0.1 deg at 5 deg x 3 deg); it breaks down when the
  x axis points straight up or down. Moving the observations to :func:`heading` changes what
  every policy sees, so it waits for a full retrain of the shipped policies and sets.
"""

from __future__ import annotations

import numpy as np


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``(..., 4)``."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)  # fmt: skip


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 3, 3) rotation matrices."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(q.shape[:-1] + (3, 3))  # fmt: skip


def hinges_to_quat(ang: np.ndarray, order: str) -> np.ndarray:
    """(N, 4) wxyz rotation of chained hinges (intrinsic ``order``, e.g. ``"xzy"``: MuJoCo applies
    a body's joints in order), from (N, len(order)) angles in radians."""
    out = None
    for k, axis in enumerate(order):
        h = np.zeros((len(ang), 4))
        h[:, 0] = np.cos(ang[:, k] / 2)
        h[:, 1 + "xyz".index(axis)] = np.sin(ang[:, k] / 2)
        out = h if out is None else quat_mul(out, h)
    return out


def heading(q_wxyz: np.ndarray) -> np.ndarray:
    """(...) heading (yaw about the world's up axis) in radians of quaternions (..., 4): the twist
    of the swing-twist split, ``2 atan2(q_z, q_w)``, written so that q and -q give the same."""
    w, z = q_wxyz[..., 0], q_wxyz[..., 3]
    return np.arctan2(2.0 * w * z, w * w - z * z)


def heading_from_matrix(R: np.ndarray) -> np.ndarray:
    """(...) :func:`heading` of rotation matrices (..., 3, 3): ``R = Rz(yaw) S`` with S a rotation
    about a horizontal axis (``R10 - R01 = 4 w z``, ``R00 + R11 = 2 (w^2 - z^2)``)."""
    return np.arctan2(R[..., 1, 0] - R[..., 0, 1], R[..., 0, 0] + R[..., 1, 1])


def x_axis_yaw(q: np.ndarray) -> np.ndarray:
    """(...,) yaw in radians of the rotated x axis of quaternions (..., 4) wxyz: the frame of the
    environment's observations (see the module docstring for how it differs from :func:`heading`)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
