"""Would overlapping the Python of one half of the characters with the physics of the other close
``pdlib bench sim``'s gap? Measured, in one process, rounds alternated:

* ``one``: one environment of ``--envs`` characters on a pool of 2 MuJoCo threads, the compact
  actor in the loop (what ``pdlib bench sim`` and ``pdlib train`` run);
* ``halves``: two environments of half as many characters, one MuJoCo thread each, each stepped
  with its actor by its own Python thread: MuJoCo's rollout releases the GIL, so one half's
  physics can run while the other half's observation, reward and actor hold it;
* the raw physics of ``--envs`` characters from the same states on 1 and on 2 threads, and of two
  halves on one thread each side by side: how much the second core adds to MuJoCo alone.

Prints milliseconds per control step of all the characters (medians over rounds) and each
layout's physics time. Read in docs/performance.md (session 27).

    python tools/halves_ab.py --rounds 3
"""

from __future__ import annotations

import argparse
import threading
import time

import mujoco
import numpy as np
import torch
from mujoco import rollout as mjr

from pdlib.rl.policy import CompactActor
from pdlib.sim.env import EnvConfig, ImitationEnv


def drive(env: ImitationEnv, actor: CompactActor, steps: int, out: dict, key: str) -> None:
    """``steps`` control steps of ``env`` with ``actor``'s mean actions; seconds in ``out[key]``."""
    obs = env.reset(seed=0)
    env.seconds_physics = env.seconds_sensing = 0.0
    t = time.perf_counter()
    for _ in range(steps):
        obs = env.step(actor.act(obs, deterministic=True))[0]
    out[key] = (time.perf_counter() - t, env.seconds_physics + env.seconds_sensing)


def raw(envs: int, steps: int) -> dict:
    """ms per control step of raw physics: all on 1 thread, on 2, and two halves side by side."""
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=envs, seed=0))
    env.reset(seed=0)
    m, sub = env.models, env.cfg.substeps
    x0 = env.physics_state().copy()
    u = np.repeat(np.tile(env.mean_pose(), (envs, 1))[:, None, :], sub, axis=1)

    def job(pool, datas, rows):
        st, sd = np.zeros((len(rows), sub, env.nstate)), np.zeros((len(rows), sub, m[0].nsensordata))
        for _ in range(steps):
            pool.rollout([m[i] for i in rows], datas, x0[rows], u[rows], nstep=sub, state=st, sensordata=sd,
                         skip_checks=True)  # fmt: skip

    res = {}
    for nt in (1, 2):
        pool, datas = mjr.Rollout(nthread=nt), [mujoco.MjData(m[0]) for _ in range(nt)]
        t = time.perf_counter()
        job(pool, datas, np.arange(envs))
        res[f"raw, {nt} thread(s)"] = (time.perf_counter() - t) / steps
    halves = [np.arange(envs)[h::2] for h in (0, 1)]
    pools = [(mjr.Rollout(nthread=1), [mujoco.MjData(m[0])]) for _ in halves]
    t = time.perf_counter()
    th = threading.Thread(target=job, args=(*pools[1], halves[1]))
    th.start()
    job(*pools[0], halves[0])
    th.join()
    res["raw, two halves side by side"] = (time.perf_counter() - t) / steps
    env.close()
    return res


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    probe = ImitationEnv(EnvConfig(motion="walk", num_envs=1))
    actor = CompactActor(probe.obs_dim)
    with torch.no_grad():
        actor.pi[-1].bias.copy_(torch.as_tensor(probe.mean_pose(), dtype=torch.float32))
    probe.close()
    rec: dict = {}
    for r in range(a.rounds):
        out: dict = {}
        one = ImitationEnv(EnvConfig(motion="walk", num_envs=a.envs, seed=r, nthread=2))
        drive(one, actor, a.steps, out, "one")
        one.close()
        hs = [ImitationEnv(EnvConfig(motion="walk", num_envs=a.envs // 2, seed=r + 100 * h, nthread=1)) for h in (0, 1)]
        th = threading.Thread(target=drive, args=(hs[1], actor, a.steps, out, "half 2"))
        t = time.perf_counter()
        th.start()
        drive(hs[0], actor, a.steps, out, "half 1")
        th.join()
        out["halves"] = (time.perf_counter() - t, max(out["half 1"][1], out["half 2"][1]))
        for h in hs:
            h.close()
        for k in ("one", "halves"):
            rec.setdefault(k, []).append(out[k])
        for k, v in raw(a.envs, a.steps // 3).items():
            rec.setdefault(k, []).append((v * a.steps, v * a.steps))
    ms = lambda k, i: 1000 * np.median([v[i] for v in rec[k]]) / a.steps  # noqa: E731
    print(f"| layout ({a.envs} characters) | ms per control step | of it physics and sensing |")
    print("|---|---|---|")
    for k in rec:
        print(f"| {k} | {ms(k, 0):.2f} | {ms(k, 1):.2f} |")


if __name__ == "__main__":
    main()
