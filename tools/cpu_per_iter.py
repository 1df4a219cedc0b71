"""CPU seconds per 4096-sample PPO iteration, overall and by phase (issue 16).

Runs the ``pdlib bench train`` setup (walk on body A from base/tpose, PPOConfig defaults: 128
characters x 32 steps) with one MuJoCo thread and one torch thread, as set jobs run, and with
``time.perf_counter`` replaced by ``time.process_time`` so that the ``timing`` phases of
:func:`pdlib.ppo.train` are CPU seconds of this process (all its threads) rather than wall time
(robust to other load on the machine). Prints one JSON line. Compare two checkouts alternately::

    for i in 1 2 3; do for t in /tmp/orig /work/speed; do
        PYTHONPATH=$t nice -n 19 python tools/cpu_per_iter.py --tag $t; done; done
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

time.perf_counter = time.process_time  # noqa: the phases of ppo.train in CPU seconds

import torch  # noqa: E402

import pdlib  # noqa: E402
from pdlib import ppo  # noqa: E402
from pdlib.env import EnvConfig  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--tag", default="")
    ap.add_argument("--motion", default="walk")
    ap.add_argument("--morph", default="A")
    ap.add_argument("--cnp", default="base/tpose")
    a = ap.parse_args()
    torch.set_num_threads(1)
    env_cfg = EnvConfig(motion=a.motion, morph=a.morph, nthread=1)
    cfg = ppo.PPOConfig(seed=0, torch_threads=1)
    cfg.samples = a.iterations * cfg.batch
    timing: dict = {}
    c0 = time.process_time()
    with tempfile.TemporaryDirectory() as d:
        ppo.train(env_cfg, cfg, d, cnp=a.cnp, resume=False, progress=False, timing=timing)
    whole = time.process_time() - c0
    it = timing["samples"] / cfg.batch
    out = {k: round(timing[k] / it, 4) for k in ppo.PHASES}
    out.update(total=round(timing["total"] / it, 4), incl_setup=round(whole / it, 4), tag=a.tag,
               pdlib=pdlib.__file__, iterations=it)  # fmt: skip
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
