"""Figure helpers shared by notebooks and ``pdlib reproduce``.

Every figure goes through :func:`save_figure`, which writes ``figures/<name>.png`` (the folder
from :func:`pdlib.config.figures_dir`), so names carry the paper's figure number
(``fig02_pipeline``, ``fig03_pca_clusters``) and nothing else decides where files land.
"""

from __future__ import annotations

from pathlib import Path

from pdlib.config import atomic_path, figures_dir


def save_figure(fig, name: str, dpi: int = 150) -> Path:
    """Save a matplotlib figure as ``figures/<name>.png`` and return the path.

    ``name`` is a bare file name such as ``"fig02_pipeline"`` (".png" is added if missing); a name
    with a folder in it is refused so every figure stays in one place.
    """
    if not name or Path(name).name != name:
        raise ValueError(f"figure name must be a bare file name like 'fig02_pipeline', got {name!r}")
    if not name.endswith(".png"):
        name += ".png"
    path = figures_dir() / name
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    return path


####################################################################################################
# Paper Figs. 8 and 11: distributions of the motion-quality metrics per policy kind
####################################################################################################

KIND_STYLE = {  # policy kind -> (label, colour)
    "generated": ("generated (DM)", "#e6862e"),
    "rl": ("RL-trained", "#3b75af"),
    "default": ("default (naive)", "#9a9a9a"),
    "nearest": ("nearest training body", "#59a14f"),
    "linear": ("linear regression", "#b07aa1"),
}
METRIC_LABELS = {"dtw": ("DTW", "cm", 100.0), "fmd": ("FMD", "", 1.0), "fall": ("fall rate", "%", 100.0)}


