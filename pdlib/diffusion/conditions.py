"""Condition encoders: raw labels of a policy -> the ``cond`` vector the DiT sees (Sec. 3.3).

The paper conditions on

* min-max normalised scalars for continuous parameters: 10 morphology scalars (Sec. 5.1), or
  10 + 2 with terrain (Sec. 5.2) -> :class:`ScalarCondition`;
* a one-hot vector for categorical factors such as the motion type -> :class:`OneHotCondition`;
* the first k = 12 principal components of the training policies' ``theta`` as a continuous
  stand-in for the one-hot motion label (Sec. 3.3, Fig. 5) -> :class:`PCACondition`.

Every encoder is fitted on the training set, maps to ``cond (N, C)`` float32, and is stored with
the model as plain tensors (:meth:`state` / :func:`condition_from_state`). Scalars and PCA scores
are mapped to ``[-1, 1]``, the range of the normalised weights they are concatenated with.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from pdlib.policyset.dataset import PolicySet
from pdlib.policyset.pca import fit_pca, motion_labels

PCA_BY = ("policy", "motion")
"""what a PCA condition conditions each training policy on: its own scores, or its motion's mean"""
PCA_SCALE = ("component", "common")
"""how PCA scores are brought to [-1, 1]: each component by its own min and max (the paper's
min-max, which stretches the small components to the range of the first), or all by one factor
(the largest absolute score), which keeps the proportions of distances"""

CondEncoding = Literal["scalar", "onehot", "pca", "none"]

####################################################################################################
# Min-max scalars
####################################################################################################


