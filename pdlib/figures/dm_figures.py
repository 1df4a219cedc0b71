"""Figures of the diffusion model: Fig. 2's pipeline from real shapes, tokens, curves, denoising.

Each function takes library objects (a :class:`pdlib.diffusion.dit.DiT`, a training history, a sampling
trajectory) and returns a matplotlib figure; saving is left to :func:`pdlib.figures.plots.save_figure`.
"""

from __future__ import annotations

import numpy as np

####################################################################################################
# Tokens
####################################################################################################

_KIND_COLOUR = {"cond": "#e6a23c", "time": "#67c23a", "layer": "#409eff"}


def plot_token_sizes(model):
    """Bar chart (log scale) of how many numbers each token of the DiT's sequence holds."""
    import matplotlib.pyplot as plt

    rows = model.describe()
    fig, ax = plt.subplots(figsize=(max(6.0, 0.38 * len(rows) + 2), 3.4))
    x = np.arange(len(rows))
    ax.bar(x, [r["size"] for r in rows], color=[_KIND_COLOUR[r["kind"]] for r in rows])
    for xi, r in zip(x, rows):
        if r["kind"] == "layer":
            ax.text(xi, r["size"] * 1.15, f"{r['size']:,}", ha="center", va="bottom", fontsize=7, rotation=90)
    ax.set_yscale("log")
    ax.set_xticks(x, [r["name"] for r in rows], rotation=70, fontsize=7)
    ax.set_ylabel("numbers in the token")
    ax.set_title(f"{len(rows)} tokens, each linearly encoded to width {model.cfg.width}")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in _KIND_COLOUR.values()]
    ax.legend(handles, ["condition scalar", "timestep (sinusoidal)", "weight / bias"], fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


####################################################################################################
# Fig. 2: the pipeline
####################################################################################################


def draw_pipeline(model, batch: int = 64):
    """Paper Fig. 2 (bottom right) drawn from ``model``'s real shapes.

    Left to right: the generated content ``x = [cond | theta_t]``, one token per condition scalar,
    weight matrix and bias vector (plus the timestep), the per-token linear encoders, the
    transformer, the per-token decoders ending in tanh, and the DDIM loop that refreshes the
    condition part at every step.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    rows = model.describe()
    layer_rows = [r for r in rows if r["kind"] == "layer"]
    cond_rows = [r for r in rows if r["kind"] == "cond"]
    cfg = model.cfg
    shown = []  # condense many condition tokens into one row
    if cond_rows:
        shown.append(dict(kind="cond", label=f"cond: {len(cond_rows)} token(s) of {cond_rows[0]['size']} scalar(s)"))
    shown.append(dict(kind="time", label=f"t: sinusoidal {cfg.time_freq_dim}"))
    shapes = {n: s for n, s in model.layout}
    for r in layer_rows:
        shp = shapes.get(r["name"].split("[")[0], (r["size"],))
        shp_txt = "x".join(map(str, shp))
        shown.append(dict(kind="layer", label=f"{r['name']}  ({shp_txt}) = {r['size']:,}", size=r["size"]))

    n = len(shown)
    h = max(4.0, 0.45 * n + 2.0)
    fig, ax = plt.subplots(figsize=(13, h))
    ax.set_xlim(0, 13)
    ax.set_ylim(-1.4, n + 0.8)
    ax.axis("off")

    def box(x, y, w, hh, text, colour, fs=8):
        ax.add_patch(FancyBboxPatch((x, y), w, hh, boxstyle="round,pad=0.02", fc=colour, ec="k", lw=0.8, alpha=0.9))
        ax.text(x + w / 2, y + hh / 2, text, ha="center", va="center", fontsize=fs)

    def arrow(x0, y0, x1, y1, **kw):
        ax.add_patch(FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=10, lw=0.9, **kw))

    ys = [n - 1 - i for i in range(n)]
    for y, r in zip(ys, shown):
        box(0.1, y + 0.1, 3.3, 0.7, r["label"], _KIND_COLOUR[r["kind"]], fs=7)
        box(3.8, y + 0.1, 1.3, 0.7, f"Linear -> {cfg.width}", "#f4f4f5", fs=7)
        arrow(3.4, y + 0.45, 3.8, y + 0.45)
        arrow(5.1, y + 0.45, 5.6, n / 2)
    total = model.seq_len
    box(5.6, n / 2 - 1.4, 2.3, 2.8,
        f"Transformer\n{cfg.depth} blocks x {cfg.heads} heads\nwidth {cfg.width}\n+ learned position emb.\n"
        f"tokens ({batch}, {total}, {cfg.width})", "#d9ecff", fs=8)  # fmt: skip
    for y, r in zip(ys, shown):
        if r["kind"] == "layer":
            arrow(7.9, n / 2, 8.4, y + 0.45)
            box(8.4, y + 0.1, 1.6, 0.7, f"Linear -> {r['size']:,}{' + tanh' if cfg.out_tanh else ''}", "#f4f4f5", fs=7)
            arrow(10.0, y + 0.45, 10.4, y + 0.45)
    d = model.theta_dim
    box(10.4, 0.1, 2.4, n - 2.2 if n > 3 else 0.8, f"denoised theta\n({batch}, {d:,})\nin [-1, 1]\n-> min-max inverse", "#e1f3d8", fs=8)
    # The DDIM loop: the prediction feeds the next step; the condition part is overwritten.
    ax.annotate("", xy=(1.7, -0.25), xytext=(11.6, -0.25),
                arrowprops=dict(arrowstyle="-|>", connectionstyle="arc3,rad=0.0", lw=1.2, color="#c45656"))  # fmt: skip
    ax.text(6.6, -0.85, "DDIM step t -> t_prev: x_theta updated, condition part of x refreshed with the given "
            "condition (input-based conditioning)", ha="center", fontsize=8, color="#c45656")  # fmt: skip
    params = sum(p.numel() for p in model.parameters()) if not next(model.parameters()).is_meta else None
    title = f"Policy-space DiT: x = [cond ({model.cond_dim}) | theta ({d:,})], sequence of {total} tokens"
    if params is not None:
        title += f", {params / 1e6:.1f}M parameters"
    ax.set_title(title, fontsize=10)
    return fig


####################################################################################################
# Training curves, denoising, memorisation
####################################################################################################


def plot_loss_curves(history: list[dict], title: str = ""):
    """Training and validation loss against step (log scale), as in paper Sec. 6.1."""
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in history]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(steps, [r["train_loss"] for r in history], label="train (batch mean)", alpha=0.6)
    ax.plot(steps, [r["train_eval"] for r in history], label="train (fixed t grid, EMA)")
    if any("val_loss" in r for r in history):
        ax.plot(steps, [r.get("val_loss", np.nan) for r in history], label="validation (fixed t grid, EMA)")
    ax.set_yscale("log")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("DDPM loss (MSE)")
    ax.set_title(title or "Validation loss falls together with training loss")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_denoising_step(x0_hats: list[np.ndarray], xs: list[np.ndarray], tokenizer, step: int, ts: list[int] | None = None):
    """One policy's layers at DDIM step ``step``: the current ``x_t`` and the predicted ``x0``.

    ``xs[i]`` and ``x0_hats[i]`` are ``(D,)`` normalised ``theta`` at step i (from the sampler's
    callback). Weight matrices are drawn as images, biases as strips.
    """
    import matplotlib.pyplot as plt

    layers = [(n, s) for n, s in tokenizer.layout]
    fig, axes = plt.subplots(2, len(layers), figsize=(2.2 * len(layers), 4.2), squeeze=False,
                             gridspec_kw=dict(width_ratios=[2.5 if len(s) > 1 else 0.6 for _, s in layers]))  # fmt: skip
    for row, (vec, name) in enumerate([(xs[step], "x_t"), (x0_hats[step], "predicted x0")]):
        views = tokenizer.layer_views(vec[None])
        for col, (lname, shape) in enumerate(layers):
            a = views[lname][0].numpy()
            a = a if a.ndim == 2 else a[:, None]
            axes[row, col].imshow(a, aspect="auto", cmap="RdBu_r", vmin=-1, vmax=1, interpolation="nearest")
            axes[row, col].set_xticks([])
            axes[row, col].set_yticks([])
            if row == 0:
                axes[row, col].set_title(lname, fontsize=8)
        axes[row, 0].set_ylabel(name, fontsize=9)
    t_txt = f", t = {ts[step]}" if ts is not None else ""
    fig.suptitle(f"DDIM step {step + 1}/{len(xs)}{t_txt}", fontsize=10)
    fig.tight_layout()
    return fig


def plot_memorisation(sample_nn: np.ndarray, train_nn: np.ndarray, title: str = ""):
    """Histogram: sample-to-nearest-training distance vs training-to-nearest-training distance."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    bins = np.linspace(0, max(np.max(sample_nn), np.max(train_nn)) * 1.05, 30)
    ax.hist(train_nn, bins=bins, alpha=0.6, label="training policy -> nearest other training policy")
    ax.hist(sample_nn, bins=bins, alpha=0.6, label="sample -> nearest training policy")
    ax.set_xlabel("Euclidean distance in theta")
    ax.set_ylabel("count")
    ax.set_title(title or "Memorisation check")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
