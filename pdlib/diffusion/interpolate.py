"""Interpolation between policies (paper Sec. 5.3, Figs. 13-16 and 22-23): in weight space and in
the diffusion model's condition space, and how curved a path through PCA space is.

* :func:`lerp` -- ``(1 - s) a + s b`` for every ``s``: applied to two policies' weights it is the
  paper's *direct interpolation* (Fig. 13, 22); applied to two condition vectors (e.g. the mean
  PCA scores of two motion clusters) it gives the conditions a model samples along (Fig. 14).
* :func:`path_curvature` -- length over chord and the largest distance from the chord of a path
  of points (e.g. the generated policies' 2-D PCA scores, Fig. 16). A straight path (direct
  interpolation) gives 1 and 0.
"""

from __future__ import annotations

import numpy as np


def interpolation_grid(points: int = 11) -> np.ndarray:
    """``points`` values of s evenly spaced over [0, 1] (11: 0, 0.1, ..., 1, the issue's grid)."""
    if int(points) != points or points < 2:
        raise ValueError(f"an interpolation grid needs at least 2 points, got {points}")
    return np.linspace(0.0, 1.0, int(points))


def lerp(a, b, s) -> np.ndarray:
    """``(1 - s) a + s b`` for each s: (len(s), *a.shape) for a sequence ``s``, a.shape for a scalar.

    ``a`` and ``b`` must have the same shape and be finite; s outside [0, 1] extrapolates and is
    refused (ValueError), since neither the policies nor the model were trained there."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"cannot interpolate between shapes {a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("cannot interpolate non-finite values")
    s_arr = np.asarray(s, dtype=np.float64)
    if not np.isfinite(s_arr).all() or (s_arr < 0).any() or (s_arr > 1).any():
        raise ValueError(f"s must lie in [0, 1], got {s}")
    w = s_arr.reshape(s_arr.shape + (1,) * a.ndim)
    return (1.0 - w) * a + w * b


def path_curvature(points) -> dict[str, float]:
    """How far a path (K, d) of K >= 2 points bends from the straight line between its ends.

    ``length_over_chord``: the polyline's length over the distance between its ends (1 for a
    straight path, larger when it bends or wanders); ``max_deviation``: the largest distance of
    a point from the line through the ends; ``max_deviation_rel``: that over the chord. A path
    whose ends coincide has no chord (ValueError)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or len(p) < 2:
        raise ValueError(f"a path needs shape (K >= 2, d), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("the path holds non-finite points")
    chord = p[-1] - p[0]
    c = float(np.linalg.norm(chord))
    if c < 1e-12:
        raise ValueError("the path's ends coincide: no chord to measure against")
    u = chord / c
    rel = p - p[0]
    off = rel - np.outer(rel @ u, u)
    dev = float(np.linalg.norm(off, axis=1).max())
    length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    return dict(length_over_chord=length / c, max_deviation=dev, max_deviation_rel=dev / c, chord=c)
