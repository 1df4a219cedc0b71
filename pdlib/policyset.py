"""The Policy-set: trained policies' ``theta`` and their conditions (paper Sec. 3, Table 1).

The real Policy-set comes from the training engine (CNP-regularised AMP policies, one per
morphology, terrain or motion). Until those exist, :func:`synthetic_policy_set` makes a
**SYNTHETIC** stand-in so the diffusion model can be developed and tested: it is *not* made of
trained policies and says nothing about motion quality. Real arrays drop in through
:meth:`PolicySet.from_arrays` (or :func:`load_npz` for a file written by :meth:`PolicySet.save_npz`).

How the synthetic set is built, and why: a fixed random base ``theta`` at the scale of PyTorch's
default ``nn.Linear`` init (``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``) stands in for the CNP; each
policy adds a smooth, nonlinear function of its condition (random sinusoidal features of the
condition, mapped to weight space by a fixed random matrix, per layer at the layer's init scale)
plus a little independent "training noise". So policies are close to the CNP (as CNP
regularisation makes them, Sec. 3.1), vary continuously with the condition (the manifold the
paper assumes), and the variation is not linear in the condition (Fig. 16's curved paths), which
gives a diffusion model a real continuum to learn and interpolate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pdlib.tokens import COMPACT_LAYOUT, Layout, as_float_array, check_layout, layout_size

CondKind = Literal["morph", "morph_terrain", "motion"]

####################################################################################################
# Condition vocabularies
####################################################################################################

# The 10 morphology scalars of Sec. 5.1 (height, five proportions of the height, four segment
# lengths) with the ranges the synthetic set draws from: (name, low, high), metres or fractions.
MORPH_SCALARS: list[tuple[str, float, float]] = [
    ("height_m", 1.40, 2.00),
    ("head_frac", 0.10, 0.16),
    ("torso_frac", 0.28, 0.38),
    ("thigh_frac", 0.22, 0.30),
    ("shin_frac", 0.20, 0.28),
    ("heel_frac", 0.02, 0.06),
    ("shoulder_width_m", 0.30, 0.50),
    ("upper_arm_m", 0.22, 0.36),
    ("lower_arm_m", 0.20, 0.32),
    ("hip_width_m", 0.18, 0.32),
]
# The 2 terrain scalars of Sec. 5.2: spatial scale (metres) and depth (fraction of the maximum).
TERRAIN_SCALARS: list[tuple[str, float, float]] = [
    ("terrain_scale_m", 0.25, 1.50),
    ("terrain_depth", 0.0, 1.0),
]
# The 12 motion types of Fig. 3.
MOTIONS: list[str] = [
    "walk", "fast_walk", "slow_walk", "military", "happy_hops", "dance",
    "cartwheel", "monkey", "crawling", "old_walk", "painful_walk", "backward_walk",
]  # fmt: skip

####################################################################################################
# PolicySet
####################################################################################################


@dataclass
class PolicySet:
    """N policies of one layout and their conditions."""

    theta: np.ndarray
    """(N, D) float32 flat parameters, each in the layout's order."""
    cond: np.ndarray
    """(N, C) float32 raw conditions in physical units (one-hot for motion types; C may be 0)."""
    cond_names: list[str]
    """C names of the condition columns."""
    labels: list[str]
    """N labels, one per policy (motion type, or a morphology/terrain id)."""
    layout: Layout = field(default_factory=lambda: list(COMPACT_LAYOUT))
    """The layout that cuts ``theta`` into layers (:mod:`pdlib.tokens`)."""
    synthetic: bool = False
    """True for :func:`synthetic_policy_set` output: not trained policies."""

    def __post_init__(self):
        self.layout = check_layout(self.layout)
        self.theta = as_float_array(self.theta, "theta")
        d = layout_size(self.layout)
        if self.theta.shape[1] != d:
            raise ValueError(f"theta has {self.theta.shape[1]} numbers per policy but the layout holds {d}")
        n = self.theta.shape[0]
        self.cond = np.zeros((n, 0), np.float32) if self.cond is None else as_float_array(self.cond, "cond")
        if self.cond.shape[0] != n:
            raise ValueError(f"cond has {self.cond.shape[0]} rows for {n} policies: give one row per policy")
        self.cond_names = list(self.cond_names) if self.cond_names is not None else [f"c{i}" for i in range(self.cond.shape[1])]
        if len(self.cond_names) != self.cond.shape[1]:
            raise ValueError(f"{len(self.cond_names)} cond_names for {self.cond.shape[1]} condition columns")
        self.labels = [str(s) for s in self.labels] if self.labels is not None else [f"p{i}" for i in range(n)]
        if len(self.labels) != n:
            raise ValueError(f"{len(self.labels)} labels for {n} policies: give one label per policy")

    @classmethod
    def from_arrays(cls, theta, cond=None, cond_names=None, labels=None, layout: Layout = COMPACT_LAYOUT) -> "PolicySet":
        """Real policies: ``theta (N, D)``, ``cond (N, C)`` raw conditions, optional names/labels."""
        return cls(theta, cond, cond_names, labels, list(layout), synthetic=False)

    def __len__(self) -> int:
        return self.theta.shape[0]

    @property
    def dim(self) -> int:
        return self.theta.shape[1]

    def subset(self, idx) -> "PolicySet":
        idx = np.asarray(idx, dtype=int)
        return PolicySet(self.theta[idx], self.cond[idx], self.cond_names, [self.labels[i] for i in idx],
                         self.layout, self.synthetic)  # fmt: skip

    def split(self, val_fraction: float = 0.1, seed: int = 0) -> tuple["PolicySet", "PolicySet"]:
        """(train, val): a random ``val_fraction`` held out (paper Table 1: 10 %), at least 1 if N >= 2."""
        n = len(self)
        n_val = int(round(val_fraction * n)) if val_fraction > 0 else 0
        if val_fraction > 0 and n >= 2:
            n_val = min(max(n_val, 1), n - 1)
        perm = np.random.default_rng(seed).permutation(n)
        return self.subset(np.sort(perm[n_val:])), self.subset(np.sort(perm[:n_val]))

    def save_npz(self, path) -> Path:
        path = Path(path)
        np.savez(path, theta=self.theta, cond=self.cond, cond_names=np.array(self.cond_names, dtype=str),
                 labels=np.array(self.labels, dtype=str), synthetic=np.array(self.synthetic),
                 layout_names=np.array([n for n, _ in self.layout], dtype=str),
                 layout_shapes=np.array([",".join(map(str, s)) for _, s in self.layout], dtype=str))  # fmt: skip
        return path

    def describe(self) -> str:
        kind = "SYNTHETIC (not trained policies)" if self.synthetic else "real"
        return f"{len(self)} {kind} policies, D={self.dim}, condition: {self.cond.shape[1]} columns"