def _wilson(k: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson interval of a proportion k / n (fall rates near 0 % or 100 % stay inside [0, 1])."""
    if n == 0:
        return 0.0, 0.0
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * ((p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def metric_boxes(results: dict, metrics=("dtw", "fmd", "fall"), kinds=None, title: str | None = None,
                 figsize=None, stacked: bool = False, axes=None, legend: bool = True):  # fmt: skip
    """Box plots of DTW, FMD and fall rate per policy kind, one panel per metric (paper Figs. 8, 11).

    ``results``: ``{kind: {metric: (R,) per-rollout values}}`` for one test condition (as
    returned by :func:`pdlib.evaluation.evaluate.compare_policies`), or ``{condition: {kind: {...}}}`` for
    several (e.g. the A+X characters of Fig. 11), grouped along the x axis. DTW is drawn in
    centimetres, FMD as is. A per-rollout fall is 0 or 1, so its box would say nothing: the
    fall panel shows the fall rate in % as a bar with its 95 % Wilson interval and ``falls/R``.
    NaN values (e.g. FMD of a rollout shorter than a window) are left out. ``stacked``: one
    panel per row (paper Fig. 11's layout, for many conditions) instead of side by side.
    ``axes``: one matplotlib axis per metric to draw into (a larger figure's), instead of a new
    figure; ``legend``: draw the kinds' legend in the first panel. Returns the figure.
    """
    import matplotlib.pyplot as plt
    import numpy as np

    if not results:
        raise ValueError("metric_boxes needs at least one policy kind")
    first = next(iter(results.values()))
    nested = isinstance(next(iter(first.values())), dict)
    groups = results if nested else {"": results}
    kinds = list(kinds) if kinds is not None else list(dict.fromkeys(k for g in groups.values() for k in g))
    nk = len(kinds)
    own_axes = axes is None
    if axes is not None:
        axes = list(axes)
        if len(axes) != len(metrics):
            raise ValueError(f"axes: give one axis per metric ({len(metrics)}), got {len(axes)}")
        fig = axes[0].figure
    elif stacked:
        fig, axes = plt.subplots(len(metrics), 1, figsize=figsize or (max(6.0, 0.35 * nk * len(groups) + 2), 2.6 * len(metrics)),
                                 squeeze=False)  # fmt: skip
        axes = axes[:, 0]
    else:
        fig, axes = plt.subplots(1, len(metrics), figsize=figsize or (4.2 * len(metrics), 3.6), squeeze=False)
        axes = axes[0]
    width = 0.8 / nk
    for ax, metric in zip(axes, metrics):
        name, unit, scale = METRIC_LABELS.get(metric, (metric, "", 1.0))
        for gi, (cond, group) in enumerate(groups.items()):
            for ki, kind in enumerate(kinds):
                if kind not in group or metric not in group[kind]:
                    continue
                label, colour = KIND_STYLE.get(kind, (kind, f"C{ki}"))
                x = gi + (ki - (nk - 1) / 2) * width
                v = np.asarray(group[kind][metric], dtype=float).reshape(-1)
                v = v[np.isfinite(v)]
                if metric == "fall":
                    lo, hi = _wilson(v.sum(), len(v))
                    rate = v.mean() if len(v) else 0.0
                    ax.bar(x, scale * rate, width * 0.9, color=colour, label=label if gi == 0 else None)
                    ax.errorbar(x, scale * rate, yerr=[[scale * (rate - lo)], [scale * (hi - rate)]], color="k",
                                capsize=3, lw=1)  # fmt: skip
                    ax.text(x, scale * hi, f"{int(v.sum())}/{len(v)}", ha="center", va="bottom", fontsize=7)
                elif len(v):
                    bp = ax.boxplot(scale * v, positions=[x], widths=width * 0.8, patch_artist=True,
                                    showfliers=True, flierprops={"markersize": 2})  # fmt: skip
                    for patch in bp["boxes"]:
                        patch.set(facecolor=colour, alpha=0.85)
                    for med in bp["medians"]:
                        med.set(color="k")
                    if gi == 0:
                        ax.plot([], [], "s", color=colour, label=label)  # legend handle
        ax.set_xticks(range(len(groups)), list(groups) if nested else [""] * len(groups))
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_ylabel(f"{name} ({unit})" if unit else name)
        ax.set_title(name)
        if metric == "fall":
            ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    if legend:
        axes[0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    if not own_axes:
        return fig
    fig.tight_layout()
    return fig


def quality_curve(rows_by_run: dict, title: str = "walk from the T-pose CNP", target: tuple | None = (0.10, 0.10)):
    """Fall rate and tracking error against training wall time, one line per run.

    ``rows_by_run``: ``{label: [{"wall_s", "fall_rate", "tracking_error"}, ...]}`` as returned
    by :func:`pdlib.evaluation.evaluate.snapshot_curve`; ``target``: (metres, fall rate) drawn dashed, or None.
    """
    import matplotlib.pyplot as plt

    legend_rows = (len(rows_by_run) + 2) // 2
    height = 3.2 + 0.2 * legend_rows
    fig, ax = plt.subplots(1, 2, figsize=(11, height))
    colours = plt.get_cmap("tab10" if len(rows_by_run) <= 10 else "tab20").colors  # no colour twice (up to 20 runs)
    for (label, rows), c in zip(rows_by_run.items(), colours * 2):
        t = [r["wall_s"] / 60 for r in rows]
        ax[0].plot(t, [r["tracking_error"] for r in rows], "o-", color=c, label=label)
        ax[1].plot(t, [r["fall_rate"] for r in rows], "o-", color=c)
    if target is not None:
        ax[0].axhline(target[0], color="0.5", ls="--", lw=1, label=f"target: {target[0]:.2f} m, {100 * target[1]:g} % falls")
        ax[1].axhline(target[1], color="0.5", ls="--", lw=1)
    ax[0].set_ylabel("tracking error (m)")
    ax[1].set_ylabel("fall rate (10-s rollouts)")
    for a in ax:
        a.set_xlabel("training wall time (min)")
    # one legend under both panels, so no curve is hidden behind it
    fig.legend(loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=(0.6 + 0.2 * legend_rows) / height, top=1 - 0.45 / height, wspace=0.25)
    fig.suptitle(title)
    return fig


def morphology_panels(morphs: dict, height: int = 420, width: int = 220, azimuth: float = 150.0) -> dict:
    """``{key: image (H, W, 3)}``: each character in its zero pose, same camera, same scale."""
    import mujoco

    from pdlib.body import character
    from pdlib.sim import render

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