def _minmax_fit(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = x.min(0).astype(np.float64), x.max(0).astype(np.float64)
    return lo, np.where(hi > lo, hi, lo + 1.0)  # a constant column maps to -1, not to NaN


class ScalarCondition:
    """Continuous conditions (metres, fractions) min-max normalised to ``[-1, 1]`` per column:
    on the set's ``cond_ranges`` (the parameters' own ranges) when it has them, else on the
    training set's minimum and maximum."""

    kind = "scalar"

    def __init__(self):
        self.names: list[str] = []
        self.lo = self.hi = None

    @property
    def dim(self) -> int:
        return len(self.names)

    def fit(self, ps: PolicySet) -> "ScalarCondition":
        if ps.cond.shape[1] == 0:
            raise ValueError("this policy set has no scalar conditions: use cond encoding 'pca' or 'none'")
        self.names = list(ps.cond_names)
        if ps.cond_ranges is not None:  # the parameters' own ranges (Morphology, Terrain)
            self.lo = np.array([lo for lo, _ in ps.cond_ranges], np.float64)
            self.hi = np.array([hi for _, hi in ps.cond_ranges], np.float64)
        else:
            self.lo, self.hi = _minmax_fit(ps.cond)
        return self

    def encode_raw(self, raw) -> np.ndarray:
        """Raw values ``(N, C)`` in physical units -> ``(N, C)`` in ``[-1, 1]`` on the training range."""
        raw = np.asarray(raw, dtype=np.float64)
        if raw.ndim == 1:
            raw = raw[None]
        if raw.ndim != 2 or raw.shape[1] != self.dim:
            raise ValueError(f"condition must have {self.dim} columns ({', '.join(self.names)}), got shape {raw.shape}")
        if not np.isfinite(raw).all():
            raise ValueError("condition contains NaN or inf")
        return (2.0 * (raw - self.lo) / (self.hi - self.lo) - 1.0).astype(np.float32)

    def decode(self, cond) -> np.ndarray:
        return (np.asarray(cond, np.float64) + 1.0) * 0.5 * (self.hi - self.lo) + self.lo

    def encode(self, ps: PolicySet) -> np.ndarray:
        return self.encode_raw(ps.cond)

    def state(self) -> dict:
        return {"kind": self.kind, "names": self.names, "lo": torch.from_numpy(self.lo), "hi": torch.from_numpy(self.hi)}

    def _load(self, s: dict) -> None:
        self.names, self.lo, self.hi = list(s["names"]), s["lo"].numpy(), s["hi"].numpy()


####################################################################################################
# One-hot categories
####################################################################################################


class OneHotCondition:
    """A categorical label (motion type) as a one-hot vector ``{0, 1}^K``."""

    kind = "onehot"

    def __init__(self):
        self.names: list[str] = []

    @property
    def dim(self) -> int:
        return len(self.names)

    def fit(self, ps: PolicySet) -> "OneHotCondition":
        self.names = sorted(set(ps.labels))
        return self

    def encode_labels(self, labels) -> np.ndarray:
        index = {c: i for i, c in enumerate(self.names)}
        unknown = sorted({str(s) for s in labels} - set(index))
        if unknown:
            raise ValueError(f"unknown labels {unknown}: the model knows {self.names}")
        out = np.zeros((len(labels), self.dim), np.float32)
        out[np.arange(len(labels)), [index[str(s)] for s in labels]] = 1.0
        return out

    def encode_raw(self, raw) -> np.ndarray:
        """Rows already one-hot (or blends of them, for motion combination) ``(N, K)``."""
        raw = np.asarray(raw, np.float32)
        if raw.ndim != 2 or raw.shape[1] != self.dim:
            raise ValueError(f"one-hot condition must have {self.dim} columns ({', '.join(self.names)}), got {raw.shape}")
        return raw

    def encode(self, ps: PolicySet) -> np.ndarray:
        return self.encode_labels(ps.labels)

    def state(self) -> dict:
        return {"kind": self.kind, "names": self.names}

    def _load(self, s: dict) -> None:
        self.names = list(s["names"])


####################################################################################################
# PCA of theta
####################################################################################################


class PCACondition:
    """The first ``k`` principal components of the training ``theta`` (k = 12, Sec. 3.3, Fig. 5).

    Fitted by :func:`pdlib.policyset.pca.fit_pca` (the one PCA of the kit: notebooks 01 and 05
    use it too) on the raw (unnormalised) ``theta`` of the training set; the scores are then
    min-max normalised to ``[-1, 1]``. ``explained_variance_ratio`` is Fig. 5's curve (the first
    ``k`` components' fractions of the set's total variance).

    ``by``: what a training policy is conditioned on. ``"policy"``: its own scores, so the model
    learns one point per policy. ``"motion"``: the mean scores of its motion's policies (the
    cluster's centre, :attr:`centroids`), so that the motion label becomes a continuous code
    (the paper's "latent representation as a condition label", Sec. 3.3) and the seeds of one
    motion are the model's spread at that code rather than points of their own.

    ``scale``: :data:`PCA_SCALE`.
    """

    kind = "pca"

    def __init__(self, k: int = 12, by: str = "policy", scale: str = "component"):
        if k < 1:
            raise ValueError(f"k must be >= 1 principal components, got {k}")
        if by not in PCA_BY:
            raise ValueError(f"a PCA condition is by {' or '.join(map(repr, PCA_BY))}, got {by!r}")
        if scale not in PCA_SCALE:
            raise ValueError(f"a PCA condition's scale is {' or '.join(map(repr, PCA_SCALE))}, got {scale!r}")
        self.k, self.by, self.scale = k, by, scale
        self.mean = self.components = self.lo = self.hi = self.explained_variance_ratio = None
        self.centroids: dict[str, np.ndarray] = {}

    @property
    def dim(self) -> int:
        return self.k

    @property
    def names(self) -> list[str]:
        return [f"pc{i + 1}" for i in range(self.k)]

    def fit(self, ps: PolicySet) -> "PCACondition":
        n = len(ps)
        if self.k > min(n, ps.dim):
            raise ValueError(f"PCA with k={self.k} needs at least {self.k} training policies, got {n}: lower k")
        pca = fit_pca(ps, self.k)
        self.mean, self.components = pca.mean, pca.components  # (D,), (k, D)
        self.explained_variance_ratio = pca.explained_variance_ratio
        raw = self.scores(ps.theta)
        if self.by == "motion":
            labels = motion_labels(ps)
            self.centroids = {m: raw[[i for i, x in enumerate(labels) if x == m]].mean(0) for m in dict.fromkeys(labels)}
            raw = np.stack(list(self.centroids.values()))
        if self.scale == "common":  # one factor for every component: distances keep their proportions
            half = float(np.max(np.abs(raw)))
            self.lo, self.hi = np.full(self.k, -half), np.full(self.k, half)
        else:
            self.lo, self.hi = _minmax_fit(raw)
        return self

    def scores(self, theta) -> np.ndarray:
        """Raw principal-component coordinates ``(N, k)`` of ``theta (N, D)``."""
        return (np.asarray(theta, np.float64) - self.mean) @ self.components.T

    def encode_theta(self, theta) -> np.ndarray:
        return (2.0 * (self.scores(theta) - self.lo) / (self.hi - self.lo) - 1.0).astype(np.float32)

    def encode_raw(self, raw) -> np.ndarray:
        """Raw principal-component scores ``(N, k)`` -> normalised condition."""
        raw = np.asarray(raw, np.float64)
        if raw.ndim != 2 or raw.shape[1] != self.k:
            raise ValueError(f"PCA condition must have k={self.k} columns, got shape {raw.shape}")
        return (2.0 * (raw - self.lo) / (self.hi - self.lo) - 1.0).astype(np.float32)

    def encode(self, ps: PolicySet) -> np.ndarray:
        """Each policy's own scores (``by="policy"``) or its motion's centroid (``by="motion"``)."""
        if self.by == "policy":
            return self.encode_theta(ps.theta)
        labels = motion_labels(ps)
        unknown = sorted(set(labels) - set(self.centroids))
        if unknown:
            raise ValueError(f"no training policy of {unknown} fixed a centroid (the condition has {sorted(self.centroids)})")
        return self.encode_raw(np.stack([self.centroids[m] for m in labels]))

    def state(self) -> dict:
        t = lambda a: torch.from_numpy(np.asarray(a, np.float64))  # noqa: E731
        return {"kind": self.kind, "k": self.k, "mean": t(self.mean), "components": t(self.components),
                "lo": t(self.lo), "hi": t(self.hi), "evr": t(self.explained_variance_ratio), "by": self.by,
                "scale": self.scale,
                "centroids": {m: t(c) for m, c in self.centroids.items()}}  # fmt: skip

    def _load(self, s: dict) -> None:
        self.k, self.by = int(s["k"]), s.get("by", "policy")  # checkpoints from before "by" were by policy
        self.scale = s.get("scale", "component")
        self.mean, self.components = s["mean"].numpy(), s["components"].numpy()
        self.lo, self.hi, self.explained_variance_ratio = s["lo"].numpy(), s["hi"].numpy(), s["evr"].numpy()
        self.centroids = {m: c.numpy() for m, c in s.get("centroids", {}).items()}


class NoCondition:
    """Unconditional generation: an empty condition."""

    kind = "none"
    names: list[str] = []
    dim = 0

    def fit(self, ps: PolicySet) -> "NoCondition":
        return self

    def encode(self, ps: PolicySet) -> np.ndarray:
        return np.zeros((len(ps), 0), np.float32)

    def encode_raw(self, raw) -> np.ndarray:
        return np.zeros((len(np.atleast_2d(raw)), 0), np.float32)

    def state(self) -> dict:
        return {"kind": self.kind}

    def _load(self, s: dict) -> None:
        pass


####################################################################################################
# Factory
####################################################################################################


def make_condition(kind: CondEncoding, pca_k: int = 12, pca_by: str = "policy", pca_scale: str = "component"):
    """An unfitted encoder of the given kind."""
    if kind == "scalar":
        return ScalarCondition()
    if kind == "onehot":
        return OneHotCondition()
    if kind == "pca":
        return PCACondition(pca_k, pca_by, pca_scale)
    if kind == "none":
        return NoCondition()
    raise ValueError(f"unknown condition encoding {kind!r}: choose 'scalar', 'onehot', 'pca' or 'none'")


def condition_from_state(state: dict):
    enc = make_condition(state["kind"], int(state.get("k", 12)), state.get("by", "policy"), state.get("scale", "component"))
    enc._load(state)
    return enc