def load_npz(path) -> PolicySet:
    """A :class:`PolicySet` written by :meth:`PolicySet.save_npz`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no policy-set file at {path}: write one with PolicySet.save_npz")
    with np.load(path, allow_pickle=False) as z:
        layout = [(str(n), tuple(int(v) for v in str(s).split(","))) for n, s in zip(z["layout_names"], z["layout_shapes"])]
        return PolicySet(z["theta"], z["cond"], [str(s) for s in z["cond_names"]], [str(s) for s in z["labels"]],
                         layout, bool(z["synthetic"]))  # fmt: skip


####################################################################################################
# The synthetic Policy-set
####################################################################################################


def _init_scale(layout: Layout) -> np.ndarray:
    """(D,) the bound ``1/sqrt(fan_in)`` of PyTorch's default Linear init, per number."""
    parts, fan_in = [], None
    for name, shape in layout:
        if len(shape) >= 2:
            fan_in = math.prod(shape[1:])
        bound = 1.0 / math.sqrt(fan_in if fan_in else shape[0])
        parts.append(np.full(math.prod(shape), bound, np.float64))
    return np.concatenate(parts)


def synthetic_policy_set(
    n: int = 40,
    cond_kind: CondKind = "morph",
    seed: int = 0,
    layout: Layout = COMPACT_LAYOUT,
    amplitude: float = 0.3,
    noise: float = 0.01,
    num_features: int = 16,
    frequency: float = 1.0,
    manifold_seed: int = 1234,
) -> PolicySet:
    """A SYNTHETIC Policy-set: ``theta`` a smooth nonlinear function of the condition.

    ``cond_kind``: ``"morph"`` (10 morphology scalars, Sec. 5.1), ``"morph_terrain"`` (10 + 2
    terrain scalars, Sec. 5.2) or ``"motion"`` (12 motion types, one-hot; ``n`` policies cycle
    through them, as 5 instances of 12 motions in Fig. 3). ``amplitude``: size of the
    condition-driven variation, as a fraction of the init scale (0.3: policies stay near the
    "CNP" base); ``noise``: independent per-policy jitter, same units; ``frequency``: angular
    frequency of the sinusoidal features across the condition range (1.0: gently curved, about a
    third of the variation not linear in the condition; 3.0: wiggly, hard to learn from 40
    policies). The manifold (base and
    feature maps) is fixed by ``manifold_seed``; ``seed`` draws the conditions and the jitter, so
    two calls with different seeds sample the same manifold.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    layout = check_layout(layout)
    d = layout_size(layout)
    scale = _init_scale(layout)  # (D,)
    man = np.random.default_rng(manifold_seed)
    base = man.uniform(-1.0, 1.0, d) * scale  # the stand-in CNP, at default-init scale
    rng = np.random.default_rng(seed)

    if cond_kind in ("morph", "morph_terrain"):
        spec = MORPH_SCALARS + (TERRAIN_SCALARS if cond_kind == "morph_terrain" else [])
        lo = np.array([s[1] for s in spec])
        hi = np.array([s[2] for s in spec])
        unit = rng.uniform(0.0, 1.0, (n, len(spec)))  # (N, C) in [0, 1]
        cond = lo + unit * (hi - lo)  # physical units
        z = 2.0 * unit - 1.0  # (N, C) in [-1, 1]
        cond_names = [s[0] for s in spec]
        labels = [f"{cond_kind}-{i:03d}" for i in range(n)]
    elif cond_kind == "motion":
        m = len(MOTIONS)
        motion_of = np.arange(n) % m
        codes = man.uniform(-1.0, 1.0, (m, 4))  # each motion a fixed point of a 4-D latent space
        z = codes[motion_of] + 0.05 * rng.standard_normal((n, 4))
        cond = np.eye(m)[motion_of]
        cond_names = list(MOTIONS)
        labels = [MOTIONS[k] for k in motion_of]
    else:
        raise ValueError(f"cond_kind must be 'morph', 'morph_terrain' or 'motion', got {cond_kind!r}")

    # Smooth nonlinear features of the condition: phi(z) = sin(A z + b), then a fixed random map to
    # weight space, scaled per number by the layer's init scale.
    c_dim = z.shape[1]
    a = man.normal(0.0, frequency / math.sqrt(c_dim), (c_dim, num_features))
    b = man.uniform(0.0, 2 * np.pi, num_features)
    phi = np.sin(z @ a + b)  # (N, F)
    basis = man.standard_normal((num_features, d)) / math.sqrt(num_features)  # (F, D)
    theta = base + amplitude * scale * (phi @ basis) + noise * scale * rng.standard_normal((n, d))
    return PolicySet(theta.astype(np.float32), cond.astype(np.float32), cond_names, labels, layout, synthetic=True)
