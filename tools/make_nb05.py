"""Writes notebooks/05_motion_combination.ipynb (kept as code so the notebook is reviewable).

    python tools/make_nb05.py
"""
import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s.strip()))  # noqa: E731
code = lambda s, **meta: cells.append(nbf.v4.new_code_cell(s.strip(), metadata=meta))  # noqa: E731

md(r"""
# 05 · Between two motions: interpolating policies

Paper: *Policy-Space Diffusion for Physics-Based Character Animation* (Rocca et al., TOG 2025),
§5.3 (motion combination), Figs. 13-16 and 22-23.

**What you will learn**

* why two policies of the same motion can be far apart in weight space, and what a shared CNP
  (the policy both were fine-tuned from) changes;
* how a policy *between* two is made by plain weight interpolation, `(1 - s) theta_a + s theta_b`,
  and on which clock it runs (a policy observes the phase of its clip; between the walk and the
  fast walk, the walk played at the interpolated speed);
* how to measure a path of policies, point by point: fall rate, forward speed, step frequency and
  DTW against the nearer end's clip (`pdlib.evaluation.gait`, `pdlib.figures.interpolation`);
* where direct interpolation works (Figs. 22-23: the fast walk fine-tuned from the walk) and where
  it breaks (two walks trained apart).

**Time on the 2-core CPU:** `quick` about 1 minute (3 points x 8 rollouts of 4 s per path, one
fine-tuned fast walk); `full` about 30 minutes once the motion model is trained (about an hour
of one core, kept in `runs/`): 5 paths of Figs. 22-23 and, for each of 3 pairs, 4 DDIM seeds'
condition paths and one direct path, at 11 points x 64 rollouts of 10 s (a point took 7.7-8.4 s
on the busy build machine); each point is cached in `runs/interpolation`, so a rerun takes seconds.

> **The paper's claims (§5.3):** direct interpolation between independently trained policies of
> neighbouring motions breaks in the middle (Fig. 13); the diffusion model conditioned on the
> motion set's principal components generates usable policies between the clusters, along a
> curved path in PCA space (Figs. 14-16); and when the fast walk is fine-tuned from the walk, the
> two are so close that direct interpolation works (Figs. 22-23). **This notebook measures all
> three**: §1-§4 the direct paths (Figs. 13, 22-23), §5 the motion-combination model trained on
> the 40 policies of the `motions` set (Figs. 13-16), and where each works and where it fails.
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

from pdlib.config import get_profile
from pdlib.evaluation import gait
from pdlib.figures import interpolation as IP
from pdlib.figures import reproduce
from pdlib.figures.widgets import interact_view
from pdlib.policyset import builder
from pdlib.rl import policy as P
from pdlib.sim import render

torch.manual_seed(0)
np.random.seed(0)
torch.set_num_threads(1)
""")
code(r"""
PROFILE = os.environ.get("PDLIB_PROFILE", "full")
""", tags=["parameters"])
code(r"""
PROFILE = get_profile(PROFILE)
SECONDS = 4.0  # the slider's video
print("profile:", PROFILE)
""")
md(r"""
## 1 · A walk, fast walks fine-tuned from it, and one trained apart

A *fast walk* is the walk clip played 1.3x faster, a motion type of its own (`walk_fast`). Two
small sets hold fast walks fine-tuned from a walk as their CNP with `lambda = 0.02`:
`walk_fast_from_set` from the motion set's own `motions/walk-A-s0` (both ends in the motion
set's PCA), and `walk_fast_ft` from `base/walk`. The first one built in full is used
(`IP.ft_set()`); beside them, a policy trained apart from that walk (`motions/walk_fast-A-s0`,
from the same T-pose CNP; or `base/walk_scratch`, from random weights). Below: how far apart
they are in weight space, and the gait of each clip.
""")
code(r"""
FT = IP.ft_set()
ENDS = IP.FT_SETS[FT]
walk, apart = P.load(P.resolve(ENDS["walk"])), P.load(P.resolve(ENDS["apart"]))
fast = [(job, P.load(f)) for job, f in IP.set_policies(FT)]
if not fast:
    raise FileNotFoundError(f"no policy of {FT} is built: pdlib set build {FT} --workers 2")
print(f"set {FT}: {len(fast)} fast walks fine-tuned from {ENDS['walk']}: {', '.join(j for j, _ in fast)}")
print(f"|theta| of {ENDS['walk']}: {np.linalg.norm(walk.theta):.2f}")
for name, pol in [(ENDS["apart"] + " (trained apart)", apart)] + fast:
    print(f"  distance {ENDS['walk']} -> {name:44s} {np.linalg.norm(pol.theta - walk.theta):6.2f}")
for motion in ("walk", "walk_fast"):
    g = gait.clip_gait(motion)
    print(f"clip {motion:9s}: {g['forward_speed']:.2f} m/s, {g['step_frequency']:.2f} steps/s")
""")
md(r"""
## 2 · Figs. 22-23: direct interpolation, measured

For each pair, 11 policies at s = 0, 0.1, ..., 1 (quick: 0, 0.5, 1), each run for seeded rollouts
(the same seeds at every point). The curves come from the registry, the same code as
`pdlib reproduce --only fig22_23`; the numbers beside them are read from its report, never typed in.
""")
code(r"""
t0 = time.time()
png, report_path = reproduce.make("fig22_23", PROFILE)
print(f"{time.time() - t0:.0f} s")
display(Image(filename=str(png)))
rep = json.loads(open(report_path).read())
for r in rep["paths"]:
    print(f"{r['label']}: worst falls {100 * r['max_fall_rate']:.1f} % at s = {r['worst_s']:g}; "
          f"forward speed {r['speed_ends'][0]:.2f} -> {r['speed_ends'][1]:.2f} m/s, Spearman rho {r['speed_spearman']:.2f}")
c = rep["check"]
print(f"\n{c['target']}: worst {100 * c['worst_fall_rate']:.1f} % -> {'met' if c['ok'] else 'NOT met'}")
""")
md(r"""
## 3 · A slider over s

Pick a pair and move `s`: the interpolated policy is made, simulated for 4 s on its clock and shown
beside its reference (at 15 frames per second: rendering on the CPU is most of the wait).
""")
code(r"""
from ipywidgets import Dropdown, FloatSlider, IntSlider

PAIRS = {f"walk -> {job}": pol for job, pol in fast}
PAIRS[ENDS["apart_label"]] = apart

def view(pair, s):
    t0 = time.perf_counter()
    pol = IP.weight_policy(walk, PAIRS[pair], s)
    frames = render.policy_video(pol, seconds=SECONDS, seed=0, every=2)
    render.show_video(frames, fps=15)
    r = IP.measure_point(pol, IP.PathConfig(rollouts=8, seconds=SECONDS))
    speed = "-" if r["forward_speed"] is None else f"{r['forward_speed']:.2f} m/s"
    print(f"s = {s:.2f}, clock {pol.motion}: falls {100 * r['fall_rate']:.0f} % of 8 rollouts, speed {speed}; "
          f"{time.perf_counter() - t0:.1f} s")

interact_view(view, pair=Dropdown(options=list(PAIRS)), s=FloatSlider(min=0, max=1, step=0.1, value=0.5, continuous_update=False))
""")
md(r"""
## 4 · Why the fine-tuned pair interpolates and the other does not

The CNP term keeps a fine-tuned policy near the policy it started from: the hidden units keep their
roles, so the straight line between the two stays among working policies. Two policies trained
apart may compute the same motion with their units in another order (notebook 01 shows a walk whose
hidden units are permuted: the same actions, far away in weight space); the middle of the line
between them belongs to neither. The distances of §1 and the curves of §2 are the measured
version of this argument.
""")
md(r"""
## 5 · The motion-combination model (Figs. 13-16)

The paper's model is a DiT conditioned on the first 12 principal components of a motion set; a
policy between two clusters is sampled at an interpolated condition `(1 - s) c_a + s c_b` (the
clusters' mean scores), and its path through PCA space bends (Fig. 16), where direct
interpolation between independently trained walk and fast walk breaks (Fig. 13). pdlib's model
departs from the paper's settings in three measured ways (`pdlib.figures.motion_model.TRAIN`,
docs/diffusion-notes.md): every seed of a motion is conditioned on its motion's centre, so that a
condition names the motion's seeds and the model samples among them; each weight is normalised
by its own spread; and the noise schedule ends at beta = 0.1, where the paper's (0.01) leaves
22 % of the signal in the noisiest input, enough to name a training policy without reading the
condition. With the paper's settings the samples between two walks were blends of seeds, and
fell. Both need the `motions` set (walk, walk_slow, walk_fast, run, punch, kick, crawl, jump x 5 seeds, from the
T-pose CNP). The full profile uses the whole set; the quick one the first two walks and two
fast walks (a smoke run of the same code). Its state:
""")
code(r"""
from collections import Counter

from pdlib.figures import motion_model as MM

spec = builder.load_spec("motions")
man = builder.read_manifest(spec.default_out(), spec)
done = [j for j in spec.jobs if j.name in man["jobs"]]
per_motion = Counter(j.motion for j in done)
print(f"motions: {len(done)} of {len(spec.jobs)} policies built (pdlib set build motions --workers 2):",
      dict(per_motion))
WAITS = reproduce.FIGURES["fig13_16"].missing(PROFILE)  # None when ready (full: all 40; quick: 2 walks, 2 fast walks)
READY = WAITS is None
print("ready" if READY else f"not yet: {WAITS}")
""")
md(r"""
When it is ready: the model, both kinds of path for each pair (each point 64 rollouts of 10 s in
the full profile, cached in `runs/interpolation`), the curves (Figs. 13-14), the paths in the
set's 2-D PCA with their length over chord (Fig. 16), and the character at five values of s
(Figs. 14-15). The check is computed from the report.
""")
code(r"""
if READY:
    paths_m = reproduce.make("fig13_16", PROFILE)
    display(Image(filename=str(paths_m[0])))
    display(Image(filename=str(paths_m[1])))
    rep_m = json.loads(paths_m[2].read_text())
    for sd in rep_m["check"].get("seeds", []):  # the check above pools them; each seed alone:
        print(f"DDIM seed {sd['seed']}: worst falls {100 * sd['worst_fall_rate']:.1f} % at s = {sd['worst_s']:g}, "
              f"Spearman {sd['spearman']:.2f}: {'meets' if sd['ok'] else 'does not meet'} the target alone")
    print("does the model reproduce its set?", MM.own_summary(rep_m))
    render.show_video(render.read_video(paths_m[4]), fps=30, title="generated, s = 0 ... 1")
else:
    print("not ready: the motion set is still being built; rerun this section when it is")
""")
md(r"""
A slider over s for the model: sample at the interpolated condition, simulate 4 s, show it, and
mark where the sample sits in the set's PCA (the other points: the set's policies). The model is
a sampler: a condition names a motion's seeds, not one policy, so the DDIM seed picks one of
them (at a centre, mostly a training seed; between two centres, a policy of its own), and the
measured curves above pool four seeds per point.
""")
code(r"""
if READY:
    model_m = MM.motion_model(PROFILE, out_dir=MM.model_dir(PROFILE))
    pca_m, ps_m, labels_m = MM.set_pca()
    MPAIRS = {f"{a} -> {b}": (a, b) for a, b in (MM.PAIRS[:1] if PROFILE == "quick" else MM.PAIRS)}

    def view_m(pair, s, ddim_seed):
        t0 = time.perf_counter()
        a, b = MPAIRS[pair]
        pol = MM.condition_policy(model_m, a, b, s, seed=ddim_seed)
        render.show_video(render.policy_video(pol, seconds=SECONDS, seed=0, every=2), fps=15)
        pts, p = pca_m.project(ps_m, 2), pca_m.project(pol.theta[None], 2)[0]
        fig, ax = plt.subplots(figsize=(4, 3.2))
        for m in sorted(set(labels_m)):
            sel = [i for i, x in enumerate(labels_m) if x == m]
            ax.scatter(pts[sel, 0], pts[sel, 1], s=12, label=m)
        ax.scatter([p[0]], [p[1]], marker="*", s=160, color="k", label=f"s = {s:g}")
        ax.legend(fontsize=6)
        plt.show()
        d = np.linalg.norm(ps_m.theta - pol.theta[None], axis=1)
        print(f"{pair}, s = {s:.2f}, DDIM seed {ddim_seed}, clock {pol.motion}: nearest set policy "
              f"{ps_m.labels[int(d.argmin())]} ({d.min():.2f} away); {time.perf_counter() - t0:.1f} s")

    interact_view(view_m, pair=Dropdown(options=list(MPAIRS)),
                  s=FloatSlider(min=0, max=1, step=0.1, value=0.5, continuous_update=False),
                  ddim_seed=IntSlider(min=0, max=7, value=0, continuous_update=False))
""")
md(r"""
## What we found

* Read §2's printout: the fine-tuned pair and the pair trained apart, at every s.
* A fast walk fine-tuned from the walk stays within a few units of it (§1), a policy trained
  apart from it is several times farther.
* The motion-combination model (§5's check, computed from its report): between the walk and the
  fast walk, condition interpolation keeps the character up where direct interpolation of two
  policies trained apart falls in the middle, and its speed rises with s; read which DDIM seeds
  meet the target alone. Between the walk and the slow walk it is a switch from one cluster to
  the other rather than a gradual change, and between the walk and the punch (not neighbours)
  both methods fall in the middle, direct interpolation far more often.
* Its samples at a motion's centre are mostly copies of that motion's training seeds (the
  memorisation line of §5's printout): the model names clusters well, and between them it makes
  policies of its own.
* The same model trained on `motions_fromwalk` (notebook 01's arm (h): every motion fine-tuned
  from the walk) is no longer a switch: walk -> walk_fast falls in at most 1.2 % with the speed
  rising step by step, walk -> walk_slow in at most 2.7 %, and its paths stay within 5-11 % of the
  straight line in weight space; walk -> punch still fails, running midway (exercise 5;
  docs/diffusion-notes.md has the table).

## Exercises

1. The clock: run `IP.weight_policy(walk, fast[0][1], 0.5)` with `motion="walk"` and with
   `motion="walk_fast"` (`render.policy_video(pol, motion=...)`). Which one does the policy follow?
2. Interpolate between two seeds of the same fine-tuned fast walk (`fast[0]` and `fast[1]`): is
   the middle as good as the ends?
3. `gait.step_frequency` reads the feet's signed distance along the heading. Plot
   `gait.feet_signal` for a rollout at s = 0 and s = 1: how do the two cadences look?
4. Paper §6.4 regularises the fast walk towards the walk. `motions_fromwalk` does that for every
   motion (notebook 01's arm (h)). Load two of its policies
   (`files = dict(IP.set_policies("motions_fromwalk"))`, then `P.load(files["walk-A-s0"])` and
   `files["run-A-s0"]`), and measure
   `IP.weight_policy(a, b, s)` at a few s with `IP.measure_point`; then the motion set's pair. Does
   the line between a walk and a run stay standing? (`python tools/centre_probe.py` measures it for
   several pairs and the clusters' weight means; docs/diffusion-notes.md has its numbers.)
5. Train the motion model on that set (about 30 min on one core: `MM.motion_model("full",
   set_name="motions_fromwalk", out_dir=MM.model_dir("full", "motions_fromwalk"))`) and measure
   its paths against that set's own ends, away from `figures/` (in a terminal, about 15 min:
   `PDLIB_FIGURES=runs/fig13_fromwalk python tools/motion_model_paths.py
   runs/dm_motions_fromwalk_full/checkpoint.pt`). Where does the walk -> punch path go in its
   Fig. 16, and what does the character do there?
""")

nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}})
for i, c in enumerate(nb.cells):  # stable cell ids: regenerating an unchanged notebook changes nothing
    c.id = f"cell-{i:02d}"
nbf.write(nb, "notebooks/05_motion_combination.ipynb")
print("wrote notebooks/05_motion_combination.ipynb")
