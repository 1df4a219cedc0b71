"""Figures of the motion-quality metrics: paper Fig. 6 (DTW) and Fig. 7 (FMD), drawn from real clips.

Each ``figXX_*(profile) -> list[Path]`` is registered in :data:`pdlib.figures.reproduce.FIGURES` (the one figure registry)
entries; the plotting functions they call take arrays and return matplotlib figures.
The "simulated" motions here are kinematic stand-ins (a clip replayed slower, lifted, or
frozen), not rollouts: they show what the metrics measure; the policy comparisons of
paper Figs. 8 and 11 come from :func:`pdlib.evaluation.evaluate.compare_policies` on real rollouts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdlib.evaluation import metrics as Mx

####################################################################################################
# Fig. 6: DTW on point clouds
####################################################################################################


def plot_dtw(sim: np.ndarray, ref: np.ndarray, point: int = 5 * 8, others: dict | None = None,
             label: str = "simulated"):
    """Cost matrix with the warping path, one point's matched trajectories, and the scores.

    ``point``: index of the cloud point whose height is drawn (default: a right-wrist corner).
    ``others``: more ``{label: sim cloud}`` to score against ``ref`` in the bar panel;
    ``label``: the name of ``sim`` there.
    """
    import matplotlib.pyplot as plt

    cost = Mx.cost_matrix(sim, ref)  # (n, m) metres
    D, path = Mx.dtw_path(cost)
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.0), gridspec_kw={"width_ratios": [1.0, 1.5, 1.0]})
    im = ax[0].imshow(100 * cost, origin="lower", cmap="magma", aspect="auto")
    ax[0].plot(path[:, 1], path[:, 0], "c-", lw=1.5, label="warping path")
    ax[0].set_xlabel("reference frame j")
    ax[0].set_ylabel("simulated frame i")
    ax[0].set_title("frame cost c(i, j) = mean_p ||s_ip - r_jp||")
    fig.colorbar(im, ax=ax[0], label="cm")
    ax[0].legend(fontsize=8, loc="upper left")

    off = 0.25  # metres: draw the simulated curve above the reference one
    ax[1].plot(ref[:, point, 2], "k-", label="reference (ground truth)")
    ax[1].plot(sim[:, point, 2] + off, "-", color="#e6862e", label=f"simulated (+{off * 100:.0f} cm for clarity)")
    for i, j in path[:: max(1, len(path) // 40)]:
        ax[1].plot([i, j], [sim[i, point, 2] + off, ref[j, point, 2]], color="0.6", lw=0.6)
    ax[1].set_xlabel("frame")
    ax[1].set_ylabel("height of one cloud point (m)")
    ax[1].set_title("matched frames along the path")
    ax[1].legend(fontsize=8, loc="lower right")

    rows = {label: sim, **(others or {})}
    labels = list(rows)
    dtw = [100 * Mx.dtw_distance(s, ref) for s in rows.values()]
    frame = [100 * Mx.frame_distance(s, ref) for s in rows.values()]
    x = np.arange(len(labels))
    ax[2].bar(x - 0.2, dtw, 0.4, color="#3b75af", label="DTW: D[n, m] / min(n, m)")
    ax[2].bar(x + 0.2, frame, 0.4, color="0.65", label="frame by frame (no warping)")
    for xi, (a, b) in enumerate(zip(dtw, frame)):
        ax[2].text(xi - 0.2, a, f"{a:.1f}", ha="center", va="bottom", fontsize=7)
        ax[2].text(xi + 0.2, b, f"{b:.1f}", ha="center", va="bottom", fontsize=7)
    ax[2].set_xticks(x, labels, fontsize=8, rotation=15)
    ax[2].set_ylabel("mean point distance (cm)")
    ax[2].set_title("scores against the reference")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    return fig


def fig06_dtw(profile: str) -> list[Path]:
    """Paper Fig. 6: DTW of a slower, slightly drifting walk against the walk clip (character A)."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    seconds = 2.0 if profile == "full" else 1.0
    n = int(seconds * 30)
    ref = Mx.reference_point_cloud("walk", "A", np.arange(n) / 30.0)
    rng = np.random.default_rng(0)
    slow_t = 0.8 * np.arange(int(n / 0.8)) / 30.0  # played at 0.8x: 25 % more frames
    sim = Mx.reference_point_cloud("walk", "A", slow_t)
    sim = sim + np.array([0.0, 0.03, 0.0]) * np.linspace(0, 1, len(sim))[:, None, None]  # 3 cm lateral drift
    sim = sim + 0.005 * rng.normal(size=sim.shape)
    stand = np.repeat(ref[:1], n, axis=0)
    fig = plot_dtw(sim, ref, others={"standing still": stand}, label="0.8x walk, drifting")
    fig.suptitle("DTW on the cube point cloud (cf. paper Fig. 6): a walk at 0.8x speed vs the walk clip", y=1.02)
    path = plots.save_figure(fig, "fig06_dtw")
    plt.close(fig)
    return [path]


