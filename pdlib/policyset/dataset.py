"""The Policy-set: trained policies' ``theta`` and their conditions (paper Sec. 3, Table 1).

The real Policy-sets are built by :mod:`pdlib.policyset.builder` (many ``pdlib train`` runs from a spec, each
evaluated, in a manifest); :func:`load` reads one (``load("walk_morph", split="train")``): theta in
the files' own layout, conditions from each file's real body, terrain and motion, and the
condition ranges of :class:`~pdlib.body.character.Morphology` and :class:`~pdlib.body.terrain.Terrain`.
:func:`synthetic_policy_set` makes a **SYNTHETIC** stand-in (for tests and for a first look
without the sets): it is *not* made of trained policies and says nothing about motion quality.
Arrays drop in through :meth:`PolicySet.from_arrays` (or :func:`load_npz`).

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

from pdlib.rl.policy import Layout, actor_layout, check_layout, layout_size

CondKind = Literal["morph", "morph_terrain", "motion"]

####################################################################################################
# Condition vocabularies: the kit's own (character.Morphology, terrain.Terrain, motion clips)
####################################################################################################


def morph_scalars() -> list[tuple[str, float, float]]:
    """The 10 body parameters of Sec. 5.1 with :class:`~pdlib.body.character.Morphology`'s ranges:
    ``(name, low, high)``, metres or fractions of the height."""
    from pdlib.body.character import Morphology

    return [(k, lo, hi) for k, (lo, hi) in Morphology.ranges().items()]


def terrain_scalars() -> list[tuple[str, float, float]]:
    """The 2 terrain parameters of Sec. 5.2 with :class:`~pdlib.body.terrain.Terrain`'s ranges."""
    from pdlib.body.terrain import SCALE_RANGE

    return [("spatial_scale", *SCALE_RANGE), ("depth", 0.0, 1.0)]


def motion_names(k: int = 12) -> list[str]:
    """``k`` motion names of the kit's clips (the synthetic set's 12 motion types, as Fig. 3)."""
    from pdlib.body.motion import available_clips

    return available_clips()[:k]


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
    layout: Layout = field(default_factory=actor_layout)
    """The layout that cuts ``theta`` into layers (:mod:`pdlib.diffusion.tokens`)."""
    synthetic: bool = False
    """True for :func:`synthetic_policy_set` output: not trained policies."""
    cond_ranges: list | None = None
    """C ``(low, high)`` ranges of the condition columns (the parameters' own ranges, which the
    scalar condition encoder maps to [-1, 1]); None: the training set's min and max"""
    meta: list | None = None
    """N dicts, one per policy: where it came from (set, job, file, SHA-256, metrics)"""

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
        if self.cond_ranges is not None:
            self.cond_ranges = [(float(lo), float(hi)) for lo, hi in self.cond_ranges]
            if len(self.cond_ranges) != self.cond.shape[1] or any(not hi > lo for lo, hi in self.cond_ranges):
                raise ValueError(f"cond_ranges must give one (low, high) with high > low per condition column "
                                 f"({self.cond.shape[1]}), got {self.cond_ranges}")  # fmt: skip
        if self.meta is not None and len(self.meta) != n:
            raise ValueError(f"{len(self.meta)} meta entries for {n} policies")

    @classmethod
    def from_arrays(cls, theta, cond=None, cond_names=None, labels=None, layout: Layout | None = None,
                    cond_ranges=None) -> "PolicySet":  # fmt: skip
        """Real policies: ``theta (N, D)``, ``cond (N, C)`` raw conditions, optional names/labels."""
        return cls(theta, cond, cond_names, labels, list(layout or actor_layout()), synthetic=False,
                   cond_ranges=cond_ranges)  # fmt: skip

    def __len__(self) -> int:
        return self.theta.shape[0]

    @property
    def dim(self) -> int:
        return self.theta.shape[1]

    def subset(self, idx) -> "PolicySet":
        idx = np.asarray(idx, dtype=int)
        return PolicySet(self.theta[idx], self.cond[idx], self.cond_names, [self.labels[i] for i in idx],
                         self.layout, self.synthetic, self.cond_ranges,
                         None if self.meta is None else [self.meta[i] for i in idx])  # fmt: skip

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
                 layout_shapes=np.array([",".join(map(str, s)) for _, s in self.layout], dtype=str),
                 cond_ranges=np.array(self.cond_ranges if self.cond_ranges is not None else np.zeros((0, 2))))  # fmt: skip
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
        ranges = z["cond_ranges"].tolist() if "cond_ranges" in z and len(z["cond_ranges"]) else None
        return PolicySet(z["theta"], z["cond"], [str(s) for s in z["cond_names"]], [str(s) for s in z["labels"]],
                         layout, bool(z["synthetic"]), ranges)  # fmt: skip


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
    layout: Layout | None = None,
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
    layout = check_layout(layout or actor_layout())
    d = layout_size(layout)
    scale = _init_scale(layout)  # (D,)
    man = np.random.default_rng(manifold_seed)
    base = man.uniform(-1.0, 1.0, d) * scale  # the stand-in CNP, at default-init scale
    rng = np.random.default_rng(seed)

    if cond_kind in ("morph", "morph_terrain"):
        spec = morph_scalars() + (terrain_scalars() if cond_kind == "morph_terrain" else [])
        lo = np.array([s[1] for s in spec])
        hi = np.array([s[2] for s in spec])
        unit = rng.uniform(0.0, 1.0, (n, len(spec)))  # (N, C) in [0, 1]
        cond = lo + unit * (hi - lo)  # physical units
        z = 2.0 * unit - 1.0  # (N, C) in [-1, 1]
        cond_names = [s[0] for s in spec]
        labels = [f"{cond_kind}-{i:03d}" for i in range(n)]
    elif cond_kind == "motion":
        motions = motion_names(12)
        m = len(motions)
        motion_of = np.arange(n) % m
        codes = man.uniform(-1.0, 1.0, (m, 4))  # each motion a fixed point of a 4-D latent space
        z = codes[motion_of] + 0.05 * rng.standard_normal((n, 4))
        cond = np.eye(m)[motion_of]
        cond_names = list(motions)
        labels = [motions[k] for k in motion_of]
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
    ranges = [(s[1], s[2]) for s in spec] if cond_kind != "motion" else None
    return PolicySet(theta.astype(np.float32), cond.astype(np.float32), cond_names, labels, layout, synthetic=True,
                     cond_ranges=ranges)  # fmt: skip


