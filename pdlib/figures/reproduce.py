"""``pdlib reproduce``: regenerate the figures in ``figures/`` from code.

Each entry of :data:`FIGURES` is a function ``(profile) -> list[Path]``. The ``quick`` profile
runs the same code with smaller budgets (shorter videos); the ``full`` profile makes what is
committed in ``figures/``. Set ``PDLIB_FIGURES`` to write elsewhere.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from pdlib.config import figures_dir, get_profile, profile_scope
from pdlib.figures.plots import morphology_panels

####################################################################################################
# Fig. 9: the ten characters
####################################################################################################


def fig09_morphologies(profile: str) -> list[Path]:
    """Paper Fig. 9: the default humanoid (A) and nine caricatures (B-J), side by side."""
    import matplotlib.pyplot as plt

    from pdlib.body import character
    from pdlib.figures import plots

    panels = morphology_panels(character.PRESETS)
    fig, axes = plt.subplots(1, len(panels), figsize=(2.0 * len(panels), 4.4))
    for ax, (key, img) in zip(axes, panels.items()):
        m = character.PRESETS[key]
        ax.imshow(img)
        ax.set_title(f"{key}: {character.PRESET_NOTES[key]}\n{m.height:.2f} m, {character.total_mass(m):.0f} kg",
                     fontsize=9)  # fmt: skip
        ax.axis("off")
    fig.suptitle("The default humanoid (A) and nine caricatures (B-J) -- cf. paper Fig. 9", fontsize=11)
    path = plots.save_figure(fig, "fig09_morphologies")
    plt.close(fig)
    return [path]


####################################################################################################
# Kinematic replays of clips on several characters
####################################################################################################

VIDEO_MORPHS = ("A", "B", "D")  # the reference, big head, long legs


def clip_video(clip_name: str, morphs=VIDEO_MORPHS, seconds: float = 4.0, fps: float = 30.0) -> np.ndarray:
    """Frames of ``clip_name`` retargeted to each of ``morphs`` and replayed, side by side."""
    from pdlib.body import character, motion
    from pdlib.sim import render

    clip = motion.load_clip(clip_name)
    times = np.arange(0.0, seconds, 1.0 / fps)
    videos, labels = [], []
    for key in morphs:
        morph = character.get_morphology(key)
        qpos = motion.retarget(clip, morph).sample(times)
        videos.append(render.render_qpos(character.load_model(morph), qpos))
        labels.append(f"{clip_name} on {key} ({character.PRESET_NOTES.get(key, '')})")
    return render.side_by_side(*videos, labels=labels)


def clip_videos(profile: str) -> list[Path]:
    """``figures/clip_<name>.mp4``: walk and dance_a on A and two caricatures (kinematic)."""
    from pdlib.sim import render

    seconds = 4.0 if profile == "full" else 1.0
    paths = []
    for name in ("walk", "dance_a"):
        frames = clip_video(name, seconds=seconds)
        paths.append(render.write_video(figures_dir() / f"clip_{name}.mp4", frames, fps=30))
    return paths


def policy_videos(profile: str) -> list[Path]:
    """``figures/walk_policies_A_D.mp4``: the walk on A (``base/walk``, from the T-pose CNP), its
    fine-tune to D (CNP = that walk), and the walk-on-A policy run unchanged on D (the naive
    baseline of paper Fig. 10)."""
    from pdlib.body import character
    from pdlib.sim import render
    from pdlib.rl import policy as P

    seconds = 4.0 if profile == "full" else 1.0
    walk, walk_d = P.load(P.resolve("base/walk")), P.load(P.resolve("base/walk_D"))
    runs = [(walk, "A", "walk on A (policy)"), (walk_d, "D", "D: fine-tuned, CNP = walk on A"),
            (walk, "D", "D: the walk-on-A policy as is")]  # fmt: skip
    videos, labels = [], []
    for pol, morph, text in runs:
        sim, _, fell = render.policy_rollout_qpos(pol, seconds, seed=0, morph=morph)
        videos.append(render.render_qpos(character.load_model(morph), sim))
        labels.append(text + (" - fell" if fell else ""))
    frames = render.side_by_side(*videos, labels=labels)
    return [render.write_video(figures_dir() / "walk_policies_A_D.mp4", frames, fps=30)]


####################################################################################################
# Training: quality against wall time, and Fig. 4 (compact vs big)
####################################################################################################

CURVES_FILE = "walk.curves.json"
"""curves of the walk runs, ``{label: rows of pdlib.evaluation.evaluate.snapshot_curve}``, made by
``pdlib curve runs/<run> --into pdlib/data/policies/base/walk.curves.json --label <label>``"""


def load_curves(name: str = CURVES_FILE) -> dict:
    import json

    from pdlib.rl import policy as P

    return json.loads((P.shipped_policies_dir() / "base" / name).read_text())


def _curves_figure(curves_file: str, figure_name: str, title: str, target) -> list[Path]:
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    fig = plots.quality_curve(load_curves(curves_file), title=title, target=target)
    path = plots.save_figure(fig, figure_name)
    plt.close(fig)
    return [path]


def training_curves(profile: str) -> list[Path]:
    """``figures/walk_quality_vs_wall.png``: fall rate and tracking error of the walk runs'
    snapshots (64 rollouts of 10 s each) against training wall time on the 2-core machine."""
    return _curves_figure(CURVES_FILE, "walk_quality_vs_wall", "walk on A: quality against training wall time (2 cores)",
                          target=(0.10, 0.10))  # fmt: skip


HARD_CURVES_FILE = "hard_motions.curves.json"
"""curves of the dance_a and cartwheel runs (the shipped files are their best attempts), made as ``CURVES_FILE``"""


def hard_motion_curves(profile: str) -> list[Path]:
    """``figures/dance_cartwheel_quality_vs_wall.png``: the dance_a and cartwheel runs from the
    T-pose CNP, as the walk's curves (the cartwheel's early low fall rates come with 0.5 m of
    error, a crouch on hands and feet; the shipped lineage ends it with ``max_trunk_drop``; see README)."""
    return _curves_figure(HARD_CURVES_FILE, "dance_cartwheel_quality_vs_wall",
                          "dance_a and cartwheel from the T-pose CNP: quality against wall time (2 cores)", target=None)


def hard_motion_videos(profile: str) -> list[Path]:
    """``figures/policy_<motion>.mp4``: the shipped dance_a and cartwheel policies (left) beside
    their clips (right), from the same start frame, so that one sees how far from the clip they
    are (the README's numbers: dance_a is the best attempt so far, the cartwheel imitates its clip)."""
    from pdlib.sim import render
    from pdlib.rl import policy as P

    seconds = 5.0 if profile == "full" else 1.0
    paths = []
    for name in ("dance_a", "cartwheel"):
        frames = render.policy_video(P.load(P.resolve(f"base/{name}")), seconds, seed=0)
        paths.append(render.write_video(figures_dir() / f"policy_{name}.mp4", frames, fps=30))
    return paths


def _eval_line(pol) -> str:
    ev = next(iter(pol.meta.get("metrics", {}).values()), None)
    mins = pol.meta["wall_s"] / 60
    txt = f"{pol.actor.num_params():,} numbers, {mins:.0f} min, {pol.meta['samples'] / 1e6:.1f}M samples"
    if ev:
        txt += f"\n{100 * ev['fall_rate']:.1f} % falls, {100 * ev['tracking_error']:.1f} cm error ({ev['rollouts']} rollouts)"
    return txt


def fig04_compact_vs_big(profile: str) -> list[Path]:
    """Paper Fig. 4: the compact policy (128-32, ~34k numbers) and the big one (1024-512 with
    input standardisation, ~770k) trained on the same clip (walk on A, tracking reward, from
    scratch), filmed from the same start frame: ``figures/fig04_compact_vs_big.png`` (a film
    strip and the quality curves) and ``figures/fig04_compact_vs_big.mp4``."""
    import matplotlib.pyplot as plt

    from pdlib.body import character
    from pdlib.figures import plots
    from pdlib.sim import render
    from pdlib.rl import policy as P

    seconds = 4.0 if profile == "full" else 1.0
    model = character.load_model("A")
    pols = {"compact": P.load(P.resolve("base/walk_scratch")), "big": P.load(P.resolve("base/walk_big"))}
    videos, labels = [], []
    for key, pol in pols.items():  # the same seed: the same start frame, so the same reference
        sim, ref, fell = render.policy_rollout_qpos(pol, seconds, seed=0)
        videos.append(render.render_qpos(model, sim))
        labels.append(f"{key}: {pol.actor.num_params():,} numbers" + (" - fell" if fell else ""))
    n = min(len(v) for v in videos)
    videos = [render.render_qpos(model, ref[:n])] + [v[:n] for v in videos]
    labels = ["reference (kinematic)"] + labels
    paths = [render.write_video(figures_dir() / "fig04_compact_vs_big.mp4", render.side_by_side(*videos, labels=labels), fps=30)]

    k = 5
    idx = np.linspace(0, n - 1, k).astype(int)
    H, W = videos[0].shape[1:3]
    crop = (slice(int(0.12 * H), int(0.95 * H)), slice(int(0.28 * W), int(0.72 * W)))  # the tracked character
    fig = plt.figure(figsize=(1.55 * k + 5.0, 7.4))
    gs = fig.add_gridspec(3, k + 2, width_ratios=[1] * k + [0.5, 3.2], wspace=0.05, hspace=0.12)
    rows = [("reference", None)] + list(pols.items())
    for r, ((key, pol), vid) in enumerate(zip(rows, videos)):
        for c, i in enumerate(idx):
            ax = fig.add_subplot(gs[r, c])
            ax.imshow(vid[i][crop])
            ax.set_xticks([]), ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t = {i / 30:.1f} s", fontsize=9)
            if c == 0:
                ax.set_ylabel(key if pol is None else f"{key} ({pol.actor.num_params():,})", fontsize=9)
    caption = "   |   ".join(f"{key}: {_eval_line(pol)}".replace("\n", ", ") for key, pol in pols.items())
    fig.text(0.5, 0.015, caption, ha="center", fontsize=8)
    curves = load_curves()
    ax_e = fig.add_subplot(gs[0:2, k + 1])
    ax_f = fig.add_subplot(gs[2, k + 1])
    for label, rows_ in curves.items():
        if "from scratch" not in label or "AMP" in label:
            continue
        t = [x["wall_s"] / 60 for x in rows_]
        ax_e.plot(t, [x["tracking_error"] for x in rows_], "o-", label=label)
        ax_f.plot(t, [x["fall_rate"] for x in rows_], "o-", label=label)
    ax_e.set_ylabel("tracking error (m)"), ax_f.set_ylabel("fall rate"), ax_f.set_xlabel("training wall time (min)")
    ax_e.legend(fontsize=7)
    red = P.reduction(pols["compact"].actor, pols["big"].actor)
    fig.suptitle(f"Compact vs big policy on the walk clip, same start frame (cf. paper Fig. 4): {100 * red:.1f} % fewer numbers",
                 fontsize=11)  # fmt: skip
    paths.insert(0, plots.save_figure(fig, "fig04_compact_vs_big"))
    plt.close(fig)
    return paths


####################################################################################################
# Fig. 2: the pipeline, drawn from the real model's shapes
####################################################################################################


def fig02_pipeline(profile: str) -> list[Path]:
    """Paper Fig. 2: the DiT's input tokens, blocks and per-layer decoders, drawn from the real
    ``small`` model (the compact policy's layout, 10 body scalars); the same in both profiles."""
    import matplotlib.pyplot as plt

    from pdlib.figures import dm_figures, plots
    from pdlib.diffusion.dit import build_dit

    fig = dm_figures.draw_pipeline(build_dit("small", cond_dim=10))
    path = plots.save_figure(fig, "fig02_pipeline")
    plt.close(fig)
    return [path]


####################################################################################################
# Registry and gallery
####################################################################################################


def _metrics(name: str) -> dict:
    from pdlib.rl import policy as P

    pol = P.load(P.resolve(name))
    ev = pol.meta.get("metrics", {}).get("eval_256x10s_seed0", {})
    return dict(ev, wall_min=pol.meta.get("wall_s", 0) / 60, samples_m=pol.meta.get("samples", 0) / 1e6)


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _measured_fig04() -> str:
    a, b = _metrics("base/walk_scratch"), _metrics("base/walk_big")
    return (f"compact (walk_scratch): {_pct(a.get('fall_rate'))} falls, {a.get('tracking_error', float('nan')):.3f} m "
            f"after {a['wall_min']:.0f} min; big (walk_big): {_pct(b.get('fall_rate'))} falls, "
            f"{b.get('tracking_error', float('nan')):.3f} m after {b['wall_min']:.0f} min (256 rollouts, stored in the files)")


def _measured_walk() -> str:
    w, d = _metrics("base/walk"), _metrics("base/walk_D")
    return (f"base/walk: {_pct(w.get('fall_rate'))} falls, {w.get('tracking_error', float('nan')):.3f} m, "
            f"{w['samples_m']:.1f}M samples in {w['wall_min']:.0f} min; base/walk_D: {_pct(d.get('fall_rate'))} falls "
            f"after {d['wall_min']:.0f} min of fine-tuning from base/walk")


def _measured_hard() -> str:
    a, c = _metrics("base/dance_a"), _metrics("base/cartwheel")
    return (f"dance_a: {_pct(a.get('fall_rate'))} falls, {a.get('tracking_error', float('nan')):.2f} m (best attempt); "
            f"cartwheel: {_pct(c.get('fall_rate'))} falls, {c.get('tracking_error', float('nan')):.2f} m "
            "(both under the previous observations)")


@dataclass(frozen=True)
class Figure:
    """One entry of the figure registry: what makes it and what the gallery says about it."""

    make: Callable[[str], list[Path]]
    """``(profile) -> written paths``"""
    paper: str
    """the paper figure it recreates (``"Fig. 9"``), or ``""`` for our own"""
    claim: str
    """the paper's claim (or the figure's purpose) in one line"""
    differs: str = ""
    """what differs from the paper, and why"""
    measured: Callable[[], str] | None = None
    """a line of numbers read from the shipped files when the figure is made (kept in
    :data:`MEASURED_FILE`, so that the gallery shows the numbers of the run that drew the picture)"""
    waits_for: Callable[[str], str | None] | None = None
    """``(profile) -> None`` when the data it needs are there, else why not and the command that
    makes them (a set not built yet): ``pdlib reproduce`` then skips it and says so"""

    def missing(self, profile: str) -> str | None:
        return self.waits_for(profile) if self.waits_for is not None else None


def waits_for_set(set_name: str, quick_needs: dict | int = 1):
    """A :attr:`Figure.waits_for` for a figure made from ``set_name``: the full profile needs every
    job of the set; the quick one ``quick_needs`` jobs (a number) or that many per motion (a dict)."""

    def check(profile: str) -> str | None:
        from pdlib.policyset.builder import built_jobs

        done, total, per_motion = built_jobs(set_name)
        if profile == "full":
            ok = done == total
        elif isinstance(quick_needs, dict):
            ok = all(per_motion.get(m, 0) >= k for m, k in quick_needs.items())
        else:
            ok = done >= quick_needs
        return None if ok else f"the set {set_name} has {done} of {total} policies built (pdlib set build {set_name})"

    return check


FIGURES: dict[str, Figure] = {
    "fig02": Figure(fig02_pipeline, "Fig. 2", "the DiT reads condition, timestep and layer tokens; per-token "
                    "decoders return the denoised weights", "drawn from the real small model, not the paper's 1.5B one"),
    "fig09": Figure(fig09_morphologies, "Fig. 9", "the default character and caricatures of it",
                    "the paper does not publish its nine bodies: B-J are ours"),
    "clip_videos": Figure(clip_videos, "", "the clips retargeted to other bodies, replayed kinematically"),
    "fig06": Figure(lambda p: _metric_figures().fig06_dtw(p), "Fig. 6", "DTW on cube point clouds",
                    "DeepMimic clips instead of LaFan1"),
    "fig07": Figure(lambda p: _metric_figures().fig07_fmd(p), "Fig. 7", "FMD between motion windows",
                    "our encoder is trained from scratch (no ImageNet weights here): FMD values are on its scale"),
    "policy_videos": Figure(policy_videos, "Fig. 10 (naive baseline)", "a policy run unchanged on another body falls; "
                            "a fine-tuned one does not", measured=_measured_walk),
    "training_curves": Figure(training_curves, "", "quality of the walk runs against training wall time"),
    "hard_motion_curves": Figure(hard_motion_curves, "", "dance_a and cartwheel against training wall time",
                                 measured=_measured_hard),
    "hard_motion_videos": Figure(hard_motion_videos, "", "the shipped dance_a and cartwheel beside their clips",
                                 measured=_measured_hard),
    "fig03": Figure(lambda p: _pca_figures().fig03_pca_clusters(p), "Fig. 3", "policies of one motion, trained "
                    "from the T-pose CNP with lambda 0.02, cluster in the first two principal components of theta",
                    "8 DeepMimic motions x 5 seeds instead of 12 LaFan1 motions; arms (a) random init, (b) no pull, "
                    "(d) a 10x pull, (e) the pull inside Adam, (f) a tenth of it, (g) (e) from the set's walk and (h) the whole motion set made as (g) beside once built; the quick profile (and the full one until the motion set is "
                    "built) draws a preview of shipped policies (its title says so)",
                    measured=lambda: _pca_figures().measured_line()),
    "fig05": Figure(lambda p: _pca_figures().fig05_explained_variance(p), "Fig. 5", "the first 12 principal "
                    "components hold 80 % of the variance of the motion set's theta",
                    "one curve per arm, each with the most any k components of it could hold (dashed: Ky Fan's "
                    "bound from its motions' means and within-motion spread); in the quick profile (and until the "
                    "motion set is built) a preview of shipped policies"),
    "cnp_distance": Figure(lambda p: _pca_figures().cnp_distance_figure(p), "", "the distance to the CNP during "
                           "training, from the runs' logs (arm (b), lambda 0, shows what the pull changes)"),
    "fig04": Figure(fig04_compact_vs_big, "Fig. 4", "a compact policy (95 % fewer numbers) imitates as well as AMP's",
                    "tracking reward instead of AMP, 25 min on 2 cores", measured=_measured_fig04),
    "fig10": Figure(lambda p: _morphology().make_fig10(p), "Fig. 10", "the default policy run on another body loses "
                    "the motion and falls; the generated policy keeps it", "walk instead of dance, on A+D and A+J"),
    "fig11": Figure(lambda p: _morphology().make_fig11(p), "Fig. 11", "on bodies never trained on, generated policies "
                    "walk about as well as RL-trained ones, where the default policy falls",
                    "walk instead of dance; 18 test bodies (midpoints A+X and A+3X); two more baselines (nearest "
                    "training body, linear regression); our FMD encoder's scale", measured=lambda: _morphology().measured_fig11()),
    "fig17": Figure(lambda p: _morphology().make_fig17(p), "Fig. 17", "where it fails: bodies far from every training "
                    "body", "walk instead of dance; five bodies outside the presets' hull, each with the naive, nearest-"
                    "body and linear baselines and its distance from the training bodies",
                    measured=lambda: _morphology().measured_fig17()),
    "fig12": Figure(lambda p: _terrain().make_fig12(p), "Fig. 12", "with 12 terrain policies added to the set, "
                    "generated policies for unseen bodies on unseen terrains fall less often than the bodies' RL policies "
                    "trained on flat ground (paper: in 63.73 % of combinations, by 9.24 points)",
                    "walk instead of Military; 6 unseen terrains x 18 test bodies; the body-only model and a linear "
                    "regression beside", measured=lambda: _terrain().measured_fig12(),
                    waits_for=waits_for_set("walk_terrain")),
    "fig13_16": Figure(lambda p: _motion_model().make_fig13_16(p), "Figs. 13-16", "a model conditioned on 12 principal "
                       "components generates policies between neighbouring motion clusters, where direct interpolation "
                       "breaks; its path through PCA space bends", "eight DeepMimic motion types x 5 seeds; falls, speed, "
                       "cadence and DTW against s instead of pictures", measured=lambda: _motion_model().measured_fig13_16(),
                       waits_for=waits_for_set("motions", {"walk": 2, "walk_fast": 2})),
    "fig22_23": Figure(lambda p: _interpolation().make_fig22_23(p), "Figs. 22-23", "when the fast walk is fine-tuned "
                       "with the walk as its CNP, direct interpolation between the two works at every s",
                       "fall rate, speed, cadence and DTW against s instead of pictures; beside them a fast walk "
                       "trained apart from the walk (the motion set's, from the same T-pose CNP), where "
                       "interpolation breaks", measured=lambda: _interpolation().measured_fig22_23()),
}  # fmt: skip
"""Every figure any notebook or ``pdlib reproduce`` makes: notebooks call these entries too."""


def _pca_figures():
    from pdlib.figures import pca_figures

    return pca_figures


def _metric_figures():
    from pdlib.figures import metrics_figures

    return metrics_figures


def _morphology():
    from pdlib.figures import morphology

    return morphology


def _interpolation():
    from pdlib.figures import interpolation

    return interpolation


def _terrain():
    from pdlib.figures import terrain

    return terrain


def _motion_model():
    from pdlib.figures import motion_model

    return motion_model


def make(name: str, profile: str | None = None) -> list[Path]:
    """Make one registered figure (what notebooks call); returns the paths written."""
    if name not in FIGURES:
        raise ValueError(f"unknown figure {name!r}: choose from {list(FIGURES)}")
    with profile_scope(get_profile(profile)) as p:  # figures_dir(): quick output apart from figures/
        why = FIGURES[name].missing(p)
        if why:
            raise FileNotFoundError(f"{name} cannot be made yet: {why}")
        paths = FIGURES[name].make(p)
        record_measured(name)
        return paths


MEASURED_FILE = "measured.json"
"""``{figure: its Measured line}`` beside the figures, written when a figure is made (by
``pdlib reproduce`` or a notebook's :func:`make`): the gallery reads it, so that a figure's numbers
are those of the run that drew it, not of data that changed since (a set built further)"""


def record_measured(name: str) -> str | None:
    """Compute figure ``name``'s Measured line now and keep it in :data:`MEASURED_FILE` of
    :func:`figures_dir`; returns it (None if the figure has none)."""
    import json

    from pdlib.config import atomic_path

    f = FIGURES[name]
    if f.measured is None:
        return None
    try:
        line = f.measured()
    except (FileNotFoundError, KeyError, ValueError) as e:
        line = f"not available ({e})"
    path = figures_dir() / MEASURED_FILE
    rec = _measured_lines()  # one reader: a corrupt file is the same one-line error here
    rec[name] = line
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(rec, indent=1, sort_keys=True) + "\n")
    return line


