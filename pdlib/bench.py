"""Micro-benchmarks behind ``pdlib bench``: how close the environment runs to MuJoCo's limit.

``sim()`` measures, on the walk environment of character A with ``num_envs`` characters:

* ``raw_physics_steps_per_s``: plain ``mj_step`` loops in C (``mujoco.rollout`` over every core)
  from exactly the (state, control) pairs the environment stepped from, nothing else;
* ``env_steps_per_s``: 30-Hz control steps of :class:`pdlib.sim.env.ImitationEnv` with the compact
  actor in the loop (observation, reward, termination, resets included);
* ``ratio = env_steps_per_s * substeps / raw_physics_steps_per_s`` (1.0 = no overhead at all);
* ``breakdown_ms_per_step``: one control step of all ``num_envs`` characters in the environment's
  loop, split into ``physics`` (MuJoCo's substeps), ``sensing`` (the end-of-step sensors), ``actor``
  (the policy's forward pass) and ``other`` (the step's own Python and numpy: observation, reward,
  terminations, resets);
* ``ratio_without_numpy``: the ratio the environment would reach if ``other`` took no time (each
  repeat's ratio times its loop time over physics + sensing + actor; the median): how far trimming
  the step's Python and numpy alone could go.

Each repeat times the environment and then the raw physics of the states it stepped through; the
steps/s are the medians over ``repeats``, the ratio the median of each repeat's own ratio (its two
timings seconds apart, so that the host's speed, which drifts by 10-20 % from one repeat to the
next on a shared machine, cancels), with its range (``ratio_min``, ``ratio_max``).

``train()`` measures a fixed short ``pdlib train`` run (its defaults: walk on A from the T-pose
CNP, 128 characters, horizon 32) and, in the same process, the raw physics limit in samples/s
(raw physics steps/s over ``substeps``); it reports their ratio and where the wall time went
(:data:`pdlib.rl.ppo.PHASES`, summing to the total), and the CPU seconds the run's process used
(every thread): ``cpu_utilisation`` of the machine's ``cores`` over the run, and
``ratio_if_packed = ratio / cpu_utilisation``, the ratio the same work would reach if it kept every
core busy all the time: the most that overlapping phases could give without less work per sample.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np


def sim(num_envs: int = 128, control_steps: int = 60, repeats: int = 5, seed: int = 0, motion: str = "walk",
        threads: int | None = None) -> dict:
    import mujoco
    import torch
    from mujoco import rollout as mjr

    from pdlib.sim import rollout
    from pdlib.sim.env import EnvConfig, ImitationEnv
    from pdlib.rl.policy import CompactActor, Policy

    torch.set_num_threads(1)
    over = {} if threads is None else dict(nthread=threads)
    env = ImitationEnv(EnvConfig(motion=motion, num_envs=num_envs, seed=seed, **over))  # its models, for raw physics
    actor = CompactActor(env.obs_dim)
    with torch.no_grad():
        actor.pi[-1].bias.copy_(torch.as_tensor(env.mean_pose(), dtype=torch.float32))
    pol = Policy(actor.eval(), {"motion": motion})
    sub, m0 = env.cfg.substeps, env.models[0]
    pool = mjr.Rollout(nthread=env.cfg.nthread)
    datas = [mujoco.MjData(m0) for _ in range(env.cfg.nthread)]
    raw, envt, parts, bound = [], [], [], []
    for r in range(repeats):
        # the environment, actor in the loop (the one rollout loop), recording every state and
        # control it steps from; every character stepped for the whole time, restarting after a fall
        res = rollout.run(pol, n=num_envs, seconds=control_steps / 30.0, seed=seed + r, batch=num_envs,
                          record=("state",), keep_going=True, **over)  # fmt: skip
        envt.append(res["character_steps"] / res["loop_s"])
        ph = [res["physics_s"], res["sensing_s"], res["actor_s"]]
        parts.append([*ph, res["loop_s"] - sum(ph)])
        bound.append(res["loop_s"] / sum(ph))
        # raw physics: the very same (state, control) pairs, plain mj_step in C on every core,
        # in the same batches of num_envs (one huge batch measured 2x slower: memory traffic)
        out_s = np.zeros((num_envs, sub, env.nstate))
        out_d = np.zeros((num_envs, sub, m0.nsensordata))
        u = np.zeros((num_envs, sub, m0.nu))
        t = time.perf_counter()
        for x0, a in zip(res["states"], res["actions"]):
            u[:] = a[:, None, :]
            pool.rollout(env.models, datas, x0, u, nstep=sub, state=out_s, sensordata=out_d, skip_checks=True)
        raw.append(num_envs * len(res["states"]) * sub / (time.perf_counter() - t))
    env.close()
    raw_s, env_s = float(np.median(raw)), float(np.median(envt))
    ratios = np.array(envt) * sub / np.array(raw)
    ms = np.median(np.array(parts), axis=0) * 1e3 / control_steps
    return dict(
        motion=motion, num_envs=num_envs, substeps=sub, timestep_s=env.timestep, threads=env.cfg.nthread,
        cpu_count=os.cpu_count(), repeats=repeats, raw_physics_steps_per_s=round(raw_s, 1), env_steps_per_s=round(env_s, 1),
        ratio=round(float(np.median(ratios)), 3), ratio_min=round(float(ratios.min()), 3), ratio_max=round(float(ratios.max()), 3),
        breakdown_ms_per_step={k: round(float(v), 3) for k, v in zip(("physics", "sensing", "actor", "other"), ms)},
        ratio_without_numpy=round(float(np.median(ratios * np.array(bound))), 3),
    )  # fmt: skip


def train(iterations: int = 40, seed: int = 0, threads: int | None = None, overlap_critic: str = "auto",
          num_envs: int = 128, **ppo_overrides) -> dict:
    """Samples/s of a short training run against the physics limit, with a breakdown by phase
    (``overlap_critic``: :attr:`pdlib.rl.ppo.PPOConfig.overlap_critic`; ``num_envs`` characters, the
    horizon unchanged, so a larger batch per iteration; ``ppo_overrides``: other
    :class:`pdlib.rl.ppo.PPOConfig` fields, e.g. ``critic_hidden=(128, 64)``)."""
    import tempfile

    import torch

    from pdlib.rl import ppo
    from pdlib.sim.env import EnvConfig

    env_cfg = EnvConfig(motion="walk", **({} if threads is None else dict(nthread=threads)))
    cfg = ppo.PPOConfig(seed=seed, overlap_critic=overlap_critic, num_envs=num_envs, **ppo_overrides)
    cfg.samples = iterations * cfg.batch
    timing: dict = {}
    with tempfile.TemporaryDirectory() as d:
        ppo.train(env_cfg, cfg, d, cnp="base/tpose", resume=False, progress=False, timing=timing)
    torch.set_num_threads(cfg.torch_threads)
    limit = sim(num_envs=cfg.num_envs, control_steps=30, repeats=3, seed=seed, threads=threads)
    samples_per_s = timing["samples"] / timing["total"]
    limit_samples = limit["raw_physics_steps_per_s"] / limit["substeps"]
    phases = {k: timing[k] for k in ppo.PHASES}
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    util = timing["cpu"] / (timing["total"] * cores)
    return dict(
        iterations=iterations, num_envs=num_envs, samples=timing["samples"], wall_s=timing["total"], samples_per_s=round(samples_per_s, 1),
        physics_limit_samples_per_s=round(limit_samples, 1), ratio=round(samples_per_s / limit_samples, 3),
        threads=limit["threads"], breakdown_s=phases, breakdown_share={k: round(v / timing["total"], 3) for k, v in phases.items()},
        breakdown_sum_s=round(sum(phases.values()), 3), cpu_s=timing["cpu"], cores=cores,
        cpu_utilisation=round(util, 3), ratio_if_packed=round(samples_per_s / limit_samples / util, 3),
    )  # fmt: skip


def _train_worker(args) -> dict:
    iterations, seed, threads = args
    return train(iterations=iterations, seed=seed, threads=threads)


def workers(iterations: int = 20, seed: int = 0) -> dict:
    """Training throughput of one process on every core against one process per core (what
    ``pdlib set build --workers N`` does): total samples/s of each, measured one after the other."""
    import multiprocessing as mp

    cores = os.cpu_count() or 1
    one = train(iterations=iterations, seed=seed, threads=cores)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(cores) as pool:
        runs = pool.map(_train_worker, [(iterations, seed + k, 1) for k in range(cores)])
    wall = time.perf_counter() - t0
    many = sum(r["samples"] for r in runs) / max(r["wall_s"] for r in runs)
    return dict(cores=cores, iterations=iterations, one_worker_samples_per_s=one["samples_per_s"],
                workers=cores, many_workers_samples_per_s=round(many, 1), ratio=round(many / one["samples_per_s"], 3),
                wall_s_incl_start=round(wall, 1), physics_limit_samples_per_s=one["physics_limit_samples_per_s"])  # fmt: skip


def ray_overhead(seed: int = 0) -> dict:
    """Seconds Ray adds to one set job: the same tiny job (T-pose, 2 PPO iterations of 8
    characters, 4 evaluation rollouts) by :func:`pdlib.policyset.builder.run_job` in this process and as a
    Ray task of a local Ray (``ray.init`` timed apart)."""
    import tempfile

    import ray

    from pdlib.policyset import builder as sets

    job = sets.Job(name="bench", split="train", motion="tpose", body="A", terrain="flat", seed=seed, cnp="none",
                   cnp_lambda=0.0, samples=2 * 8 * 32, max_minutes=None, train=(("num_envs", 8),))  # fmt: skip
    info = dict(name="bench", spec_sha256="", cnp_sha256={}, flag_fall_rate=0.2)
    ev = dict(rollouts=4, seconds=0.5, seed=0)
    with tempfile.TemporaryDirectory() as d:
        sets.run_job(job, info, Path(d) / "warm", 1, ev)  # imports and caches warm
        t0 = time.perf_counter()
        local = sets.run_job(job, info, Path(d) / "local", 1, ev)
        t_local = time.perf_counter() - t0
        t0 = time.perf_counter()
        ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
        t_init = time.perf_counter() - t0
        try:
            task = ray.remote(num_cpus=1)(sets.run_job)
            times = []
            for k in range(3):
                t0 = time.perf_counter()
                res = ray.get(task.remote(job, info, Path(d) / f"ray{k}", 1, ev))
                times.append(time.perf_counter() - t0)
        finally:
            ray.shutdown()
    same = "error" not in res and "error" not in local and res["entry"]["samples"] == local["entry"]["samples"]
    return dict(local_job_s=round(t_local, 2), ray_init_s=round(t_init, 2), ray_job_s=[round(t, 2) for t in times],
                ray_overhead_first_job_s=round(times[0] - t_local, 2),
                ray_overhead_per_job_s=round(float(np.median(times[1:])) - t_local, 2), same_result=bool(same))  # fmt: skip


def sb3(steps: int = 4096, motion: str = "walk", seed: int = 0) -> dict:
    """Stable-Baselines3's PPO (its defaults but ``n_steps=256, batch_size=64, n_epochs=1``) on
    ``pdlib/Imitation-v0`` for ``steps`` environment steps: steps/s of a third-party library on the
    kit's Gymnasium environment (one character, one thread)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    import pdlib.sim.gym_env  # noqa: F401  (registers pdlib/Imitation-v0)

    torch.set_num_threads(1)
    env = gym.make("pdlib/Imitation-v0", motion=motion, morph="A", terrain="flat", nthread=1)
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=1, seed=seed, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    env.close()
    return dict(library="stable-baselines3 PPO", env="pdlib/Imitation-v0", motion=motion, steps=steps,
                wall_s=round(wall, 2), steps_per_s=round(steps / wall, 1))  # fmt: skip
