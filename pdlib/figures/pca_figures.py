"""Figures of the CNP and the PCA of policy weights: paper Fig. 3 (2-D PCA coloured by motion),
Fig. 5 (cumulative explained variance) and the distance to the CNP against training time.

Data: :func:`pca_data` gives the *arms* to draw. With the motion set built
(``pdlib/data/policies/motions/manifest.json``) and the full profile: arm (c), the motion set
itself (T-pose CNP, lambda 0.02), and, once ``motions_ablation`` is built, arms (a) (random
initialisation, lambda 0) and (b) (T-pose start, lambda 0). Until then, and in the quick profile,
the same code draws a **PREVIEW** made of what is shipped: the base policies trained from the
T-pose CNP and the walk_morph policies (all walks, trained from ``base/walk``), with
``base/walk_scratch`` (random initialisation, no CNP) projected onto the preview's components.
Every title says which data it shows. Each arm gets its own PCA (:func:`pdlib.policyset.pca.fit_pca`).
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdlib.policyset import pca as PC

PREVIEW_BASE = ("tpose", "walk", "run", "dance_a", "cartwheel")
"""the shipped base policies of the T-pose CNP lineage (tpose itself, trained from scratch, is the CNP)"""
PREVIEW_BODIES = {"quick": ("A", "B", "C"), "full": ("A", "B", "C", "D", "E")}
"""walk_morph bodies in the preview, per profile"""
PREVIEW_NOTE = "PREVIEW: the motion set is not built yet; shipped policies, not the paper's data"


@dataclass
class Arm:
    """One group of policies drawn in its own PCA."""

    key: str
    """short name: ``"c"``, ``"a"``, ``"b"`` (the ablation's arms), a key of :data:`SET_ARMS`,
    ``"preview"``, ``"walk_morph"``"""
    title: str
    ps: object
    """the :class:`~pdlib.policyset.dataset.PolicySet`"""
    labels: list[str]
    """colour label per policy (its motion, or ``walk on B`` in the preview)"""
    paths: list[Path]
    """each policy's file (for videos and logs)"""
    cnp: str | None = None
    """the CNP most of the arm was trained from, None: none"""
    cnps: list | None = None
    """each policy's own CNP (a shipped name or file), None where it had none"""

    def __post_init__(self):
        if self.cnps is None:
            self.cnps = [_cnp_name(m.get("cnp")) for m in self.ps.meta] if self.ps.meta else [self.cnp] * len(self.ps)

    def names(self) -> list[str]:
        return [p.stem for p in self.paths]


@dataclass
class PCAData:
    arms: dict[str, Arm]
    preview: bool
    source: str
    """one line naming the data, used in every title"""
    extra: dict = field(default_factory=dict)
    """``{arm key: [(name, theta (D,), path)]}``: policies projected onto an arm's components, not fitted"""

    def targets(self, **kw):
        """Issue 18's targets (:func:`pdlib.policyset.pca.check_targets`) of the motion set's arms:
        (c) against (a), (b) and every built arm of :data:`SET_ARMS` reported beside; on the preview,
        the same code on the shipped policies (not the targets' data)."""
        ps = {k: a.ps for k, a in self.arms.items()}
        return PC.check_targets(ps.get("c", ps.get("preview")), ps.get("a"), ps.get("b"),
                                others={k: ps[k] for k in SET_ARMS if k in ps}, **kw)  # fmt: skip


def _cnp_name(v) -> str | None:
    """A CNP as a manifest or a policy file names it (``"base/walk"``, ``"walk"``, ``"none"``) ->
    a name :func:`pdlib.rl.policy.resolve` finds, or None."""
    if v in (None, "", "none"):
        return None
    v = str(v)
    return v if "/" in v or v.endswith(".policy") else f"base/{v}"


def set_started(name: str) -> bool:
    """Whether the shipped set has a manifest (one job or more built)."""
    from pdlib.config import data_dir

    return (data_dir() / "policies" / name / "manifest.json").is_file()


def set_built(name: str) -> bool:
    """Whether every job of the shipped set's spec is built (a half-built set is not the figure's
    data: the preview stays until then)."""
    from pdlib.policyset.builder import built_jobs

    done, total, _ = built_jobs(name)
    return done == total


SET_ARMS = {
    "d": ("motions_pull", "(d) T-pose start, lambda 0.2", "motions_pull (lambda 0.2)"),
    "e": ("motions_adam", "(e) T-pose start, lambda 0.02 inside Adam", "motions_adam (the pull inside Adam)"),
    "f": ("motions_adam_weak", "(f) T-pose start, lambda 0.002 inside Adam", "motions_adam_weak (a tenth of it)"),
    "g": ("motions_walkcnp", "(g) walk start, lambda 0.02 inside Adam", "motions_walkcnp (from the set's walk)"),
    "h": ("motions_fromwalk", "(h) walk start, lambda 0.02 inside Adam: 8 motions x 5 seeds",
          "motions_fromwalk (the motion set as (g))"),
}
"""arms not in the paper, each its own set, drawn once every job of it is built: ``{key: (set, title,
words in the source line)}`` (docs/training-notes.md: (d) a pull that acts within a job, (e) the
paper's loss read literally, its CNP term inside Adam's gradient, (f) the same at a tenth of (e)'s lambda,
(g) (e)'s pull from the motion set's walk ``motions/walk-A-s0`` instead of the T-pose, (h) the whole
motion set made as (g): its 8 motions x 5 seeds, arm (g)'s 12 jobs reused; the paper's walk CNP of
Sec. 6.4, which it uses for the fast walk alone, carried over to every motion)"""

_ABLATION_ARM = {"a": lambda cnp, lam: cnp == "none", "b": lambda cnp, lam: cnp != "none" and lam == 0}
"""which jobs of ``motions_ablation`` make each arm: (a) random init (no CNP), (b) the CNP as the
start with lambda 0"""


def ablation_arms_built() -> set[str]:
    """The arms of ``motions_ablation`` whose every job is built: an arm is the figure's data once
    it is complete, whatever the other arm's state (the build queue builds arm (a) first)."""
    from pdlib.policyset import builder

    spec = builder.load_spec("motions_ablation")
    folder = spec.default_out()
    man = builder.read_manifest(folder, spec) if (folder / "manifest.json").is_file() else {"jobs": {}}
    out = set()
    for key, member in _ABLATION_ARM.items():
        jobs = [j for j in spec.jobs if member(j.cnp, j.cnp_lambda)]
        if jobs and all(j.name in man["jobs"] for j in jobs):
            out.add(key)
    return out


def _quality_of(meta: dict) -> dict:
    ev = meta.get("metrics", {}).get("eval_256x10s_seed0") or next(iter(meta.get("metrics", {}).values()), {})
    return dict(fall_rate=ev.get("fall_rate", float("nan")), fall_rate_defined=ev.get("fall_rate_defined", True),
                tracking_error=ev.get("tracking_error", float("nan")))  # fmt: skip


def _files_set(paths: list[Path], labels: list[str]):
    """A PolicySet of policy files (one layout), with each file's motion label and 256-rollout metrics."""
    from pdlib.policyset.dataset import PolicySet
    from pdlib.rl import policy as P

    pols = [P.load(p) for p in paths]
    lay = [(n, tuple(s)) for n, s in pols[0].actor.layout()]
    meta = [dict(_quality_of(pol.meta), job=p.stem, file=str(p), condition={"motion": lab}, cnp=pol.meta.get("cnp"))
            for pol, p, lab in zip(pols, paths, labels)]  # fmt: skip
    return PolicySet(np.stack([pol.theta for pol in pols]), None, None, [p.stem for p in paths], lay, meta=meta)


def _set_arm(key: str, title: str, ps, cnp) -> Arm:
    paths = [Path(e["folder"]) / e["file"] for e in ps.meta]
    return Arm(key, title, ps, PC.motion_labels(ps), paths, cnp)


def pca_data(profile: str | None = None, source: str = "auto") -> PCAData:
    """The arms to draw: ``source`` ``"motions"`` (the motion set as far as it is built, and each arm
    of its ablation once that arm is complete; an error if no policy is built), ``"preview"`` (shipped policies), or
    ``"auto"`` (the motion set when every job is built and the profile is full, else the
    preview)."""
    from pdlib.config import get_profile
    from pdlib.policyset import builder, dataset
    from pdlib.rl import policy as P

    profile = get_profile(profile)
    if source not in ("auto", "motions", "preview"):
        raise ValueError(f"source must be 'auto', 'motions' or 'preview', got {source!r}")
    if source == "motions" or (source == "auto" and profile == "full" and set_built("motions")):
        c = dataset.load("motions", split=None, cond="motion")
        arms = {"c": _set_arm("c", "(c) T-pose CNP, lambda 0.02 (the motion set)", c, "base/tpose")}
        built = ablation_arms_built()
        if built:
            ab = dataset.load("motions_ablation", split=None, cond="motion")
            for key, title, cnp in (("a", "(a) random init, lambda 0", None), ("b", "(b) T-pose start, lambda 0", "base/tpose")):
                rows = [i for i, e in enumerate(ab.meta) if _ABLATION_ARM[key](e["cnp"], e["cnp_lambda"])]
                if key in built and rows:
                    arms[key] = _set_arm(key, title, ab.subset(rows), cnp)
        for key, (name, title, _) in SET_ARMS.items():  # not in the paper (SET_ARMS)
            if set_built(name):
                cnp = builder.load_spec(name).jobs[0].cnp  # base/tpose, or motions/walk-A-s0 for (g) and (h)
                arms[key] = _set_arm(key, title, dataset.load(name, split=None, cond="motion"), cnp)
        n = sum(len(x.ps) for x in arms.values())
        total = len(builder.load_spec("motions").jobs)
        parts = ["the motion set" + ("" if len(c) == total else f" ({len(c)} of {total} built)")]
        abl = [k for k in "ab" if k in arms]
        if abl:
            parts.append(f"its ablation's arm{'s' * (len(abl) > 1)} ({', '.join(abl)})")
        else:
            parts[0] += " (no ablation arm complete yet)"
        parts += [words for key, (_, _, words) in SET_ARMS.items() if key in arms]
        src = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
        return PCAData(arms, False, f"{src}: {n} policies")
    base = P.shipped_policies_dir() / "base"
    wm = P.shipped_policies_dir() / "walk_morph"
    bodies = PREVIEW_BODIES[profile]
    wm_paths = sorted(p for p in wm.glob("walk-*.policy") if p.stem.split("-")[1] in bodies)
    wm_labels = [f"walk on {p.stem.split('-')[1]}" for p in wm_paths]
    base_paths = [base / f"{n}.policy" for n in PREVIEW_BASE]
    pre = _files_set(base_paths + wm_paths, list(PREVIEW_BASE) + wm_labels)
    arms = {
        "preview": Arm("preview", "shipped: T-pose CNP lineage + walk_morph", pre, list(PREVIEW_BASE) + wm_labels,
                       base_paths + wm_paths, "base/tpose"),
        "walk_morph": Arm("walk_morph", f"walk_morph alone: bodies {', '.join(bodies)} x seeds (CNP base/walk)",
                          pre.subset(range(len(base_paths), len(pre))), wm_labels, wm_paths, "base/walk"),
    }  # fmt: skip
    scratch = P.load(base / "walk_scratch.policy")
    extra = {"preview": [("walk_scratch (random init, no CNP; projected)", scratch.theta, base / "walk_scratch.policy")]}
    return PCAData(arms, True, f"{PREVIEW_NOTE}: {len(pre)} policies", extra)


####################################################################################################
# Numbers
####################################################################################################


def arm_summary(arm: Arm, k: int = 2) -> dict:
    """The arm's PCA and the statistics of its labels in the first ``k`` components."""
    pca = PC.fit_pca(arm.ps)
    x = pca.project(arm.ps, min(k, pca.k))
    st = PC.cluster_stats(x, arm.labels)
    return dict(pca=pca, scores=x, stats=st, n=len(arm.ps), c80=pca.components_for(0.8),
                var12=float(pca.cumulative()[11]) if len(arm.ps) - 1 > 12 else None)  # fmt: skip


def summary_lines(data: PCAData) -> list[str]:
    out = [data.source]
    for arm in data.arms.values():
        s = arm_summary(arm)
        sil = "n/a" if s["stats"].silhouette is None else f"{s['stats'].silhouette:.3f}"
        v12 = "n/a (N <= 13: trivially 100 %)" if s["var12"] is None else f"{100 * s['var12']:.1f} %"
        out.append(f"{arm.title}: N = {s['n']}, silhouette (2-D) {sil}, 12 PCs hold {v12}, "
                   f"{s['c80']} PCs reach 80 %")  # fmt: skip
    return out


####################################################################################################
# Fig. 3: the 2-D PCA, coloured by motion
####################################################################################################


def _colours(labels: list[str]) -> dict:
    import matplotlib.pyplot as plt

    names = sorted(set(labels), key=labels.index)
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    return {n: cmap(i % cmap.N) for i, n in enumerate(names)}


def scatter_arm(ax, arm: Arm, pcs=(0, 1), extra=(), highlight: int | None = None, summary: dict | None = None,
                seeds: bool = False):
    """One arm's policies on principal components ``pcs`` (0-based) of its own PCA; ``seeds``:
    each point marked with its seed (arm (a), whose random start is drawn from it)."""
    s = summary or arm_summary(arm)
    pca = s["pca"]
    i, j = pcs
    if max(i, j) >= pca.k:
        raise ValueError(f"{arm.title} has {pca.k} components: choose pcs below that")
    x = pca.project(arm.ps, max(i, j) + 1)
    col = _colours(arm.labels)
    for name, c in col.items():
        m = np.array([lab == name for lab in arm.labels])
        ax.scatter(x[m, i], x[m, j], s=36, color=c, label=f"{name} ({m.sum()})", edgecolor="k", linewidth=0.3)
    if seeds and arm.ps.meta is not None and all("seed" in m for m in arm.ps.meta):
        for k, m in enumerate(arm.ps.meta):
            ax.annotate(f"s{m['seed']}", (x[k, i], x[k, j]), xytext=(4, 3), textcoords="offset points", fontsize=6)
    for name, theta, _ in extra:
        p = pca.project(theta[None], max(i, j) + 1)[0]
        off = np.linalg.norm(theta - pca.reconstruct(pca.project(theta[None]))[0])  # distance to the fitted span
        ax.scatter(p[i], p[j], marker="x", s=70, color="k", label=f"{name}, {off:.1f} off the span")
    if highlight is not None:
        ax.scatter(x[highlight, i], x[highlight, j], s=220, facecolor="none", edgecolor="red", linewidth=2,
                   label=f"chosen: {arm.names()[highlight]}")  # fmt: skip
    evr = pca.explained_variance_ratio
    ax.set_xlabel(f"PC{i + 1} ({100 * evr[i]:.1f} %)")
    ax.set_ylabel(f"PC{j + 1} ({100 * evr[j]:.1f} %)")
    sil = s["stats"].silhouette
    single = " (a label with one policy counts 0)" if (s["stats"].counts == 1).any() else ""
    ax.set_title(f"{arm.title}\nN = {len(arm.ps)}, silhouette (2-D) = {'n/a' if sil is None else f'{sil:.2f}'}{single}",
                 fontsize=9)  # fmt: skip
    ax.legend(fontsize=6, loc="best")
    return ax


def _panels(n: int, width: float, height: float):
    """A figure of ``n`` panels of ``width`` x ``height`` inches: one row up to four, else rows of
    three; the unused cells off. Returns (figure, the ``n`` axes in order)."""
    import matplotlib.pyplot as plt

    n = max(n, 1)
    cols = n if n <= 4 else 3
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    return fig, list(axes.flat[:n])


def fig03_pca_clusters(profile: str, data: PCAData | None = None) -> list[Path]:
    """Paper Fig. 3: the first two principal components of every arm's policies, coloured by
    motion, in ``figures/fig03_pca_clusters.png``; the title names the data (preview or the set)."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    data = data or pca_data(profile)
    arms = list(data.arms.values())
    fig, axes = _panels(len(arms), 5.2, 4.6)
    for ax, arm in zip(axes, arms):
        scatter_arm(ax, arm, extra=data.extra.get(arm.key, ()), seeds=arm.key == "a")
    what = "cf. paper Fig. 3" if not data.preview else "NOT paper Fig. 3's data"
    fig.suptitle(f"2-D PCA of policy weights, coloured by motion ({what})\n{data.source}", fontsize=10,
                 color="firebrick" if data.preview else "k")  # fmt: skip
    fig.tight_layout()
    path = plots.save_figure(fig, "fig03_pca_clusters")
    plt.close(fig)
    return [path]


####################################################################################################
# Fig. 5: cumulative explained variance
####################################################################################################


def fig05_explained_variance(profile: str, data: PCAData | None = None) -> list[Path]:
    """Paper Fig. 5: cumulative explained variance of each arm's PCA (12 components and 80 %
    marked), in ``figures/fig05_explained_variance.png``; the title names the data."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    data = data or pca_data(profile)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    bounds = False
    for arm in data.arms.values():
        s = arm_summary(arm)
        cum = s["pca"].cumulative()
        label = f"{arm.title} (N = {s['n']}; 80 % at {s['c80']} PCs"
        if not data.preview and len(set(arm.labels)) >= 2:  # what any k components could hold (Ky Fan)
            vs = PC.variance_split(arm.ps, arm.labels)
            label += f"; motion means {100 * vs.between:.0f} %"
        (line,) = ax.plot(np.arange(1, len(cum) + 1), 100 * cum, "o-", ms=3, label=label + ")")
        if "motion means" in label:  # one legend line per arm: the dashed curve shares its colour
            bound = vs.bound_curve()[: len(cum)]
            ax.plot(np.arange(1, len(bound) + 1), 100 * bound, "--", lw=1, color=line.get_color())
            bounds = True
    if bounds:
        ax.plot([], [], "--", lw=1, color="grey",
                label="dashed, each arm's colour: the most any k PCs could hold (Ky Fan),\n"
                      "its motions' means plus the within-motion directions")  # fmt: skip
    ax.axhline(80, color="grey", ls="--", lw=1)
    ax.axvline(12, color="grey", ls=":", lw=1)
    ax.text(12.3, 5, "12 PCs (paper)", fontsize=7, color="grey")
    ax.set_xlabel("principal components"), ax.set_ylabel("cumulative explained variance (%)")
    ax.set_ylim(0, 101)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the curves, not over them
    what = "cf. paper Fig. 5" if not data.preview else "NOT paper Fig. 5's data"
    src = textwrap.fill(data.source, 100)  # a long list of arms: wrapped, not a figure wider than its plot
    ax.set_title(f"Cumulative explained variance ({what})\n{src}", fontsize=9,
                 color="firebrick" if data.preview else "k")  # fmt: skip
    path = plots.save_figure(fig, "fig05_explained_variance")
    plt.close(fig)
    return [path]


