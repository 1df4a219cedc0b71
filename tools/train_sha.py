"""SHA-256 of what a short training run learns: theta, the critic and the critic's Adam state
after a few PPO iterations of 128 walk characters from the T-pose CNP (issue 16: a speed change
must not change what is learned). Run it on two checkouts and compare the lines:

    PYTHONPATH=OLD_CHECKOUT python tools/train_sha.py --overlap-critic on
    python tools/train_sha.py --overlap-critic on; python tools/train_sha.py --overlap-critic off
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile

import torch

from pdlib.rl import policy as P
from pdlib.rl import ppo
from pdlib.sim.env import EnvConfig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--overlap-critic", default="auto", choices=["auto", "on", "off"])
    ap.add_argument("--threads", type=int, default=2, help="rollout pool threads (auto overlaps from 2)")
    a = ap.parse_args()
    cfg = ppo.PPOConfig(samples=a.iterations * 128 * 32, num_envs=128, horizon=32, overlap_critic=a.overlap_critic)
    with tempfile.TemporaryDirectory() as out:
        path = ppo.train(EnvConfig(motion="walk", nthread=a.threads), cfg, out, cnp="base/tpose", progress=False)
        ck = torch.load(f"{out}/checkpoint.pt", weights_only=False)
        h = hashlib.sha256(P.load(path).theta.tobytes())
        for v in ck["critic"].values():
            h.update(v.numpy().tobytes())
        for s in ck["opt_v"]["state"].values():
            h.update(s["exp_avg"].numpy().tobytes())
            h.update(s["exp_avg_sq"].numpy().tobytes())
        losses = [r["loss_v"] for r in ppo.load_log(f"{out}/log.csv")]
    print(f"overlap_critic={a.overlap_critic} iterations={a.iterations} sha256={h.hexdigest()[:16]} loss_v={losses}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
