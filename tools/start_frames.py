"""Which start frames of its clip a policy falls from (issue 16's D fine-tune figure).

``pdlib eval`` starts each rollout at a random frame of the clip with 0.02 rad of start noise, so its
fall rate mixes two things: how many of the clip's start frames the policy cannot recover from,
and the noise. Here every start frame gets one rollout, without noise and with the deterministic
action, so the outcome of each frame is exact; the fraction of frames that fall is the noise-free
fall rate over uniformly drawn starts (a walk has 37 start frames: one frame is 2.7 %).

    python tools/start_frames.py base/walk_D runs/walkD10/walk_D10.policy [--seconds 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from pdlib.rl import policy as P
from pdlib.sim import rollout
from pdlib.sim.env import CONTROL_HZ, ImitationEnv


def start_frames(pol: P.Policy, seconds: float = 10.0) -> dict:
    """One noise-free rollout of ``pol`` from each start frame: ``num_starts``, ``phase`` (per
    frame), ``fell_at_s`` (per frame; NaN = lived the whole ``seconds``)."""
    n = ImitationEnv(rollout.env_config(pol, num_envs=1, episode_seconds=seconds)).reference_of(0).num_starts
    env = ImitationEnv(rollout.env_config(pol, num_envs=n, episode_seconds=seconds))
    obs = env.reset(starts=np.arange(n))
    phase = env.reference_of(0).phase[:n]
    alive, fell_at = np.ones(n, bool), np.full(n, np.nan)
    for step in range(int(round(seconds * CONTROL_HZ))):
        obs, _, term, _, _ = env.step(pol.actor.act(obs, deterministic=True))
        fell_at[alive & term] = (step + 1) / CONTROL_HZ
        alive &= ~term
    env.close()
    return dict(num_starts=n, phase=phase, fell_at_s=fell_at)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+", help="policy files or shipped names")
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args(argv)
    for p in a.policies:
        r = start_frames(P.load(P.resolve(p)), a.seconds)
        bad = np.flatnonzero(~np.isnan(r["fell_at_s"]))
        falls = ", ".join(f"{b} (phase {r['phase'][b]:.2f}, at {r['fell_at_s'][b]:.1f} s)" for b in bad)
        print(f"{p}: {len(bad)} of {r['num_starts']} start frames fall ({100 * len(bad) / r['num_starts']:.1f} %)"
              + (f": {falls}" if len(bad) else ""))  # fmt: skip


if __name__ == "__main__":
    main()
