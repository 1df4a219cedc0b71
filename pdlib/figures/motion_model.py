"""New motions from the diffusion model's condition (paper Sec. 5.3, Figs. 13-16), measured.

The motion-combination model (Table 1, "12 Motions Comb.") is a DiT trained on the motion set
(``motions``: eight motion types x 5 trainings, all from the T-pose CNP), conditioned not on a
one-hot motion label but on the first ``k = 12`` principal-component scores of the set
(:class:`pdlib.diffusion.conditions.PCACondition`, the PCA of notebook 01): every policy at its
motion's mean scores, so that a condition names a motion's seeds and the model samples among
them (:data:`TRAIN` says why, with the numbers). A policy *between*
two motions is sampled at the interpolated condition ``(1 - s) c_a + s c_b``, where ``c_a`` and
``c_b`` are the mean scores of the two motions' clusters (:func:`condition_policy`). The paper
shows a gradual change from slow walk to fast walk where direct weight interpolation of two
independently trained policies breaks in the middle (Fig. 13), and that the generated path bends
through PCA space (Fig. 16).

This module measures it with the same point-by-point measure as Figs. 22-23
(:func:`pdlib.figures.interpolation.measure_path`: falls, forward speed, cadence, DTW against
the nearer end), for each pair of :data:`PAIRS` and both methods, draws the curves
(``figures/fig13_14_interpolation.png``), the paths in the set's 2-D PCA with their curvature
(``figures/fig16_pca_paths.png``) and a video of the character at several s
(``figures/fig14_slow_to_fast.mp4``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pdlib.config import get_profile
from pdlib.figures import interpolation as IP
from pdlib.figures import morphology as MO

MOTION_SET = "motions"
PAIRS = (("walk", "walk_fast"), ("walk", "walk_slow"), ("walk", "punch"))
"""(a, b) pairs interpolated: two pairs of neighbouring clusters (Fig. 14: slow to fast walk) and
one of clusters that are not neighbours (the paper: forward and backward walking give an
incoherent policy)"""
TARGET = dict(pair=("walk", "walk_fast"), max_fall_rate=0.20, min_spearman=0.9)
"""issue 19: condition interpolation walk -> fast walk falls in <= 20 % at every s, and its forward
speed rises with s (Spearman >= 0.9)"""
REPORT = "fig13_16_motion_model.json"


TRAIN = dict(val_fraction=0.0, pca_scale="common", pca_by="motion", normalization="param",
             diffusion=dict(beta_end=0.1))
"""the motion model's settings in both profiles, three of them departures from the paper, each
measured (``tools/motion_model_probe.py``, docs/diffusion-notes.md, the probe sections):

