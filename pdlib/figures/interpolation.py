"""Policies between two motions, measured along the way (paper Sec. 5.3, Figs. 13-16 and 22-23).

A *path* is a list of policies at s = 0, 0.1, ..., 1 between an end policy ``a`` (s = 0) and an
end policy ``b`` (s = 1). This module makes the direct one, :func:`weight_policy`: the weights
``(1 - s) theta_a + s theta_b`` (paper Fig. 13: between independently trained walk and fast walk
it breaks in the middle; Figs. 22-23: between the walk and a fast walk fine-tuned from it, it
does not), and measures any path point by point (:func:`measure_path`): fall rate, forward root
speed and step frequency (:mod:`pdlib.evaluation.gait`) and DTW against the nearer end's clip.

Every policy of a path runs on a *clock*, the clip whose phase it observes
(:func:`clock_motion`): the ends' own clips, and in between, for two time warps of one clip (the
walk at 1x, the fast walk at 1.3x), that clip played at the interpolated speed
(``walk@1.15x`` at s = 0.5); for two unrelated motions, the nearer end's.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pdlib.config import get_profile


@dataclass
class PathConfig:
    """How :func:`measure_path` measures each point of a path."""

    points: int = 11
    """values of s over [0, 1] (11: 0, 0.1, ..., 1)"""
    rollouts: int = 64
    """seeded rollouts per point (the issue: 64)"""
    seconds: float = 10.0
    """length of a rollout, seconds"""
    seed: int = 0
    """seed of the rollouts (start frames and noise): the same at every point"""

    @classmethod
    def for_profile(cls, profile: str | None = None, **overrides) -> "PathConfig":
        """``full``: 11 points x 64 rollouts of 10 s; ``quick``: 3 points x 8 rollouts of 4 s."""
        base = dict(points=3, rollouts=8, seconds=4.0) if get_profile(profile) == "quick" else {}
        base.update(overrides)
        return cls(**base)

    def __post_init__(self):
        if self.points < 2 or self.rollouts < 1 or not self.seconds > 0:
            raise ValueError(f"points >= 2, rollouts >= 1 and seconds > 0, got {self.points}, {self.rollouts}, "
                             f"{self.seconds}")  # fmt: skip


####################################################################################################
# Clocks and direct interpolation
####################################################################################################


def base_speed(motion: str) -> tuple[str, float]:
    """``(clip, speed)`` a motion plays: ``("walk", 1.3)`` for ``walk_fast`` and ``walk@1.3x``,
    ``("run", 1.0)`` for ``run``."""
    from pdlib.body import motion as M

    if motion in M.DERIVED_MOTIONS:
        return M.DERIVED_MOTIONS[motion]
    warp = M.warp_of(motion)
    if warp is not None:
        base, speed = base_speed(warp[0])
        return base, speed * warp[1]
    return motion, 1.0


def clock_motion(motion_a: str, motion_b: str, s: float) -> str:
    """The motion a policy at ``s`` between ends imitating ``motion_a`` and ``motion_b`` observes:
    the ends' own at s = 0 and 1; for two speeds of one clip, that clip at the interpolated speed
    (``clock_motion("walk", "walk_fast", 0.5) == "walk@1.15x"``); else the nearer end's."""
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"s must lie in [0, 1], got {s}")
    if motion_a == motion_b or s == 0.0:
        return motion_a
    if s == 1.0:
        return motion_b
    (ca, ka), (cb, kb) = base_speed(motion_a), base_speed(motion_b)
    if ca != cb or ca == "tpose":
        return motion_a if s < 0.5 else motion_b
    k = (1.0 - s) * ka + s * kb
    return ca if abs(k - 1.0) < 1e-9 else f"{ca}@{k:.6g}x"


def policy_id(pol) -> str:
    """A short name of a policy for a path's record: its name or file, and its weights' SHA-256."""
    h = hashlib.sha256(np.ascontiguousarray(pol.theta, dtype=np.float32).tobytes()).hexdigest()[:16]
    return f"{pol.meta.get('name', 'policy')}:{h}"