####################################################################################################
# Fig. 7: FMD
####################################################################################################


def plot_fmd(encoder, clips: dict[str, np.ndarray], others: dict[str, np.ndarray], other_body: str = "other body"):
    """A window as an x/y/z image, the latent clouds in 2-D, and the FMD between motions.

    ``clips``: ``{name: cloud}`` references; ``others``: ``{name: cloud}`` of the same motions on
    another character (rows of the FMD matrix).
    """
    import matplotlib.pyplot as plt

    from pdlib.evaluation import fmd as F

    names = list(clips)
    fig = plt.figure(figsize=(15, 4.4))
    gs = fig.add_gridspec(1, 5, width_ratios=[0.55, 0.55, 0.55, 1.5, 1.3])
    w = F.motion_windows(clips[names[0]], encoder.cfg.window, 1)[0]  # (3, K, P)
    for c, lab in enumerate("xyz"):
        ax = fig.add_subplot(gs[0, c])
        im = ax.imshow(w[c], aspect="auto", cmap="coolwarm" if c < 2 else "viridis", origin="lower")
        ax.set_title(f"{lab} channel", fontsize=9)
        ax.set_xlabel("cloud point (15 bodies x 8)", fontsize=7)
        if c == 0:
            ax.set_ylabel(f"frame of the window (K = {encoder.cfg.window})", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.08, pad=0.02).ax.tick_params(labelsize=6)
    # latent clouds, projected on the two principal axes of all of them
    zs = {n: encoder.encode(pc) for n, pc in clips.items()}
    zo = {n: encoder.encode(pc) for n, pc in others.items()}
    allz = np.concatenate(list(zs.values()))
    mu = allz.mean(0)
    _, _, vt = np.linalg.svd(allz - mu, full_matrices=False)
    ax = fig.add_subplot(gs[0, 3])
    for k, n in enumerate(names):
        p = (zs[n] - mu) @ vt[:2].T
        ax.scatter(p[:, 0], p[:, 1], s=6, color=f"C{k}", label=n)
        if n in zo:
            q = (zo[n] - mu) @ vt[:2].T
            ax.scatter(q[:, 0], q[:, 1], s=6, color=f"C{k}", marker="x", alpha=0.5)
    ax.set_title(f"latent windows (PCA): o on A, x on {other_body}", fontsize=9)
    ax.legend(fontsize=7, markerscale=2)
    # FMD matrix
    st_r = {n: encoder.stats(pc) for n, pc in clips.items()}
    st_o = {n: encoder.stats(pc) for n, pc in others.items()}
    M = np.array([[F.frechet_distance(*st_o[a], *st_r[b]) for b in names] for a in others])
    ax = fig.add_subplot(gs[0, 4])
    im = ax.imshow(np.log10(M + 1e-3), cmap="viridis_r")
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            ax.text(j, i, f"{M[i, j]:.0f}" if M[i, j] >= 10 else f"{M[i, j]:.1f}", ha="center", va="center",
                    fontsize=7, color="w" if M[i, j] > np.median(M) else "k")  # fmt: skip
    ax.set_xticks(range(len(names)), names, rotation=30, fontsize=8)
    ax.set_yticks(range(len(others)), [f"{n} on {other_body}" for n in others], fontsize=8)
    ax.set_xlabel("reference motion on A")
    ax.set_title("FMD (log colour scale)", fontsize=9)
    fig.tight_layout()
    return fig


def fig07_fmd(profile: str) -> list[Path]:
    """Paper Fig. 7: windows as images, latent distributions and FMDs of five clips (A vs A+D)."""
    import matplotlib.pyplot as plt

    from pdlib.evaluation import fmd as F
    from pdlib.figures import plots

    encoder = F.load_encoder()
    names = ("walk", "run", "jump", "dance_a", "crawl") if profile == "full" else ("walk", "run", "crawl")
    clips = {n: F.clip_cloud(n, "A") for n in names}
    others = {n: F.clip_cloud(n, "A+D") for n in names}
    fig = plot_fmd(encoder, clips, others, other_body="A+D")
    fig.suptitle("FMD (cf. paper Fig. 7): 34-pose windows as x/y/z images, encoded; Fréchet distance "
                 "between the latent Gaussians", y=1.03)  # fmt: skip
    path = plots.save_figure(fig, "fig07_fmd")
    plt.close(fig)
    return [path]
