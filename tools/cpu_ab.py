"""CPU seconds per 4096-sample PPO iteration of two checkouts, alternated in one process (issue 16).

Loads the environment and PPO modules (``pdlib/sim/env.py``, ``pdlib/rl/ppo.py``, or before the
stage layout ``pdlib/env.py``, ``pdlib/ppo.py``) of an old checkout (``--old``, e.g. a worktree of
d1802dc) beside the ``pdlib`` on the path, and runs the ``pdlib bench train`` setup (walk on A
from base/tpose, PPOConfig defaults: 128 characters x 32 steps; one MuJoCo and one torch thread,
as set jobs run) with each, alternately, ``--rounds`` times after one warm-up run each.
``time.perf_counter`` is replaced by ``time.process_time``, so the ``timing`` phases of
``ppo.train`` are CPU seconds of the process. Prints the median of each phase per iteration and
checks that both trained the same actor (SHA-256 of theta)::

    PYTHONPATH=/work/speed nice -n 19 python tools/cpu_ab.py --old /tmp/orig
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import statistics
import sys
import tempfile
import time

time.perf_counter = time.process_time  # noqa: the phases of ppo.train in CPU seconds

import numpy as np  # noqa: E402
import torch  # noqa: E402

from pdlib.rl import policy as P  # noqa: E402
from pdlib.rl import ppo as ppo_new  # noqa: E402
from pdlib.sim import env as env_new  # noqa: E402


def load(path: str, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def run(ppo, env_mod, iterations: int, motion: str, morph: str, cnp: str, terrain: str = "flat"):
    frame = dict(heading="x_axis") if "heading" in env_mod.EnvConfig.__dataclass_fields__ else {}
    env_cfg = env_mod.EnvConfig(motion=motion, morph=morph, terrain=terrain, nthread=1, **frame)
    cfg = ppo.PPOConfig(seed=0, torch_threads=1)
    cfg.samples = iterations * cfg.batch
    timing: dict = {}
    with tempfile.TemporaryDirectory() as d:
        path = ppo.train(env_cfg, cfg, d, cnp=cnp, resume=False, progress=False, timing=timing)
        theta = hashlib.sha256(np.asarray(P.load(path).theta, np.float32).tobytes()).hexdigest()[:16]
    it = timing["samples"] / cfg.batch
    return {k: timing[k] / it for k in (*ppo.PHASES, "total")}, theta


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True, help="root of the old checkout")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--motion", default="walk")
    ap.add_argument("--morph", default="A")
    ap.add_argument("--cnp", default="base/tpose")
    ap.add_argument("--terrain", default="flat", help="e.g. 0.667,0.175,5 (a walk_terrain job's ground)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    from pathlib import Path

    flat = Path(a.old, "pdlib", "env.py").is_file()  # a checkout from before the stage layout
    env_old = load(f"{a.old}/pdlib/{'env' if flat else 'sim/env'}.py", "pdlib_env_old")
    ppo_old = load(f"{a.old}/pdlib/{'ppo' if flat else 'rl/ppo'}.py", "pdlib_ppo_old")
    ppo_old.ImitationEnv, ppo_old.EnvConfig = env_old.ImitationEnv, env_old.EnvConfig
    sides = dict(old=(ppo_old, env_old), new=(ppo_new, env_new))
    res = {k: [] for k in sides}
    thetas = {k: set() for k in sides}
    for r in range(a.rounds + 1):
        for k, (ppo, env_mod) in (sides.items() if r % 2 == 0 else reversed(sides.items())):
            t, theta = run(ppo, env_mod, a.iterations, a.motion, a.morph, a.cnp, a.terrain)
            thetas[k].add(theta)
            if r > 0:  # round 0 warms up
                res[k].append(t)
    keys = (*ppo_new.PHASES, "total")
    print(f"CPU s per 4096-sample iteration, median of {a.rounds} alternated runs of {a.iterations} iterations")
    print(f"{'phase':16s} {'old':>8s} {'new':>8s} {'new-old':>8s} {'%':>7s}")
    for k in keys:
        o, n = (statistics.median(x[k] for x in res[s]) for s in ("old", "new"))
        print(f"{k:16s} {o:8.4f} {n:8.4f} {n - o:+8.4f} {100 * (n - o) / o if o else 0:+6.1f}%")
    for s in ("old", "new"):
        np_ = [x["total"] - x["physics"] - x["sensing"] for x in res[s]]
        print(f"{s} totals {[round(x['total'], 3) for x in res[s]]}  non-physics {[round(v, 3) for v in np_]}")
    print(json.dumps(dict(theta_old=sorted(thetas["old"]), theta_new=sorted(thetas["new"]))))


if __name__ == "__main__":
    main()
