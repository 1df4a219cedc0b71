"""Micro-benchmarks behind ``pdlib bench``: how close the environment runs to MuJoCo's limit.

``sim()`` measures, on the walk environment of character A with ``num_envs`` characters:

* ``raw_physics_steps_per_s``: plain ``mj_step`` loops in C (``mujoco.rollout`` over every core)
  from exactly the (state, control) pairs the environment stepped from, nothing else;
* ``env_steps_per_s``: 30-Hz control steps of :class:`pdlib.env.ImitationEnv` with the compact
  actor in the loop (observation, reward, termination, resets included);
* ``ratio = env_steps_per_s * substeps / raw_physics_steps_per_s`` (1.0 = no overhead at all).

Each is the median of ``repeats`` timings taken in the same process, one after the other.
"""

from __future__ import annotations

import os
import time

import numpy as np


def sim(num_envs: int = 128, control_steps: int = 60, repeats: int = 3, seed: int = 0, motion: str = "walk") -> dict:
    import torch
    from mujoco import rollout

    from pdlib.env import EnvConfig, ImitationEnv
    from pdlib.policy import CompactActor

    torch.set_num_threads(1)
    env = ImitationEnv(EnvConfig(motion=motion, num_envs=num_envs, seed=seed))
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
