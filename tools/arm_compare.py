"""Notebook 01's arms side by side on the ablation's terms: the motion set on the same motions
and seeds (arm (c)), arm (b) (``motions_ablation`` from ``base/tpose``, lambda 0), arm (d)
(``motions_pull``, lambda 0.2) and, as far as it is built, arm (e) (``motions_adam``: the paper's
lambda 0.02 inside Adam's loss), each arm after the motion set on exactly its own jobs' motions
and seeds. Per arm: the 2-D silhouette by motion and per motion, the
silhouette in the full weight space, the mean distance between two policies of one motion and of
two motions, the share of the variance the motions' means hold (``pca.variance_split``), and that
share split in two: the actor's 28 output biases (the mean pose, which the CNP's re-centring sets
per clip) hold some part of the variance and are almost all motion; the share without them is
what the rest of the weights cluster by.
Read in docs/training-notes.md (session 26: arm (d) built; session 28: arm (e)).

    python tools/arm_compare.py
"""

from __future__ import annotations

import numpy as np

from pdlib.figures.pca_figures import pca_data
from pdlib.policyset import pca as PC


def spread(x: np.ndarray, nb: int) -> tuple[float, float]:
    """Sums of squared deviations from the mean of the last ``nb`` numbers of each row of ``x`` (the
    output layer's bias) and of the rest."""
    d = x - x.mean(0)
    return float((d[:, -nb:] ** 2).sum()), float((d[:, :-nb] ** 2).sum())


def row(name: str, arm) -> str:
    lab = PC.motion_labels(arm)
    p2 = PC.fit_pca(arm, 2).project(arm)
    s2 = PC.silhouette_samples(p2, lab)
    per = ", ".join(f"{m} {np.mean([s for s, l in zip(s2, lab) if l == m]):.2f}" for m in sorted(set(lab)))
    la = np.array(lab)
    d = PC.pairwise_distances(arm.theta)
    within = d[(la[:, None] == la[None]) & ~np.eye(len(la), dtype=bool)].mean()
    between = d[la[:, None] != la[None]].mean()
    x = arm.theta.astype(float)

    def share(cols):
        return float(np.sum(PC.variance_split(x[:, cols], lab, 12).between_shares))

    nb = arm.layout[-1][1][0]  # the output layer's bias, the last numbers of theta
    b, r = spread(x, nb)
    bias_var = b / (b + r)
    return (f"| {name} | {len(arm)} | {PC.silhouette_score(p2, lab):.3f} ({per}) | {PC.silhouette_score(arm.theta, lab):.3f} "
            f"| {within:.2f} / {between:.2f} ({between / within:.2f}) | {share(slice(None)):.3f} "
            f"| {bias_var:.3f} | {share(slice(-nb, None)):.3f} / {share(slice(0, -nb)):.3f} |")  # fmt: skip


def main() -> None:
    from pdlib.policyset import builder, dataset

    arms = pca_data("full", source="motions").arms  # the arms as Figs. 3 and 5 draw them
    missing = [k for k in "bd" if k not in arms]
    if missing:
        raise SystemExit(f"arm(s) {', '.join(missing)} not built: pdlib set build motions_ablation motions_pull")
    print("| arm | N | 2-D silhouette (per motion) | full-space silhouette | mean distance within / between (ratio) "
          "| motions' means, share of the variance | output bias, share of the variance "
          "| motions' share in the output bias / without it |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    c = arms["c"].ps
    for name, ps in (("(c) the motion set, the same motions and seeds", PC.subset_like(c, arms["d"].ps)),
                     ("(b) lambda 0", arms["b"].ps), ("(d) lambda 0.2", arms["d"].ps)):  # fmt: skip
        print(row(name, ps))
    # arm (e), the paper's loss read literally, as far as it is built (its jobs' motions and seeds)
    done, total, _ = builder.built_jobs("motions_adam")
    if done:
        e = arms["e"].ps if "e" in arms else dataset.load("motions_adam", split=None, cond="motion")
        lab = PC.motion_labels(e)
        if len(set(lab)) < 2 or len(lab) == len(set(lab)):
            print(f"(e): {done} of {total} built, too few for the table (two motions, one with two seeds)")
            done = 0
    if done:
        print(row("(c) the motion set, the same motions and seeds as (e)", PC.subset_like(c, e)))
        print(row("(e) lambda 0.02 inside Adam" + ("" if done == total else f" ({done} of {total} built)"), e))
        # what-if (an extrapolation, not a measurement): the whole motion set with its output biases'
        # and its other weights' spread scaled as arm (e) scales them against the set's same jobs
        nb = c.layout[-1][1][0]
        same = PC.subset_like(c, e)
        (be, re_), (bc, rc) = spread(e.theta.astype(float), nb), spread(same.theta.astype(float), nb)
        # root mean square per policy: the two arms may differ in size
        beta, alpha = np.sqrt(be / len(e) / (bc / len(same))), np.sqrt(re_ / len(e) / (rc / len(same)))
        d = c.theta.astype(float) - c.theta.astype(float).mean(0)
        scaled = d.copy()
        scaled[:, -nb:] *= beta
        scaled[:, :-nb] *= alpha
        first12 = [float(PC.fit_pca(x).cumulative()[11]) for x in (scaled, d)]
        print(f"\nArm (e) against the set's same jobs: the output biases' spread x{beta:.2f}, the other weights' x{alpha:.2f}. "
              f"The motion set ({len(c)} policies) scaled so: its first 12 components would hold {first12[0]:.3f} "
              f"of the variance (as it is: {first12[1]:.3f}; an extrapolation from {len(e)} policies).")  # fmt: skip
    # the paper min-max normalises every parameter over the set for its DM (Sec. 3.3): the PCA of the
    # normalised weights, in case Fig. 5 was read on them
    from pdlib.diffusion.tokens import LayerTokenizer, MinMaxNormalizer

    ms = arms["c"].ps
    tok = LayerTokenizer(ms.layout)
    mm = MinMaxNormalizer("param").fit(ms.theta, tok).normalize(ms.theta).numpy()
    for what, y in (("as they are", ms.theta.astype(float)), ("each parameter min-max normalised to [-1, 1]", mm)):
        p = PC.fit_pca(y)
        print(f"\nThe motion set's weights {what}: the first 12 components hold {p.cumulative()[11]:.3f}, "
              f"80 % at {p.components_for(0.8)} components")  # fmt: skip


if __name__ == "__main__":
    main()
