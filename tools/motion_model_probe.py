"""Probe the motion model on the motion set built so far: does it reproduce its training
policies, and what does it sample between them? (docs/diffusion-notes.md, the probe sections.)

Trains (or resumes) the full-profile motion model (`pdlib.figures.motion_model.TRAIN`,
`TRAIN_FULL`: the small DiT on every chosen policy, 5000 steps) on the built policies of the
`motions` set, or on `--jobs` of them, with the PCA condition `--pca-by policy` (each policy's
own scores) or `--pca-by motion` (its motion's mean scores), and `--pca-scale`, then measures with short rollouts
(`--rollouts` of 10 s, DDIM seed 0, 50 steps):

* each motion's centre: the sample at the cluster's mean scores, its distance to the nearest
  training policy and to the cluster's weight mean, and its falls (and those of the weight mean);
* each walk and fast walk at its own scores (by policy only): distance to it and falls;
* condition paths between cluster means: walk -> walk_fast and walk -> walk_slow;
* by policy: walk s0 -> walk s1 between the two policies' own scores (one motion, two seeds).

``--samples n`` samples n policies per path point (DDIM seeds 0..n-1, the rollouts split between
them) and records the training policy nearest to each: does the model pick one of the set's
policies there, or make a new one? ``--cond-noise``, ``--normalization`` and ``--beta-end`` set those fields of
``TrainConfig``.

One thread, so that it can run beside a set build. Writes `OUT/probe.json` and prints a table.

    python tools/motion_model_probe.py --out runs/probe_by_motion --pca-by motion \\
        --jobs crawl-A-s0 jump-A-s0 kick-A-s0 punch-A-s0 walk-A-s0 walk-A-s1 walk_fast-A-s0 \\
               walk_fast-A-s1 walk_slow-A-s0 walk_slow-A-s1
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="model folder (resumed when it holds a checkpoint)")
    ap.add_argument("--pca-by", choices=("policy", "motion"), default=None, help="default: the motion model's (motion_model.TRAIN)")
    ap.add_argument("--pca-scale", choices=("component", "common"), default=None,
                    help="default: the motion model's (motion_model.TRAIN)")
    ap.add_argument("--jobs", nargs="+", help="train on these jobs of the set only (default: every built job)")
    ap.add_argument("--steps", type=int, default=None, help="DiT steps (default: motion_model.TRAIN_FULL's)")
    ap.add_argument("--rollouts", type=int, default=16)
    ap.add_argument("--points", type=int, default=6, help="points of each path, s from 0 to 1")
    ap.add_argument("--samples", type=int, default=1,
                    help="policies sampled per path point (DDIM seeds 0..n-1), the rollouts split between them")
    ap.add_argument("--cond-noise", type=float, default=None, help="TrainConfig.cond_noise (default: the motion model's)")
    ap.add_argument("--normalization", choices=("global", "token", "param"), default=None,
                    help="TrainConfig.normalization (default: the motion model's)")
    ap.add_argument("--beta-end", type=float, default=None,
                    help="DiffusionConfig.beta_end (default: the motion model's; the paper's 1e-2 leaves alpha-bar_T = 0.22)")
    ap.add_argument("--set", default="motions")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from pdlib.diffusion import baselines as B
    from pdlib.diffusion import dm
    from pdlib.diffusion.ddpm import DiffusionConfig
    from pdlib.diffusion.interpolate import lerp
    from pdlib.figures import interpolation as IP
    from pdlib.figures import morphology as MO
    from pdlib.figures import motion_model as MM
    from pdlib.policyset import dataset as policyset
    from pdlib.policyset.pca import motion_labels

    ps = policyset.load(args.set, split="train", cond="motion")
    if args.jobs:
        missing = sorted(set(args.jobs) - set(ps.labels))
        if missing:
            print(f"not built (or not in {args.set}): {missing}", file=sys.stderr)
            return 2
        ps = ps.subset([ps.labels.index(j) for j in args.jobs])
    settings = dict(cond="pca", pca_k=min(12, len(ps) - 1), **MM.TRAIN, **MM.TRAIN_FULL)
    settings.update(pca_by=args.pca_by or settings.get("pca_by", "policy"),
                    pca_scale=args.pca_scale or settings.get("pca_scale", "component"))
    if args.steps:
        settings["steps"] = args.steps
    if args.cond_noise is not None:
        settings["cond_noise"] = args.cond_noise
    if args.normalization:
        settings["normalization"] = args.normalization
    if args.beta_end is not None:
        settings["diffusion"] = DiffusionConfig(beta_end=args.beta_end)
    cfg = dm.TrainConfig.for_profile("full", **settings)
    t0 = time.time()
    resume = (args.out / "checkpoint.pt").is_file()
    pd = dm.train(ps, cfg, out_dir=args.out, resume=resume, progress=False)
    train_min = (pd.history[-1]["seconds"] if pd.history else time.time() - t0) / 60
    ts, labels = pd.train_set, motion_labels(pd.train_set)
    pcfg = IP.PathConfig(points=2, rollouts=args.rollouts, seconds=10.0)
    out = dict(jobs=list(ts.labels), cond_noise=cfg.cond_noise, normalization=cfg.normalization, beta_end=cfg.diffusion.beta_end, samples=args.samples, pca_by=cfg.pca_by, pca_scale=settings["pca_scale"], pca_k=cfg.pca_k, steps=pd.step, train_min=round(train_min, 1),
               train_loss=pd.history[-1]["train_loss"] if pd.history else None, rollouts=args.rollouts,
               centres={}, own={}, paths={})  # fmt: skip

    def sample(raw, template: int, motion: str, name: str, seed: int = 0):
        th = pd.sample(pd.cond_from_raw(np.asarray(raw, np.float64)[None]), ddim_steps=50, seed=seed)[0]
        pol = B.runnable_policy(ts, th, "A", template=template, generated={}, name=name, motion=motion)
        return th, pol

    def falls(pol) -> float:
        return IP.measure_point(pol, pcfg)["fall_rate"]

    for m in ("walk", "walk_fast", "walk_slow"):
        idx = [i for i, x in enumerate(labels) if x == m]
        if not idx:
            continue
        th, pol = sample(MM.cluster_scores(pd, m), idx[0], m, f"centre-{m}")
        d = np.linalg.norm(ts.theta - th, axis=1)
        mean = ts.theta[idx].mean(0)
        mean_pol = B.runnable_policy(ts, mean.astype(np.float32), "A", template=idx[0], generated={}, name="mean", motion=m)
        out["centres"][m] = dict(nearest=ts.labels[int(d.argmin())], nearest_dist=round(float(d.min()), 3),
                                 to_weight_mean=round(float(np.linalg.norm(th - mean)), 3), falls=falls(pol),
                                 weight_mean_falls=falls(mean_pol))  # fmt: skip
        print(m, "centre:", out["centres"][m], flush=True)
        if cfg.pca_by == "policy" and m != "walk_slow":
            for i in idx:
                th, pol = sample(pd.condition.scores(ts.theta[[i]])[0], i, m, f"own-{i}")
                out["own"][ts.labels[i]] = dict(dist=round(float(np.linalg.norm(th - ts.theta[i])), 3), falls=falls(pol))
                print(ts.labels[i], "own scores:", out["own"][ts.labels[i]], flush=True)

    n = args.samples
    cfgs = IP.PathConfig(points=2, rollouts=max(1, args.rollouts // n), seconds=10.0)

    def path(name, make):
        """``make(s, seed) -> policy`` at every s; with ``--samples`` n > 1, n DDIM seeds per point,
        each measured on rollouts / n rollouts, and the training policy nearest to each sample (a
        mode of the set, or a blend between them?)."""
        rows = []
        for s in np.linspace(0.0, 1.0, args.points):
            pts = []
            for seed in range(n):
                pol = make(float(s), seed)
                d = np.linalg.norm(ts.theta - pol.theta[None], axis=1)
                m = IP.measure_point(pol, cfgs)
                pts.append(dict(seed=seed, nearest=ts.labels[int(d.argmin())], nearest_dist=round(float(d.min()), 3),
                                falls=m["fall_rate"], speed=m["forward_speed"]))  # fmt: skip
            rows.append(dict(s=round(float(s), 3), falls=float(np.mean([q["falls"] for q in pts])),
                             speed=_median([q["speed"] for q in pts]), samples=pts if n > 1 else None))  # fmt: skip
        out["paths"][name] = rows
        print(name, [(q["s"], q["falls"], q["speed"]) for q in rows], flush=True)
        if n > 1:
            print("   nearest:", [[(q["nearest"], q["nearest_dist"]) for q in r["samples"]] for r in rows], flush=True)

    for a, b in (("walk", "walk_fast"), ("walk", "walk_slow")):
        if a in labels and b in labels:
            path(f"{a}->{b} centres", lambda s, seed: MM.condition_policy(pd, a, b, s, seed=seed))
    walks = [i for i, x in enumerate(labels) if x == "walk"]
    if cfg.pca_by == "policy" and len(walks) >= 2:
        i, j = walks[:2]
        ci, cj = (pd.condition.scores(ts.theta[[k]])[0] for k in (i, j))
        path(f"{ts.labels[i]}->{ts.labels[j]} own scores", lambda s, seed: sample(lerp(ci, cj, s), i, "walk", "p", seed)[1])
    (args.out / "probe.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out / 'probe.json'} ({(time.time() - t0) / 60:.1f} min)")
    return 0


def _median(xs):
    xs = [x for x in xs if x is not None]
    return round(float(np.median(xs)), 3) if xs else None


if __name__ == "__main__":
    sys.exit(main())
