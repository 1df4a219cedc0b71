"""Writes notebooks/02_compact_policy_training.ipynb (kept as code so the notebook is reviewable)."""
import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s.strip()))
code = lambda s, **meta: cells.append(nbf.v4.new_code_cell(s.strip(), metadata=meta))

md(r"""
# 02 · Compact-policy training: imitation with PPO and the CNP prior

Paper: *Policy-Space Diffusion for Physics-Based Character Animation* (Rocca et al., TOG 2025),
§3.1 (CNP regularization), §3.2 (the compact policy) and Fig. 4.

**What you will learn**

* what the policy sees (the 223 numbers of AMP's observation, here + 2 for the clip's phase) and
  what it does (28 PD targets at 30 Hz) in a real MuJoCo simulation of the DeepMimic humanoid;
* why the paper shrinks the policy from ~770k to ~33.7k numbers and drops input normalisation:
  the weights alone must *be* the motion, so that a diffusion model can generate them;
* how PPO with the CNP term `lambda * ||theta - theta_cnp||^2` trains such a policy, starting from
  the T-pose common neighbour policy;
* how to read the training curves and watch the result.

**Time on a laptop CPU:** `quick` under a minute (a 2-iteration training run, short videos);
`full` about 1–2 minutes (a 200k-sample run and longer videos). The policies shown at the end were
trained beforehand; how each was made is in the README's training notes, and policies trained
since session 8 carry their recipe (`pdlib policy recipe FILE` prints it, `pdlib train --recipe
FILE` reruns it; `base/walk.recipe.toml` is the walk's). Retraining them takes 12 minutes (T-pose)
to 25 minutes (walk) on 2 cores.

*Data note:* the paper trains on LaFan1 clips; pdlib uses the 15 DeepMimic clips shipped with
`pybullet` (LaFan1 cannot be downloaded here).
""")
code(r"""
import os
os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import tempfile
import numpy as np
import matplotlib.pyplot as plt
import torch

import pdlib
from pdlib.body import character
from pdlib.sim import env as E, render
from pdlib.rl import policy as P, ppo
from pdlib.evaluation import evaluate
from pdlib.figures import plots
from pdlib.config import data_dir

torch.manual_seed(0)
np.random.seed(0)
""")
code(r"""
PROFILE = os.environ.get("PDLIB_PROFILE", "full")
""", tags=["parameters"])
md(r"""
## 1. The environment: what the policy observes and does

`pdlib.sim.env.ImitationEnv` simulates N characters at once. Every 1/30 s the policy sends 28 PD
targets (radians, one per hinge); MuJoCo then takes 5 physics steps of 1/150 s, all characters
together, in C, on every core. The observation is measured in the root's *heading frame* (turned
about the vertical so the character faces +x), so it does not change when the character walks
elsewhere or turns.
""")
code(r"""
env = E.ImitationEnv(E.EnvConfig(motion="walk", num_envs=4, nthread=1))
obs = env.reset(seed=0)
layout = [("root height", 0, 1), ("body positions (14 x 3)", 1, 43), ("orientations, 6D (15 x 6)", 43, 133),
          ("linear velocities (15 x 3)", 133, 178), ("angular velocities (15 x 3)", 178, 223), ("phase sin, cos", 223, 225)]
fig, ax = plt.subplots(figsize=(11, 2.8))
for i, (name, a, b) in enumerate(layout):
    ax.bar(np.arange(a, b), obs[0, a:b], color=f"C{i}", label=f"[{a}:{b}] {name}")
ax.set_xlabel("observation index"); ax.set_ylabel("value"); ax.legend(fontsize=7, ncol=3)
ax.set_title(f"one observation of the walk: {obs.shape[1]} numbers, all finite: {np.isfinite(obs).all()}")
plt.show()
print("joints (action order):", ", ".join(character.JOINT_NAMES))
""")
md(r"""
## 2. Compact versus big

AMP's actor has two hidden layers of 1024 and 512 units and standardises its input with running
statistics. The paper's compact actor has 128 and 32 units and no input normalisation: then
`theta`, one flat vector, is the whole policy.
""")
code(r"""
obs_dim = env.obs_dim
small, big = P.CompactActor(obs_dim), P.BigActor(obs_dim)
for name, a in (("compact", small), ("big", big)):
    print(f"{name:8s} {a.num_params():>8,d} parameters  {P.file_size_mb(a):5.2f} MB as float32   layout: "
          + ", ".join(f"{n}{tuple(s)}" for n, s in a.layout()))
print(f"reduction: {100 * P.reduction(small, big):.1f} %  (paper: 'by 95 % or more')")
""")
md(r"""
## 3. A short training run (PPO + CNP)

`pdlib.rl.ppo.train` is one readable loop (Spinning Up style): roll out `horizon` steps of every
character, compute GAE advantages, take clipped-PPO steps on the actor with the CNP penalty and
regression steps on a separate critic, log, checkpoint atomically. Here we fine-tune the shipped
T-pose CNP on the walk for a tiny budget — enough to see the machinery, not a walk.
""")
code(r"""
budget = 2 * 32 * 32 if PROFILE == "quick" else 200_000
run_dir = tempfile.mkdtemp(prefix="pdlib_nb02_")
cfg = ppo.PPOConfig(samples=budget, num_envs=32, horizon=32)
path = ppo.train(E.EnvConfig(motion="walk"), cfg, run_dir, cnp="base/tpose", progress=True)
log = ppo.load_log(os.path.join(run_dir, "log.csv"))
print(f"{path}: {len(log)} iterations, {log[-1]['samples']:.0f} samples in {log[-1]['wall_s']:.0f} s; "
      f"distance to the CNP {log[-1]['cnp_dist']:.3f}")
""")
md(r"""
## 4. The committed runs

The policies in `pdlib/data/policies/base/` were trained with `pdlib train` and evaluated with
`pdlib eval --rollouts 256` (the numbers are in each file's metadata, `metrics`). Their logs are
shipped too.
""")
code(r"""
base = data_dir() / "policies" / "base"
fig, ax = plt.subplots(1, 2, figsize=(11, 3.2))
for logf in sorted(base.glob("*.log.csv")):
    rows = ppo.load_log(logf)
    t = np.array([r["wall_s"] for r in rows]) / 60
    ax[0].plot(t, [r["mean_reward"] for r in rows], label=logf.name.split(".")[0])
    ax[1].plot(t, [r["episode_len"] / 30 for r in rows], label=logf.name.split(".")[0])
ax[0].set_ylabel("mean reward per step"); ax[1].set_ylabel("episode length (s)")
for a in ax:
    a.set_xlabel("training wall time (min, 2-core CPU)"); a.legend()
plt.show()
for f in sorted(base.glob("*.policy")):
    meta = P.read_meta(f)
    m = {k: v for k, v in meta.get("metrics", {}).items()}
    print(f"{f.name:16s} samples {meta['samples']:>10,d}  wall {meta['wall_s'] / 60:5.1f} min  cnp {meta.get('cnp')}  metrics {m}")
""")
md(r"""
## 5. Watch them

Choose a shipped policy and a start seed: left, the simulated character driven by the policy;
right, the reference clip replayed kinematically from the same start frame. The numbers under
the video are the policy's 256-rollout evaluation. (Without OpenGL, pdlib draws stick figures
instead and says so.)
""")
code(r"""
from ipywidgets import Dropdown, IntSlider
from pdlib.figures.widgets import interact_view

seconds = 1.0 if PROFILE == "quick" else 4.0
names = [f.stem for f in sorted(base.glob("*.policy"))]

def watch(policy="walk", seed=0):
    pol = P.load(base / f"{policy}.policy")
    render.show_video(render.policy_video(pol, seconds=seconds, seed=seed), fps=30, title=policy)
    ev = pol.meta.get("metrics", {}).get("eval_256x10s_seed0")
    if ev:
        print(f"{policy}: {100 * ev['fall_rate']:.1f} % falls, tracking error {ev['tracking_error']:.3f} m (256 rollouts)")

interact_view(watch, policy=Dropdown(options=names, value="walk"), seed=IntSlider(min=0, max=9, value=0))
""")
md(r"""
## 6. Paper Fig. 4: compact versus big on the same clip

The paper's claim: the compact network reaches the same visual quality as one of AMP/ASE's size.
`base/walk_scratch` (compact) and `base/walk_big` (1024-512 with input standardisation) were trained on
the same clip with the same reward, from scratch, for the same wall time (25 min) on the 2-core machine
(the cell below prints what each file reached and its 256-rollout evaluation):

    pdlib train --motion walk --cnp none --max-minutes 25 --snapshot-minutes 5 --out runs/walk_scratch --name walk_scratch
    pdlib train --motion walk --cnp none --arch big --max-minutes 25 --snapshot-minutes 5 --out runs/walk_big --name walk_big

`pdlib.figures.reproduce.fig04_compact_vs_big` films both from the same start frame beside the reference
and plots their quality against wall time (64 rollouts per snapshot, `pdlib curve`).
""")
code(r"""
for name in ("walk_scratch", "walk_big"):
    pol = P.load(base / f"{name}.policy")
    ev = pol.meta["metrics"]["eval_256x10s_seed0"]
    print(f"{name}: {pol.meta['num_params']:,} numbers, {pol.meta['samples'] / 1e6:.2f}M samples in "
          f"{pol.meta['wall_s'] / 60:.0f} min; {100 * ev['fall_rate']:.1f} % falls, tracking error "
          f"{ev['tracking_error']:.3f} m")
""")
code(r"""
from pdlib.figures import reproduce

paths = reproduce.fig04_compact_vs_big(PROFILE)
print("wrote", *paths, sep="\n  ")
from IPython.display import Image, display
display(Image(filename=str(paths[0])))
render.show_video(render.read_video(paths[1]), fps=30, title="reference | compact | big")
""")
md(r"""
## Summary

* The environment gives the policy 223 (+2) numbers and takes 28 PD targets at 30 Hz; MuJoCo
  steps every character in C on all cores.
* The compact actor keeps about 4 % of AMP's parameters and no input statistics, so its weights
  alone are the motion.
* PPO starts from the T-pose CNP and is pulled back to it by `lambda * ||theta - theta_cnp||^2`,
  `lambda = 0.02`: this is what makes policies of nearby tasks numerically close. pdlib applies
  the term's gradient as a plain step beside Adam's (inside Adam's loss the walk plateaued at
  58 % falls) and first moves the CNP's output bias to the new clip's mean pose (otherwise the
  arms keep the T-pose); both measured in the README's curves.
* Compact and big reach the same quality on the walk (Fig. 4); on two cores the compact one gets
  there sooner, with about four times the samples in the same wall time.

## Exercises

1. Train the T-pose yourself (`pdlib train --motion tpose --cnp none --max-minutes 10 --out runs/tpose`)
   and compare `pdlib eval` with the shipped one. How much does the seed change the numbers?
2. Set `cnp_lambda=0` and fine-tune the walk from the T-pose twice with different seeds. How far
   apart are the two thetas, compared with two runs that keep `lambda = 0.02`?
3. Increase `PPOConfig.action_std` to 0.1. What happens to the episode length early in training, and why?
""")

nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}})
for i, c in enumerate(nb.cells):  # stable cell ids: regenerating an unchanged notebook changes nothing
    c.id = f"cell-{i:02d}"
nbf.write(nb, "notebooks/02_compact_policy_training.ipynb")
print("wrote notebooks/02_compact_policy_training.ipynb")
