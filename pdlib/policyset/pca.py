"""PCA of a Policy-set's ``theta`` and the cluster statistics of Figs. 3 and 5 (paper Sec. 3.1, 3.3).

The paper's first claim is about weight space: policies trained from the same common neighbour
policy (CNP), pulled back to it by ``lambda * ||theta - theta_cnp||^2``, land so that the first
two principal components of ``theta`` show one cluster per motion (Fig. 3), and the first 12
components hold 80 % of the variance (Fig. 5); those 12 components are then the continuous
condition of the motion-combination model (:class:`pdlib.diffusion.conditions.PCACondition`,
which uses :func:`fit_pca` below: one PCA for notebooks 01 and 05 and the model).

* :func:`fit_pca` -> :class:`ThetaPCA`: fit on a set (``(N, D)`` array or a
  :class:`~pdlib.policyset.dataset.PolicySet`), :meth:`ThetaPCA.project` others, the explained
  variance ratio, its cumulative curve and :meth:`ThetaPCA.components_for` a threshold.
* :func:`silhouette_score` and :func:`cluster_stats`: how well the labels separate in the
  k-D projection (per-cluster mean and spread, distances between the cluster means).
* :func:`variance_split`: the share of the variance between the motions' means, and the upper
  bound it puts on what the first k components can hold (why Fig. 5's 80 % is or is not reachable).
* :func:`distance_to_cnp`: ``||theta_i - theta_cnp||`` per policy.
* :func:`motion_labels`: the motion of every policy of a loaded set (for colouring);
  :func:`subset_motions` and :func:`subset_like` select some motions (and seeds) of a set.

The PCA is a plain SVD of the centred float64 ``theta`` (no scikit-learn at run time; the tests
hold it against ``sklearn.decomposition.PCA``), with scikit-learn's sign convention (the largest
entry of every component is positive), so the scores are reproducible across runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdlib.policyset.dataset import as_float_array
from pdlib.rl.policy import Layout, check_layout

####################################################################################################
# PCA of theta
####################################################################################################


def _theta_and_layout(x, what: str = "theta") -> tuple[np.ndarray, Layout | None]:
    """``(N, D)`` float64 and the layout (None for a bare array) of a PolicySet or an array."""
    layout = getattr(x, "layout", None)
    a = as_float_array(getattr(x, "theta", x), what, np.float64)  # (N, D) flat parameter vectors
    return a, (check_layout(layout) if layout is not None else None)


@dataclass
class ThetaPCA:
    """A PCA fitted on ``N`` policies' ``theta``: ``scores = (theta - mean) @ components.T``."""

    mean: np.ndarray
    """(D,) the mean ``theta`` of the fitting set"""
    components: np.ndarray
    """(k, D) orthonormal principal directions, largest variance first"""
    explained_variance: np.ndarray
    """(k,) variance along each component (``s**2 / (N - 1)``, as scikit-learn)"""
    explained_variance_ratio: np.ndarray
    """(k,) each component's fraction of the set's total variance (Fig. 5 before the cumsum)"""
    n_fit: int
    """how many policies it was fitted on"""
    layout: Layout | None = None
    """the layout of the fitting set's theta (None when fitted on a bare array)"""

    @property
    def k(self) -> int:
        return self.components.shape[0]

    @property
    def dim(self) -> int:
        return self.components.shape[1]

    def cumulative(self) -> np.ndarray:
        """(k,) cumulative explained variance ratio: Fig. 5's curve."""
        return np.cumsum(self.explained_variance_ratio)

    def components_for(self, threshold: float = 0.8) -> int | None:
        """The fewest components whose cumulative explained variance reaches ``threshold``
        (paper: 12 for 80 %); None if the fitted ``k`` components do not reach it."""
        if not 0.0 < threshold <= 1.0:
            raise ValueError(f"threshold must be a fraction in (0, 1], got {threshold}")
        reached = np.nonzero(self.cumulative() >= threshold - 1e-12)[0]
        return int(reached[0]) + 1 if len(reached) else None

    def project(self, x, k: int | None = None) -> np.ndarray:
        """Scores ``(N, k)`` of ``x`` (a PolicySet or ``(N, D)`` theta), on the first ``k`` components."""
        theta, layout = _theta_and_layout(x)
        if layout is not None and self.layout is not None and layout != self.layout:
            raise ValueError(f"this PCA was fitted on layout {self.layout[0]}... ({self.dim} numbers), the set has "
                             f"{layout[0]}...: project policies of the same layout")  # fmt: skip
        if theta.shape[1] != self.dim:
            raise ValueError(f"theta has {theta.shape[1]} numbers per policy, this PCA was fitted on {self.dim}")
        k = self.k if k is None else int(k)
        if not 1 <= k <= self.k:
            raise ValueError(f"k must be in [1, {self.k}] (the fitted components), got {k}")
        return (theta - self.mean) @ self.components[:k].T  # (N, k)

    def reconstruct(self, scores) -> np.ndarray:
        """``theta (N, D)`` back from scores ``(N, j)`` on the first ``j`` components."""
        s = np.atleast_2d(np.asarray(scores, np.float64))
        return self.mean + s @ self.components[: s.shape[1]]