def _measured_lines() -> dict[str, str]:
    import json

    path = figures_dir() / MEASURED_FILE
    try:
        return json.loads(path.read_text()) if path.is_file() else {}
    except ValueError as e:
        raise ValueError(f"{path} is not valid JSON ({e}): restore it (git checkout {path}) or delete it and "
                         "remake the figures") from None  # fmt: skip


def write_gallery(made: dict[str, list[Path]] | None = None) -> Path:
    """``figures/README.md``: per registered figure, its picture (or video link), the paper's
    claim, what we measured (the line recorded when the figure was made, :data:`MEASURED_FILE`)
    and what differs."""
    out = figures_dir()
    recorded = _measured_lines()
    lines = ["# Figure gallery", "",
             "Made by `pdlib reproduce` (this file too). Per figure: the picture, the paper's claim, what we",
             "measured (read from the shipped files when the figure was made; `measured.json`) and what differs.", ""]  # fmt: skip
    for name, f in FIGURES.items():
        files = sorted(p.name for p in (made or {}).get(name, [])) or sorted(
            q.name for q in out.glob("*") if q.suffix in (".png", ".mp4") and _belongs(name, q.name))  # fmt: skip
        title = f"{f.paper}: " if f.paper else ""
        lines += [f"## {title}{f.claim}", "", f"`pdlib reproduce --only {name}`", ""]
        for fn in files:
            lines.append(f"![{fn}]({fn})" if fn.endswith(".png") else f"[{fn}]({fn}) (video)")
        if files:
            lines.append("")
        if name in recorded:
            lines += [f"**Measured:** {recorded[name]}", ""]
        elif f.measured is not None:
            lines += ["**Measured:** not recorded yet (`pdlib reproduce --only " + name + "` records it)", ""]
        if f.differs:
            lines += [f"**Differs from the paper:** {f.differs}", ""]
    path = out / "README.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


