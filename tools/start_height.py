"""How high above the ground does each start frame put the character, and do the falls come from it?

An episode starts at a frame of the clip with the reference's pose and velocities on the body
(``ImitationEnv._reset_envs``), the root at the reference's height above the ground. A rigid box
foot cannot roll onto its toes as the mocap's foot does, so late in each stance the retargeted
pose holds the whole character above the ground, and around heel strike it sinks into it. This
prints, per start frame of the walk on each body, the lowest point of the character (mm; below 0:
in the ground), and evaluates a policy as ``pdlib eval`` does (256 rollouts, 0.02 rad start noise)
twice: from the starts as they are, and from the same starts moved vertically so that the lowest
point touches the ground (``--grounded``: a diagnosis, not an option of the environment).

    python tools/start_height.py                       # the heights on A and D
    python tools/start_height.py runs/ftprobe/base/walk_D.policy
"""

from __future__ import annotations

import argparse
import contextlib

import mujoco
import numpy as np

from pdlib.evaluation import evaluate
from pdlib.rl import policy as P
from pdlib.sim.env import EnvConfig, ImitationEnv

_SHAPES = {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}


def lowest_point(m: mujoco.MjModel, d: mujoco.MjData) -> float:
    """The lowest z of the character's boxes, spheres and capsules after ``mj_kinematics``."""
    best = np.inf
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0 or int(m.geom_type[g]) not in _SHAPES:
            continue
        t, p, s = int(m.geom_type[g]), d.geom_xpos[g], m.geom_size[g]
        R = d.geom_xmat[g].reshape(3, 3)
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            z = p[2] - np.abs(R[2]) @ s
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            z = p[2] - s[0]
        else:  # capsule: half-length s[1] along the local z axis, radius s[0]
            z = p[2] - abs(R[2, 2]) * s[1] - s[0]
        best = min(best, z)
    return float(best)


def heights(morph: str, motion: str = "walk") -> np.ndarray:
    """(num_starts,) lowest point in metres above the (flat) ground at each start frame, no noise."""
    env = ImitationEnv(EnvConfig(motion=motion, morph=morph, num_envs=1, nthread=1))
    m, nq = env.models[0], env.models[0].nq
    d = mujoco.MjData(m)
    out = []
    for s in range(env.reference_of(0).num_starts):
        env.reset(starts=np.array([s]))
        d.qpos[:], d.qvel[:] = env._state[0, 1 : 1 + nq], env._state[0, 1 + nq :]
        mujoco.mj_kinematics(m, d)
        out.append(lowest_point(m, d))
    env.close()
    return np.array(out)


@contextlib.contextmanager
def grounded_starts():
    """While active, every reset moves the characters it restarts vertically so that their lowest
    point touches the flat ground, and re-reads their sensors."""
    orig = ImitationEnv._reset_envs

    def reset(self, ids, starts=None):
        orig(self, ids, starts)
        nq, d = self.models[0].nq, self._datas[0]
        for e in np.atleast_1d(ids):
            m = self.models[e]
            d.qpos[:], d.qvel[:] = self._state[e, 1 : 1 + nq], self._state[e, 1 + nq :]
            mujoco.mj_kinematics(m, d)
            self._state[e, 3] -= lowest_point(m, d) - self.origin[e, 2]  # qpos[2], the root's height
            d.qpos[:] = self._state[e, 1 : 1 + nq]
            mujoco.mj_forward(m, d)
            self._last_sens[e] = d.sensordata

    ImitationEnv._reset_envs = reset
    try:
        yield
    finally:
        ImitationEnv._reset_envs = orig


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policy", nargs="?", help="a policy file to evaluate from both kinds of start")
    ap.add_argument("--rollouts", type=int, default=256)
    a = ap.parse_args(argv)
    for morph in ("A", "D"):
        h = 1000 * heights(morph)
        print(f"{morph}: lowest point per start frame, mm: " + " ".join(f"{s}:{v:.0f}" for s, v in enumerate(h)))
    if a.policy:
        pol = P.load(P.resolve(a.policy))
        for name, ctx in (("starts as they are", contextlib.nullcontext()), ("grounded starts", grounded_starts())):
            with ctx:
                ev = evaluate.summary(pol, n=a.rollouts, seconds=10.0, seed=0, motion_metrics=False)
            by = " ".join(f"{v:.2f}" for v in ev["fall_rate_by_start_phase"])
            print(f"| {a.policy} | {name} | {100 * ev['fall_rate']:.1f} % | {ev['tracking_error']:.3f} | {by} |")


if __name__ == "__main__":
    main()
