"""Notebook 01's arms side by side on the ablation's terms: the motion set on the same motions
and seeds (arm (c)), arm (b) (``motions_ablation`` from ``base/tpose``, lambda 0), arm (d)
(``motions_pull``, lambda 0.2) and, each as far as it is built, the other arms of ``SET_ARMS`` ((e)
``motions_adam``: the paper's lambda 0.02 inside Adam's loss; (f) ``motions_adam_weak``: 0.002 inside
Adam; (g) ``motions_walkcnp``: (e) from the set's walk), each arm after the motion set on exactly its own jobs' motions
and seeds. Per arm: the 2-D silhouette by motion and per motion, the
silhouette in the full weight space, the mean distance between two policies of one motion and of
two motions, the share of the variance the motions' means hold (``pca.variance_split``), and that
share split in two: the actor's 28 output biases (the mean pose, which the CNP's re-centring sets
per clip) hold some part of the variance and are almost all motion; the share without them is
what the rest of the weights cluster by.
Read in docs/training-notes.md (session 26: arm (d) built; session 28: arm (e)).

    python tools/arm_compare.py
    python tools/arm_compare.py --also SET   # and a scout not in SET_ARMS, as far as built
"""

from __future__ import annotations

import argparse

import numpy as np

from pdlib.figures.pca_figures import SET_ARMS, pca_data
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


def set_arm(key: str, name: str, title: str, arms: dict, c) -> None:
    """The rows of one arm of SET_ARMS (its jobs as far as built, and the motion set on them) and the
    what-if of the whole motion set scaled as that arm scales its weights' spread."""
    from pdlib.policyset import builder, dataset

    done, total, _ = builder.built_jobs(name)
    if not done:
        return
    e = arms[key].ps if key in arms else dataset.load(name, split=None, cond="motion")
    lab = PC.motion_labels(e)
    if len(set(lab)) < 2 or len(lab) == len(set(lab)):
        print(f"({key}): {done} of {total} built, too few for the table (two motions, one with two seeds)")
        return
    same = PC.subset_like(c, e)
    print(row(f"(c) the motion set, the same motions and seeds as ({key})", same))
    print(row(title + ("" if done == total else f" ({done} of {total} built)"), e))
    # what-if (an extrapolation, not a measurement): the whole motion set with its output biases'
    # and its other weights' spread scaled as the arm scales them against the set's same jobs
    nb = c.layout[-1][1][0]
    (be, re_), (bc, rc) = spread(e.theta.astype(float), nb), spread(same.theta.astype(float), nb)
    # root mean square per policy: the two arms may differ in size
    beta, alpha = np.sqrt(be / len(e) / (bc / len(same))), np.sqrt(re_ / len(e) / (rc / len(same)))
    d = c.theta.astype(float) - c.theta.astype(float).mean(0)
    first12 = [held(d, nb, beta, alpha), held(d, nb, 1.0, 1.0)]
    need = alpha_for(d, nb, beta, 0.8)
    print(f"\nArm ({key}) against the set's same jobs: the output biases' spread x{beta:.2f}, the other weights' "
          f"x{alpha:.2f}. The motion set ({len(c)} policies) scaled so: its first 12 components would hold "
          f"{first12[0]:.3f} of the variance (as it is: {first12[1]:.3f}; an extrapolation from {len(e)} policies); "
          f"80 % would need the other weights' spread x{need:.2f} at that bias spread.")
    per = layer_scales(e, same)
    print("Per tensor: " + ", ".join(f"{n} x{a:.2f}" for n, a in per.items())
          + f"; the motion set scaled so, tensor by tensor: {held_scaled(d, c.layout, per):.3f} in 12 components.\n")


def held(d: np.ndarray, nb: int, beta: float, alpha: float, k: int = 12) -> float:
    """The share of the first ``k`` components of the centred weights ``d`` with the output biases
    (the last ``nb`` columns) scaled by ``beta`` and the other weights by ``alpha``."""
    x = d.copy()
    x[:, -nb:] *= beta
    x[:, :-nb] *= alpha
    return float(PC.fit_pca(x).cumulative()[k - 1])


def layer_scales(e, same) -> dict[str, float]:
    """Each tensor's spread in arm ``e`` against the set's same jobs ``same`` (root mean square of the
    deviations from the arm's mean, per policy)."""
    out, off = {}, 0
    for name, shape in e.layout:
        n = int(np.prod(shape))
        msq = [float(((t - t.mean(0)) ** 2).sum()) / len(t) for t in
               (a.theta[:, off:off + n].astype(float) for a in (e, same))]  # fmt: skip
        out[name], off = np.sqrt(msq[0] / msq[1]), off + n
    return out


def held_scaled(d: np.ndarray, layout, scales: dict[str, float], k: int = 12) -> float:
    """The share of the first ``k`` components of the centred weights ``d`` with each tensor of
    ``layout`` scaled by ``scales[name]`` (1 where absent)."""
    col = np.concatenate([np.full(int(np.prod(shape)), scales.get(name, 1.0)) for name, shape in layout])
    return float(PC.fit_pca(d * col).cumulative()[k - 1])


def alpha_for(d: np.ndarray, nb: int, beta: float, share: float) -> float:
    """The largest scale of the other weights at which the first 12 components hold ``share``
    (bisection: a smaller scale gives the biases, almost all motion, more of the variance)."""
    lo, hi = 0.0, 1.0
    if held(d, nb, beta, hi) >= share:
        return hi
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if held(d, nb, beta, mid) >= share else (lo, mid)
    return lo


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--also", nargs="*", default=[], metavar="SET", help="more sets, each drawn as an arm after SET_ARMS'")
    a = ap.parse_args(argv)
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
    for key, (name, title, _) in SET_ARMS.items():  # (e), (f), ...: each as far as it is built
        if key != "d":
            set_arm(key, name, title, arms, c)
    for name in a.also:
        set_arm(name, name, f"({name})", arms, c)
    # a pull on some tensors only: the first layer holds most of the seeds' spread; how far can pinning it go?
    d = c.theta.astype(float) - c.theta.astype(float).mean(0)
    first = [n for n, _ in c.layout[:2]]  # the first layer's weight and bias
    print("\nThe motion set with only its first layer's spread scaled (the other tensors as built): 12 components "
          + ", ".join(f"x{a:g} {held_scaled(d, c.layout, dict.fromkeys(first, a)):.3f}" for a in (1, 0.5, 0.24, 0)))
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