* every policy trains it (paper Table 1, "12 Motions Comb.": validation N/A);
* ``pca_by="motion"``: every seed of a motion is conditioned on its motion's mean scores, so a
  condition names a *distribution* (the motion's seeds) and the model is a sampler of it; with
  each policy at its own scores (``"policy"``) a condition names one policy and the model was a
  regression whose samples between two seeds were blends, and fell;
* ``normalization="param"`` (each weight scaled by its own spread over the set) and
  ``beta_end=0.1`` instead of the paper's 1e-2: with the paper's schedule the last step keeps
  alpha-bar_T = 0.22 of the signal, so in 33,980 dimensions the noisiest training input still
  names its policy and the model never has to read its condition; with 0.1, alpha-bar_T = 1.8e-7;
* ``pca_scale="common"``: one factor for all components, so the condition keeps its geometry.

Measured on the 27 policies built at the start of session 17 (10,000 steps, 4 DDIM seeds x 8
rollouts per point): at the walk, fast-walk and slow-walk centres the four seeds returned
different training seeds (0.13-0.16 from one), falling in 0, 0 and 12.5 % where the seeds'
weight means fall in 100, 22 and 100 %; walk -> walk_fast fell in 9, 9, 16, 0, 0, 0 % at
s = 0, 0.2, ..., 1. With the paper's settings (by policy, global normalisation, beta_end 1e-2)
the same path fell in 6-100 % (24 policies, session 16)"""
TRAIN_FULL = dict(steps=10000, plateau_patience=0)
"""the full profile's budget: a fixed 10,000 steps. Measured (docs/diffusion-notes.md): on 11
motion policies (session 14), stopped at the validation plateau (step 1700), the samples at the
training policies' own conditions were 0.9-1.65 away from them and fell in 6-100 % of rollouts;
at step 4400, 0.10-0.15 away and 0-6 %. On 18 (session 15), 5000 steps left them 0.41-0.83 away
(the walks falling in 75-100 %); 10,000 steps, 0.05-0.08 and 0-25 %, as the policies themselves.
The full set (40) may need more: ``tools/motion_model_probe.py`` measures it"""


def model_dir(profile: str, set_name: str = MOTION_SET) -> Path:
    """``runs/dm_<set>_<profile>`` (``runs/dm_motions_<profile>`` for the motion set): where the
    motion model of a set is kept."""
    return MO.runs_dir() / f"dm_{set_name}_{profile}"


def motion_model(profile: str | None = None, set_name=MOTION_SET, out_dir=None, retrain: bool = False,
                 progress: bool = True, log=print, **overrides):  # fmt: skip
    """The DiT on the motion set conditioned on ``pca_k`` principal components of theta (paper:
    12; fewer when the set has fewer policies than 13), trained or loaded as
    :func:`pdlib.figures.morphology.train_or_load` does, on every policy (:data:`TRAIN`).
    ``quick``: the tiny DiT and two policies per motion; ``full``: the small DiT on every policy of
    the set for :data:`TRAIN_FULL`'s steps."""
    from pdlib.diffusion import dm
    from pdlib.policyset import dataset as policyset
    from pdlib.policyset.pca import motion_labels

    profile = get_profile(profile)
    ps = policyset.load(set_name, split="train", cond="motion")
    if profile == "quick":
        labels, seen, keep = motion_labels(ps), {}, []
        for i, m in enumerate(labels):
            if seen.get(m, 0) < 2:
                seen[m] = seen.get(m, 0) + 1
                keep.append(i)
        ps = ps.subset(keep)
    settings = dict(cond="pca", pca_k=min(12, max(1, len(ps) - 1)), **TRAIN)
    if profile == "full":
        settings.update(TRAIN_FULL)
    settings.update(overrides)
    cfg = dm.TrainConfig.for_profile(profile, **settings)
    return MO.train_or_load(ps, cfg, out_dir, retrain=retrain, progress=progress, log=log)


def cluster_scores(model, motion: str) -> np.ndarray:
    """Mean raw PCA scores ``(k,)`` of the model's training policies of ``motion`` (the cluster's
    centre in the condition space). ValueError naming the motions present when it has none."""
    from pdlib.policyset.pca import motion_labels

    pd = MO._as_model(model)
    labels = motion_labels(pd.train_set)
    idx = [i for i, m in enumerate(labels) if m == motion]
    if not idx:
        raise ValueError(f"the model has no training policy of {motion!r} (it has {sorted(set(labels))})")
    return pd.condition.scores(pd.train_set.theta[idx]).mean(0)


def _template(pd, motion: str) -> int:
    from pdlib.policyset.pca import motion_labels

    return motion_labels(pd.train_set).index(motion)


def condition_policy(model, motion_a: str, motion_b: str, s: float, seed: int = 0, ddim_steps: int = 50):
    """The policy the model samples at the condition ``(1 - s) c_a + s c_b`` between the two
    clusters' mean scores (:func:`cluster_scores`), on the clock of
    :func:`pdlib.figures.interpolation.clock_motion`, its settings from a training policy of the
    nearer end's motion."""
    from pdlib.diffusion import baselines as B
    from pdlib.diffusion.interpolate import lerp

    pd = MO._as_model(model)
    if pd.condition.kind != "pca":
        raise ValueError(f"this model's condition is {pd.condition.kind!r}: condition interpolation needs a model "
                         "conditioned on PCA scores (motion_model)")  # fmt: skip
    raw = lerp(cluster_scores(pd, motion_a), cluster_scores(pd, motion_b), float(s))
    theta = pd.sample(pd.cond_from_raw(raw[None]), ddim_steps=ddim_steps, seed=seed)[0]
    if not np.isfinite(theta).all():
        raise ValueError("the sampled theta holds non-finite values (a diverged model?)")
    info = dict(method="condition_interpolation", a=motion_a, b=motion_b, s=float(s), seed=int(seed),
                ddim_steps=int(ddim_steps), model_sha256=MO.model_checksum(pd), pca_scores=raw.tolist())  # fmt: skip
    nearer = motion_a if s < 0.5 else motion_b
    return B.runnable_policy(pd.train_set, theta, "A", template=_template(pd, nearer), generated=info,
                             name=f"cond-{motion_a}-{motion_b}-{s:g}", motion=IP.clock_motion(motion_a, motion_b, float(s)))  # fmt: skip


def end_policies(set_name: str, motion_a: str, motion_b: str, seed: int = 0):
    """The set's seed-``seed`` policies of the two motions (the ends of a direct interpolation);
    FileNotFoundError naming the build command when one is not built."""
    from pdlib.rl import policy as P

    built = dict(IP.set_policies(set_name))
    out = []
    for m in (motion_a, motion_b):
        job = next((j for j in built if j.startswith(f"{m}-") and j.endswith(f"-s{seed}")), None)
        if job is None:
            raise FileNotFoundError(f"no {m} policy with seed {seed} in the set {set_name} yet: pdlib set build {set_name}")
        out.append(P.load(built[job]))
    return out


SAMPLES = {"quick": 1, "full": 4}
"""DDIM seeds per condition path, per profile: the model is a sampler (a condition names a
motion's seeds, :data:`TRAIN`), so each seed is a path of its own and a point's fall rate is
measured on every seed's rollouts together (:func:`pool`)"""


def paths(model, profile: str | None = None, pairs=PAIRS, set_name=MOTION_SET, cache=None, progress: bool = True,
          seed: int = 0, ddim_steps: int = 50, samples: int | None = None) -> list[dict]:  # fmt: skip
    """For each pair: the condition path of each of ``samples`` DDIM seeds (``seed``,
    ``seed + 1``, ...; default :data:`SAMPLES`), the direct one (the set's two seed-``seed``
    policies, weight by weight), each measured point by point
    (:func:`pdlib.figures.interpolation.measure_path`, cached), and, with more than one DDIM seed,
    the seeds' paths pooled (:func:`pool`). Each result also holds ``"method"`` (``"condition"``:
    the pooled path, or the only seed's; ``"condition_seed"``: one seed's of several;
    ``"direct"``), ``"pair"`` and, for condition paths, ``"seeds"``."""
    pd = MO._as_model(model)
    cfg = IP.PathConfig.for_profile(profile)
    n = SAMPLES[get_profile(profile)] if samples is None else int(samples)
    if n < 1:
        raise ValueError(f"samples is a number of DDIM seeds (>= 1), got {samples!r}")
    out = []
    for a, b in pairs:
        per_seed = []
        for k in range(seed, seed + n):
            key = dict(model=MO.model_checksum(pd), seed=k, ddim_steps=ddim_steps)
            tag = "" if n == 1 else f", DDIM seed {k}"
            r = IP.measure_path(lambda s, a=a, b=b, k=k: condition_policy(pd, a, b, s, seed=k, ddim_steps=ddim_steps), a, b,
                                cfg, label=f"{a} -> {b}: condition (model{tag})", cache=cache, key=key, progress=progress)  # fmt: skip
            per_seed.append(dict(r, method="condition" if n == 1 else "condition_seed", pair=[a, b], seeds=[k]))
        if n > 1:
            out.append(dict(pool(per_seed, f"{a} -> {b}: condition (model, {n} DDIM seeds)"), method="condition",
                            pair=[a, b], seeds=list(range(seed, seed + n))))  # fmt: skip
        out += per_seed
        pa, pb = end_policies(set_name, a, b, seed)
        key = dict(a=IP.policy_id(pa), b=IP.policy_id(pb))
        r = IP.measure_path(lambda s, pa=pa, pb=pb: IP.weight_policy(pa, pb, s), a, b, cfg,
                            label=f"{a} -> {b}: weights (direct)", cache=cache, key=key, progress=progress)  # fmt: skip
        out.append(dict(r, method="direct", pair=[a, b]))
    return out


def pool(results: list[dict], label: str) -> dict:
    """Paths over the same grid (one per DDIM seed) as one: at each s every path's rollouts
    together, the fall rate and the medians (over the rollouts that did not fall) recomputed from
    the per-rollout records; ``thetas``: every path's policies, ``(paths, points, D)``."""
    if not results or any(r["s"] != results[0]["s"] for r in results):
        raise ValueError("pool needs one or more paths over the same grid of s")
    points = []
    for i, s in enumerate(results[0]["s"]):
        per = [r["points"][i]["per_rollout"] for r in results]
        fell = np.concatenate([p["fell"] for p in per]).astype(bool)

        def med(k, per=per, fell=fell):
            x = np.array([np.nan if v is None else v for p in per for v in p[k]], float)[~fell]
            x = x[np.isfinite(x)]
            return round(float(np.median(x)), 6) if len(x) else None

        p0 = results[0]["points"][i]
        points.append(dict(s=float(s), motion=p0["motion"], dtw_motion=p0["dtw_motion"], fall_rate=float(fell.mean()),
                           forward_speed=med("forward_speed"), step_frequency=med("step_frequency"), dtw=med("dtw"),
                           rollouts=int(len(fell))))  # fmt: skip
    key = dict(results[0]["key"], pooled=[r["key"] for r in results])
    key["settings"] = dict(key["settings"], rollouts=sum(len(r["points"][0]["per_rollout"]["fell"]) for r in results))
    return dict(label=label, key=key, s=list(results[0]["s"]), points=points,
                wall_s=round(sum(r.get("wall_s", 0.0) for r in results), 1),
                thetas=np.stack([np.asarray(r["thetas"]) for r in results]))  # fmt: skip


####################################################################################################
# Fig. 16: the paths in the set's PCA, and their curvature
####################################################################################################


def set_pca(set_name=MOTION_SET):
    """``(ThetaPCA with 2 components, PolicySet, labels)`` of the motion set (notebook 01's
    definition: :func:`pdlib.policyset.pca.fit_pca` on every policy of the set)."""
    from pdlib.policyset import dataset as policyset
    from pdlib.policyset.pca import fit_pca, motion_labels

    ps = policyset.load(set_name, split=None, cond="motion")
    return fit_pca(ps, 2), ps, motion_labels(ps)


def curvature(result: dict, pca) -> dict:
    """:func:`pdlib.diffusion.interpolate.path_curvature` of a path's policies in the set's 2-D
    PCA (``pca2``) and in the full weight space (``theta``); of a pooled path (:func:`pool`,
    ``thetas`` of shape ``(paths, points, D)``), each number's median over its paths."""
    from pdlib.diffusion.interpolate import path_curvature

    th = np.asarray(result["thetas"], np.float64)
    if th.ndim == 3:
        each = [curvature(dict(thetas=t), pca) for t in th]
        return {sp: {k: float(np.median([e[sp][k] for e in each])) for k in each[0][sp]} for sp in ("pca2", "theta")}
    return dict(pca2=path_curvature(pca.project(th, 2)), theta=path_curvature(th))


def ft_lines(points: int = 11) -> list[tuple[str, np.ndarray]]:
    """Fig. 22's paths, for :func:`fig16`: ``[(label, thetas (points, D))]`` of the direct
    interpolation from the motion set's walk to each fast walk fine-tuned from it
    (``walk_fast_from_set``), once that set is built in full; else ``[]`` (the other fine-tuned set
    starts from ``base/walk``, which is not in the motion set's PCA)."""
    from pdlib.diffusion.interpolate import interpolation_grid, lerp
    from pdlib.rl import policy as P

    if IP.ft_set() != "walk_fast_from_set":
        return []
    walk = P.load(P.resolve(IP.FT_SETS["walk_fast_from_set"]["walk"])).theta
    return [(f"walk -> {job} (fine-tuned from it; direct)",
             np.stack([lerp(walk, P.load(f).theta, s) for s in interpolation_grid(points)]))
            for job, f in IP.set_policies("walk_fast_from_set")]  # fmt: skip


ZOOM = ("walk", "walk_fast", "walk_slow")
"""the motions whose own 2-D PCA is :func:`fig16`'s right-hand panel"""


def fig16(results: list[dict], pca, ps, labels, name: str = "fig16_pca_paths", extra=(), set_title="the motion set"):
    """The set's policies in its 2-D PCA coloured by motion, and every path through it, one colour
    per pair: each DDIM seed's generated path solid, the direct one dashed, the length over chord
    (in the set's 2-D PCA) in the legend (of a pooled path: the median over its seeds); ``extra``:
    ``[(label, thetas)]`` of more paths, dotted grey (:func:`ft_lines`, Fig. 22). Left: the whole
    set; right: the same in the 2-D PCA of the :data:`ZOOM` motions' policies alone (in the set's
    first two components the crawl, punch and kick set the axes and the walks overlap)."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots
    from pdlib.policyset import pca as PCA

    theta = np.asarray(ps.theta, np.float64)
    near = np.array([x in ZOOM for x in labels])
    local = PCA.fit_pca(theta[near], 2) if near.sum() >= 3 else None
    views = [(pca, set_title, "PC")] + ([(local, f"the 2-D PCA of {', '.join(ZOOM)} alone ({near.sum()} "
                                                 "policies)", "walks' PC")] if local is not None else [])  # fmt: skip
    fig, axes = plt.subplots(1, len(views), figsize=(6 * len(views), 5.6), squeeze=False)
    motions = sorted(set(labels))
    mc, pc = plt.get_cmap("tab10"), plt.get_cmap("Dark2")
    pairs = list(dict.fromkeys(tuple(r["pair"]) for r in results))
    lines = []  # (thetas, style, colour, label or None)
    for r in results:
        if r["method"] == "condition_seed":  # one seed of several: drawn with their pooled path
            continue
        th = np.asarray(r["thetas"], np.float64)
        c = curvature(r, pca)["pca2"]["length_over_chord"]
        colour = pc(pairs.index(tuple(r["pair"])) % 8)
        if th.ndim == 3:  # a pooled path: its seeds' paths, labelled once with the median
            for k, t in enumerate(th):
                lines.append((t, "-", colour, f"{r['label']} (length/chord, median {c:.2f})" if k == 0 else None))
        else:
            lines.append((th, "--" if r["method"] == "direct" else "-", colour, f"{r['label']} (length/chord {c:.2f})"))
    for label, th in extra:
        lines.append((np.asarray(th, np.float64), ":", "0.45", label))
    for ax, (view, title, pcname) in zip(axes[0], views):
        pts = view.project(theta, 2)
        for i, m in enumerate(motions):
            sel = [j for j, x in enumerate(labels) if x == m]
            ax.scatter(pts[sel, 0], pts[sel, 1], s=30, color=mc(i % 10), label=m, alpha=0.55, zorder=1)
        for th, style, colour, lab in lines:
            xy = view.project(th, 2)
            ax.plot(xy[:, 0], xy[:, 1], style, color=colour, marker="o", ms=2.2, lw=1.1, label=lab, zorder=2)
        ax.set_xlabel(f"{pcname}1 ({100 * view.explained_variance_ratio[0]:.0f} %)")
        ax.set_ylabel(f"{pcname}2 ({100 * view.explained_variance_ratio[1]:.0f} %)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.25)
        if view is local:  # the walks' own plane: the other motions project far off, the view stays on the walks
            lo, hi = pts[near].min(0), pts[near].max(0)
            pad = 0.15 * np.maximum(hi - lo, 1e-9)
            ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
            ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    handles, labs = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labs, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle("Paths between motions in 2-D PCAs of policy weights (cf. paper Figs. 16, 22)", fontsize=11)
    rows = (len(labs) + 2) // 3
    fig.tight_layout(rect=(0, min(0.6, 0.035 * rows), 1, 1))
    return fig, plots.save_figure(fig, name)


def fig14_video(model, a: str = "walk", b: str = "walk_fast", s_values=(0.0, 0.25, 0.5, 0.75, 1.0), seconds: float = 4.0,
                seed: int = 0, ddim_steps: int = 50, name: str = "fig14_slow_to_fast", strip_frames: int = 5) -> list[Path]:  # fmt: skip
    """``figures/<name>.mp4``: the character under the generated policy at each of ``s_values``
    side by side, from the same start, and a film strip ``figures/<name>.png``."""
    import matplotlib.pyplot as plt

    from pdlib.body import character
    from pdlib.config import figures_dir
    from pdlib.figures import plots
    from pdlib.sim import render

    mj = character.load_model("A")
    vids, labels = [], []
    for s in s_values:
        pol = condition_policy(model, a, b, s, seed=0, ddim_steps=ddim_steps)
        sim, _, fell = render.policy_rollout_qpos(pol, seconds, seed=seed)
        vids.append(render.render_qpos(mj, sim))
        labels.append(f"s = {s:g} ({pol.motion})" + (" - fell" if fell else ""))
    n = max(len(v) for v in vids)
    vids = [MO._pad(v, n) for v in vids]
    paths = [render.write_video(figures_dir() / f"{name}.mp4", render.side_by_side(*vids, labels=labels), fps=30)]
    idx = np.linspace(0, n - 1, strip_frames).astype(int)
    fig, axes = plt.subplots(len(vids), strip_frames, figsize=(1.4 * strip_frames, 2.0 * len(vids)), squeeze=False,
                             layout="constrained")  # fmt: skip
    H, W = vids[0].shape[1:3]
    crop = (slice(int(0.10 * H), int(0.97 * H)), slice(int(0.25 * W), int(0.75 * W)))
    for r, (vid, lab) in enumerate(zip(vids, labels)):
        for c, i in enumerate(idx):
            ax = axes[r, c]
            ax.imshow(vid[i][crop])
            ax.set_xticks([]), ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t = {i / 30:.1f} s", fontsize=8)
            if c == 0:
                ax.set_ylabel(lab, fontsize=6)
    fig.suptitle(f"Generated policies from {a} (s = 0) to {b} (s = 1) (cf. paper Figs. 14-15)", fontsize=9)
    paths.insert(0, plots.save_figure(fig, name))
    plt.close(fig)
    return paths


####################################################################################################
# The numbers and the registry's entry
####################################################################################################


def own_precision(model, ddim_steps: int = 50, seed: int = 0) -> list[dict]:
    """Does the model reproduce its set? Each training policy's condition sampled (DDIM seed
    ``seed`` + the policy's index among those sharing its condition, so that a condition shared
    by a motion's seeds is sampled once per seed), and the sample compared with the training
    policy nearest to it (``job``): their distance (``dist``) beside the distance from that policy
    to its nearest other training policy (``nearest_other``, the scale of the set), their ratio,
    and whether it is of the condition's motion (``same_motion``). ``asked``: the policy whose
    condition was sampled. Conditioned by policy, a good model gives ``job == asked``; by motion,
    its samples at a centre are several seeds of that motion, not one blend of them."""
    from pdlib.policyset.pca import motion_labels

    pd = MO._as_model(model)
    ts = pd.train_set
    cond = pd.cond_of(ts)
    labels = motion_labels(ts)
    ref = ts.theta.astype(np.float64)
    pair = np.linalg.norm(ref[:, None] - ref[None], axis=2)
    np.fill_diagonal(pair, np.inf)
    rank, seen = [], {}
    for c in cond:  # the how-manieth policy with this condition
        k = np.asarray(c, np.float32).tobytes()
        rank.append(seen.get(k, 0))
        seen[k] = rank[-1] + 1
    rows = []
    for r in sorted(set(rank)):
        idx = [i for i, x in enumerate(rank) if x == r]
        theta = pd.sample(cond[idx], ddim_steps=ddim_steps, seed=seed + r).astype(np.float64)
        for i, th in zip(idx, theta):
            d = np.linalg.norm(ref - th, axis=1)
            j = int(d.argmin())
            rows.append((i, dict(asked=ts.labels[i], job=ts.labels[j], motion=labels[i], same_motion=labels[j] == labels[i],
                                 dist=round(float(d[j]), 4), nearest_other=round(float(pair[j].min()), 4),
                                 ratio=round(float(d[j] / pair[j].min()), 4), seed=seed + r)))  # fmt: skip
    return [row for _, row in sorted(rows, key=lambda x: x[0])]


def own_summary(rep: dict) -> str:
    """One line of a report's :func:`own_precision` range (for the printout, the gallery and notebook 05)."""
    (d0, d1), (r0, r1) = rep["own_range"]["dist"], rep["own_range"]["ratio"]
    own = rep["own"]
    if all(r.get("asked", r["job"]) == r["job"] for r in own):
        return (f"at its {len(own)} training conditions: samples {d0:.2f}-{d1:.2f} from their policies "
                f"({100 * r0:.0f}-{100 * r1:.0f} % of the distance to the nearest other)")  # fmt: skip
    same = sum(bool(r.get("same_motion")) for r in own)
    motions = sorted({r["motion"] for r in own})
    distinct = sum(len({r["job"] for r in own if r["motion"] == m}) for m in motions)
    return (f"{len(own)} samples at its {len(motions)} motion centres (one per training seed): {same} nearest a policy "
            f"of their own motion, {d0:.2f}-{d1:.2f} from it ({100 * r0:.0f}-{100 * r1:.0f} % of that policy's distance "
            f"to its nearest other); {distinct} distinct training policies among them")  # fmt: skip


def report(results: list[dict], pca, own: list[dict] | None = None) -> dict:
    """Per path :func:`pdlib.figures.interpolation.path_summary` and :func:`curvature`, and the
    issue's check on :data:`TARGET`'s pair (condition path); ``own``: :func:`own_precision`'s rows,
    kept with their range (``own_range``: the smallest and largest ``dist`` and ``ratio``)."""
    rows = []
    for r in results:
        rows.append(dict(IP.path_summary(r), method=r["method"], pair=r["pair"], curvature=curvature(r, pca),
                         **({"seeds": r["seeds"]} if "seeds" in r else {}),
                         points=[{k: p[k] for k in ("s", "motion", "fall_rate", "forward_speed", "step_frequency", "dtw")}
                                 for p in r["points"]]))  # fmt: skip
    a, b = TARGET["pair"]
    cond = next((x for x in rows if x["method"] == "condition" and x["pair"] == [a, b]), None)
    direct = next((x for x in rows if x["method"] == "direct" and x["pair"] == [a, b]), None)
    check = dict(target=f"condition interpolation {a} -> {b}: <= {100 * TARGET['max_fall_rate']:.0f} % falls at every s "
                        f"and forward speed Spearman >= {TARGET['min_spearman']}", ok=None)  # fmt: skip
    if cond is not None:
        check.update(worst_fall_rate=cond["max_fall_rate"], worst_s=cond["worst_s"], spearman=cond["speed_spearman"],
                     ok=bool(cond["max_fall_rate"] <= TARGET["max_fall_rate"]
                             and cond["speed_spearman"] >= TARGET["min_spearman"]))  # fmt: skip
    each = [x for x in rows if x["method"] == "condition_seed" and x["pair"] == [a, b]]
    if each:  # the check is on the seeds pooled; each seed's path beside it
        check["seeds"] = [dict(seed=x["seeds"][0], worst_fall_rate=x["max_fall_rate"], worst_s=x["worst_s"],
                               spearman=x["speed_spearman"],
                               ok=bool(x["max_fall_rate"] <= TARGET["max_fall_rate"]
                                       and x["speed_spearman"] >= TARGET["min_spearman"])) for x in each]  # fmt: skip
    if direct is not None:
        check["direct"] = dict(worst_fall_rate=direct["max_fall_rate"], worst_s=direct["worst_s"])
    settings = results[0]["key"]["settings"] if results else None
    out = dict(settings=settings, paths=rows, check=check)
    if own:
        out["own"] = own
        out["own_range"] = {k: [min(r[k] for r in own), max(r[k] for r in own)] for k in ("dist", "ratio")}
    return out


def trained_on(model) -> str | None:
    """The one set a motion model's training policies came from (from their metadata), or None
    when the model does not say (a synthetic set, an older checkpoint) or names several."""
    sets = {m.get("set") for m in (MO._as_model(model).train_set.meta or [])} - {None}
    return sets.pop() if len(sets) == 1 else None


def make_fig13_16(profile: str, model=None, set_name: str | None = None) -> list[Path]:
    """Train (or load) the motion model, measure every path (cached in ``runs/interpolation``),
    draw Figs. 13-14 and 16, film Fig. 14 and write the report. ``model``: a motion model (or its
    checkpoint) to measure instead, e.g. a probe's (``tools/motion_model_paths.py``).
    ``set_name``: the motion set whose model it is (another arm, e.g. ``motions_fromwalk``): the
    model trained on it, its seed-0 policies as the direct paths' ends, its PCA for Fig. 16; the
    fine-tunings of the motion set's walk (:func:`ft_lines`) are drawn for the motion set alone.
    None: the set the given model was trained on (:func:`trained_on`), else the motion set; a set
    that is not the given model's is a ValueError."""
    import matplotlib.pyplot as plt

    from pdlib.config import atomic_path, figures_dir

    profile = get_profile(profile)
    if model is None:
        set_name = set_name or MOTION_SET
        model = motion_model(profile, set_name=set_name, out_dir=model_dir(profile, set_name))
    model = MO._as_model(model)
    own = trained_on(model)
    if set_name is None:
        set_name = own or MOTION_SET
    elif own is not None and own != set_name:
        raise ValueError(f"this motion model was trained on the set {own}, not {set_name}: pass set_name={own!r}")
    pairs = PAIRS[:1] if profile == "quick" else PAIRS
    res = paths(model, profile, pairs, set_name=set_name, cache=MO.runs_dir() / "interpolation")
    fig, png = IP.plot_paths([r for r in res if r["method"] != "condition_seed"], "fig13_14_interpolation")
    plt.close(fig)
    pca, ps, labels = set_pca(set_name)
    fig, png16 = fig16(res, pca, ps, labels, extra=ft_lines() if set_name == MOTION_SET else (),
                       set_title="the motion set" if set_name == MOTION_SET else set_name)  # fmt: skip
    plt.close(fig)
    rep = report(res, pca, own_precision(model))
    out = figures_dir() / REPORT
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(rep, indent=1))
    print(summary_lines(rep))
    vids = fig14_video(model, seconds=4.0 if profile == "full" else 1.0)
    return [png, png16, out, *vids]


