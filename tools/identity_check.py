"""Bitwise identity check of PPO training and of the environment (issue 16: speed-ups must not
change any result).

Trains short seeded runs with :func:`pdlib.rl.ppo.train` and prints SHA-256 digests of the trained
actor's theta bytes, the critic's state (parameters and RunningNorm buffers), both optimisers'
states and the log's numeric columns (wall-time columns left out), and separately of a seeded
:class:`pdlib.sim.env.ImitationEnv` rollout with random actions (observations, rewards, terminations,
truncations and every ``info`` array). Run it against two checkouts and compare the output::

    git worktree add /tmp/orig d1802dc
    PYTHONPATH=/tmp/orig   python tools/identity_check.py --all > /tmp/orig.txt 2>/dev/null
    PYTHONPATH=/work/speed python tools/identity_check.py --all > /tmp/new.txt 2>/dev/null
    diff /tmp/orig.txt /tmp/new.txt && echo IDENTICAL

The default case is walk on body D from base/walk (falls often) with 1-second episodes (so the
rollouts also truncate); ``--all`` adds variants that reach the other code paths (mixed bodies, rough terrain, non-finite simulation outputs,
the big actor with input normalisation, the training-only terminations, the rotation pose reward,
the CNP term inside Adam, an adaptive step size, a resume from a checkpoint).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import tempfile
from pathlib import Path

import numpy as np
import torch

import pdlib

try:  # the stage layout
    from pdlib.rl import policy as P
    from pdlib.rl import ppo
    from pdlib.sim.env import EnvConfig, ImitationEnv
except ImportError:  # a checkout from before it (to compare against)
    from pdlib import policy as P
    from pdlib import ppo
    from pdlib.env import EnvConfig, ImitationEnv

# every case in the x-axis heading frame, the only one of checkouts before EnvConfig.heading
FRAME = dict(heading="x_axis") if "heading" in EnvConfig.__dataclass_fields__ else {}

TIME_COLUMNS = ("wall_s", "samples_per_s")
COUNTS = dict(terminated=0, truncated=0)


def _counting(step):
    def wrapped(self, act):
        out = step(self, act)
        COUNTS["terminated"] += int(out[2].sum())
        COUNTS["truncated"] += int(out[3].sum())
        return out

    return wrapped


ImitationEnv.step = _counting(ImitationEnv.step)  # counts the episode ends that a case reached


def sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()[:16]


def state_bytes(sd: dict) -> bytes:
    """Bytes of a (nested) state dict: tensors as raw bytes, in key order."""
    out = io.BytesIO()

    def walk(x, key=""):
        if isinstance(x, torch.Tensor):
            out.write(key.encode() + str(x.dtype).encode() + str(tuple(x.shape)).encode())
            out.write(x.detach().contiguous().numpy().tobytes())
        elif isinstance(x, dict):
            for k in x:
                walk(x[k], f"{key}/{k}")
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{key}[{i}]")
        else:
            out.write(f"{key}={x!r}".encode())

    walk(sd)
    return out.getvalue()


def log_digest(path: Path) -> tuple[str, int, str]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    text = "\n".join(",".join(f"{k}={v}" for k, v in r.items() if k not in TIME_COLUMNS) for r in rows)
    eps = sum(int(r["episodes"]) for r in rows)
    return sha(text.encode()), eps, rows[-1]["mean_reward"]


def train_case(name: str, env_kw: dict, ppo_kw: dict, cnp: str | None = "base/walk", resume_split: int | None = None):
    env_cfg = EnvConfig(**dict(dict(motion="walk", morph="D", nthread=1, **FRAME), **env_kw))
    kw = dict(samples=3 * 4096, num_envs=128, horizon=32, seed=0, torch_threads=1)
    kw.update(ppo_kw)
    COUNTS.update(terminated=0, truncated=0)
    with tempfile.TemporaryDirectory() as d:
        if resume_split is not None:  # train part of the budget, then resume from the checkpoint
            ppo.train(env_cfg, ppo.PPOConfig(**dict(kw, samples=resume_split)), d, cnp=cnp, progress=False, name="x")
        path = ppo.train(env_cfg, ppo.PPOConfig(**kw), d, cnp=cnp, progress=False, name="x")
        pol = P.load(path)
        ck = torch.load(Path(d) / "checkpoint.pt", weights_only=False)
        lg, eps, rew = log_digest(Path(d) / "log.csv")
    theta = sha(np.asarray(pol.theta, np.float32).tobytes())
    critic = sha(state_bytes(ck["critic"]))
    opt = sha(state_bytes(dict(pi=ck["opt_pi"], v=ck["opt_v"])))
    rng = f"{ck['env_rng_seed']},{ck['gen_seed']}"
    print(f"{name:14s} actor_theta={theta} critic={critic} optims={opt} log={lg} rng={sha(rng.encode())} "
          f"(episodes={eps}, terminated={COUNTS['terminated']}, truncated={COUNTS['truncated']}, "
          f"last mean_reward={rew})", flush=True)


class _NaNPool:
    """A rollout pool that writes NaN into some outputs (a blown-up simulation's state or
    sensors), so that the non-finite paths of ``env.step`` run too."""

    def __init__(self, pool, rng):
        self.pool, self.rng = pool, rng

    def rollout(self, *args, **kw):
        self.pool.rollout(*args, **kw)
        if self.rng.random() < 0.3:
            out = kw["state"] if self.rng.random() < 0.5 else kw["sensordata"]
            rows = self.rng.choice(len(out), size=2, replace=False)
            out[rows, -1, self.rng.integers(out.shape[-1])] = np.nan if self.rng.random() < 0.7 else np.inf

    def close(self):
        self.pool.close()


def env_case(name: str, steps: int = 200, nan: bool = False, **env_kw):
    cfg = EnvConfig(**dict(dict(motion="walk", morph="D", num_envs=64, nthread=1, seed=3, **FRAME), **env_kw))
    env = ImitationEnv(cfg)
    if nan:
        env._pool = _NaNPool(env._pool, np.random.default_rng(9))
    h = hashlib.sha256()
    rng = np.random.default_rng(5)
    obs = env.reset(seed=11)
    h.update(obs.tobytes())
    actor = P.load(P.resolve("base/walk")).actor if cfg.reward == "tracking" else None
    mp = env.mean_pose()
    n_done = n_trunc = 0
    for _ in range(steps):
        mean = actor.act(obs) if actor is not None else mp
        act = mean + 0.05 * rng.standard_normal((cfg.num_envs, 28))
        obs, rew, term, trunc, info = env.step(act)
        for x in (obs, rew, term, trunc):
            h.update(np.ascontiguousarray(x).tobytes())
        for k in sorted(info):
            h.update(k.encode() + np.ascontiguousarray(info[k]).tobytes())
        for k in sorted(env.step_poses):
            h.update(k.encode() + np.ascontiguousarray(env.step_poses[k]).tobytes())
        n_done += int((term | trunc).sum())
        n_trunc += int(trunc.sum())
    env.close()
    print(f"{name:14s} env_stream={h.hexdigest()[:16]} (dones={n_done}, truncations={n_trunc})", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help="also the variants (slower)")
    args = ap.parse_args()
    print(f"# pdlib from {Path(pdlib.__file__).parent}", flush=True)
    torch.set_num_threads(1)
    env_case("env-default", episode_seconds=1.0)
    train_case("ppo-default", dict(episode_seconds=1.0), {})
    if args.all:
        env_case("env-mixed", episode_seconds=1.0, morph=["D", "A"] * 32)
        env_case("env-limits", episode_seconds=1.5, max_root_drift=0.5, max_pose_error=0.15, max_trunk_drop=0.3,
                 pose_reward="rotation")  # fmt: skip
        env_case("env-amp", reward="amp", episode_seconds=1.0)
        env_case("env-terrain", episode_seconds=1.0, terrain="0.5,0.3,2")
        env_case("env-nan", episode_seconds=1.0, nan=True, max_root_drift=0.5, max_pose_error=0.15)
        train_case("ppo-mixed", dict(episode_seconds=1.0, morph=["D", "A"] * 64), {})
        train_case("ppo-limits", dict(episode_seconds=1.5, max_root_drift=0.5, max_pose_error=0.15, max_trunk_drop=0.3,
                                      pose_reward="rotation"), dict(cnp_decoupled=False, kl_target=0.01))  # fmt: skip
        train_case("ppo-big", dict(episode_seconds=1.0), dict(arch="big", samples=2 * 4096), cnp=None)
        train_case("ppo-resume", dict(episode_seconds=1.0), {}, resume_split=4096)
        train_case("ppo-mb", dict(episode_seconds=1.0), dict(num_envs=100, minibatch=1000, samples=2 * 3200))


if __name__ == "__main__":
    main()
