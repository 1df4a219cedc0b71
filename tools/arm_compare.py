"""Notebook 01's arms side by side on the ablation's terms: the motion set on the same motions
and seeds (arm (c)), arm (b) (``motions_ablation`` from ``base/tpose``, lambda 0) and arm (d)
(``motions_pull``, lambda 0.2). Per arm: the 2-D silhouette by motion and per motion, the
silhouette in the full weight space, the mean distance between two policies of one motion and of
two motions, and the share of the variance the motions' means hold (``pca.variance_split``).
Read in docs/training-notes.md (session 26: arm (d) built).

    python tools/arm_compare.py
"""

from __future__ import annotations

import numpy as np

from pdlib.policyset import dataset
from pdlib.policyset import pca as PC


def row(name: str, arm) -> str:
    lab = PC.motion_labels(arm)
    p2 = PC.fit_pca(arm, 2).project(arm)
    s2 = PC.silhouette_samples(p2, lab)
    per = ", ".join(f"{m} {np.mean([s for s, l in zip(s2, lab) if l == m]):.2f}" for m in sorted(set(lab)))
    la = np.array(lab)
    d = PC.pairwise_distances(arm.theta)
    within = d[(la[:, None] == la[None]) & ~np.eye(len(la), dtype=bool)].mean()
    between = d[la[:, None] != la[None]].mean()
    share = float(np.sum(PC.variance_split(arm, lab, 12).between_shares))
    return (f"| {name} | {len(arm)} | {PC.silhouette_score(p2, lab):.3f} ({per}) | {PC.silhouette_score(arm.theta, lab):.3f} "
            f"| {within:.2f} / {between:.2f} ({between / within:.2f}) | {share:.3f} |")  # fmt: skip


def main() -> None:
    c = dataset.load("motions", split=None, cond="motion")
    ab = dataset.load("motions_ablation", split=None, cond="motion")
    d = dataset.load("motions_pull", split=None, cond="motion")
    b = ab.subset([i for i, e in enumerate(ab.meta) if e["cnp"] == "base/tpose"])
    print("| arm | N | 2-D silhouette (per motion) | full-space silhouette | mean distance within / between (ratio) "
          "| motions' means, share of the variance |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for name, arm in (("(c) the motion set, the same motions and seeds", PC._subset_like(c, d)), ("(b) lambda 0", b),
                      ("(d) lambda 0.2", d)):  # fmt: skip
        print(row(name, arm))


if __name__ == "__main__":
    main()
