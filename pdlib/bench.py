"""Micro-benchmarks behind ``pdlib bench``: how close the environment runs to MuJoCo's limit.

``sim()`` measures, on the walk environment of character A with ``num_envs`` characters:

* ``raw_physics_steps_per_s``: plain ``mj_step`` loops in C (``mujoco.rollout`` over every core)
  from exactly the (state, control) pairs the environment stepped from, nothing else;
* ``env_steps_per_s``: 30-Hz control steps of :class:`pdlib.env.ImitationEnv` with the compact
  actor in the loop (observation, reward, termination, resets included);
* ``ratio = env_steps_per_s * substeps / raw_physics_steps_per_s`` (1.0 = no overhead at all).

Each is the median of ``repeats`` timings taken in the same process, one after the other.

``train()`` measures a fixed short ``pdlib train`` run (its defaults: walk on A from the T-pose
CNP, 128 characters, horizon 32) and, in the same process, the raw physics limit in samples/s
(raw physics steps/s over ``substeps``); it reports their ratio and where the wall time went
(:data:`pdlib.ppo.PHASES`, summing to the total).
"""

from __future__ import annotations

import os
import time

import numpy as np


def sim(num_envs: int = 128, control_steps: int = 60, repeats: int = 3, seed: int = 0, motion: str = "walk",
        threads: int | None = None) -> dict:
    import torch
    from mujoco import rollout

    from pdlib.env import EnvConfig, ImitationEnv
    from pdlib.policy import CompactActor

    torch.set_num_threads(1)
    env = ImitationEnv(EnvConfig(motion=motion, num_envs=num_envs, seed=seed,
                                 **({} if threads is None else dict(nthread=threads))))  # fmt: skip
    actor = CompactActor(env.obs_dim)
    with torch.no_grad():
        actor.pi[-1].bias.copy_(torch.as_tensor(env.mean_pose(), dtype=torch.float32))
    sub = env.cfg.substeps

    pool = rollout.Rollout(nthread=env.cfg.nthread)
    raw, envt = [], []
    for r in range(repeats):
        # the environment, actor in the loop; record every state and control it steps from
        obs = env.reset(seed=seed + r)
        states, ctrls = [], []
        t = time.perf_counter()
        for _ in range(control_steps):
            act = actor.act(obs)
            states.append(env._state.copy())
            ctrls.append(act)
            obs, *_ = env.step(act)
        envt.append(num_envs * control_steps / (time.perf_counter() - t))
        # raw physics: the very same (state, control) pairs, plain mj_step in C on every core,
        # in the same batches of num_envs (one huge batch measured 2x slower: memory traffic)
        out_s = np.zeros((num_envs, sub, env.nstate))
        out_d = np.zeros((num_envs, sub, env.models[0].nsensordata))
        u = np.zeros((num_envs, sub, env.models[0].nu))
        t = time.perf_counter()
        for x0, a in zip(states, ctrls):
            u[:] = a[:, None, :]
            pool.rollout(env.models, env._datas, x0, u, nstep=sub, state=out_s, sensordata=out_d, skip_checks=True)
        raw.append(num_envs * control_steps * sub / (time.perf_counter() - t))
    raw_s, env_s = float(np.median(raw)), float(np.median(envt))
    return dict(
        motion=motion, num_envs=num_envs, substeps=sub, timestep_s=env.timestep, threads=env.cfg.nthread,
        cpu_count=os.cpu_count(), raw_physics_steps_per_s=round(raw_s, 1), env_steps_per_s=round(env_s, 1),
        ratio=round(env_s * sub / raw_s, 3),
    )  # fmt: skip


def train(iterations: int = 40, seed: int = 0, threads: int | None = None) -> dict:
    """Samples/s of a short training run against the physics limit, with a breakdown by phase."""
    import tempfile

    import torch

    from pdlib import ppo
    from pdlib.env import EnvConfig

    env_cfg = EnvConfig(motion="walk", **({} if threads is None else dict(nthread=threads)))
    cfg = ppo.PPOConfig(seed=seed)
    cfg.samples = iterations * cfg.batch
    timing: dict = {}
    with tempfile.TemporaryDirectory() as d:
        ppo.train(env_cfg, cfg, d, cnp="base/tpose", resume=False, progress=False, timing=timing)
    torch.set_num_threads(cfg.torch_threads)
    limit = sim(num_envs=cfg.num_envs, control_steps=30, repeats=3, seed=seed, threads=threads)
    samples_per_s = timing["samples"] / timing["total"]
    limit_samples = limit["raw_physics_steps_per_s"] / limit["substeps"]
    phases = {k: timing[k] for k in ppo.PHASES}
    return dict(
        iterations=iterations, samples=timing["samples"], wall_s=timing["total"], samples_per_s=round(samples_per_s, 1),
        physics_limit_samples_per_s=round(limit_samples, 1), ratio=round(samples_per_s / limit_samples, 3),
        threads=limit["threads"], breakdown_s=phases, breakdown_share={k: round(v / timing["total"], 3) for k, v in phases.items()},
        breakdown_sum_s=round(sum(phases.values()), 3),
    )  # fmt: skip