def fit_pca(x, k: int | None = None) -> ThetaPCA:
    """PCA of a set's ``theta`` (a PolicySet or ``(N, D)``), keeping ``k`` components
    (default: all ``min(N, D)``; the ratios are always of the set's *total* variance).

    # Eq. (PCA): theta_c = theta - mean = U S V^T;  components = V^T[:k];  var_i = s_i^2 / (N - 1)
    """
    theta, layout = _theta_and_layout(x)
    n, d = theta.shape
    if n < 2:
        raise ValueError(f"PCA needs at least 2 policies, got {n}")
    kmax = min(n, d)
    k = kmax if k is None else int(k)
    if not 1 <= k <= kmax:
        raise ValueError(f"PCA with k={k} needs k in [1, {kmax}] for {n} policies of {d} numbers: lower k")
    mean = theta.mean(0)
    _, s, vt = np.linalg.svd(theta - mean, full_matrices=False)  # (min(n, d),), (min(n, d), D)
    # scikit-learn's convention (svd_flip, v-based): the largest |entry| of every component positive
    flip = np.sign(vt[np.arange(len(vt)), np.argmax(np.abs(vt), axis=1)])
    vt *= np.where(flip == 0, 1.0, flip)[:, None]
    var = s**2 / (n - 1)
    total = var.sum()
    ratio = var / total if total > 0 else np.zeros_like(var)
    return ThetaPCA(mean, vt[:k].copy(), var[:k], ratio[:k], n, layout)


####################################################################################################
# Cluster statistics in the projection
####################################################################################################


def _points_and_labels(points, labels) -> tuple[np.ndarray, np.ndarray, list[str]]:
    x = np.asarray(points, np.float64)
    if x.ndim == 1:
        x = x[:, None]
    labels = [str(s) for s in labels]
    if x.ndim != 2 or x.shape[0] != len(labels):
        raise ValueError(f"points must be (N, k) with one label per row: got {x.shape} and {len(labels)} labels")
    names = sorted(set(labels), key=labels.index)  # in order of first appearance
    idx = np.array([names.index(s) for s in labels])
    return x, idx, names


def silhouette_samples(points, labels) -> np.ndarray:
    """(N,) silhouette of every point: ``(b - a) / max(a, b)``, ``a`` the mean Euclidean distance to
    the other points of its cluster, ``b`` the smallest mean distance to another cluster; 0 for a
    point alone in its cluster (Rousseeuw 1987; scikit-learn's convention)."""
    x, idx, names = _points_and_labels(points, labels)
    n, m = len(x), len(names)
    if not 2 <= m <= n - 1:
        raise ValueError(f"the silhouette needs 2 <= number of labels <= N - 1: got {m} labels for {n} points")
    dist = np.sqrt(np.maximum(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1), 0.0))  # (N, N)
    onehot = np.eye(m)[idx]  # (N, M)
    counts = onehot.sum(0)  # (M,)
    sums = dist @ onehot  # (N, M) summed distances to each cluster
    own = counts[idx] - 1  # other members of one's own cluster
    a = np.where(own > 0, sums[np.arange(n), idx] / np.maximum(own, 1), 0.0)
    mean_other = sums / counts
    mean_other[np.arange(n), idx] = np.inf
    b = mean_other.min(1)
    s = (b - a) / np.maximum(np.maximum(a, b), 1e-300)
    return np.where(own > 0, s, 0.0)


