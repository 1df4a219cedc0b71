"""Wall-clock A/B of two training settings in one process: short ``pdlib bench train`` runs
alternated ABBA, medians per side (issue 16). By default the critic's steps on their own thread
(``PPOConfig.overlap_critic`` off against on); ``--a`` / ``--b`` give each side's PPOConfig fields.

    python tools/overlap_ab.py --rounds 6 --iterations 12 [--pause PATTERN]
    python tools/overlap_ab.py --a "" --b critic_hidden=128,64   # the default critic against a smaller one

``--pause`` as in ``tools/bench_ab.py``: SIGSTOP the matching processes (a set build) while measuring.
"""

from __future__ import annotations

import argparse
import json
import statistics

from bench_ab import paused  # tools/, beside this script

from pdlib import bench


def fields(text: str) -> dict:
    """``"overlap_critic=on;critic_hidden=128,64;num_envs=256"`` -> PPOConfig fields (numbers as numbers,
    a comma makes a tuple)."""

    def number(v: str):
        for kind in (int, float):
            try:
                return kind(v)
            except ValueError:
                pass
        return v

    out = {}
    for item in filter(None, (t.strip() for t in text.split(";"))):
        key, _, val = item.partition("=")
        out[key] = tuple(number(v) for v in val.split(",")) if "," in val else number(val)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=6, help="ABBA rounds (each runs both sides twice)")
    ap.add_argument("--iterations", type=int, default=12, help="PPO iterations per run")
    ap.add_argument("--threads", type=int, default=None, help="rollout pool threads (default: every core)")
    ap.add_argument("--pause", default=None, help="pgrep -f pattern of processes to stop while measuring")
    ap.add_argument("--a", default="overlap_critic=off", help="side A's PPOConfig fields, KEY=VALUE[;KEY=VALUE]")
    ap.add_argument("--b", default="overlap_critic=on", help="side B's, the same form; the speed-up is B over A")
    a = ap.parse_args()
    sides = {"A": fields(a.a), "B": fields(a.b)}
    runs: dict = {"A": [], "B": []}
    with paused(a.pause):
        for _ in range(a.rounds):
            for side in ("A", "B", "B", "A"):
                runs[side].append(bench.train(iterations=a.iterations, threads=a.threads, **sides[side]))
    out: dict = {}
    for side, rs in runs.items():
        med = {k: statistics.median(r["breakdown_s"][k] for r in rs) for k in rs[0]["breakdown_s"]}
        out[side] = dict(fields=getattr(a, side.lower()), samples_per_s=statistics.median(r["samples_per_s"] for r in rs),
                         runs=[r["samples_per_s"] for r in rs],
                         update_s=statistics.median(r["breakdown_s"]["actor_update"] + r["breakdown_s"]["critic_update"] for r in rs),
                         breakdown_s={k: round(v, 3) for k, v in med.items()}, samples=rs[0]["samples"])  # fmt: skip
    # the ratio of each ABBA pair's sums: the machine's drift cancels within a pair
    pairs = [sum(runs["B"][2 * i + j]["samples_per_s"] for j in (0, 1)) / sum(runs["A"][2 * i + j]["samples_per_s"] for j in (0, 1))
             for i in range(a.rounds)]  # fmt: skip
    out["speedup_per_round"] = [round(p, 3) for p in pairs]
    out["speedup_median"] = round(statistics.median(pairs), 3)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
