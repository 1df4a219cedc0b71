"""Batched, seeded evaluation rollouts of a policy: falls, tracking error, body trajectories.

A *fall* is what ends an episode early in :class:`pdlib.sim.env.ImitationEnv`: a body other than the
feet (and the hands, for motions that need them) touches the ground, or the root drops more
than ``fall_height`` (0.5 m) below the reference. Floor motions (crawl, roll, getups) cannot fall
by that rule; as in the paper their fall rate is reported as 0 with ``fall_rate_defined=False``.

Each rollout starts at a random frame of the clip (seeded), with ``init_noise`` (default 0.02 rad
on every hinge, 0.2 rad/s on its velocity) so that no two rollouts are the same even from the
same frame (the T-pose has only one), and runs with the policy's mean action (no exploration
noise) for ``seconds`` or until the clip ends (non-cyclic clips).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from pdlib.body import motion as M
from pdlib.evaluation import fmd as F
from pdlib.evaluation import gait as G
from pdlib.evaluation import metrics as Mx
from pdlib.rl import policy as P
from pdlib.sim import rollout as R
from pdlib.sim.env import EnvConfig


def env_config_for(pol: P.Policy, **overrides) -> EnvConfig:
    """The environment a policy was trained in (motion, body, terrain, reward), with overrides
    (:meth:`pdlib.sim.env.EnvConfig.from_meta`, evaluation settings)."""
    return EnvConfig.from_meta(pol.meta, **overrides)


def rollouts(pol: P.Policy, n: int = 256, seconds: float = 10.0, seed: int = 0, batch: int = 256,
             record: bool = False, progress: bool = False, init_noise: float = 0.02, motion_metrics: bool = False,
             **env_overrides) -> dict:
    """Run ``n`` evaluation rollouts; returns per-rollout arrays and summary numbers.

    Keys: ``fell`` (n,) bool, ``seconds`` (n,) time survived, ``tracking_error`` (n,) metres,
    ``start_phase`` (n,) the clip's phase in [0, 1) at each start, ``fall_causes`` (a dict:
    for each cause, the number of falls it ended -- a body's name for a body that touched the
    ground, ``root_height`` for a root too far below the reference's, ``diverged`` for a
    simulation that blew up; one fall can have several causes), ``fall_rate``,
    ``fall_rate_defined``, ``mean_tracking_error``, ``wall_s``; with ``record``,
    ``sim_pos``/``sim_quat``/``ref_pos``/``ref_quat`` lists of (T_i, 15, 3|4) body trajectories
    and, from them, :func:`pdlib.evaluation.gait.gait`'s per-rollout forward speed and step
    frequency of the character and of its reference over the same time span.

    With ``motion_metrics`` also ``dtw`` (n,) metres and ``fmd`` (paper Sec. 4). DTW protocol:
    each rollout's cube point cloud against the reference's over the *same time span* from the
    same start (already retargeted to the body and aligned with the start, since the character
    starts on it): a rollout that falls after 1.8 s is compared with the reference's first 1.8 s.
    The paper scores DTW "for successful policies" and divides by the shorter sequence's length;
    against the whole 10-s reference one fall at 1.8 s scored 21.9 m although its tracking error
    was 0.15 m, and lifted the mean DTW of 16 walk rollouts from 0.71 to 2.03. The fall itself is
    what the fall rate counts; ``dtw_no_fall`` holds the rollouts that did not fall (NaN for the
    others), the paper's "successful" ones. FMD: all rollouts' windows against the clip's.
    """
    if motion_metrics:
        record = True
    res = R.run(pol, n=n, seconds=seconds, seed=seed, init_noise=init_noise, batch=batch, progress=progress,
                record=("poses",) if record else (), **env_overrides)  # fmt: skip
    fell, alive_s, err, start_phase, causes = (res["fell"], res["seconds"], res["tracking_error"], res["start_phase"],
                                               res["fall_causes"])  # fmt: skip
    rec = {k: res[k] for k in ("sim_pos", "sim_quat", "ref_pos", "ref_quat")} if record else {}
    defined = env_overrides.get("motion", pol.motion) not in M.FLOOR_MOTIONS
    out = dict(
        n=n, seconds_per_rollout=seconds, fell=fell, seconds=alive_s, tracking_error=err, start_phase=start_phase,
        fall_causes=causes, fall_rate=float(fell.mean()) if defined else 0.0, fall_rate_defined=defined,
        mean_tracking_error=float(err.mean()), wall_s=res["wall_s"],
    )  # fmt: skip
    if record:
        out.update(rec)
        out.update(G.gait(rec))
    if motion_metrics:
        out.update(_motion_metrics(pol, rec, env_overrides, fell))
    return out


def gait_summary(res: dict) -> dict:
    """``<key>_median`` of every :data:`pdlib.evaluation.gait.GAIT_KEYS` over the rollouts that
    did not fall (None where none did, or none could be measured), and ``speed_ratio_median``:
    the median of each such rollout's forward speed over its reference's, for rollouts whose
    reference moves at 0.2 m/s or more (None for a motion in place: punch, kick, jump)."""
    ok = ~np.asarray(res["fell"], bool)

    def med(x):
        x = np.asarray(x, np.float64)[ok]
        x = x[np.isfinite(x)]
        return round(float(np.median(x)), 5) if len(x) else None

    out = {f"{k}_median": med(res[k]) for k in G.GAIT_KEYS}
    v, ref = np.asarray(res["forward_speed"]), np.asarray(res["ref_forward_speed"])
    moving = np.isfinite(ref) & (ref >= 0.2)
    with np.errstate(divide="ignore", invalid="ignore"):
        out["speed_ratio_median"] = med(np.where(moving, v / np.where(moving, ref, 1.0), np.nan))
    return out


def summary(pol: P.Policy, n: int = 256, seconds: float = 10.0, seed: int = 0, motion_metrics: bool = True,
            progress: bool = False, **env_overrides) -> dict:
    """The numbers ``pdlib eval`` prints (and a set's manifest records) for ``n`` rollouts: fall
    rate, tracking error, seconds survived, fall rate by start phase and fall causes, and with
    ``motion_metrics`` DTW (mean, std, median), FMD and the gait (:func:`gait_summary`: forward
    speed and step frequency against the reference's). Plain JSON types."""
    res = rollouts(pol, n=n, seconds=seconds, seed=seed, progress=progress, motion_metrics=motion_metrics,
                   **env_overrides)  # fmt: skip
    out = dict(motion=env_overrides.get("motion", pol.motion), rollouts=res["n"], seconds=seconds,
               fall_rate=res["fall_rate"], fall_rate_defined=res["fall_rate_defined"],
               tracking_error=round(res["mean_tracking_error"], 5),
               mean_seconds_survived=round(float(res["seconds"].mean()), 3), wall_s=round(res["wall_s"], 2))  # fmt: skip
    if res["fall_rate_defined"]:  # ten bins of the clip phase each rollout started at
        out["fall_rate_by_start_phase"] = [None if f is None else round(f, 3)
                                           for f in fall_rate_by_phase(res["fell"], res["start_phase"])]  # fmt: skip
        out["fall_causes"] = res["fall_causes"]
    if "dtw_mean" in res:
        nf = res["dtw_no_fall"]
        out.update(dtw_mean=round(res["dtw_mean"], 5), dtw_std=round(res["dtw_std"], 5),
                   dtw_median=round(float(np.nanmedian(res["dtw"])), 5),
                   dtw_median_no_fall=round(float(np.nanmedian(nf)), 5) if np.isfinite(nf).any() else None,
                   fmd=round(res["fmd"], 4), dtw_protocol="same time span as the rollout survived")  # fmt: skip
    if "forward_speed" in res:
        out.update(gait_summary(res))
    return out


def summary_key(s: dict, seed: int) -> str:
    """The metadata ``metrics`` key of a :func:`summary`, e.g. ``eval_256x10s_seed0``."""
    return f"eval_{s['rollouts']}x{s['seconds']:g}s_seed{seed}"


def store_summary(path, pol: P.Policy, s: dict, seed: int = 0):
    """Keep a :func:`summary` in the policy file's metadata (``metrics``), rewritten atomically."""
    pol.meta.setdefault("metrics", {})[summary_key(s, seed)] = s
    P.save(path, pol.actor, {k: v for k, v in pol.meta.items() if k != "format_version"})


def fall_rate_by_phase(fell: np.ndarray, start_phase: np.ndarray, bins: int = 10) -> list:
    """Fraction of rollouts that fell, by the clip phase they started at: ``bins`` equal bins of
    [0, 1), ``None`` for a bin no rollout started in. Where a policy's falls come from: a few bad
    start phases (a hard segment that it never learned) or everywhere alike."""
    fell, start_phase = np.asarray(fell, bool), np.asarray(start_phase, float)
    if fell.shape != start_phase.shape:
        raise ValueError(f"fell {fell.shape} and start_phase {start_phase.shape} must have the same shape")
    k = np.clip((start_phase * bins).astype(int), 0, bins - 1)
    return [float(fell[k == b].mean()) if np.any(k == b) else None for b in range(bins)]


def rollout_clouds(rec: dict, morph) -> tuple[list[int], list[np.ndarray], list[np.ndarray]]:
    """``(keep, sims, refs)``: the cube point clouds (T_i, 120, 3) of the recorded rollouts
    (:func:`rollouts` with ``record=True``) that lived at least 2 steps (their indices ``keep``),
    and of the reference over the same time span from the same start (the DTW protocol of
    :func:`rollouts`). ``morph``: the body the rollouts ran on."""
    centres = M.cube_centres(morph)
    keep = [i for i, p in enumerate(rec["sim_pos"]) if len(p) >= 2]
    sims = [M.point_cloud_from_poses(rec["sim_pos"][i], rec["sim_quat"][i], centres) for i in keep]
    refs = [M.point_cloud_from_poses(rec["ref_pos"][i][: len(rec["sim_pos"][i])],
                                     rec["ref_quat"][i][: len(rec["sim_pos"][i])], centres) for i in keep]  # fmt: skip
    return keep, sims, refs


FMD_STRIDE = 17  # frames between the simulated windows pooled for FMD (window K = 34)


def _motion_metrics(pol: P.Policy, rec: dict, env_overrides: dict, fell: np.ndarray) -> dict:
    """DTW per rollout (against the reference over the same span) and the pooled FMD, from
    recorded body trajectories."""
    cfg = env_config_for(pol, **env_overrides)
    keep, sims, refs = rollout_clouds(rec, cfg.morph)
    dtw = np.full(len(rec["sim_pos"]), np.nan)
    dtw[keep] = Mx.dtw_distance_batch(sims, refs)
    enc = F.load_encoder()
    long_sims = [s for s in sims if len(s) >= enc.cfg.window]
    # pooled windows of all rollouts: every window would be ~50 KB x 270 per 10-s rollout (13 GB
    # for 1024 rollouts), so simulated windows are taken every FMD_STRIDE frames (half-overlapping)
    if long_sims and cfg.motion != "tpose":
        ref_cloud = F.clip_cloud(M.load_clip(cfg.motion), cfg.morph)
        fmd_value = float(F.fmd(long_sims, ref_cloud, enc, stride=FMD_STRIDE, ref_stride=1))
    else:
        fmd_value = float("nan")
    dtw_no_fall = np.where(fell, np.nan, dtw)
    return dict(dtw=dtw, dtw_mean=float(np.nanmean(dtw)), dtw_std=float(np.nanstd(dtw)), dtw_no_fall=dtw_no_fall,
                fmd=fmd_value)  # fmt: skip


def snapshot_curve(run_dir, n: int = 64, seconds: float = 10.0, seed: int = 0) -> list[dict]:
    """Quality against training wall time: evaluate every ``<run>/snapshots/*.policy`` and the final one.

    Returns rows ``{wall_s, samples, fall_rate, tracking_error, mean_seconds}``, by wall time.
    """
    from pathlib import Path

    run = Path(run_dir)
    files = sorted((run / "snapshots").glob("*.policy")) + sorted(run.glob("*.policy"))
    if not files:
        raise FileNotFoundError(f"no policy files in {run} or {run / 'snapshots'}: is it a `pdlib train --out` folder?")
    rows = []
    for f in files:
        pol = P.load(f)
        res = rollouts(pol, n=n, seconds=seconds, seed=seed)
        rows.append(dict(file=f.name, wall_s=pol.meta["wall_s"], samples=pol.meta["samples"], fall_rate=res["fall_rate"],
                         tracking_error=res["mean_tracking_error"], mean_seconds=float(res["seconds"].mean())))  # fmt: skip
    return sorted(rows, key=lambda r: r["wall_s"])


def fall_rate(policy, n: int = 1024, seconds: float = 10.0, seed: int = 0, **env_overrides) -> dict:
    """Falling rate over ``n`` seeded rollouts of ``seconds`` each (Won and Lee 2019; paper Sec. 4).

    A fall is what ends an episode early in :class:`pdlib.sim.env.ImitationEnv`: a forbidden body
    touches the ground (any but the feet; hands too are allowed for cartwheel, crawl, roll,
    getups, backflip) or the root drops 0.5 m below the reference. For motions that lie on the
    floor (crawl, roll, getups) the rate is reported as 0 with ``defined=False``, as in the paper.
    ``policy``: a :class:`pdlib.rl.policy.Policy`, a file or a shipped name. Returns
    ``{"fall_rate", "defined", "falls", "n", "wall_s"}``.
    """
    pol = policy if isinstance(policy, P.Policy) else P.load(P.resolve(policy))
    res = rollouts(pol, n=n, seconds=seconds, seed=seed, **env_overrides)
    return dict(fall_rate=res["fall_rate"], defined=res["fall_rate_defined"], falls=int(res["fell"].sum()), n=n,
                wall_s=res["wall_s"])  # fmt: skip


####################################################################################################
# Comparing policy kinds on one test condition (paper Figs. 8 and 11)
####################################################################################################

POLICY_KINDS = ("generated", "rl", "default")  # DM-generated, RL-trained for the condition, naive default
METRICS = ("dtw", "fmd", "fall")


def compare_policies(rollouts: dict, refs, encoder=None, floor_motion: bool = False, fmd_ref=None,
                     fmd_stride: int = 1) -> dict[str, dict[str, np.ndarray]]:  # fmt: skip
    """Per-rollout DTW, FMD and fall flags for each policy kind of one test condition (paper Fig. 8).

    ``rollouts``: ``{kind: {"pc": clouds, "fell": (R,) bool}}`` with kinds such as
    ``"generated"``, ``"rl"``, ``"default"``; ``clouds`` is (R, T, 120, 3) or a list of (T_r, 120, 3)
    simulated at the encoder's 30 Hz. ``refs``: the ground truth for DTW, one cloud (m, 120, 3)
    shared by every rollout, or ``{kind: [R clouds]}`` realigned per rollout
    (:func:`pdlib.evaluation.metrics.reference_point_cloud`). ``encoder``: a :class:`pdlib.evaluation.fmd.MotionEncoder` (None: FMD
    left out). ``fmd_ref``: the ground truth for FMD, one cloud (default: ``refs``; a good
    choice is ``fmd.clip_cloud(clip, morph)``, every phase of the clip once). ``floor_motion``:
    the paper sets the fall rate to zero for motions on the floor (``motion.FLOOR_MOTIONS``).

    Returns ``{kind: {"dtw": (R,) metres, "fmd": (R,), "fall": (R,) 0/1}}``: distributions, not
    means -- the paper compares the spread of the generated policy with the RL-trained one.
    Each rollout's FMD compares its own windows with the reference's (as the box plots of
    paper Fig. 11 show one value per replay); a rollout shorter than the window has NaN FMD.
    """
    out: dict[str, dict[str, np.ndarray]] = {}
    for kind, ro in rollouts.items():
        pcs = list(ro["pc"])
        fell = np.asarray(ro.get("fell", np.zeros(len(pcs))), dtype=float).reshape(-1)
        if len(fell) != len(pcs):
            raise ValueError(f"{kind}: {len(pcs)} clouds but {len(fell)} fall flags")
        ref = refs[kind] if isinstance(refs, dict) else refs
        res = {"dtw": Mx.dtw_distance_batch(pcs, ref), "fall": np.zeros_like(fell) if floor_motion else fell}
        if encoder is not None:
            res["fmd"] = F.fmd_per_rollout(pcs, fmd_ref if fmd_ref is not None else ref, encoder, stride=fmd_stride)
        out[kind] = res
    return out


def summarise(results: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, float]]:
    """Median DTW / FMD and mean fall rate (%) per policy kind -- the numbers behind the boxes."""
    table = {}
    for kind, res in results.items():
        row = {}
        for k, v in res.items():
            v = np.asarray(v, dtype=float)
            row[k] = float(100 * np.nanmean(v)) if k == "fall" else float(np.nanmedian(v))
        table[kind] = row
    return table


def as_rollouts(pcs: Sequence[np.ndarray], fell=None) -> dict:
    """``{"pc": pcs, "fell": fell}`` for :func:`compare_policies` (``fell`` default: none fell)."""
    return {"pc": list(pcs), "fell": np.zeros(len(pcs)) if fell is None else np.asarray(fell)}