def silhouette_score(points, labels) -> float:
    """Mean silhouette of the labels in ``points (N, k)``: 1 compact and far apart, 0 overlapping,
    below 0 mixed up (scikit-learn's ``silhouette_score``, Euclidean)."""
    return float(silhouette_samples(points, labels).mean())


@dataclass
class ClusterStats:
    """How the labelled policies sit in a ``k``-D projection."""

    names: list[str]
    """M cluster labels, in order of first appearance"""
    counts: np.ndarray
    """(M,) policies per cluster"""
    means: np.ndarray
    """(M, k) cluster centres"""
    spread: np.ndarray
    """(M,) RMS distance of a cluster's points to its centre (0 for one policy)"""
    mean_distances: np.ndarray
    """(M, M) distances between the cluster centres"""
    silhouette: float | None
    """:func:`silhouette_score` of the labels (None with fewer than 2 labels or no label repeated)"""

    def separation(self) -> np.ndarray:
        """(M,) distance from each centre to the nearest other centre, over the cluster's spread
        (above 1: the nearest cluster is further than the cluster is wide)."""
        d = self.mean_distances + np.diag(np.full(len(self.names), np.inf))
        return d.min(1) / np.maximum(self.spread, 1e-12)

    def table(self) -> str:
        """One line per cluster: count, spread, nearest other cluster and its distance."""
        lines = [f"{'cluster':24s} {'n':>3s} {'spread':>8s}  nearest (distance)"]
        d = self.mean_distances + np.diag(np.full(len(self.names), np.inf))
        for i, name in enumerate(self.names):
            j = int(np.argmin(d[i])) if len(self.names) > 1 else i
            near = f"{self.names[j]} ({d[i, j]:.3f})" if len(self.names) > 1 else "-"
            lines.append(f"{name:24s} {int(self.counts[i]):3d} {self.spread[i]:8.3f}  {near}")
        sil = "n/a" if self.silhouette is None else f"{self.silhouette:.3f}"
        return "\n".join(lines + [f"silhouette of the labels: {sil}"])


def cluster_stats(points, labels) -> ClusterStats:
    """Per-cluster mean and spread, distances between the means, and the silhouette of ``labels``
    in ``points (N, k)`` (e.g. ``pca.project(ps, 2)``)."""
    x, idx, names = _points_and_labels(points, labels)
    m = len(names)
    counts = np.bincount(idx, minlength=m)
    means = np.stack([x[idx == j].mean(0) for j in range(m)])  # (M, k)
    spread = np.array([np.sqrt(((x[idx == j] - means[j]) ** 2).sum(1).mean()) for j in range(m)])
    dmeans = np.sqrt(((means[:, None] - means[None]) ** 2).sum(-1))  # (M, M)
    sil = silhouette_score(x, [names[j] for j in idx]) if 2 <= m <= len(x) - 1 else None
    return ClusterStats(names, counts, means, spread, dmeans, sil)


@dataclass
class VarianceSplit:
    """How a labelled set's variance splits between its label means and the spread within labels
    (each as shares of the total variance, along its own principal directions, largest first)."""

    between_shares: np.ndarray
    """along the directions of the label means ``sqrt(n_j) (mu_j - mu)``: at most M - 1 of them"""
    within_shares: np.ndarray
    """along the directions of the within-label residuals ``x_i - mu_label(i)``"""
    k: int

    @property
    def between(self) -> float:
        """share of the total variance in the label means, ``sum_j n_j ||mu_j - mu||^2 / sum_i
        ||x_i - mu||^2`` (ANOVA's R^2 of the labels; 1 when each label is one point repeated)"""
        return float(self.between_shares.sum())

    @property
    def within_top(self) -> float:
        """share of the total variance in the ``k`` largest within-label directions"""
        return float(self.within_shares[: self.k].sum())

    @property
    def bound(self) -> float:
        """An upper bound on the share the first ``k`` principal components can hold
        (:meth:`bound_curve` at ``k``)."""
        curve = self.bound_curve()
        return float(curve[min(self.k, len(curve)) - 1])  # k beyond the set's rank: all of it

    def bound_curve(self) -> np.ndarray:
        """The bound for k = 1, 2, ...: what the cumulative curve of Fig. 5 can reach. The total
        scatter is the between scatter plus the within scatter (their cross term is 0), and the
        sum of the ``k`` largest eigenvalues of a sum is at most the sums of each one's ``k``
        largest (Ky Fan)."""
        n = max(len(self.between_shares), len(self.within_shares))
        pad = lambda v: np.concatenate([v, np.zeros(n - len(v))])  # noqa: E731
        return np.minimum(1.0, np.cumsum(pad(self.between_shares)) + np.cumsum(pad(self.within_shares)))


