"""``pdlib reproduce``: regenerate the figures in ``figures/`` from code.

Each entry of :data:`FIGURES` is a function ``(profile) -> list[Path]``. The ``quick`` profile
runs the same code with smaller budgets (shorter videos); the ``full`` profile makes what is
committed in ``figures/``. Set ``PDLIB_FIGURES`` to write elsewhere.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from pdlib.config import figures_dir, get_profile

####################################################################################################
# Fig. 9: the ten characters
####################################################################################################


def morphology_panels(morphs: dict, height: int = 420, width: int = 220, azimuth: float = 150.0) -> dict:
    """``{key: image (H, W, 3)}``: each character in its zero pose, same camera, same scale."""
    import mujoco

    from pdlib import character, render

    out = {}
    for key, morph in morphs.items():
        model = character.load_model(morph)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        r = render.make_renderer(model, height, width)
        cam = render.free_camera(lookat=(0.0, 0.0, 1.0), distance=3.6, azimuth=azimuth, elevation=-4.0)
        out[key] = r.render(data, cam)
        r.close()
    return out


def fig09_morphologies(profile: str) -> list[Path]:
    """Paper Fig. 9: the default humanoid (A) and nine caricatures (B-J), side by side."""
    import matplotlib.pyplot as plt

    from pdlib import character, plots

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
    from pdlib import character, motion, render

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
    from pdlib import render

    seconds = 4.0 if profile == "full" else 1.0
    paths = []
    for name in ("walk", "dance_a"):
        frames = clip_video(name, seconds=seconds)
        paths.append(render.write_video(figures_dir() / f"clip_{name}.mp4", frames, fps=30))
    return paths


def policy_videos(profile: str) -> list[Path]:
    """``figures/walk_policies_A_D.mp4``: the shipped walk on A, its fine-tune to D (CNP = walk on
    A), and the walk-on-A policy run unchanged on D (the naive baseline of paper Fig. 10)."""
    from pdlib import character, render
    from pdlib import policy as P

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
# Registry
####################################################################################################

def _metric_figures() -> dict:
    from pdlib import metrics_figures

    return metrics_figures.FIGURES


FIGURES: dict[str, Callable[[str], list[Path]]] = {
    "fig09": fig09_morphologies,
    "clip_videos": clip_videos,
    "fig06": lambda profile: _metric_figures()["fig06"](profile),
    "fig07": lambda profile: _metric_figures()["fig07"](profile),
    "policy_videos": policy_videos,
}


def run(profile: str | None = None, only: list[str] | None = None) -> list[Path]:
    """Make the figures ``only`` (default: all) in ``profile``; print each path and its time."""
    profile = get_profile(profile)
    names = list(FIGURES) if not only else only
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}: choose from {list(FIGURES)}")
    made = []
    for n in names:
        t0 = time.perf_counter()
        paths = FIGURES[n](profile)
        for p in paths:
            print(f"[{profile}] {n}: wrote {p} ({time.perf_counter() - t0:.1f} s)", flush=True)
        made += paths
    return made
