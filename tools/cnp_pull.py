"""How strongly the CNP term pulled a set's policies back within their training (issue 18).

With the decoupled CNP step (``PPOConfig.cnp_decoupled``: ``theta -= lr * 2 lambda (theta -
theta_cnp)`` after each Adam step) the parameters whose PPO updates are noise follow an
Ornstein-Uhlenbeck process: a random walk pulled back at rate ``k = 2 lambda lr`` per optimizer
step, so the squared distance to the CNP grows as ``(1 - exp(-2 k t)) / (2 k)`` instead of ``t``.
Two points of each job's ``cnp_dist`` log, at half its samples and at the end, give its measured
rate: ``d(T)^2 / d(T/2)^2 = 1 + exp(-k T)``. The table compares it with ``2 lambda lr`` and says
how far the pull got: ``2 k T`` (the pull holds the spread at its equilibrium once ``2 k T`` is a
few units; at 0 it is a plain random walk) and the lambda that would give ``2 k T = 3`` within
the same job.

    python tools/cnp_pull.py motions              # also motions_ablation (its arm (b); arm (a) has no CNP), motions_pull, motions_adam
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
from pathlib import Path

from pdlib.policyset import builder as B
from pdlib.rl import policy as P


def job_pull(log: Path, ppo: dict) -> dict:
    rows = list(csv.DictReader(log.open()))
    s = [int(r["samples"]) for r in rows]
    d = [float(r["cnp_dist"]) for r in rows]
    batch = ppo["num_envs"] * ppo["horizon"]
    steps_per_sample = ppo["epochs"] * math.ceil(batch / ppo["minibatch"]) / batch

    def at(x):
        return d[min(range(len(s)), key=lambda i: abs(s[i] - x))]

    T = s[-1] * steps_per_sample  # optimizer steps of the job
    r = (at(s[-1]) / at(s[-1] / 2)) ** 2
    k = -math.log(r - 1) / T if 0 < r - 1 < 1 else float("nan")
    # the decoupled step's rate; inside Adam (cnp_in_adam, motions_adam) the pull has no closed form:
    # its 2 k T is then the measured rate's
    in_adam = ppo.get("cnp_decoupled") is False
    k_pred = 2 * ppo["cnp_lambda"] * ppo["lr_actor"] if ppo.get("cnp_decoupled") else float("nan")  # lambda 0: 0
    return dict(dist=d[-1], ratio=r, k=k, k_pred=k_pred, steps=T, two_kT=2 * (k if in_adam else k_pred) * T, in_adam=in_adam,
                lambda_for_3=3 / (2 * 2 * ppo["lr_actor"] * T))  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("set", help="a set spec's name or path")
    a = ap.parse_args(argv)
    spec = B.load_spec(a.set)
    out = spec.default_out()
    man = B.read_manifest(out, spec)
    by: dict[str, list[dict]] = {}
    for j in spec.jobs:
        e = man["jobs"].get(j.name)
        if e is None or not (out / f"{j.name}.log.csv").is_file():
            continue
        if j.cnp == "none":  # trained without a CNP: no distance to one in its log (arm (a) of the ablation)
            continue
        ppo = P.load(out / e["file"]).meta["ppo"]
        by.setdefault(j.motion, []).append(job_pull(out / f"{j.name}.log.csv", ppo))
    if not by:
        raise SystemExit(f"set {spec.name}: no finished job from a CNP with a log")
    print("| motion | jobs | distance to the CNP at the end | d(T)^2 / d(T/2)^2 (random walk: 2) | "
          "measured k per step (median) | 2 lambda lr | 2 k T | lambda for 2 k T = 3 |")
    print("|---|---|---|---|---|---|---|---|")
    med = statistics.median
    rows = [x for xs in by.values() for x in xs]
    for motion, xs in [*by.items(), ("all", rows)]:
        ks = [x["k"] for x in xs if x["k"] == x["k"]]
        head = (f"| {motion} | {len(xs)} | {min(x['dist'] for x in xs):.2f}-{max(x['dist'] for x in xs):.2f} | "
                f"{med(x['ratio'] for x in xs):.3f} |")  # fmt: skip
        adam = all(x["in_adam"] for x in xs)
        pred = "inside Adam (measured 2 k T)" if adam else f"{med(x['k_pred'] for x in xs):.1e}"
        print(f"{head} {med(ks):.2e} ({len(xs) - len(ks)} without slowdown) | {pred} | "
              f"{med(x['two_kT'] for x in xs):.2f} | {'' if adam else format(med(x['lambda_for_3'] for x in xs), '.2f')} |"
              if ks else f"{head} no slowdown | | | |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