def variance_split(x, labels, k: int = 12) -> VarianceSplit:
    """:class:`VarianceSplit` of ``x`` (a PolicySet or ``(N, D)``) by ``labels``: why the first
    ``k`` components hold what they do (Fig. 5). With the motions' means holding a share ``B``,
    no ``k`` components hold more than ``B`` plus the ``k`` largest within-motion directions."""
    theta, _ = _theta_and_layout(x)
    x, idx, names = _points_and_labels(theta, labels)
    mu = x.mean(0)
    total = float(((x - mu) ** 2).sum())
    if total <= 0:
        raise ValueError("the points are all equal: no variance to split")
    means = np.stack([x[idx == j].mean(0) for j in range(len(names))])
    counts = np.bincount(idx, minlength=len(names))
    resid = x - means[idx]
    b = np.linalg.svd(np.sqrt(counts)[:, None] * (means - mu), compute_uv=False) ** 2
    w = np.linalg.svd(resid, compute_uv=False) ** 2
    return VarianceSplit(between_shares=b / total, within_shares=w / total, k=k)


####################################################################################################
# Distances in weight space
####################################################################################################


def distance_to_cnp(x, cnp) -> np.ndarray:
    """(N,) ``||theta_i - theta_cnp||`` (the square root of the CNP term over lambda, Sec. 3.1).

    ``x``: a PolicySet or ``(N, D)``; ``cnp``: a policy file or shipped name (``"base/tpose"``), a
    :class:`~pdlib.rl.policy.Policy`, or a ``(D,)`` theta. Training logs' ``cnp_dist`` is measured
    to the anchor the run used, which is the CNP with its output bias moved to the clip's mean
    pose (:mod:`pdlib.rl.ppo`), so it differs from this by that shift."""
    from pathlib import Path

    from pdlib.rl import policy as P

    theta, layout = _theta_and_layout(x)
    if isinstance(cnp, (str, Path)):
        cnp = P.load(P.resolve(cnp))
    if isinstance(cnp, P.Policy):
        lay = [(n, tuple(s)) for n, s in cnp.actor.layout()]
        if layout is not None and lay != layout:
            raise ValueError(f"the CNP has layout {lay[0]}..., the policies {layout[0]}...: compare the same layout")
        cnp = cnp.theta
    c = np.asarray(cnp, np.float64).reshape(-1)
    if c.shape[0] != theta.shape[1]:
        raise ValueError(f"the CNP has {c.shape[0]} numbers, the policies {theta.shape[1]}")
    return np.linalg.norm(theta - c, axis=1)


def pairwise_distances(x) -> np.ndarray:
    """(N, N) ``||theta_i - theta_j||`` of a PolicySet or ``(N, D)``."""
    theta, _ = _theta_and_layout(x)
    g = theta @ theta.T
    sq = np.diag(g)
    return np.sqrt(np.maximum(sq[:, None] + sq[None] - 2 * g, 0.0))


def motion_labels(ps) -> list[str]:
    """The motion of every policy of a loaded set: from its manifest entry (``meta[i]["condition"]``)
    or the policy file's metadata (``meta[i]["motion"]``), else its one-hot ``cond`` column."""
    out = []
    for i in range(len(ps)):
        m = ps.meta[i] if ps.meta is not None else None
        if m is not None and "condition" in m:
            out.append(str(m["condition"]["motion"]))
        elif m is not None and "motion" in m:
            out.append(str(m["motion"]))
        elif ps.cond.shape[1] and np.isclose(ps.cond[i].sum(), 1.0):
            out.append(ps.cond_names[int(np.argmax(ps.cond[i]))])
        else:
            raise ValueError(f"policy {i} ({ps.labels[i]}) has no motion in its meta or condition")
    return out


