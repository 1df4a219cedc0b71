"""Wall-clock A/B of two checkouts: ``pdlib bench train`` (and ``bench sim``) run alternately in
ABBA order, one process each, medians per side (issue 16: speed-ups measured in one session).

    python tools/bench_ab.py --old /tmp/orig --new . --rounds 4 [--pause PATTERN]

``--pause PATTERN`` sends SIGSTOP to the processes whose command line matches PATTERN (e.g. a set
build: ``'spawn_main|pdlib set build'``) for the duration, and SIGCONT after, so that the
timings do not share the cores with them.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys


@contextlib.contextmanager
def paused(pattern: str | None):
    """SIGSTOP the processes whose command line matches ``pattern`` (``pgrep -f``; None: none)
    for the duration of the block, SIGCONT after (also on an error)."""
    pids = []
    if pattern:
        pids = [int(p) for p in subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()]
        pids = [p for p in pids if p != os.getpid()]
        for p in pids:
            os.kill(p, signal.SIGSTOP)
    try:
        yield pids
    finally:
        for p in pids:
            os.kill(p, signal.SIGCONT)


def bench(root: str, what: str) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(root))
    out = subprocess.run([sys.executable, "-m", "pdlib", "bench", what, "--json"], env=env, capture_output=True,
                         text=True, check=True, cwd="/tmp")  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True)
    ap.add_argument("--new", required=True)
    ap.add_argument("--rounds", type=int, default=4, help="ABBA rounds of bench train (bench sim: half as many)")
    ap.add_argument("--pause", default=None, help="pgrep -f pattern of processes to stop while measuring")
    a = ap.parse_args()
    res: dict = {}
    with paused(a.pause):
        for what, rounds in (("train", a.rounds), ("sim", max(1, a.rounds // 2))):
            for r in range(rounds):
                for side in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    res.setdefault((what, side), []).append(bench(getattr(a, side), what))
    med = statistics.median
    for side in ("old", "new"):
        tr, sm = res[("train", side)], res[("sim", side)]
        nonphys = [d["wall_s"] - d["breakdown_s"]["physics"] - d["breakdown_s"]["sensing"] for d in tr]
        print(f"{side}: train {med(d['samples_per_s'] for d in tr):,.0f} samples/s (runs {[d['samples_per_s'] for d in tr]}), "
              f"ratio {med(d['ratio'] for d in tr):.3f}, non-physics {med(nonphys):.2f} s per {tr[0]['samples']} samples; "
              f"sim {med(d['env_steps_per_s'] for d in sm):,.0f} env steps/s, ratio {med(d['ratio'] for d in sm):.3f}")
        print("   train phases (median s): " + ", ".join(f"{k} {med(d['breakdown_s'][k] for d in tr):.2f}"
                                                    for k in tr[0]["breakdown_s"]))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
