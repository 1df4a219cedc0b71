"""Writes notebooks/04_morphology_terrain_sampling.ipynb (kept as code so the notebook is reviewable).

    python tools/make_nb04.py
"""
import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s.strip()))  # noqa: E731
code = lambda s, **meta: cells.append(nbf.v4.new_code_cell(s.strip(), metadata=meta))  # noqa: E731

md(r"""
# 04 · Generated policies for bodies never trained on (and, as a code path, terrains)

Paper: *Policy-Space Diffusion for Physics-Based Character Animation* (Rocca et al., TOG 2025),
§5.1 (morphology adaptation), §5.2 (terrain adaptation), Figs. 10-12.

**What you will learn**

* how the morphology model is trained: the DiT of notebook 03 on the real `walk_morph` policies
  (walk fine-tuned from `base/walk` on the ten bodies A-J), conditioned on the 10 body scalars,
  10 % of the policies held out for validation (paper Table 1);
* how a condition becomes a runnable policy file (`pdlib dm sample MODEL --morph A+3D`), and how
  it walks on a body the model never saw;
* how to measure the paper's headline claim honestly: the generated policy against the RL-trained
  test policy, the naive default (`base/walk` run unchanged on the new body) and two baselines the
  paper does not have (the nearest training body's policy, a linear regression of `theta` on the
  10 scalars), each over many seeded rollouts (DTW, FMD, fall rate: Fig. 11);
* whether generated policies are copies of training policies (memorisation), and how to take a
  policy out of pdlib as an ONNX model.

**Time on the 2-core CPU:** `quick` about 2 minutes (measured under nbmake while the machine was
busy building the set: 1 min 58 s from a clean `runs/`, 51 s with the model and the comparison
cached; tiny DiT, 150 steps on one policy per training body; Fig. 11 on 2 bodies x 16 rollouts
of 4 s). `full`: the `small` DiT on the 36 training policies until the validation loss
plateaus (measured in session 10 on one thread of the busy machine: 1500 steps, about 8 minutes),
then Fig. 11 on the 18 test bodies x 5 methods x 200 rollouts of 10 s (about 40 s per body and
method on a quiet core, 2 minutes on the busy machine; each one is cached in `runs/fig11` as it
finishes, so an interrupted run resumes).

> **The paper's claim (§5.1, Fig. 11):** on test bodies, generated policies are "comparable" to
> RL-trained ones in DTW, FMD and fall rate, where the default policy falls. **Our target
> (issue 17):** over the 18 test bodies, the generated policies' median fall rate within 5 points
> of the RL test policies', and below the naive baseline's on every body where that falls in more
> than 20 %. Everything below is computed from the runs, never typed in.
""")
code(r"""
import os
os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import json
import time

import matplotlib.pyplot as plt
import numpy as np
import torch
from IPython.display import Image, display

from pdlib import cli
from pdlib.body import character
from pdlib.body.terrain import SCALE_RANGE
from pdlib.config import get_profile
from pdlib.diffusion import baselines, generate, memorisation
from pdlib.evaluation import evaluate
from pdlib.figures import dm_figures, morphology, reproduce
from pdlib.figures.widgets import interact_view
from pdlib.policyset import dataset as policyset
from pdlib.rl import policy as P
from pdlib.sim import render

torch.manual_seed(0)
np.random.seed(0)
torch.set_num_threads(1)  # the CPU is shared; on the busy machine 2 threads made training 15x slower
""")
code(r"""
PROFILE = os.environ.get("PDLIB_PROFILE", "full")
""", tags=["parameters"])
code(r"""
PROFILE = get_profile(PROFILE)
RUNS = morphology.runs_dir()  # <repo>/runs: the model and cached comparisons, shared with `pdlib reproduce`
SECONDS = 4.0  # the slider's and the first video's simulated seconds
print("profile:", PROFILE, "| runs in", RUNS)
""")
md(r"""
## 1 · The set: training bodies and test bodies

`walk_morph` (spec `pdlib/data/sets/walk_morph.toml`) holds walk policies fine-tuned from
`base/walk` (the CNP, `lambda = 0.02`) on the ten bodies A-J, 4 seeds each (the *train* split),
and one RL policy for each of 18 held-out bodies (the *test* split): the midpoints A+X and,
harder, the three-quarter bodies A+3X. The set is built by `pdlib set build walk_morph`; whatever
is built when this notebook runs is used, and what is missing is said below.
""")
code(r"""
ps_all = policyset.load("walk_morph", split="train", cond="morph")
print(ps_all.describe())
bodies = sorted({m["condition"]["body"] for m in ps_all.meta})
print("training bodies built:", ", ".join(f"{b} ({sum(m['condition']['body'] == b for m in ps_all.meta)})" for b in bodies))
tests = morphology.set_test_bodies()
built = [t.body for t in tests if t.file]
print(f"test bodies: {len(tests)}, with their RL policy built: {len(built)}" + (f" ({', '.join(built)})" if built else ""))
if len(built) < len(tests):
    print("MISSING RL test policies (method 'rl' is skipped for these):", ", ".join(t.body for t in tests if not t.file))
""")
md(r"""
## 2 · The morphology model

`morphology.morphology_model` calls `pdlib.diffusion.dm.train` on the train split (the same as
`pdlib dm train --data walk_morph`): 10 % held out for validation, the condition the 10 body
scalars min-max mapped to [-1, 1] over `Morphology`'s ranges. `quick` trains the tiny DiT for 150
steps on one policy per body (a smoke run: it is not expected to walk); `full` trains the `small`
DiT on every training policy until the validation loss stops improving. A checkpoint in `runs/`
made from the same files with the same settings is loaded instead of retrained.
""")
code(r"""
t0 = time.time()
pd = morphology.morphology_model(PROFILE, out_dir=morphology.model_dir(PROFILE), progress=False)
h = pd.history
print(f"{pd.cfg.size} DiT, {len(pd.train_set)} training + {len(pd.val_set) if pd.val_set else 0} validation policies, "
      f"step {pd.step}; {time.time() - t0:.0f} s here; training took {h[-1]['seconds']:.0f} s "
      f"({100 * h[-1]['seconds'] / pd.step:.1f} s per 100 steps)")
print("checkpoint SHA-256:", pd.checkpoint_sha256[:16], "...")
dm_figures.plot_loss_curves(h, title=f"morphology model ({PROFILE}): {len(pd.train_set)} walk_morph policies")
plt.show()
""")
md(r"""
## 3 · A policy for a body the model never saw

A+3D is three quarters of the way from A to D (long legs): no training policy was trained on it.
`generate.sample_policy` turns the body into the condition, samples `theta` by 50 DDIM steps and
makes a normal policy file (the motion, reward and simulation settings of a training policy, the
body asked for, and under `generated` the condition, the model's SHA-256, the DDIM steps and
seed): `pdlib eval`, `pdlib export` and `pdlib.sim.render` take it like a trained one. The same
from a terminal: `pdlib dm sample runs/dm_walk_morph_full --morph A+3D --out A+3D.policy`.
Left: the generated policy; right: the walk retargeted to A+3D, from the same start frame.
""")
code(r"""
pol = generate.sample_policy(pd, "A+3D", seed=0)
path = generate.write(RUNS / "nb04" / "walk_A+3D.policy", pol)
print(json.dumps(generate.describe(pol)))
render.show_video(render.policy_video(pol, seconds=SECONDS, seed=0), fps=30, title="generated policy on A+3D")
naive = evaluate.rollouts(P.load(P.resolve("base/walk")), n=8, seconds=SECONDS, morph="A+3D")  # the CNP, unchanged
gen = evaluate.rollouts(pol, n=8, seconds=SECONDS)
print(f"8 rollouts of {SECONDS:g} s on A+3D: generated falls in {100 * gen['fall_rate']:.0f} %, "
      f"base/walk run unchanged in {100 * naive['fall_rate']:.0f} %")
""")
md(r"""
**How much do the body and the DDIM seed change the sample?** The distance of the sampled
`theta` from the mean of the training policies, relative to that mean's norm, for three bodies
and six seeds (with `eta = 0` the seed only sets the starting noise). A model that has learnt the
manifold gives different samples for different bodies and similar ones across seeds.
""")
code(r"""
theta_mean = pd.train_set.theta.mean(0)
for body in ("A", "A+D", "A+3D"):
    c = pd.cond_from_raw(baselines.condition_row(pd.train_set.cond_names, body)[None])
    d = [np.linalg.norm(pd.sample(c, ddim_steps=50, seed=s)[0] - theta_mean) / np.linalg.norm(theta_mean) for s in range(6)]
    print(f"{body:5s} seeds 0-5: " + "  ".join(f"{x:.3f}" for x in d))
""")
md(r"""
## 4 · Ten body sliders and two terrain sliders

Move a slider: a policy is sampled for that body, simulated for 4 s and shown (at 15 frames per
second: rendering on the CPU is most of the wait) beside the character's picture, with the time
of the fall if it falls. The five height fractions (head,
torso, thigh, shin, heel) are divided by their sum, so every setting is a body. The two terrain
sliders (spatial scale in metres, depth as a fraction of the largest bump for that scale, §5.2)
put the same body on rough ground. With the `walk_terrain` set built, a rough terrain is
sampled from the body + terrain model of §10 (10 + 2 scalars, trained here the first time and
then loaded from `runs/`); without it the body-only model's policy is run on the terrain as it
is (the flat-trained baseline of Fig. 12), and the printout says so.
""")
code(r"""
from ipywidgets import FloatSlider
from pdlib.figures import terrain as TR

# the body + terrain model once walk_terrain is built (quick: a tiny one on what is built)
PD_TERRAIN = TR.terrain_model(PROFILE, out_dir=TR.model_dir(PROFILE)) if reproduce.FIGURES["fig12"].missing(PROFILE) is None else None
print("rough terrain:", "the body + terrain model" if PD_TERRAIN is not None else "the body-only model, run on the terrain as it is")

A, ranges = character.get_morphology("A"), character.Morphology.ranges()
SLIDER_SECONDS = []  # slider release -> video shown, seconds
SLIDER_FPS = 15  # every second control step: rendering is most of a slider move's time on a CPU

def view(terrain_scale=1.0, terrain_depth=0.0, **body_values):
    t0 = time.perf_counter()
    body = morphology.slider_body(**body_values)
    terrain = None if terrain_depth == 0 else f"{terrain_scale},{terrain_depth}"
    model = PD_TERRAIN if terrain is not None and PD_TERRAIN is not None else pd
    r = morphology.try_body(model, body, terrain, seconds=SECONDS, fps=SLIDER_FPS)
    render.show_video(render.side_by_side(np.repeat(r["picture"][None], len(r["frames"]), 0), r["frames"]), fps=r["fps"])
    SLIDER_SECONDS.append(time.perf_counter() - t0)
    fell = f"fell after {r['fall_s']:.1f} s" if r["fell"] else f"did not fall in {SECONDS:g} s"
    print(f"{body.height:.2f} m, {character.total_mass(body):.0f} kg, terrain {terrain or 'flat'}: {fell}. "
          f"slider -> video {SLIDER_SECONDS[-1]:.1f} s (sample {r['sample_s']:.2f}, simulate {r['sim_s']:.2f}, "
          f"render {r['render_s']:.2f})")
    if r["note"]:
        print("note:", r["note"])

sliders = {k: FloatSlider(min=lo, max=hi, step=0.005, value=getattr(A, k), continuous_update=False, readout_format=".3f")
           for k, (lo, hi) in ranges.items()}
sliders["terrain_scale"] = FloatSlider(min=SCALE_RANGE[0], max=SCALE_RANGE[1], step=0.05, value=1.0, continuous_update=False)
sliders["terrain_depth"] = FloatSlider(min=0.0, max=1.0, step=0.05, value=0.0, continuous_update=False)
interact_view(view, **sliders)
""")
md(r"""
What a slider move costs, measured: the same function the slider calls, for a taller body with
longer thighs (the issue's target: at most 5 s from release to video).
""")
code(r"""
view(height=1.85, thigh=0.30)
print(f"slider -> video: {SLIDER_SECONDS[-1]:.1f} s (first view, with the renderer's start: {SLIDER_SECONDS[0]:.1f} s)")
view(terrain_scale=0.875, terrain_depth=0.21)  # body A on rough ground: the terrain sliders' wait
print(f"terrain slider -> video: {SLIDER_SECONDS[-1]:.1f} s")
# a policy that falls early makes a short video; the nearest-body policy walks the whole 4 s: the longest wait
t0 = time.perf_counter()
r = morphology.try_body(pd, morphology.slider_body(height=1.85, thigh=0.30), seconds=SECONDS, fps=SLIDER_FPS, method="nearest")
render.show_video(render.side_by_side(np.repeat(r["picture"][None], len(r["frames"]), 0), r["frames"]), fps=r["fps"])
print(f"a {(len(r['frames']) - 1) / r['fps']:.1f}-s video ({'fell' if r['fell'] else 'no fall'}, nearest-body policy): "
      f"{time.perf_counter() - t0:.1f} s from the call to the video (render {r['render_s']:.1f} s)")
""")
md(r"""
## 5 · Paper Fig. 11: five methods on the test bodies

For each test body and each method, seeded rollouts (the same seeds for every method), scored per
rollout: DTW against the retargeted reference over the span the character lived, FMD of its
windows against the clip's (on our encoder's scale), and whether it fell. The methods:
**generated** (the model), **rl** (the set's RL-trained test policy, where built), **default**
(the naive baseline: `base/walk` run unchanged), **nearest** (the nearest training body's
policy) and **linear** (least squares of `theta` on the 10 scalars, same training policies). The
figure comes from the registry, the same code as `pdlib reproduce --only fig11`; the result is
cached in `runs/fig11` under a key of the model's SHA-256 and every setting.
""")
code(r"""
print(morphology.CompareConfig.for_profile(PROFILE))
t0 = time.time()
paths = reproduce.make("fig11", PROFILE)
print(f"Fig. 11 in {time.time() - t0:.0f} s:", *paths, sep="\n  ")
display(Image(filename=str(paths[0])))
rep = json.loads(paths[1].read_text())
""")
md(r"""
The target check, computed from those numbers for the generated policy and for both baselines
(`morphology.target_check`; "NOT CHECKED" while no test body has its RL policy):
""")
code(r"""
for check in rep["checks"].values():
    print(morphology.format_check(check), end="\n\n")
""")
md(r"""
## 6 · Paper Fig. 10: the naive policy against the generated one

On A+D and A+J (where `base/walk` falls most among the midpoints), from the same start frame:
the reference retargeted to the body, `base/walk` run unchanged, and the generated policy.
""")
code(r"""
paths10 = reproduce.make("fig10", PROFILE)
display(Image(filename=str(paths10[0])))
render.show_video(render.read_video(paths10[1]), fps=30, title="reference | naive | generated")
""")
md(r"""
## 7 · Are the generated policies copies?

For each generated `theta`: the distance to its nearest training `theta`, against the distances
among training policies (each to its nearest other one). A ratio near 0 means copies; near 1 or
above, samples sit as far from the training set as its members sit from each other. Sampled at
the 18 test bodies (none of them a training body) and at the training bodies themselves (where
landing near the training policy is the model working).
""")
code(r"""
test_raw = np.stack([baselines.condition_row(pd.train_set.cond_names, t.body) for t in tests])
theta_test = pd.sample(pd.cond_from_raw(test_raw), ddim_steps=50, seed=0)
theta_train = pd.sample(pd.cond_of(pd.train_set), ddim_steps=50, seed=0)
for what, th in (("test bodies", theta_test), ("training bodies", theta_train)):
    rep_m = memorisation.memorisation_report(th, pd.train_set.theta)
    print(f"at the {what}: nearest-training distance median {rep_m['sample_nn_median']:.3f}, among training "
          f"policies {rep_m['train_nn_median']:.3f}: ratio {rep_m['ratio']:.2f}; closer than the closest training "
          f"pair: {100 * rep_m['frac_closer']:.0f} %")
s_nn, _ = memorisation.nearest_training(theta_test, pd.train_set.theta)
dm_figures.plot_memorisation(s_nn, memorisation.training_nn_distances(pd.train_set.theta))
plt.show()
""")
md(r"""
## 8 · Export: a generated policy as an ONNX model

`pdlib export FILE.policy --onnx OUT.onnx` writes the actor's forward pass (observation in, mean
PD targets out) for game engines and thin clients; `--check` runs it with onnxruntime on random
observations and fails if an action differs from torch's by more than 1e-5.
""")
code(r"""
onnx_path = RUNS / "nb04" / "walk_A+3D.onnx"
assert cli.main(["export", str(path), "--onnx", str(onnx_path), "--check"]) == 0
print(f"{onnx_path}: {onnx_path.stat().st_size / 1e3:.0f} kB")
""")
md(r"""
## 9 · Where it fails (paper Fig. 17)

The paper shows its failures; so do we. Five bodies chosen to sit outside the ten presets' hull
or to be badly balanced (thighs much shorter than the shins; tall and broad; small with a big
head; legs longer than D's; high heels with long arms), each with the generated policy and the
three baselines. Under each picture: its distance from the nearest training body in the
condition's min-max units, beside the typical spacing of the training bodies (a midpoint test
body is about 0.38 from A).
""")
code(r"""
paths17 = reproduce.make("fig17", PROFILE)
display(Image(filename=str(paths17[0])))
for r in json.loads(paths17[1].read_text())["table"]:
    print(f"{r['label']:26s} {r['distance']:.2f} from {r['closest_body']}: " +
          ", ".join(f"{m} {r[m]['fall_rate_pct']:.0f} %" for m in morphology.FAILURE_METHODS if m in r))
""")
md(r"""
## 10 · Bodies and terrains together (paper §5.2, Fig. 12)

The paper adds 12 policies of the default body on rough terrains (`walk_terrain`, fine-tuned from
`base/walk`) to the 40 of `walk_morph`, conditions one model on 10 + 2 scalars, and reports that
on unseen terrain x body combinations the generated policy falls less often than the body's RL
policy trained on flat ground in 63.73 % of them, by 9.24 points on average. The same
measurement here (`pdlib.figures.terrain`): a grid of unseen terrains (other scales, depths and
height seeds) x the test bodies; beside the paper's two methods, the body-only model's policy on
the same terrain, which shows what the terrain policies add.
""")
code(r"""
WAITS = reproduce.FIGURES["fig12"].missing(PROFILE)  # None once the set is built (quick: one terrain policy)
if WAITS is None:
    paths12 = reproduce.make("fig12", PROFILE)
    display(Image(filename=str(paths12[0])))
    # make printed the paper's two numbers for the generated policies and both baselines, against RL
    render.show_video(render.read_video(paths12[2]), fps=30, title="flat-trained RL | generated, on rough ground")
else:
    print(f"not yet: {WAITS} (12 jobs of about 15 min of a core); then rerun this cell")
""")
md(r"""
## Summary

* The morphology model is notebook 03's DiT trained on real policies: `walk_morph`'s train split,
  conditioned on the 10 body scalars, 10 % held out. Any body (a preset blend, parameter values,
  the sliders) becomes a runnable policy file in well under a second of sampling.
* Fig. 11 compares five methods with the same seeds and the same scoring, and the target check is
  computed from them. Measured in session 42 (full profile, 18 test bodies x 200 rollouts): median
  falls generated 1.0 %, RL test policies 3.2 %, naive 9.2 %, nearest body 8.5 %, linear 1.0 %:
  the target is met (within 5 points of RL, and below naive wherever naive falls in more than
  20 %), by the model and by the linear regression. §5's printout is this run's numbers.
* **The full model is a regression (session 10, `python tools/dm_normalization.py`,
  docs/diffusion-notes.md).** Trained on the complete train split under the paper's
  normalisation, its validation error equals that of the training mean, and its sample does not
  depend on the DDIM seed: it returns the body's conditional mean of the CNP-fine-tuned policies.
  That mean walks: 64 rollouts of 10 s fell in 0 % on A, 4.7 % on D (whose own RL policies fall in
  13-20 %), 4.7 % on A+D, 6.2 % on A+J and 7.8 % on A+3D. Each number's own normalisation
  (`normalization="param"`) gives samples that vary with the seed but fall in 62-100 %.
* The quick model (tiny DiT, 150 steps, 4 policies) is a smoke run: it collapses to the mean of
  its training policies and, for some starting noises (seed 0 among them), saturates; its
  policies fall. The printout in §3 shows this run's numbers.
* The memorisation check: the full model's samples lie 0.65 of the training policies' spacing from
  the nearest training policy (between them, not copies); the quick model's, 0.60.
* Where it fails (§9, session 42, 100 rollouts of 10 s each): no method walks on a body whose
  thighs are much shorter than its shins (98-100 % falls). On the other four bodies outside the
  hull the generated policy falls in 0-24 %, about as often as the nearest body's, while the
  linear regression, which matches the model inside the hull, extrapolates and falls in 40-100 %.
  §9's printout is this run's numbers.
* Fig. 12 (§10, session 42, full profile: 6 unseen terrains x the 18 test bodies, 64 rollouts
  each): the body + terrain model's policy falls less often than the body's flat-trained RL
  policy in 67.6 % of the combinations, by +6.9 points on average (paper: 63.73 %, +9.24). The
  body-only model manages +1.6 points, so the 12 terrain policies add about 5; a linear regression
  on the same 12 scalars does better than both (88.9 %, +17.3): with every terrain policy on body
  A, an additive model carries the terrain's effect over to every body. §10's printout is this
  run's numbers.
* Memorisation and ONNX export work on generated policies like on trained ones.

## Exercises

1. Train the full model (`pdlib dm train --data walk_morph --profile full --threads 1 --out
   runs/dm_walk_morph_full`) and rerun §5 with `PDLIB_PROFILE=full`. On which test bodies does the
   generated policy beat the nearest training body's policy, and is that where the naive one fails?
2. The linear baseline fits 1 + 10 coefficients per weight on 36 policies. Fit it with a ridge
   term (`baselines.LinearRegression.fit(ps, ridge=1.0)`): does its fall rate on the A+3X bodies
   change?
3. Find with the sliders a body on which the generated policy falls but base/walk does not. What
   do its parameters have in common with the training bodies B-J (Fig. 9)?
""")

nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}})
for i, c in enumerate(nb.cells):  # stable cell ids: regenerating an unchanged notebook changes nothing
    c.id = f"cell-{i:02d}"
nbf.write(nb, "notebooks/04_morphology_terrain_sampling.ipynb")
print("wrote notebooks/04_morphology_terrain_sampling.ipynb")