####################################################################################################
# Distance to the CNP against training time, from the logs beside the policy files
####################################################################################################


def cnp_distance_curves(arm: Arm) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{policy name: (wall_s, cnp_dist)}`` from the ``<name>.log.csv`` beside each policy file
    (runs without a CNP, whose log says 0, are left out)."""
    from pdlib.rl import ppo

    out = {}
    for p in arm.paths:
        log = p.with_name(p.stem + ".log.csv")
        if not log.is_file():
            continue
        rows = ppo.load_log(log)
        d = np.array([r["cnp_dist"] for r in rows])
        if len(rows) and np.nanmax(d) > 0:
            out[p.stem] = (np.array([r["wall_s"] for r in rows]), d)
    return out


def cnp_distance_figure(profile: str, data: PCAData | None = None) -> list[Path]:
    """``figures/cnp_distance_vs_wall.png``: ``||theta - theta_cnp||`` of every run during training
    (its log: the distance to the run's own CNP anchor), one panel per arm with a CNP."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    data = data or pca_data(profile)
    arms = [a for a in data.arms.values() if a.cnp is not None]
    fig, axes = _panels(len(arms), 5.2, 3.6)
    for ax, arm in zip(axes, arms):
        curves = cnp_distance_curves(arm)
        col = _colours(arm.labels)
        seen = set()
        for name, (t, d) in curves.items():
            lab = arm.labels[arm.names().index(name)]
            ax.plot(t / 60, d, color=col[lab], lw=1, label=None if lab in seen else lab)
            seen.add(lab)
        ax.set_xlabel("training wall time (min)"), ax.set_ylabel("||theta - theta_cnp||, own CNP (log)")
        ax.set_title(f"{arm.title}: {len(curves)} runs", fontsize=9)
        ax.legend(fontsize=6)
    fig.suptitle(f"Distance to the CNP during training\n{data.source}", fontsize=10,
                 color="firebrick" if data.preview else "k")  # fmt: skip
    fig.tight_layout()
    path = plots.save_figure(fig, "cnp_distance_vs_wall")
    plt.close(fig)
    return [path]


####################################################################################################
# Numbers for the gallery
####################################################################################################


def measured_line() -> str:
    """What ``figures/README.md`` says under Figs. 3 and 5: the targets when the set is built,
    else the preview's numbers."""
    if set_built("motions"):
        rep = pca_data("full", "motions").targets()
        return "; ".join(" ".join(t.line().split()) for t in rep.targets)
    return "; ".join(summary_lines(pca_data("full", "preview")))
