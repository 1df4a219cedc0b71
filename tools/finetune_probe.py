"""The D fine-tune of issue 16 against training variants, measured at fixed sample counts.

Issue 16 asks for walk fine-tuned from ``base/walk`` to body D with <= 10 % falls over 256
rollouts in <= 10 min. A run's numbers are the same for a seed whatever the machine's speed (the
wall time only decides where a ``--max-minutes`` run stops), so this trains each variant of the
same command (``pdlib train --motion walk --morph D --cnp base/walk --cnp-lambda 0.02``) to
fixed sample counts, one after the other in one run folder (resumed: the same run as one without
stops; not for ``anneal``, whose schedule is over the budget, so it runs to the last count only),
and evaluates each stop as ``pdlib eval`` does (256 rollouts, 0.02 rad start noise) and, noise-free,
from each start frame of the clip (``tools/start_frames.py``). One core per job; jobs may run
side by side.

    python tools/finetune_probe.py base --stops 2.6M 3M 3.4M     # the command as it is
    python tools/finetune_probe.py failures --stops 2.6M 3M 3.4M # start_sampling="failures"
    python tools/finetune_probe.py lr2e-4 | noise | anneal ...    # see VARIANTS
    python tools/finetune_probe.py avg0.99 --stops 3M 4.2M        # averaged weights; also evaluates the
                                                                  # raw weights of the same run ("raw" rows)
    python tools/finetune_probe.py base --seed 1 --stops 3M 4.2M  # another seed: runs/ftprobe/base-s1

Prints one markdown row per stop (and keeps ``runs/ftprobe/VARIANT/report.jsonl``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from start_frames import start_frames  # noqa: E402

from pdlib.evaluation import evaluate  # noqa: E402
from pdlib.rl import policy as P  # noqa: E402
from pdlib.rl import ppo  # noqa: E402
from pdlib.rl.train_args import parse_samples  # noqa: E402
from pdlib.sim.env import EnvConfig  # noqa: E402

VARIANTS = {  # name: (EnvConfig changes, PPOConfig changes)
    "base": ({}, {}),
    "anneal": ({}, dict(lr_anneal=True)),
    "noise": (dict(init_noise=0.02), {}),  # the evaluation's start noise, in training too
    "lr2e-4": ({}, dict(lr_actor=2e-4)),
    "lr5e-5": ({}, dict(lr_actor=5e-5)),
    "envs256": ({}, dict(num_envs=256)),  # twice the batch per iteration, the same minibatch
    "failures": (dict(start_sampling="failures"), {}),
    "avg0.99": ({}, dict(weight_avg=0.99)),  # the policy file: a moving average of the weights (training unchanged)
    "avg0.995": ({}, dict(weight_avg=0.995)),
    "std0.03": ({}, dict(action_std=0.03)),  # the Gaussian actions' fixed std (0.05): nearer the evaluation's mean actions
    "std0.08": ({}, dict(action_std=0.08)),
    "warmup20": ({}, dict(critic_warmup=20)),  # the critic alone for the first 20 iterations (82k samples)
    "lambda0": ({}, dict(cnp_lambda=0.0)),  # no pull back to base/walk
    "lambda0.1": ({}, dict(cnp_lambda=0.1)),  # five times the pull
    "gamma0.98": ({}, dict(gamma=0.98)),  # a longer horizon (1.7 s at 30 Hz against 0.95's 0.67 s)
    "gamma0.99": ({}, dict(gamma=0.99)),  # 3.3 s: a fall seconds ahead weighs on today's action
    "critic128": ({}, dict(critic_hidden=(128, 64))),  # a critic of half the width: under half its CPU time
}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("variant", choices=sorted(VARIANTS))
    ap.add_argument("--stops", nargs="+", default=["2.6M", "3M", "3.4M"], help="sample counts to evaluate at")
    ap.add_argument("--out", default="runs/ftprobe")
    ap.add_argument("--seed", type=int, default=0, help="the run's seed (PPOConfig.seed); not 0: the folder VARIANT-sSEED")
    a = ap.parse_args(argv)
    env_over, ppo_over = VARIANTS[a.variant]
    stops = sorted(parse_samples(s) for s in a.stops)
    if ppo_over.get("lr_anneal"):
        stops = stops[-1:]
    out = Path(a.out) / (a.variant if a.seed == 0 else f"{a.variant}-s{a.seed}")
    env_cfg = EnvConfig(motion="walk", morph="D", nthread=1, **env_over)
    for s in stops:
        cfg = ppo.PPOConfig(samples=s, seed=a.seed, **{"cnp_lambda": 0.02, **ppo_over})
        path = ppo.train(env_cfg, cfg, out, cnp="base/walk", resume=True, progress=False, name="walk_D")
        pol = P.load(path)
        report(out, a.variant if a.seed == 0 else f"{a.variant}, seed {a.seed}", pol)
        if ppo_over.get("weight_avg"):  # the same run's last weights, as the checkpoint holds them
            ck = torch.load(out / "checkpoint.pt", weights_only=False)
            pol.actor.load_state_dict(ck["actor"])
            report(out, "raw", pol)


def report(out: Path, variant: str, pol: P.Policy) -> None:
    """Evaluate ``pol`` as ``pdlib eval`` does and from each start frame; one row to the report and stdout."""
    ev = evaluate.summary(pol, n=256, seconds=10.0, seed=0, motion_metrics=False)
    fr = start_frames(pol)
    bad = [int(i) for i, t in enumerate(fr["fell_at_s"]) if t == t]
    row = dict(variant=variant, samples=int(pol.meta["samples"]), fall_rate=ev["fall_rate"],
               tracking_error=ev["tracking_error"], frames_falling=bad, num_starts=fr["num_starts"])  # fmt: skip
    with (out / "report.jsonl").open("a") as f:
        f.write(json.dumps(row) + "\n")
    print(f"| {variant} | {row['samples'] / 1e6:.2f}M | {100 * row['fall_rate']:.1f} % | {row['tracking_error']:.3f} | "
          f"{len(bad)} of {fr['num_starts']}: {bad} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
