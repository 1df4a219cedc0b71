"""The one rollout loop: a policy driving characters in :class:`pdlib.sim.env.ImitationEnv`.

:func:`run` is what evaluation (:func:`pdlib.evaluation.evaluate.rollouts`), rendering
(:func:`pdlib.sim.render.policy_rollout_qpos`) and the benchmark (:func:`pdlib.bench.sim`) all call:
``n`` seeded rollouts of ``seconds`` each with the policy's mean action, in batches, each
character starting at a random frame of the clip (with ``init_noise``), and the per-step data
each caller asks for (``record``):

* ``"poses"``: body positions and orientations of the simulated character and of the reference
  at the end of every step it lived (``sim_pos``, ``sim_quat``: (T_i, 15, 3|4)), and the
  reference over the whole ``seconds`` from the same start (``ref_pos``, ``ref_quat``);
* ``"qpos"``: the simulated joint positions at the start and after every step it survived
  (``sim_qpos``: (1 + T_i, 35)) and the reference's at the same times (``ref_qpos``);
* ``"state"``: every character's full MuJoCo state and action before each step (``states``:
  (T, N, nstate), ``actions``: (T, N, 28)), for replaying the same physics.

Every rollout ends at its first fall or at ``seconds``; with ``keep_going`` every character is
stepped for the whole ``seconds`` instead, restarting when it falls (the benchmark's loop).
"""

from __future__ import annotations

import time

import numpy as np

from pdlib.sim.env import CONTROL_HZ, EnvConfig, ImitationEnv, pose_error

RECORD = ("poses", "qpos", "state")


def env_config(pol, **overrides) -> EnvConfig:
    """The environment a policy was trained in (its metadata: motion, body, terrain, reward,
    substeps), for evaluation (the standard fall rule), with ``overrides``."""
    return EnvConfig.from_meta(pol.meta, **overrides)