def weight_policy(pol_a, pol_b, s: float, name: str | None = None):
    """The policy ``(1 - s) theta_a + s theta_b`` (paper Fig. 13), on the ends' body and terrain,
    on :func:`clock_motion`'s clock, everything else as ``pol_a``'s. ValueError when the ends
    differ in layout, input normalisation, body or terrain."""
    import copy

    import torch

    from pdlib.diffusion.interpolate import lerp
    from pdlib.rl import policy as P

    la, lb = pol_a.actor.layout(), pol_b.actor.layout()
    if la != lb:
        raise ValueError(f"the two policies have different layouts ({la[0]} ... and {lb[0]} ...): they cannot be "
                         "interpolated weight by weight")  # fmt: skip
    na, nb = pol_a.actor.norm, pol_b.actor.norm
    if (na is None) != (nb is None) or (na is not None and not (torch.equal(na.mean, nb.mean) and torch.equal(na.var, nb.var))):
        raise ValueError("the two policies normalise their inputs differently: interpolate compact actors (whose "
                         "normalisation is part of theta), or two with the same normalisation")  # fmt: skip
    from pdlib.sim.env import EnvConfig

    ea, eb = EnvConfig.from_meta(pol_a.meta), EnvConfig.from_meta(pol_b.meta)
    for key in ("morph", "terrain", "reward", "substeps", "heading"):
        va, vb = getattr(ea, key), getattr(eb, key)
        if va != vb:
            raise ValueError(f"the two policies differ in {key!r} ({va!r} and {vb!r}): a path runs on one body and "
                             "terrain, with one observation")  # fmt: skip
    actor = copy.deepcopy(pol_a.actor)
    actor.set_theta(lerp(pol_a.theta, pol_b.theta, float(s)).astype(np.float32))
    actor.eval()
    meta = dict(pol_a.meta, motion=clock_motion(pol_a.motion, pol_b.motion, float(s)),
                name=name or f"lerp-{s:g}", interpolated=dict(a=policy_id(pol_a), b=policy_id(pol_b), s=float(s)))  # fmt: skip
    return P.Policy(actor, meta)


####################################################################################################
# Measuring a path
####################################################################################################


def end_dtw(rec: dict, morph, end_motion: str, start_phase) -> np.ndarray:
    """(n,) DTW (metres) of each recorded rollout against ``end_motion``'s clip over the same
    number of frames, from the same phase of the clip, realigned to the rollout's start
    (NaN for a rollout shorter than 2 frames)."""
    from pdlib.body import motion as M
    from pdlib.evaluation import metrics as Mx
    from pdlib.sim.env import CONTROL_HZ, load_reference_clip

    clip = load_reference_clip(end_motion, morph)
    centres = M.cube_centres(morph)
    out = np.full(len(rec["sim_pos"]), np.nan)
    sims, refs, idx = [], [], []
    for i, (p, q) in enumerate(zip(rec["sim_pos"], rec["sim_quat"])):
        if len(p) < 2:
            continue
        sim = M.point_cloud_from_poses(p, q, centres)
        t = start_phase[i] * clip.duration + np.arange(len(p)) / CONTROL_HZ
        ref = M.point_cloud(clip.sample(t), morph)
        sims.append(sim)
        refs.append(Mx.align_point_cloud(ref, sim))
        idx.append(i)
    if idx:
        out[idx] = [Mx.dtw_distance(a, b) for a, b in zip(sims, refs)]
    return out


def measure_point(pol, cfg: PathConfig, dtw_motion: str | None = None) -> dict:
    """Fall rate, per-rollout forward speed (m/s), step frequency (steps/s) and DTW (m) against
    ``dtw_motion``'s clip (default the policy's own) of ``cfg.rollouts`` seeded rollouts, with
    their medians over the rollouts that did not fall (None when all fell); plain JSON types."""
    from pdlib.evaluation import evaluate as E

    t0 = time.perf_counter()
    res = E.rollouts(pol, n=cfg.rollouts, seconds=cfg.seconds, seed=cfg.seed, record=True)  # with the gait
    morph = E.env_config_for(pol).morph
    dtw = end_dtw(res, morph, dtw_motion or pol.motion, res["start_phase"])
    ok = ~res["fell"]

    def med(x):
        x = np.asarray(x, float)[ok]
        x = x[np.isfinite(x)]
        return round(float(np.median(x)), 6) if len(x) else None

    def plain(x):
        return [None if not np.isfinite(v) else round(float(v), 6) for v in np.asarray(x, float)]

    return dict(motion=pol.motion, dtw_motion=dtw_motion or pol.motion, fall_rate=float(res["fall_rate"]),
                forward_speed=med(res["forward_speed"]), step_frequency=med(res["step_frequency"]), dtw=med(dtw),
                per_rollout=dict(fell=[int(f) for f in res["fell"]], forward_speed=plain(res["forward_speed"]),
                                 step_frequency=plain(res["step_frequency"]), dtw=plain(dtw)),
                wall_s=round(time.perf_counter() - t0, 2))  # fmt: skip


