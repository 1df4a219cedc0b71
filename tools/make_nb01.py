"""Writes notebooks/01_cnp_regularization_pca.ipynb (kept as code so the notebook is reviewable)."""
import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s.strip()))
code = lambda s, **meta: cells.append(nbf.v4.new_code_cell(s.strip(), metadata=meta))

md(r"""
# 01 · CNP regularization and the PCA clusters of policy weights

Paper: *Policy-Space Diffusion for Physics-Based Character Animation* (Rocca et al., TOG 2025),
§3.1 (common neighbour policy), §3.3 (the PCA condition), Figs. 3 and 5.

**What you will learn**

* why the weights of independently trained networks are not comparable as they are: reorder
  the hidden units of a policy and you get the *same* controller at a distant point of weight
  space (shown on a shipped walk);
* what a common neighbour policy (CNP) is: every policy starts at the same trained weights
  `theta_cnp` (here the T-pose) and is pulled back by `lambda * ||theta - theta_cnp||^2`,
  `lambda = 0.02`, so policies of one motion land together;
* how to read a PCA of policy weights: the 2-D projection coloured by motion (Fig. 3), the
  silhouette of the labels, and the cumulative explained variance (Fig. 5) whose first 12
  components become the motion-combination model's condition (notebook 05);
* what the ablation separates: (a) random start, no pull; (b) T-pose start, no pull; (c) the
  paper's T-pose start with the pull; and, not in the paper, (d) the same start with a pull ten
  times stronger (`motions_pull`, lambda 0.2): at lambda 0.02 the pull has barely begun to act
  within one training (docs/training-notes.md, session 18); and (e) the paper's loss read
  literally, `lambda = 0.02` inside the loss that Adam normalises (`motions_adam`), where pdlib's
  default applies the pull as a decoupled step beside Adam's; (f) the same at a tenth of it,
  `lambda = 0.002` inside Adam (`motions_adam_weak`); and (g) arm (e) started from the motion
  set's own walk instead of the T-pose (`motions_walkcnp`); (h) the whole motion set made as (g),
  8 motions x 5 seeds from the walk (`motions_fromwalk`; arm (g)'s 12 jobs are its own). The paper
  makes its motion set from the T-pose and uses a walk as the CNP only for its fast walk (Sec. 6.4,
  Figs. 22-23); (h) carries that choice over to every motion.

**Time on a laptop CPU:** `quick` under a minute (the preview data, a 0.5 s video; 30 s measured
on a busy 2-core machine); `full` about 1-2 minutes (all the data there is, 3 s videos; 72 s
measured there). Nothing is trained here.

**The paper's claim.** "Policies trained from the same motion cluster together, and are distant
from policies representing other motions" (Fig. 3, 12 motions x 5 trainings); "the first 12
components account for 80 % of the variation" (Fig. 5).

**Which data this notebook shows.** The motion set (`pdlib/data/sets/motions.toml`: walk,
walk_slow, walk_fast, run, punch, kick, crawl, jump x 5 seeds from the T-pose CNP) and its ablation
(`motions_ablation.toml`, `motions_pull.toml` for arm (d), `motions_adam.toml` for arm (e), `motions_adam_weak.toml` for arm (f), `motions_walkcnp.toml` for arm (g), `motions_fromwalk.toml` for arm (h)). The motion set is built and
shipped (40 policies); each arm of the ablation is drawn once all its jobs are built (arm (a) first). The `full` profile
draws the motion set; a checkout where it is not complete (and always `quick`) draws instead a
**preview** made of shipped policies (the base policies trained from the T-pose CNP, and walks
on bodies A-E from `walk_morph`), and every title says so. The preview is not Fig. 3: it has one
policy per motion, so it cannot show motion clusters.
""")
code(r"""
import os
os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import time
import numpy as np
import matplotlib.pyplot as plt
import torch
from IPython.display import Image, display

import pdlib
from pdlib.rl import policy as P
from pdlib.rl.symmetry import permute_hidden
from pdlib.policyset import pca as PC
from pdlib.figures import pca_figures as F, reproduce
from pdlib.sim import render

torch.manual_seed(0)
np.random.seed(0)
T0 = time.time()
""")
code(r"""
PROFILE = os.environ.get("PDLIB_PROFILE", "full")
SOURCE = "auto"  # "auto": the motion set when built and PROFILE is full, else the preview; or "preview", "motions"
""", tags=["parameters"])
md(r"""
## 1. Why weight space needs a common neighbour

The compact actor maps 225 observation numbers through 128 and 32 ReLU units to 28 PD targets.
Number the hidden units differently -- permute the rows of a layer's weight and bias and, with
the same permutation, the columns of the next layer's weight -- and every action stays the same.
There are 128! x 32! such orderings. Two trainings from independent random starts have no reason
to pick the same one, so the straight-line distance between their `theta`s says little about how
different their motions are, and a diffusion model would have to learn every ordering at once.
`pdlib.rl.symmetry.permute_hidden` does it to the shipped walk:
""")
code(r"""
walk = P.load(P.resolve("base/walk"))
perm = permute_hidden(walk, seed=0)
obs = np.random.default_rng(0).standard_normal((1000, walk.actor.obs_dim)).astype(np.float32)
gap = np.abs(perm.actor.act(obs) - walk.actor.act(obs)).max()
print(f"largest action difference over 1000 random observations: {gap:.1e} rad")

def dist(a, b):
    return float(np.linalg.norm(a.theta.astype(np.float64) - b.theta))

load = lambda name: P.load(P.resolve(name))
wm = P.shipped_policies_dir() / "walk_morph"
seeds = [P.load(wm / f"walk-A-s{s}.policy") for s in range(4)]
rows = {
    "walk vs the same walk, hidden units permuted": dist(walk, perm),
    "walk vs walk_scratch (independent random start, no CNP)": dist(walk, load("base/walk_scratch")),
    "walk vs its CNP, the T-pose": dist(walk, load("base/tpose")),
    "walk vs run (both from the T-pose CNP)": dist(walk, load("base/run")),
    "walk on A, seed 0 vs seed 1..3 (CNP base/walk), mean": float(np.mean([dist(seeds[0], s) for s in seeds[1:]])),
    "norm of the walk's theta itself": float(np.linalg.norm(walk.theta)),
}
fig, ax = plt.subplots(figsize=(9, 2.8))
ax.barh(list(rows)[::-1], list(rows.values())[::-1], color=["C7", "C2", "C0", "C0", "C1", "C3"][::-1])
ax.set_xlabel("||theta_1 - theta_2||"); ax.set_title("distances in weight space (shipped policies)")
plt.show()
for k, v in rows.items():
    print(f"{v:7.2f}  {k}")
""")
md(r"""
**Reading it.** The permuted walk *is* the walk, yet it sits further from it than any two
different trained policies here. Policies that share a CNP inherit its ordering of hidden
units: independent trainings of the walk on one body from `base/walk` end about 3 apart, a
fraction of their distance to anything else. That shared ordering -- inherited from the common
start, and held by the pull of `lambda` once a training runs long enough for the pull to act
(section 7) -- is what makes a PCA of weights, a linear, ordering-sensitive view, meaningful at all.
""")
md(r"""
## 2. The data

`pdlib.figures.pca_figures.pca_data` picks the arms: with the motion set built, arm (c) (the set
itself) and, if built, arms (a) and (b) of `motions_ablation`, (d) of `motions_pull`, (e) of `motions_adam`, (f) of
`motions_adam_weak`, (g) of `motions_walkcnp` and (h) of `motions_fromwalk`;
otherwise the preview. Each arm
gets its own PCA (`pdlib.policyset.pca.fit_pca`, the same PCA the motion-combination model's
condition uses). The table gives every motion's 256-rollout evaluation from the manifest (or
from the policy files in the preview); a motion whose median fall rate is above 20 % is marked
as poorly converged (the paper's Painful and Old were too); floor motions are judged by their
tracking error.
""")
code(r"""
data = F.pca_data(PROFILE, SOURCE)
print(data.source)
for arm in data.arms.values():
    print(f"\n{arm.title}")
    for motion, q in PC.motion_quality(arm.ps).items():
        flag = "" if q["ok"] else "   <- poorly converged"
        print(f"  {motion:14s} n={q['n']:2d}  median falls {100 * q['median_fall_rate']:5.1f} %  "
              f"median tracking error {q['median_tracking_error']:.3f} m  (judged by {q['judged_by']}){flag}")
""")
md(r"""
## 3. Paper Fig. 3: the first two principal components

The registry entry `fig03` (`pdlib reproduce --only fig03`) draws every arm in its own 2-D PCA,
coloured by motion, into `figures/fig03_pca_clusters.png`. The **silhouette** of the labels
summarises a panel: for every policy, `(b - a) / max(a, b)` with `a` its mean distance to its
own cluster and `b` to the nearest other cluster; 1 is tight, far-apart clusters, 0 overlap.
""")
code(r"""
(path,) = reproduce.make("fig03", PROFILE)
display(Image(filename=str(path)))
for key, arm in data.arms.items():
    s = F.arm_summary(arm)
    print(f"\n{arm.title}\n{s['stats'].table()}")
    if key == "a":  # its random start is drawn from the seed: the same points, grouped by start
        starts = [f"seed {m['seed']} (start)" for m in arm.ps.meta]
        print(f"\n{arm.title}, grouped by seed\n{PC.cluster_stats(s['scores'], starts).table()}")
""")
md(r"""
**Honest reading of the preview** (measured when this notebook was written; the cell above
prints the numbers of your run). In the first panel the five base motions lie far apart and the
walk_morph walks form one tight group next to `base/walk`, their CNP; the walk from scratch,
projected onto the preview's components, lands near the T-pose in the plane but about 9 away
from the span of *all* the preview's components: most of it lies in directions no policy of the
CNP lineage uses. In the second panel the
walks on bodies A-E do **not** separate by body (silhouette about 0): the seeds' differences
(about 3 apart) are as large as the bodies'. Fig. 3's claim is about motions, which the
preview cannot test; the motion set will.
""")
md(r"""
## 4. Paper Fig. 5: how many components hold the variance

`N` policies span at most `N - 1` directions, so the curve always reaches 100 % at `N - 1`
components; the paper's 12 components are a statement about 60 policies. Read the curves with
each arm's `N` in mind.
""")
code(r"""
(path,) = reproduce.make("fig05", PROFILE)
display(Image(filename=str(path)))
print("\n".join(F.summary_lines(data)))
""")
md(r"""
## 5. The targets

`pdlib.policyset.pca.check_targets` computes the issue's targets from the sets: silhouette of the
motion set's labels in 2-D >= 0.5 and >= 0.3 above arm (a) on the same motions (arms (b), (d), (e),
(f), (g) and (h) reported); 12 components >= 80 % of the variance (and how many reach 80 % on each arm); at least
6 motions learnt (median falls <= 20 %). On the preview these numbers are computed by the same
code but are **not** the targets' data.

It also splits each arm's variance (`pca.variance_split`): the share held by the motions' means,
and what that allows. The total scatter is the scatter of the means plus the scatter within
motions, so the first 12 components can hold at most the means' share plus the 12 largest
within-motion directions (Ky Fan's inequality). When that bound is below 80 %, no PCA of that
set reaches the paper's number: its seeds are spread too widely around their motion.

Arm (a)'s random start is drawn from the job's seed, so the four motions of one seed share it
(three random starts, not twelve): the report gives arm (a)'s silhouette by seed beside its
silhouette by motion, which shows whether its policies sit by where they started.
""")
code(r"""
report = data.targets(min_learnt=6)
print(("PREVIEW, not the motion set: " if data.preview else "") + ("all measured targets pass" if report.passed else "not all targets pass"))
print(report.table())
""")
md(r"""
## 6. Explore: arm, components, and a policy's motion

Choose an arm, a pair of principal components and a policy: the panel redraws with that
policy circled and plays its rollout (left) beside its reference clip (right), from the same
start frame.
""")
code(r"""
from ipywidgets import Dropdown
from pdlib.figures.widgets import interact_view

seconds = 0.5 if PROFILE == "quick" else 3.0
summaries = {k: F.arm_summary(a) for k, a in data.arms.items()}
pairs = {f"PC{i + 1} / PC{j + 1}": (i, j) for i, j in [(0, 1), (0, 2), (1, 2), (2, 3)]}

def explore(arm="", pcs="PC1 / PC2", policy=""):
    a = data.arms[arm]
    names = a.names()
    idx = names.index(policy) if policy in names else 0
    fig, ax = plt.subplots(figsize=(6, 4.4))
    F.scatter_arm(ax, a, pairs[pcs], data.extra.get(arm, ()), highlight=idx, summary=summaries[arm])
    plt.show()
    pol = P.load(a.paths[idx])
    q = a.ps.meta[idx]
    print(f"{names[idx]} ({a.labels[idx]}): {100 * q['fall_rate']:.1f} % falls, {q['tracking_error']:.3f} m "
          f"(256 rollouts); distance to its CNP ({a.cnps[idx]}): "
          f"{PC.distance_to_cnp(a.ps.theta[idx], a.cnps[idx])[0] if a.cnps[idx] else float('nan'):.2f}")
    render.show_video(render.policy_video(pol, seconds=seconds, seed=0), fps=30, title=names[idx])

arm_menu = Dropdown(options=[(a.title, k) for k, a in data.arms.items()], value=next(iter(data.arms)))
policy_menu = Dropdown(options=data.arms[arm_menu.value].names())
arm_menu.observe(lambda ch: setattr(policy_menu, "options", data.arms[ch["new"]].names()), names="value")
interact_view(explore, arm=arm_menu, pcs=Dropdown(options=list(pairs), value="PC1 / PC2"), policy=policy_menu)
""")
md(r"""
## 7. Distance to the CNP during training

Every run logs `cnp_dist = ||theta - theta_cnp||` (`pdlib.rl.ppo`); the logs sit beside the
policy files (`*.log.csv`). Without the pull the distance would keep growing with training;
with `lambda = 0.02` it flattens (dance_a and the cartwheel, trained for hours, level off near 10
and 8). The log measures the distance to the run's *anchor*: the CNP with its output bias moved
to the clip's mean pose (the first step of a run from a CNP trained on another clip, such as the
T-pose), so for those runs the final log value differs from the distance to the CNP file; for
the walk_morph runs (CNP: the walk itself) the two agree. In the motion set's 8M-sample runs
the distance grows almost as the square root of the samples, a random walk the pull has barely
slowed (`python tools/cnp_pull.py motions`: `2 lambda lr T` = 0.31 at lambda 0.02, where a few
units would hold the spread at the pull's equilibrium). Arm (d), lambda 0.2, is the test: its
runs end about 0.7 of the motion set's distance from the CNP, and their distance grows by 1.42
from half the run to its end where a random walk's grows by 2 (`python tools/cnp_pull.py
motions_pull`). Arm (e), the paper's lambda 0.02 inside Adam's loss, holds them closest: its runs
end 1.4-1.6 from their anchor, about a quarter of the motion set's, growing by 1.2 over the second
half, the pull near its equilibrium (`python tools/cnp_pull.py motions_adam`). Arm (f), a tenth of
that lambda inside Adam, ends 2.9-3.4 from its anchor, about half the motion set's, growing by 1.37:
inside Adam a tenth of lambda gives about 0.6 of arm (e)'s pull per step, not a tenth (`python
tools/cnp_pull.py motions_adam_weak`). Arm (g), arm (e)'s pull from the walk, ends 1.04-1.38
from its anchor (the walks nearest, the kicks furthest), growing by 1.23 (`python
tools/cnp_pull.py motions_walkcnp`).
""")
code(r"""
(path,) = reproduce.make("cnp_distance", PROFILE)
display(Image(filename=str(path)))
arm = next(a for a in data.arms.values() if a.cnp is not None)
curves = F.cnp_distance_curves(arm)
for name, (t, d) in list(curves.items())[:6]:
    i = arm.names().index(name)
    now = PC.distance_to_cnp(arm.ps.theta[i], arm.cnps[i])[0]
    print(f"{name:14s} {t[-1] / 60:6.1f} min: log {d[-1]:.2f}, to the CNP file ({arm.cnps[i]}) {now:.2f}")
print(f"\nnotebook ran in {time.time() - T0:.0f} s ({PROFILE} profile)")
""")
md(r"""
## Summary

* Hidden-unit permutations make many weight vectors one controller: the permuted walk acts
  identically to 1e-6 and lies further from the walk than the run does. Independent trainings
  from random starts are therefore not comparable point by point.
* A CNP gives all policies one start and, with `lambda * ||theta - theta_cnp||^2`, one ordering:
  policies of the lineage stay within a bounded distance of it (Section 7), and PCA of their
  weights becomes a meaningful map (Fig. 3), whose first components are the continuous motion
  condition of Sec. 3.3 (Fig. 5).
* `pdlib.policyset.pca` holds the one PCA, the silhouette and cluster statistics and the
  targets; `pdlib reproduce --only fig03 fig05` redraws the figures.
* On the motion set the 2-D picture separates the motions (the silhouette target), yet the first
  12 components hold less of the variance than the paper's 80 %: within a motion the five seeds
  differ in many directions, which PCA counts and the 2-D picture hides (Section 5 prints both numbers).
* The ablation's arm (a) (random starts, no pull) is the counterpart: in 2-D its policies sit by
  the random start their seed drew, not by motion (Section 5: its silhouette by seed against by
  motion), so the gain over it measures what the shared start does. Arm (b) (the T-pose start
  without the pull) separates the start from the pull: its motions cluster as tightly as the motion
  set's on the same motions and seeds (Section 5 prints both), so at lambda 0.02 the start does it.
* Arm (d), ten times the pull, shrinks every distance and raises the share of the variance that
  the motions' means hold (Section 5), so in all of weight space its clusters are a little tighter;
  in 2-D its walks and fast walks merge, and most of them no longer imitate their clip (their
  manifest's DTW). A pull strong enough to act within a run is not the way to the paper's 80 %.
* Arm (e), the paper's loss read literally (lambda 0.02 inside Adam's loss), holds the weights
  other than the mean pose at a quarter of the motion set's spread: its motions' means hold 0.79
  of its variance (the motion set on the same jobs: 0.56) and 4 components reach 80 % where the
  other arms need 7, the kind of set the paper's Fig. 5 describes (`python tools/arm_compare.py`).
  It pays in imitation: its walks and fast walks fall in 39-96 % of rollouts and cover 0.09-0.48
  m/s where their clips go 0.98-1.28 (Section 2's table; the speeds: `pdlib set status
  motions_adam`), and in 2-D the two merge. The pull that packs the weights stops the walk.
* Arm (f), a tenth of arm (e)'s lambda inside Adam, is the middle: its motions fall less than arm
  (e)'s (median falls walk 16.8 %, walk_fast 2.3 %, punch 7.4 %, kick 5.9 %; the motion set's 3.1,
  0.4, 4.7, 5.1 %; its walks at 0.30-0.64 of their clip's speed, its fast walks at 0.82-0.95) and
  separate best in 2-D (silhouette 0.716 against the motion set's 0.630 on the same jobs), but
  its weights other than the mean pose keep half the motion set's spread, and the motion set scaled
  alike would hold 0.678 in 12 components: 80 % needs about a quarter of the spread, which only
  arm (e)'s pull gives (`python tools/arm_compare.py`).
* Arm (g) is arm (e) started from the motion set's walk (`motions/walk-A-s0`) instead of the
  T-pose: the same pull packs the weights as tightly (the other weights at a fifth of the motion
  set's spread; its motions' means hold 0.81 of its variance and 3 components reach 80 %), and
  this time the motions imitate: median falls walk 0.4 %, walk_fast 0.8 %, punch 3.1 %, kick
  13.7 % (the motion set's 3.1, 0.4, 4.7, 5.1 %), the walks at 1.09-1.13 of their clip's speed
  (`pdlib set status motions_walkcnp`). So arm (e)'s cost was its start, not its pull; the motion
  set scaled alike would hold 0.85 in 12 components (an extrapolation from 12 policies, `python
  tools/arm_compare.py`). `motions_fromwalk` (every motion x 5 seeds so) measures it: arm (h).
* Arm (h) is that set: the motion set's 40 jobs made as (g), from the walk with the pull inside
  Adam (`motions_fromwalk`). Its first 12 components hold 84 % of the variance (the extrapolation above: 0.85; 8 reach
  80 %; the motion set 61 % and 24), its motions' means 80 % (the motion set 51 %), its 2-D
  silhouette 0.61 (0.62), and all eight motions imitate, the jumps too (median falls 9.8 % where
  the motion set's are 46.9 %; Section 5 prints the shares, `pdlib set status motions_fromwalk` the
  falls). The paper's Fig. 5 is reached here, but from a walk, not from the paper's T-pose: on
  the T-pose set it stays unmet, and arm (h) says where the gap is (a start that already travels,
  and a pull inside Adam), not that the motion set closes it.
* Where the spread lives: the first layer (225 x 128 weights) holds 91 % of the seeds' spread
  within a motion, yet with it pinned exactly and the other layers as the motion set has them, the
  first 12 components would hold 0.738 (`python tools/arm_compare.py`, its last lines): a pull on
  one layer cannot reach 80 % either; the second layer would need about half its spread as well.
* The preview (the quick profile) shows something the paper does not: walks on five bodies
  from one CNP do not separate by body in 2-D; the seed matters as much.

## Exercises

1. Align before comparing: match the hidden units of `base/walk_scratch` to those of `base/walk`
   (e.g. `scipy.optimize.linear_sum_assignment` on the first layer's weight rows), apply it with
   `permute_hidden`, and measure the distance again. How much of the distance between them
   (printed in section 1) was the ordering?
2. Project the walk_morph policies onto the components of the preview and find the direction in
   which body D (long legs) differs from A. Is it among the first ten components?
3. Refit the motion set's PCA without walk_slow and walk_fast. Does the
   silhouette of the remaining motions go up, and do fewer components reach 80 %?
""")

nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}})
for i, c in enumerate(nb.cells):  # stable cell ids: regenerating an unchanged notebook changes nothing
    c.id = f"cell-{i:02d}"
nbf.write(nb, "notebooks/01_cnp_regularization_pca.ipynb")
print("wrote notebooks/01_cnp_regularization_pca.ipynb")
