"""Would more motion types bring Fig. 5 to 80 %? The motion set's motions subsampled.

The paper's Fig. 5 has 12 motions x 5 seeds and 12 components; the motion set has 8 x 5. Its
first k components can hold no more than the motions' means' share plus the k largest
within-motion directions (``pca.variance_split``), so the question is how that share and the
first components' variance grow with the number of motions. This takes every subset of k of the
set's motions (all seeds), k = 2 .. 8, and prints per k the mean over subsets (and the range) of:
the motions' means' share of the variance, what the first k components hold (the paper's ratio:
as many components as motions) and the bound on them; then a fit ``a - b / k`` of the last two
columns' means over k = 4 .. 8, evaluated at k = 12 (an extrapolation within these motions, not
a measurement of other ones). Read in docs/training-notes.md (session 27).

    python tools/motion_count.py
"""

from __future__ import annotations

import itertools

import numpy as np

from pdlib.figures.pca_figures import pca_data
from pdlib.policyset import pca as PC


def rows(ps) -> list[dict]:
    motions = sorted(set(PC.motion_labels(ps)))
    out = []
    for k in range(2, len(motions) + 1):
        share, held, bound = [], [], []
        for sub in itertools.combinations(motions, k):
            s = PC.subset_motions(ps, set(sub))
            split = PC.variance_split(s, PC.motion_labels(s), k)
            share.append(split.between)
            held.append(float(np.cumsum(PC.fit_pca(s).explained_variance_ratio)[k - 1]))
            bound.append(split.bound)
        out.append(dict(k=k, subsets=len(share), share=share, held=held, bound=bound))
    return out


def extrapolate(rs: list[dict], key: str, at: int = 12, since: int = 4) -> float:
    """``a - b / k`` fitted by least squares to the means of ``key`` over k >= ``since``, at ``at``."""
    ks = np.array([r["k"] for r in rs if r["k"] >= since], float)
    ys = np.array([np.mean(r[key]) for r in rs if r["k"] >= since])
    (a, b), *_ = np.linalg.lstsq(np.stack([np.ones_like(ks), -1.0 / ks], 1), ys, rcond=None)
    return float(a - b / at)


def main() -> None:
    ps = pca_data("full", source="motions").arms["c"].ps  # the motion set as Figs. 3 and 5 draw it
    rs = rows(ps)
    fmt = lambda v: f"{np.mean(v):.3f} ({min(v):.3f}-{max(v):.3f})"  # noqa: E731
    print("| motions k | subsets | motions' means, share of the variance | first k components hold | bound on them |")
    print("|---|---|---|---|---|")
    for r in rs:
        print(f"| {r['k']} | {r['subsets']} | {fmt(r['share'])} | {fmt(r['held'])} | {fmt(r['bound'])} |")
    print(f"| 12 (fit a - b/k, k >= 4) | - | {extrapolate(rs, 'share'):.3f} | {extrapolate(rs, 'held'):.3f} "
          f"| {extrapolate(rs, 'bound'):.3f} |")  # fmt: skip


if __name__ == "__main__":
    main()