def measure_path(make_policy, motion_a: str, motion_b: str, cfg: PathConfig | None = None, label: str = "",
                 cache=None, key: dict | None = None, progress: bool = True) -> dict:  # fmt: skip
    """``make_policy(s)`` at every s of the grid, each measured by :func:`measure_point` with DTW
    against the nearer end's clip (``motion_a`` for s < 0.5, else ``motion_b``).

    ``cache``: a folder where the result is kept as ``path_<label>_<hash>.json`` under ``key``
    (everything the policies depend on, e.g. the ends' :func:`policy_id`, plus the config) and
    read back when it is unchanged; each point is also kept as it is measured (in
    ``path_<label>_<hash>.points/``), so an interrupted path resumes. Returns ``{"label", "key", "s", "points": [...],
    "thetas" (not stored: the policies' weights, for the PCA paths), "wall_s"}``."""
    from pdlib.config import progress_bar as tqdm

    from pdlib.config import atomic_path
    from pdlib.diffusion.interpolate import interpolation_grid

    cfg = cfg or PathConfig.for_profile()
    s_grid = interpolation_grid(cfg.points)
    full_key = dict(key or {}, label=label, motions=[motion_a, motion_b], settings=asdict(cfg))
    digest = hashlib.sha256(json.dumps(full_key, sort_keys=True).encode()).hexdigest()
    path = Path(cache) / f"path_{label or 'path'}_{digest[:16]}.json" if cache is not None else None
    pols = [make_policy(float(s)) for s in s_grid]
    thetas = np.stack([p.theta for p in pols])
    if path is not None and path.is_file():
        got = json.loads(path.read_text())
        if got.get("key_sha256") == digest:
            got["thetas"] = thetas
            return got
    t0 = time.perf_counter()
    points = []
    part = path.with_suffix(".points") if path is not None else None  # each point as it is measured: a rerun resumes
    for i, (s, pol) in enumerate(zip(tqdm(s_grid, desc=label or "path", unit="point", disable=not progress), pols)):
        done = part / f"{i:02d}.json" if part is not None else None
        if done is not None and done.is_file():
            points.append(json.loads(done.read_text()))
            continue
        r = measure_point(pol, cfg, dtw_motion=motion_a if s < 0.5 else motion_b)
        r["s"] = float(s)
        points.append(r)
        if done is not None:
            part.mkdir(parents=True, exist_ok=True)
            with atomic_path(done) as tmp:
                tmp.write_text(json.dumps(r))
    out = dict(label=label, key=full_key, key_sha256=digest, s=s_grid.tolist(), points=points,
               wall_s=round(time.perf_counter() - t0, 1))  # fmt: skip
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(out))
    out["thetas"] = thetas
    return out


def path_summary(result: dict) -> dict:
    """The numbers the issue asks of a path: the worst fall rate and where, and whether forward
    speed rises with s (Spearman rho over the points, NaN points left out)."""
    from scipy.stats import spearmanr

    s = np.array(result["s"])
    falls = np.array([p["fall_rate"] for p in result["points"]])
    speed = np.array([np.nan if p["forward_speed"] is None else p["forward_speed"] for p in result["points"]])
    ok = np.isfinite(speed)
    rho = float(spearmanr(s[ok], speed[ok]).statistic) if ok.sum() >= 3 else float("nan")
    worst = int(np.argmax(falls))
    return dict(label=result["label"], max_fall_rate=float(falls[worst]), worst_s=float(s[worst]),
                speed_spearman=rho, speed_ends=[float(speed[0]), float(speed[-1])])  # fmt: skip


def _spread(fracs: list[float], gap: float) -> list[float]:
    """Sorted positions moved apart to at least ``gap`` from each other, as little as possible
    (pushed up from the lowest, then back down so the highest stays below 1)."""
    out = list(fracs)
    for i in range(1, len(out)):
        out[i] = max(out[i], out[i - 1] + gap)
    if out and out[-1] > 1.0:
        out[-1] = 1.0
        for i in range(len(out) - 2, -1, -1):
            out[i] = min(out[i], out[i + 1] - gap)
    return out