def run(pol, n: int = 1, seconds: float = 10.0, seed: int = 0, init_noise: float = 0.0, batch: int = 256,
        record=(), keep_going: bool = False, progress: bool = False, **env_overrides) -> dict:
    """``n`` rollouts of ``pol`` (a :class:`pdlib.rl.policy.Policy`); see the module docstring.

    Always returns ``fell`` (n,) bool, ``seconds`` (n,) time lived, ``tracking_error`` (n,)
    mean :func:`pdlib.sim.env.pose_error` in metres over the steps lived, ``start_phase`` (n,),
    ``fall_causes`` ``{cause: count}`` (a body that touched the ground, ``root_height``,
    ``diverged``; a fall may have several), ``contact_bodies``, ``wall_s``, ``loop_s`` (the
    seconds inside the step loops, without building the environments), of which ``physics_s``
    (MuJoCo's control steps), ``sensing_s`` (the end-of-step sensors) and ``actor_s`` (the policy's
    forward passes), and ``character_steps`` (characters times control steps stepped); plus the
    ``record``-ed data. Batch ``b`` (rollouts ``b*batch ...``) is seeded with ``seed + b*batch``.
    """
    record = (record,) if isinstance(record, str) else tuple(record)
    bad = sorted(set(record) - set(RECORD))
    if bad:
        raise ValueError(f"record {bad}: choose from {RECORD}")
    if n < 1:
        raise ValueError(f"rollouts must be >= 1, got {n}")
    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds}")
    t0 = time.perf_counter()
    steps = int(round(seconds * CONTROL_HZ))
    fell, alive_s, err, start_phase = np.zeros(n, bool), np.zeros(n), np.zeros(n), np.zeros(n)
    causes: dict = {}
    out: dict = {k: [] for k in ("sim_pos", "sim_quat", "ref_pos", "ref_quat")} if "poses" in record else {}
    if "qpos" in record:
        out.update(sim_qpos=[], ref_qpos=[])
    if "state" in record:
        out.update(states=[], actions=[])
    bar = None
    if progress:
        from pdlib.config import progress_bar as tqdm

        bar = tqdm(total=n, unit="rollout", desc="rollouts")
    contact_bodies: list = []
    loop_s, steps_done, actor_s, physics_s, sensing_s = 0.0, 0, 0.0, 0.0, 0.0
    for b0 in range(0, n, batch):
        nb = min(batch, n - b0)
        env = ImitationEnv(env_config(pol, num_envs=nb, episode_seconds=seconds, seed=seed + b0, init_noise=init_noise,
                                      **env_overrides))  # fmt: skip
        contact_bodies = env.contact_bodies
        obs = env.reset(seed=seed + b0)
        starts, origins = env.start_idx.copy(), env.origin.copy()
        tables = [env.reference_of(i) for i in range(nb)]
        start_phase[b0 : b0 + nb] = [r.phase[s] for r, s in zip(tables, starts)]
        alive = np.ones(nb, bool)
        esum, ecount = np.zeros(nb), np.zeros(nb)
        traj = {k: [] for k in ("sim_pos", "sim_quat", "ref_pos", "ref_quat")}
        qsim = [[q] for q in env.sim_state()[0]] if "qpos" in record else None
        qref = [[q] for q in env.reference("qpos")] if "qpos" in record else None
        t_loop = time.perf_counter()
        done_steps = 0
        for _step in range(steps):
            t_act = time.perf_counter()
            act = pol.actor.act(obs, deterministic=True)
            actor_s += time.perf_counter() - t_act
            if "state" in record:
                out["states"].append(env.physics_state())
                out["actions"].append(act)
            q_ref_next = env.reference("qpos", env.start_idx + env.t_idx + 1) if qref is not None else None
            obs, _, term, trunc, info = env.step(act)
            sp = env.step_poses  # poses at the end of the step, before any auto-reset
            pos, quat, rpos, rquat = sp["pos"], sp["quat"], sp["ref_pos"], sp["ref_quat"]
            esum += np.where(alive, pose_error(pos, quat, rpos, rquat, env.cfg.heading), 0.0)
            ecount += alive
            if "poses" in record:
                for k, v in zip(traj, (pos, quat, rpos, rquat)):
                    traj[k].append(v.copy())
            if qsim is not None:
                q_now = env.sim_state()[0]
                for i in np.flatnonzero(alive & ~(term | trunc)):  # survived this step: its state is real
                    qsim[i].append(q_now[i])
                    qref[i].append(q_ref_next[i])
            new_falls = alive & term
            fell[b0 : b0 + nb] |= new_falls
            if new_falls.any():
                count_causes(causes, info, new_falls, env.contact_bodies)
            alive &= ~(term | trunc)
            done_steps += 1
            if not keep_going and not alive.any():
                break
        loop_s += time.perf_counter() - t_loop
        physics_s, sensing_s = physics_s + env.seconds_physics, sensing_s + env.seconds_sensing
        steps_done += nb * done_steps
        alive_s[b0 : b0 + nb] = ecount / CONTROL_HZ
        err[b0 : b0 + nb] = esum / np.maximum(ecount, 1)
        if "poses" in record:
            for k in ("sim_pos", "sim_quat"):
                arr = np.stack(traj[k], axis=1)  # (nb, T, 15, d)
                out[k] += [arr[i, : int(ecount[i])] for i in range(nb)]
            for i in range(nb):  # the reference over the whole episode, not just what the character lived
                j = np.minimum(starts[i] + 1 + np.arange(steps), len(tables[i].pos) - 1)
                out["ref_pos"].append(tables[i].pos[j] + origins[i])
                out["ref_quat"].append(tables[i].quat[j])
        if qsim is not None:
            out["sim_qpos"] += [np.array(q) for q in qsim]
            out["ref_qpos"] += [np.array(q) for q in qref]
        env.close()
        if bar is not None:
            bar.update(nb)
    if bar is not None:
        bar.close()
    if "state" in record:
        out["states"], out["actions"] = np.stack(out["states"]), np.stack(out["actions"])
    out.update(fell=fell, seconds=alive_s, tracking_error=err, start_phase=start_phase,
               fall_causes=dict(sorted(causes.items(), key=lambda kv: -kv[1])), contact_bodies=contact_bodies,
               wall_s=time.perf_counter() - t0, loop_s=loop_s, physics_s=physics_s, sensing_s=sensing_s, actor_s=actor_s,
               character_steps=steps_done)  # fmt: skip
    return out


def count_causes(causes: dict, info: dict, falls: np.ndarray, contact_bodies: list):
    """Add, for the characters ``falls`` (bool) that fell this step, what ended them."""
    flags = {"diverged": info["diverged"], "root_height": info.get("low")}
    if "touched" in info:  # (N, len(contact_bodies)) -> one flag per body
        flags.update(zip(contact_bodies, info["touched"].T))
    for name, flag in flags.items():
        k = int((falls & flag).sum()) if flag is not None else 0
        if k:
            causes[name] = causes.get(name, 0) + k
