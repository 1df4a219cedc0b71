"""How the weight normalisation decides what the morphology model learns (docs/diffusion-notes.md).

Trains the full-profile morphology model (``pdlib.figures.morphology.morphology_model``) on
walk_morph's train split once per normalisation (``global``: the paper's one min-max over the
set; ``param``: each number's own range), cached under ``runs/dm_norm_param`` and, for ``global``,
the folder of the model that ``pdlib reproduce --only fig11`` uses (the same config), then
measures for each:

* ``best_val_x0_mse`` against ``mean_predictor_val_mse``: the validation policies' x0 error
  (normalised units, the log's best) and the error of predicting the training mean for every
  policy -- a model no better than the mean has learnt nothing but the mean;
* ``sample_spread``: mean distance between samples of one body under different DDIM seeds
  (0: the sample does not depend on the noise, the model is a regression);
* ``nearest_train_rel``: each sample's distance to its nearest training policy over the median
  distance of training policies to their nearest other one (near 0: copies);
* ``same_body``: share of samples at a training body whose nearest training policy is that
  body's (the condition at work);
* falls over ``--rollouts`` rollouts of 10 s at a few training and test bodies.

    python tools/dm_normalization.py [--rollouts 32] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pdlib.diffusion import generate  # noqa: E402
from pdlib.diffusion import memorisation as MEM  # noqa: E402
from pdlib.evaluation import evaluate as E  # noqa: E402
from pdlib.figures import morphology as MO  # noqa: E402

TRAIN_BODIES = tuple("ABCDEFGHIJ")
FALL_BODIES = ("A", "D", "A+D", "A+J", "A+3D")


def model(granularity: str):
    """The full-profile morphology model with this normalisation (``global``: the one of Fig. 11)."""
    out = MO.model_dir("full") if granularity == "global" else MO.runs_dir() / f"dm_norm_{granularity}"
    return MO.morphology_model("full", out_dir=out, normalization=granularity, progress=False)


def measure(pd, rollouts: int, seeds=(0, 1, 2)) -> dict:
    granularity = pd.cfg.normalization
    ps = pd.train_set
    log = [json.loads(line) for line in (Path(pd.checkpoint_path).parent / "log.jsonl").read_text().splitlines()]
    best = min(r["val_x0_mse"] for r in log if r.get("val_x0_mse") is not None)
    norm = pd.normalizer
    zt = norm.normalize(torch.from_numpy(ps.theta).double()).numpy()
    zv = norm.normalize(torch.from_numpy(pd.val_set.theta).double()).numpy()
    mean_mse = float(((zv - zt.mean(0)) ** 2).mean())
    body_of = [m.get("condition", {}).get("body") for m in ps.meta]
    nn_train = float(np.median(MEM.training_nn_distances(ps.theta)))
    pair = np.linalg.norm(ps.theta[:, None] - ps.theta[None], axis=-1)[np.triu_indices(len(ps), 1)]
    lo, hi = ps.theta.min(), ps.theta.max()
    var_global = float(((2 * (ps.theta - lo) / (hi - lo) - 1).var(0)).mean())  # the paper's map, across policies
    samples, spread, same, rel = {}, [], [], []
    for body in TRAIN_BODIES + FALL_BODIES:
        if body in samples:
            continue
        th = np.stack([generate.sample_policy(pd, body, seed=s).theta for s in seeds])
        samples[body] = th
        d = np.linalg.norm(th[:, None] - th[None], axis=-1)
        spread.append(d[np.triu_indices(len(seeds), 1)].mean())
        dist, idx = MEM.nearest_training(th, ps.theta)
        rel.extend((dist / nn_train).tolist())
        if body in TRAIN_BODIES:
            same.extend(body_of[i] == body for i in idx)
    falls = {}
    for body in FALL_BODIES:
        pol = generate.sample_policy(pd, body, seed=0)
        falls[body] = E.rollouts(pol, n=rollouts, seconds=10.0, seed=0)["fall_rate"]
    return dict(normalization=granularity, train_policies=len(ps), val_policies=len(pd.val_set), step=pd.step,
                best_val_x0_mse=best, mean_predictor_val_mse=mean_mse, sample_spread=float(np.mean(spread)),
                theta_norm=float(np.linalg.norm(ps.theta, axis=1).mean()), pairwise_median=float(np.median(pair)),
                pairwise_range=[float(pair.min()), float(pair.max())], var_across_policies_global=var_global,
                train_nn_distance=nn_train, nearest_train_rel_median=float(np.median(rel)),
                same_body=float(np.mean(same)), falls=falls, rollouts=rollouts)  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollouts", type=int, default=32)
    ap.add_argument("--normalizations", default="global,param")
    ap.add_argument("--json", default=None, help="write the results here too")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = [measure(model(g), args.rollouts) for g in args.normalizations.split(",")]
    r = out[0]
    print(f"set: |theta| {r['theta_norm']:.2f}, distances between policies median {r['pairwise_median']:.2f} "
          f"(range {r['pairwise_range'][0]:.2f}-{r['pairwise_range'][1]:.2f}); variance across policies under the "
          f"global map {r['var_across_policies_global']:.2g}")  # fmt: skip
    for r in out:
        f = ", ".join(f"{b} {100 * v:.1f} %" for b, v in r["falls"].items())
        print(f"{r['normalization']:>6}: {r['train_policies']} + {r['val_policies']} policies, step {r['step']}; "
              f"val x0 MSE {r['best_val_x0_mse']:.3g} (the mean: {r['mean_predictor_val_mse']:.3g}); "
              f"sample spread {r['sample_spread']:.2f} (training NN {r['train_nn_distance']:.2f}); "
              f"nearest training / NN {r['nearest_train_rel_median']:.2f}; same body {100 * r['same_body']:.0f} %; "
              f"falls ({r['rollouts']} x 10 s): {f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