####################################################################################################
# The targets of Figs. 3 and 5, computed from the sets
####################################################################################################


@dataclass
class Target:
    """One target: what was measured, the goal, and whether it was met (None: not measurable)."""

    name: str
    value: float | None
    goal: str
    passed: bool | None
    detail: str = ""

    def line(self) -> str:
        mark = {True: "PASS", False: "FAIL", None: "n/a "}[self.passed]
        val = "-" if self.value is None else f"{self.value:.3f}" if isinstance(self.value, float) else str(self.value)
        return f"[{mark}] {self.name:44s} {val:>8s}  (goal {self.goal}){'  ' + self.detail if self.detail else ''}"


@dataclass
class TargetReport:
    targets: list[Target]

    @property
    def passed(self) -> bool:
        """True when every measurable target passed (and at least one was measured)."""
        measured = [t for t in self.targets if t.passed is not None]
        return bool(measured) and all(t.passed for t in measured)

    def __getitem__(self, name: str) -> Target:
        for t in self.targets:
            if t.name == name:
                return t
        raise KeyError(f"no target {name!r}: {[t.name for t in self.targets]}")

    def table(self) -> str:
        return "\n".join(t.line() for t in self.targets)


def _quality(ps) -> list[dict]:
    """Per policy: fall_rate, fall_rate_defined, tracking_error from the set's manifest entries."""
    if ps.meta is None:
        raise ValueError("the set has no per-policy metrics (meta): load it with policyset.load")
    out = []
    for i, m in enumerate(ps.meta):
        try:
            out.append(dict(fall_rate=float(m["fall_rate"]), defined=bool(m.get("fall_rate_defined", True)),
                            tracking_error=float(m["tracking_error"])))  # fmt: skip
        except KeyError as e:
            raise ValueError(f"policy {i} ({ps.labels[i]}) has no {e} in its metrics") from None
    return out


def motion_quality(ps, max_fall_rate: float = 0.2, max_tracking_error: float = 0.10) -> dict[str, dict]:
    """``{motion: {n, median_fall_rate, median_tracking_error, judged_by, ok}}``: a motion is
    learnt when its median fall rate is at most ``max_fall_rate``; floor motions, whose fall
    rate is not defined (``metrics.fall_rate``, ``motion.FLOOR_MOTIONS``), when their median
    tracking error is at most ``max_tracking_error`` metres."""
    q, motions = _quality(ps), motion_labels(ps)
    out = {}
    for name in sorted(set(motions), key=motions.index):
        rows = [r for r, m in zip(q, motions) if m == name]
        fr = float(np.median([r["fall_rate"] for r in rows]))
        te = float(np.median([r["tracking_error"] for r in rows]))
        defined = all(r["defined"] for r in rows)
        ok = fr <= max_fall_rate if defined else te <= max_tracking_error
        out[name] = dict(n=len(rows), median_fall_rate=fr, median_tracking_error=te,
                         judged_by="fall rate" if defined else "tracking error", ok=bool(ok))  # fmt: skip
    return out


def subset_motions(ps, keep: set[str], seeds: set | None = None):
    """The policies of ``ps`` of the motions ``keep`` and, where ``seeds`` is given and every one of
    them records its seed, of those seeds."""
    mot = motion_labels(ps)
    rows = [i for i, m in enumerate(mot) if m in keep]
    if seeds is not None and None not in seeds and ps.meta is not None and all("seed" in ps.meta[i] for i in rows):
        rows = [i for i in rows if ps.meta[i]["seed"] in seeds]
    return ps.subset(rows)


def subset_like(ps, ref):
    """The policies of ``ps`` of the motions of ``ref`` and, where both record them, its seeds: the
    motion set on the ablation's terms (4 motions x seeds 0-2), so that a share compares like with like.
    With seeds, the (motion, seed) pairs of ``ref`` are matched, so that a partly built arm (seed 1 of
    some motions only) is compared with exactly its own jobs."""
    seeds = {m.get("seed") for m in ref.meta} if ref.meta is not None else None
    sub = subset_motions(ps, set(motion_labels(ref)), seeds)
    if seeds is None or None in seeds or sub.meta is None or any("seed" not in m for m in sub.meta):
        return sub
    pairs = set(zip(motion_labels(ref), (m["seed"] for m in ref.meta)))
    return sub.subset([i for i, (mo, m) in enumerate(zip(motion_labels(sub), sub.meta)) if (mo, m["seed"]) in pairs])


