"""Are a set's clusters convex? The weight mean of each motion's seeds, and straight lines between two
motions' seed-0 policies, simulated.

docs/diffusion-notes.md (session 15-16) found that on the motion set (T-pose CNP) the weight mean of a
motion's seeds is not a working policy (the walk's 5 seeds: 100 % falls) and that the straight line
between the walk and a fast walk trained apart breaks in the middle (paper Fig. 13). Paper Sec. 6.4
says a fast walk regularised towards a walk ends where even a linear interpolation works (Figs. 22-23).
This measures both on two sets over exactly the same jobs (motion and seed): by default
``motions_fromwalk`` (every motion from the walk, lambda 0.02 inside Adam) and the motion set.
Per set: for each motion with two or more seeds built in both sets, the mean of those seeds'
weights (the cluster's centre in weight space), its fall rate, forward speed and DTW against the
clip (:func:`pdlib.figures.interpolation.measure_point`, ``--rollouts`` seeded rollouts of 10 s);
then ``(1 - s) theta_walk + s theta_other`` from walk-A-s0 to each of ``--to``'s seed-0 policies
at ``--points`` values of s (:func:`pdlib.figures.interpolation.measure_path`). Read in
docs/policy-sets.md (session 33).

    python tools/centre_probe.py [--sets motions_fromwalk motions] [--rollouts 64] [--points 6]
                                 [--to walk_fast walk_slow run] [--json OUT]
"""

from __future__ import annotations

import argparse
import copy
import json

import numpy as np

from pdlib.figures import interpolation as I
from pdlib.policyset import dataset
from pdlib.policyset import pca as PC
from pdlib.rl import policy as P


def centre(paths: list[str], name: str):
    """A policy with the mean of the files' weights (their first file's everything else)."""
    pols = [P.load(p) for p in paths]
    actor = copy.deepcopy(pols[0].actor)
    actor.set_theta(np.mean([p.theta.astype(np.float64) for p in pols], 0).astype(np.float32))
    actor.eval()
    return P.Policy(actor, dict(pols[0].meta, name=name))


def jobs_of(ps) -> dict[tuple[str, int], str]:
    return {(m["condition"]["motion"], int(m["seed"])): str(p) for m, p in
            zip(ps.meta, (f"{e['folder']}/{e['file']}" for e in ps.meta))}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", nargs="+", default=["motions_fromwalk", "motions"])
    ap.add_argument("--rollouts", type=int, default=64)
    ap.add_argument("--points", type=int, default=6)
    ap.add_argument("--to", nargs="*", default=["walk_fast", "walk_slow", "run"])
    ap.add_argument("--json", default=None, help="write every number here")
    args = ap.parse_args()
    cfg = I.PathConfig(points=args.points, rollouts=args.rollouts)
    sets = {s: jobs_of(dataset.load([s], split=None)) for s in args.sets}
    common = set.intersection(*(set(j) for j in sets.values()))
    motions = sorted({m for m, _ in common})
    out = {}
    for name, jobs in sets.items():
        rows = {}
        for m in motions:
            seeds = sorted(s for mm, s in common if mm == m)
            if len(seeds) < 2:
                continue
            pol = centre([jobs[(m, s)] for s in seeds], f"{name}-{m}-centre")
            r = I.measure_point(pol, cfg)
            each = [PC.pairwise_distances(np.stack([pol.theta, P.load(jobs[(m, s)]).theta]))[0, 1] for s in seeds]
            rows[m] = dict(seeds=seeds, fall_rate=r["fall_rate"], forward_speed=r["forward_speed"], dtw=r["dtw"],
                           to_seeds=[round(float(d), 3) for d in each])  # fmt: skip
            print(f"{name:18s} centre of {m:10s} ({len(seeds)} seeds, {np.mean(each):.2f} from each): "
                  f"falls {100 * r['fall_rate']:5.1f} %  speed {r['forward_speed']}  dtw {r['dtw']}")
        paths = {}
        walk = P.load(jobs[("walk", 0)]) if ("walk", 0) in common else None
        for m in args.to:
            if walk is None or (m, 0) not in common:
                continue
            b = P.load(jobs[(m, 0)])
            res = I.measure_path(lambda s, b=b: I.weight_policy(walk, b, s), "walk", m, cfg, label=f"{name} walk->{m}",
                                 progress=False)  # fmt: skip
            falls = [round(100 * p["fall_rate"], 1) for p in res["points"]]
            speed = [p["forward_speed"] for p in res["points"]]
            paths[m] = dict(s=res["s"], falls=falls, forward_speed=speed)
            print(f"{name:18s} walk-A-s0 -> {m}-A-s0: falls {falls} %, speed {speed}")
        out[name] = dict(centres=rows, paths=paths)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(settings=vars(args), sets=out), f, indent=1)


if __name__ == "__main__":
    main()