_PREFIX = {"fig02": "fig02_", "fig09": "fig09_", "clip_videos": "clip_", "fig06": "fig06_", "fig07": "fig07_",
           "policy_videos": "walk_policies_", "training_curves": "walk_quality", "hard_motion_curves": "dance_cartwheel",
           "hard_motion_videos": "policy_", "fig04": "fig04_", "fig03": "fig03_", "fig05": "fig05_",
           "cnp_distance": "cnp_distance", "fig10": "fig10_", "fig11": "fig11_", "fig12": "fig12_", "fig17": "fig17_",
           "fig13_16": ("fig13_14", "fig14_", "fig16_"), "fig22_23": "fig22_23"}  # fmt: skip


def _belongs(name: str, filename: str) -> bool:
    prefix = _PREFIX.get(name, name)
    return filename.startswith(prefix if isinstance(prefix, tuple) else (prefix,))


def run(profile: str | None = None, only: list[str] | None = None) -> list[Path]:
    """Make the figures ``only`` (default: all) in ``profile``; print each path and its time;
    then rewrite the gallery ``figures/README.md``."""
    profile = get_profile(profile)
    names = list(FIGURES) if not only else only
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}: choose from {list(FIGURES)}")
    with profile_scope(profile):  # figures_dir(): quick output apart from the committed figures/
        return _run(profile, names, only)


def _run(profile: str, names: list[str], only) -> list[Path]:
    made, by_name = [], {}
    t_all = time.perf_counter()
    for n in names:
        t0 = time.perf_counter()
        why = FIGURES[n].missing(profile)
        if why:
            print(f"[{profile}] {n}: skipped: {why}", flush=True)
            continue
        paths = FIGURES[n].make(profile)
        record_measured(n)
        for p in paths:
            print(f"[{profile}] {n}: wrote {p} ({time.perf_counter() - t0:.1f} s)", flush=True)
        made += paths
        by_name[n] = paths
    g = write_gallery(by_name if not only else None)
    print(f"[{profile}] gallery: wrote {g}; {len(made)} files in {time.perf_counter() - t_all:.1f} s", flush=True)
    return made