def _r3(x):
    return x if x is None else round(x, 3)


def _silhouette_2d(ps, by: str = "motion") -> float | None:
    """The silhouette of ``ps``'s motions (or, ``by="seed"``, of its seeds, when every policy
    records one) in its own 2-D PCA; None where it is not defined."""
    if by == "seed":
        if ps.meta is None or any("seed" not in m for m in ps.meta):
            return None
        lab = [f"seed {m['seed']}" for m in ps.meta]
    else:
        lab = motion_labels(ps)
    if len(ps) < 3 or not 2 <= len(set(lab)) <= len(ps) - 1:
        return None
    return silhouette_score(fit_pca(ps, 2).project(ps), lab)


def set_report(ps, k: int = 12, threshold: float = 0.8) -> dict:
    """Fig. 5's numbers and Fig. 3's silhouette for one loaded set (whole or half built), as
    ``pdlib set pca`` prints them: how many policies of each motion, the share of the variance in
    the first ``k`` components (all of it when the set has fewer), how many components reach
    ``threshold``, the motions' means' share and the most any ``k`` components could hold (Ky Fan,
    :func:`variance_split`), and the 2-D silhouette by motion (None where fewer than two motions
    or a single policy per motion leave it undefined)."""
    if not 1 <= int(k):
        raise ValueError(f"k must be >= 1, got {k}")
    if len(ps) < 2:
        raise ValueError(f"the set has {len(ps)} built policy: PCA needs at least 2 (build more jobs)")
    labels = motion_labels(ps)
    pca = fit_pca(ps)
    cum = pca.cumulative()
    names = sorted(set(labels), key=labels.index)
    out = dict(policies=len(ps), motions={m: labels.count(m) for m in names}, k=int(k),
               share_k=_r3(float(cum[min(int(k), len(cum)) - 1])), components_for=pca.components_for(threshold),
               threshold=threshold, max_components=len(ps) - 1, silhouette_2d=_r3(_silhouette_2d(ps)),
               between_share=None, bound_k=None)  # fmt: skip
    if len(names) >= 2 and len(names) < len(ps):  # the means and the spread around them are both defined
        split = variance_split(ps, labels, k=int(k))
        out.update(between_share=_r3(split.between), bound_k=_r3(split.bound))
    return out


