"""Diagnostics of a motion-model checkpoint (docs/diffusion-notes.md, session 16), no rollouts:

* does the noisiest training input name its policy? ``draws`` times, a random training policy is
  noised to ``x_T = sqrt(abar_T) x0 + sqrt(1 - abar_T) eps`` (the schedule's last step) and
  assigned to the policy whose ``sqrt(abar_T) x0`` is nearest; the share assigned correctly (chance:
  1 / N). Near 1, the model never needs its condition;
* at each training condition (DDIM seeds 0 and 1), the sample's distance to its policy; along
  walk -> walk_fast between the cluster centres, the nearest training policy of DDIM seeds 0-3;
* with ``cond_noise > 0``: along walk -> walk_fast and walk -> walk_slow between the cluster centres,
  the distance of the model's sample (DDIM seed 0) to the Gaussian-kernel weighted mean of the
  training policies at that condition (weights ``exp(-|c - c_i|^2 / 2 sigma^2)``), and of both to
  the nearest training policy.

    python tools/probe_diagnostics.py runs/probe_noise/checkpoint.pt
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--points", type=int, default=6)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from pdlib.diffusion import dm
    from pdlib.figures import motion_model as MM
    from pdlib.policyset.pca import motion_labels

    pd, _ = dm.PolicyDiffusion.load(args.checkpoint)
    ts = pd.train_set
    x0 = pd.x0_of(ts).numpy().astype(np.float64)
    abar = float(pd.diffusion.alphas_cumprod[-1])
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(args.draws):
        i = int(rng.integers(len(x0)))
        xt = np.sqrt(abar) * x0[i] + np.sqrt(1 - abar) * rng.standard_normal(x0.shape[1])
        hits += int(np.argmin(((xt[None] - np.sqrt(abar) * x0) ** 2).sum(1)) == i)
    gap = np.linalg.norm(x0[:, None] - x0[None], axis=2)
    np.fill_diagonal(gap, np.inf)
    print(f"{len(ts)} policies, normalisation {pd.cfg.normalization}, abar_T {abar:.3g}: x_T names its policy in "
          f"{100 * hits / args.draws:.0f} % of {args.draws} draws (chance {100 / len(ts):.0f} %); nearest-neighbour "
          f"distance {np.median(gap.min(1)):.3g}, noise norm {np.sqrt((1 - abar) * x0.shape[1]):.3g} (normalised units)")

    th = ts.theta.astype(np.float64)
    for seed in (0, 1):  # does it reproduce its set, and does the DDIM seed matter?
        own = MM.own_precision(pd, seed=seed)
        rng_ = {k: [min(r[k] for r in own), max(r[k] for r in own)] for k in ("dist", "ratio")}
        print(f"step {pd.step}, DDIM seed {seed}: " + MM.own_summary(dict(own=own, own_range=rng_))
              + f"; median distance {np.median([r['dist'] for r in own]):.2f}")
    labels = set(motion_labels(ts))
    if {"walk", "walk_fast"} <= labels:
        ca, cb = MM.cluster_scores(pd, "walk"), MM.cluster_scores(pd, "walk_fast")
        for s in (0.0, 0.4, 0.6, 1.0):
            cond = pd.cond_from_raw(((1 - s) * ca + s * cb)[None])
            smp = np.stack([pd.sample(cond, ddim_steps=50, seed=k)[0].astype(np.float64) for k in range(4)])
            d = np.linalg.norm(smp[:, None] - th[None], axis=2)
            near = ", ".join(f"{ts.labels[int(i)]} {d[k, i]:.2f}" for k, i in enumerate(d.argmin(1)))
            print(f"walk -> walk_fast centres, s = {s:.1f}, DDIM seeds 0-3: nearest {near}; seeds 0 and 1 "
                  f"{np.linalg.norm(smp[0] - smp[1]):.2f} apart")  # fmt: skip

    sigma = pd.cfg.cond_noise
    if sigma <= 0:
        return 0
    c = pd.cond_of(ts).numpy().astype(np.float64)
    for a, b in (("walk", "walk_fast"), ("walk", "walk_slow")):
        if not {a, b} <= labels:
            continue
        ca, cb = (pd.cond_from_raw(MM.cluster_scores(pd, m)[None]).numpy()[0].astype(np.float64) for m in (a, b))
        for s in np.linspace(0.0, 1.0, args.points):
            x = (1 - s) * ca + s * cb
            d2 = ((c - x) ** 2).sum(1)
            w = np.exp(-(d2 - d2.min()) / (2 * sigma**2))
            kr = (w / w.sum()) @ th
            smp = pd.sample(torch.as_tensor(x[None], dtype=torch.float32), ddim_steps=50, seed=0)[0].astype(np.float64)
            print(f"{a} -> {b} s = {s:.1f}: sample - kernel mean {np.linalg.norm(smp - kr):.2f}; nearest policy: "
                  f"to the kernel mean {np.linalg.norm(th - kr, axis=1).min():.2f}, to the sample "
                  f"{np.linalg.norm(th - smp, axis=1).min():.2f}; largest weight {w.max() / w.sum():.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