def plot_paths(results: list[dict], name: str = "fig13_14_interpolation"):
    """Fall rate, forward speed, step frequency and DTW against s, one line per path, with the
    end clips' own speed and cadence dotted; saved as ``figures/<name>.png``. Returns ``(fig, png path)``."""
    import matplotlib.pyplot as plt

    from pdlib.figures.plots import save_figure

    panels = (("fall_rate", "fall rate (%)", 100.0), ("forward_speed", "forward speed (m/s)", 1.0),
              ("step_frequency", "steps per second", 1.0), ("dtw", "DTW to the nearer end (m)", 1.0))  # fmt: skip
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for r in results:
        for ax, (k, title, scale) in zip(axes, panels):
            y = [np.nan if p[k] is None else scale * p[k] for p in r["points"]]
            ax.plot(r["s"], y, marker="o", ms=3, label=r["label"])
    from pdlib.evaluation import gait

    # the end clips' own speed and cadence (dotted): how far the policies keep up with their clips
    # labelled in the right margin, outside the curves, spread apart where two clips' lines are close
    ends = sorted({m for r in results for m in r.get("key", {}).get("motions", [])})
    clips = {m: gait.clip_gait(m) for m in ends}
    for ax, k in ((axes[1], "forward_speed"), (axes[2], "step_frequency")):
        lines = sorted((g[k], m) for m, g in clips.items() if np.isfinite(g[k]))
        for y, _ in lines:
            ax.axhline(y, color="0.55", ls=":", lw=0.9, zorder=0)
        lo, hi = ax.get_ylim()
        at = _spread([(y - lo) / (hi - lo) for y, _ in lines], gap=0.09)
        for (_, m), f in zip(lines, at):
            ax.annotate(m, (1.01, f), xycoords="axes fraction", fontsize=6.5, color="0.4", va="center")
    for ax, (_, title, _) in zip(axes, panels):
        ax.set_xlabel("s")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(3, max(1, len(labels))), fontsize=8, frameon=False)
    ns = sorted({r["key"]["settings"]["rollouts"] for r in results}) or [0]
    n = str(ns[0]) if len(ns) == 1 else f"{ns[0]}-{ns[-1]}"
    fig.suptitle(f"Interpolating between two policies ({n} rollouts per point; medians over rollouts that did not fall; dotted: the clips' own gait)",
                 fontsize=11)  # fmt: skip
    rows = (len(labels) + 2) // 3
    fig.tight_layout(rect=(0, 0.07 * rows, 1, 1))
    return fig, save_figure(fig, name)


####################################################################################################
# Figs. 22-23: the walk and a fast walk fine-tuned from it (pdlib reproduce --only fig22_23)
####################################################################################################

FT_SETS = {
    "walk_fast_from_set": dict(walk="motions/walk-A-s0", apart="motions/walk_fast-A-s0", apart_motion="walk_fast",
                               apart_label="walk -> motions' walk_fast (trained apart, same T-pose CNP)"),
    "walk_fast_ft": dict(walk="base/walk", apart="base/walk_scratch", apart_motion="walk",
                         apart_label="walk -> walk_scratch (trained apart)"),
}  # fmt: skip
"""The sets of fast walks fine-tuned from a walk, in order of preference, each with its walk (the
left-hand end, s = 0) and the contrast: a policy trained apart from that walk. The first is
fine-tuned from the motion set's own walk (both ends in the motion set's PCA, Figs. 16 and 22);
the second from ``base/walk``, which the motion set does not hold."""
FT_SET = "walk_fast_ft"
"""the set of Figs. 22-23 until :data:`FT_SETS`' first is built (:func:`ft_set`)"""
FT_REPORT = "fig22_23_interpolation.json"
FT_MAX_FALLS = 0.20
"""the issue's figure: direct interpolation between a walk and its fine-tuned fast walk stays at
or below 20 % falls at every s"""


def set_policies(set_name: str) -> list[tuple[str, str]]:
    """``[(job, file)]`` of a set's built policies, in the spec's order."""
    from pdlib.policyset.builder import load_spec, read_manifest

    spec = load_spec(set_name)
    folder = spec.default_out()
    man = read_manifest(folder, spec)
    return [(j.name, str(folder / man["jobs"][j.name]["file"])) for j in spec.jobs
            if j.name in man["jobs"] and (folder / man["jobs"][j.name]["file"]).is_file()]  # fmt: skip


def ft_set() -> str:
    """The first of :data:`FT_SETS` whose every job is built (its manifest complete), else
    :data:`FT_SET`."""
    from pdlib.policyset.builder import load_spec

    for name in FT_SETS:
        if len(set_policies(name)) == len(load_spec(name).jobs):
            return name
    return FT_SET