def check_targets(motion_set, arm_a=None, arm_b=None, *, others=None, min_silhouette: float = 0.5,
                  min_gain: float = 0.3, n_components: int = 12, min_variance: float = 0.8, min_learnt: int = 6,
                  max_fall_rate: float = 0.2, max_tracking_error: float = 0.10) -> TargetReport:  # fmt: skip
    """The targets of issue 18 from the sets themselves (each PCA fitted on its own arm):

    * the silhouette of the motion labels in the 2-D PCA of ``motion_set`` (arm (c)) >= 0.5;
    * on the motions of ``arm_a`` (random init, lambda 0), arm (c) restricted to them beats
      arm (a)'s silhouette by >= 0.3; arm (b) (T-pose start, lambda 0) reported beside, and the
      arms of ``others`` (a mapping of short names to sets, e.g. ``{"d": ..., "e": ...}``: arms not
      in the paper, such as a pull that acts within a job or the CNP term inside Adam's loss),
      each reported the same way and never a target;
    * arm (a)'s silhouette by seed (reported: its random start is drawn from the seed, so one
      seed's motions share it);
    * the first 12 components of the motion set hold >= 80 % of its variance, and the number of
      components reaching 80 % on each arm (reported; it also depends on each arm's size N);
    * per arm, and for the motion set on the arms' own motions and seeds, the share of the
      variance between the motions' means and the bound it puts on the first 12 components
      (:func:`variance_split`; reported);
    * at least 6 motions learnt (:func:`motion_quality`).
    """
    others = {k: v for k, v in (others or {}).items() if v is not None}
    extra = {"b": arm_b} if arm_b is not None else {}
    extra.update(others)  # every arm beyond (a), reported: (b) and the ones not in the paper
    if "a" in extra or "c" in extra:
        raise ValueError("check_targets: arms (a) and (c) are arguments of their own, not in others")
    t = []
    sil_c = _silhouette_2d(motion_set)
    t.append(Target("silhouette, motion set, 2-D PCA", sil_c, f">= {min_silhouette}",
                    None if sil_c is None else sil_c >= min_silhouette, f"{len(motion_set)} policies"))
    if arm_a is not None:
        keep = set(motion_labels(arm_a))
        sub = subset_motions(motion_set, keep)
        sil_c4, sil_a = _silhouette_2d(sub), _silhouette_2d(arm_a)
        like = subset_like(motion_set, arm_a)  # and on arm (a)'s seeds alone, like for like
        sil_like = _silhouette_2d(like) if len(like) < len(sub) else None
        gain = None if sil_c4 is None or sil_a is None else sil_c4 - sil_a
        t.append(Target("silhouette gain over arm (a), same motions", gain, f">= {min_gain}",
                        None if gain is None else gain >= min_gain,
                        f"(c) {_r3(sil_c4)} on {len(sub)} vs (a) {_r3(sil_a)} on {len(arm_a)}: {', '.join(sorted(keep))}"
                        + (f"; (c) on (a)'s seeds alone {_r3(sil_like)} on {len(like)}" if sil_like is not None else "")))
    else:
        t.append(Target("silhouette gain over arm (a), same motions", None, f">= {min_gain}", None, "arm (a) not given"))
    for key, arm in extra.items():  # no None among them
        t.append(Target(f"silhouette, arm ({key}) (reported)", _silhouette_2d(arm), "reported", None,
                        f"{len(arm)} policies"))
    if arm_a is not None:  # its random start is drawn from the seed: one seed's motions share it
        t.append(Target("silhouette by seed, arm (a) (reported)", _silhouette_2d(arm_a, by="seed"), "reported", None,
                        "the same policies labelled by their seed (their shared random start) instead of motion"))
    pca = fit_pca(motion_set)
    cum = pca.cumulative()
    # N policies span at most N - 1 directions: with N - 1 <= 12 the first 12 hold 100 % trivially
    var = float(cum[n_components - 1]) if len(motion_set) - 1 > n_components else None
    t.append(Target(f"variance in the first {n_components} components", var, f">= {min_variance:.0%}",
                    None if var is None else var >= min_variance,
                    f"N = {len(motion_set)}" + (" (too few policies to measure)" if var is None else "")))
    named = [("arm (a)", arm_a)] + [(f"arm ({k})", v) for k, v in extra.items()]
    for name, arm in [("motion set", motion_set)] + named:
        if arm is not None and len(arm) >= 2:
            c = fit_pca(arm).components_for(min_variance)
            t.append(Target(f"components reaching {min_variance:.0%}, {name}", c, "reported", None,
                            f"of at most {min(len(arm), arm.dim) - 1} (N = {len(arm)})"))
    ref = next((arm for _, arm in named if arm is not None), None)
    same = subset_like(motion_set, ref) if ref is not None else None  # the arms' motions and seeds
    for name, arm in [("motion set", motion_set), ("(c), the arms' motions and seeds", same)] + named:
        mot = motion_labels(arm) if arm is not None and len(arm) >= 2 else []
        if len(set(mot)) >= 2 and len(mot) > len(set(mot)):  # two motions, one of them with seeds to spread
            vs = variance_split(arm, mot, n_components)
            t.append(Target(f"between-motion variance share, {name}", vs.between, "reported", None,
                            f"the first {n_components} components hold at most {vs.bound:.1%} (that + the "
                            f"{n_components} largest within-motion directions, {vs.within_top:.1%})"))
    mq = motion_quality(motion_set, max_fall_rate, max_tracking_error)
    learnt = [m for m, v in mq.items() if v["ok"]]
    t.append(Target("motions learnt", len(learnt), f">= {min_learnt}", len(learnt) >= min_learnt,
                    f"median falls <= {max_fall_rate:.0%} (floor: error <= {max_tracking_error} m): "
                    f"{', '.join(learnt) or 'none'}"))
    return TargetReport(t)