def summary_lines(rep: dict) -> str:
    """The report as lines: each path's worst fall rate, speed and curvature, the model's
    precision on its set, and the issue's check."""
    lines = [f"{r['label']}: worst falls {100 * r['max_fall_rate']:.1f} % at s = {r['worst_s']:g}; speed "
             f"{r['speed_ends'][0]:.2f} -> {r['speed_ends'][1]:.2f} m/s (Spearman {r['speed_spearman']:.2f}); "
             f"length/chord in 2-D PCA {r['curvature']['pca2']['length_over_chord']:.2f}" for r in rep["paths"]]  # fmt: skip
    if "own_range" in rep:
        lines.append(own_summary(rep))
    word = {True: "met", False: "NOT met", None: "not checked"}[rep["check"]["ok"]]
    lines.append(f"{rep['check']['target']}: {word}" + _seeds_note(rep))
    return "\n".join(lines)


def _seeds_note(rep: dict) -> str:
    seeds = rep["check"].get("seeds")
    return f" (on the seeds pooled; {sum(x['ok'] for x in seeds)} of {len(seeds)} DDIM seeds meet it alone)" if seeds else ""


def measured_fig13_16() -> str:
    """The gallery's line, read from the report."""
    from pdlib.config import figures_dir

    path = figures_dir() / REPORT
    if not path.is_file():
        raise FileNotFoundError(f"{path.name} is not there yet: pdlib reproduce --only fig13_16")
    rep = json.loads(path.read_text())
    parts = [f"{r['label']}: worst {100 * r['max_fall_rate']:.0f} % at s = {r['worst_s']:g}, length/chord "
             f"{r['curvature']['pca2']['length_over_chord']:.2f}" for r in rep["paths"] if r["method"] != "condition_seed"]  # fmt: skip
    if "own_range" in rep:
        parts.append(own_summary(rep))
    return "; ".join(parts)