####################################################################################################
# Real sets: the bridge from policy files to the diffusion model
####################################################################################################


def load(names, split: str | None = "train", max_fall_rate: float | None = None, cond: str = "auto",
         out=None) -> PolicySet:
    """The real policies of one set or several (``"walk_morph"``, ``["walk_morph", "walk_terrain"]``,
    a set folder, or a ``manifest.json`` path) as a :class:`PolicySet`.

    ``split``: ``"train"``, ``"test"`` or None (both). ``max_fall_rate``: leave out the policies
    whose evaluation fell more often (the manifest's ``fall_rate``). ``cond``: the condition
    columns: ``"morph"`` (the 10 body parameters), ``"morph_terrain"`` (10 + spatial scale and
    depth), ``"motion"`` (one-hot of the motion names), or ``"auto"`` (motion if the set has
    several motions, else morph_terrain if any terrain is rough, else morph). Each file is read
    and checked (:func:`pdlib.rl.policy.load`); its body, terrain and motion come from its own
    metadata. Files of different layouts are refused.
    """
    import json

    from pdlib.rl import policy as P
    from pdlib.body.character import Morphology
    from pdlib.policyset.builder import MANIFEST, SetError, check_manifest, set_folder

    if split not in ("train", "test", None):
        raise ValueError(f"split must be 'train', 'test' or None, got {split!r}")
    if max_fall_rate is not None and not 0 <= max_fall_rate <= 1:
        raise ValueError(f"max_fall_rate must be in [0, 1] or None, got {max_fall_rate}")
    names = [names] if isinstance(names, (str, Path)) else list(names)
    thetas, metas, entries, layout, origin = [], [], [], None, None
    for name in names:
        folder = set_folder(name, out)
        try:
            man = json.loads((folder / MANIFEST).read_text())
        except json.JSONDecodeError as e:
            raise SetError(f"{folder / MANIFEST} is corrupt ({e})") from None
        check_manifest(man, folder)
        for job, e in sorted(man["jobs"].items()):
            if split is not None and e["split"] != split:
                continue
            if max_fall_rate is not None and e["fall_rate"] > max_fall_rate:
                continue
            pol = P.load(folder / e["file"])
            lay = [(n, tuple(s)) for n, s in pol.actor.layout()]
            if layout is None:
                layout, origin = lay, folder / e["file"]
            elif lay != layout:
                raise ValueError(f"{folder / e['file']} has layout {lay[0]}..., {origin} has {layout[0]}...: a policy "
                                 "set holds one layout")  # fmt: skip
            thetas.append(pol.theta)
            metas.append(pol.meta)
            entries.append(dict(e, set=man.get("set"), folder=str(folder)))
    if not thetas:
        raise ValueError(f"no policies in {names} for split={split!r}, max_fall_rate={max_fall_rate}")
    motions = sorted({m["motion"] for m in metas})
    rough = any(m.get("terrain", {}).get("depth", 0.0) > 0 for m in metas)
    if cond == "auto":
        cond = "motion" if len(motions) > 1 else "morph_terrain" if rough else "morph"
    if cond in ("morph", "morph_terrain"):
        spec = morph_scalars() + (terrain_scalars() if cond == "morph_terrain" else [])
        rows = []
        for m in metas:
            body = Morphology(**m["morphology"]).to_array().tolist()
            t = m.get("terrain", {"spatial_scale": 1.0, "depth": 0.0})
            rows.append(body + ([t["spatial_scale"], t["depth"]] if cond == "morph_terrain" else []))
        values, cond_names, ranges = np.array(rows), [s[0] for s in spec], [(s[1], s[2]) for s in spec]
    elif cond == "motion":
        values = np.eye(len(motions))[[motions.index(m["motion"]) for m in metas]]
        cond_names, ranges = motions, None
    else:
        raise ValueError(f"cond must be 'auto', 'morph', 'morph_terrain' or 'motion', got {cond!r}")
    labels = [e["job"] for e in entries]
    return PolicySet(np.stack(thetas), values.astype(np.float32), cond_names, labels, layout, synthetic=False,
                     cond_ranges=ranges, meta=entries)  # fmt: skip


def as_float_array(x, name: str, dtype=np.float32) -> np.ndarray:
    """``x`` as a finite 2-D array of ``dtype`` (one row for a 1-D ``x``), else ValueError naming ``name``."""
    a = np.asarray(x, dtype=dtype)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, C), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf: remove or repair those rows")
    return a