def ft_paths(profile: str | None = None, cache=None, progress: bool = True, seeds: int | None = None,
             set_name: str | None = None) -> list[dict]:  # fmt: skip
    """Direct interpolation from the walk of ``set_name`` (one of :data:`FT_SETS`; default
    :func:`ft_set`) at s = 0 to each of its built fast walks (s = 1, fine-tuned from that walk),
    and for contrast to a policy trained apart from the walk (no shared fine-tuning). ``seeds``:
    how many of the set's policies (default all built; quick: 1). FileNotFoundError naming the
    build command when none is built."""
    from pdlib.rl import policy as P

    profile = get_profile(profile)
    cfg = PathConfig.for_profile(profile)
    set_name = set_name or ft_set()
    if set_name not in FT_SETS:
        raise ValueError(f"unknown fine-tuned set {set_name!r}: use one of {sorted(FT_SETS)}")
    ends_of = FT_SETS[set_name]
    built = set_policies(set_name)
    if not built:
        raise FileNotFoundError(f"no policy of the set {set_name} is built yet: pdlib set build {set_name} --workers 2")
    built = built[: seeds or (1 if profile == "quick" else len(built))]
    walk = P.load(P.resolve(ends_of["walk"]))
    ends = [(f"walk -> {job} (fine-tuned from it)", P.load(f), "walk_fast") for job, f in built]
    ends.append((ends_of["apart_label"], P.load(P.resolve(ends_of["apart"])), ends_of["apart_motion"]))
    out = []
    for label, b, motion_b in ends:
        key = dict(a=policy_id(walk), b=policy_id(b))
        out.append(measure_path(lambda s, b=b: weight_policy(walk, b, s), "walk", motion_b, cfg, label=label,
                                cache=cache, key=key, progress=progress))  # fmt: skip
    return out


def ft_report(paths: list[dict]) -> dict:
    """Per path :func:`path_summary` and its points' medians, and the check of :data:`FT_MAX_FALLS`
    on the fine-tuned ones."""
    rows = [dict(path_summary(r), points=[{k: p[k] for k in ("s", "motion", "fall_rate", "forward_speed", "step_frequency",
                                                            "dtw")} for p in r["points"]]) for r in paths]  # fmt: skip
    ft = [r for r in rows if "fine-tuned" in r["label"]]
    worst = max((r["max_fall_rate"] for r in ft), default=float("nan"))
    check = dict(target=f"direct interpolation walk -> fine-tuned fast walk: <= {100 * FT_MAX_FALLS:.0f} % falls at every s",
                 worst_fall_rate=worst, paths=len(ft), ok=bool(ft) and worst <= FT_MAX_FALLS)  # fmt: skip
    return dict(settings=paths[0]["key"]["settings"] if paths else None, paths=rows, check=check)


def make_fig22_23(profile: str) -> list[Path]:
    """Figs. 22-23: the curves of :func:`ft_paths` (cached in ``runs/interpolation``), the
    report beside them in ``figures/``; prints the summary and the check."""
    import matplotlib.pyplot as plt

    from pdlib.config import atomic_path, figures_dir
    from pdlib.figures.morphology import runs_dir

    name = ft_set()
    paths = ft_paths(profile, cache=runs_dir() / "interpolation", set_name=name)
    fig, png = plot_paths(paths, "fig22_23_interpolation")
    plt.close(fig)
    rep = dict(set=name, walk=FT_SETS[name]["walk"], **ft_report(paths))
    out = figures_dir() / FT_REPORT
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(rep, indent=1))
    for r in rep["paths"]:
        print(f"{r['label']}: worst falls {100 * r['max_fall_rate']:.1f} % at s = {r['worst_s']:g}; forward speed "
              f"{r['speed_ends'][0]:.2f} -> {r['speed_ends'][1]:.2f} m/s (Spearman {r['speed_spearman']:.2f})")  # fmt: skip
    c = rep["check"]
    print(f"{c['target']}: worst {100 * c['worst_fall_rate']:.1f} % over {c['paths']} paths -> "
          f"{'met' if c['ok'] else 'NOT met'}")  # fmt: skip
    return [png, out]


def measured_fig22_23() -> str:
    """The gallery's line, read from the report."""
    from pdlib.config import figures_dir

    path = figures_dir() / FT_REPORT
    if not path.is_file():
        raise FileNotFoundError(f"{path.name} is not there yet: pdlib reproduce --only fig22_23")
    rep = json.loads(path.read_text())
    parts = [f"{r['label']}: worst {100 * r['max_fall_rate']:.0f} % at s = {r['worst_s']:g}" for r in rep["paths"]]
    s = rep["settings"]
    src = f"fast walks of {rep['set']} from {rep['walk']}; " if "set" in rep else ""
    return src + f"{s['rollouts']} rollouts of {s['seconds']:g} s per point; " + "; ".join(parts)
