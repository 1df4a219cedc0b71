"""Generated policies for bodies never trained on, measured (paper Sec. 5.1, Figs. 10 and 11).

The question of the paper's headline: a diffusion model trained on the policies of ten bodies
(``walk_morph``'s train split, 4 seeds each) generates, for a body it has never seen, a policy
that walks about as well as one trained by RL for that body, where the default policy run
unchanged on that body falls. This module measures it, method against method:

* ``generated``: DDIM sample of the morphology model (:func:`pdlib.diffusion.generate.sample_policy`);
* ``rl``: the set's RL-trained test policy for that body (the spec's test split);
* ``default``: the naive baseline, the set's CNP (``base/walk``) run unchanged on that body;
* ``nearest``: the policy of the nearest training body (:func:`pdlib.diffusion.baselines.nearest`);
* ``linear``: least squares of theta on the 10 body scalars
  (:class:`pdlib.diffusion.baselines.LinearRegression`), fitted on the model's training policies.

Each runs ``rollouts`` seeded rollouts (:func:`pdlib.evaluation.evaluate.rollouts`), scored per
rollout by DTW against the retargeted reference over the same span and by FMD against the clip
(:func:`pdlib.evaluation.evaluate.compare_policies`), and the falls. :func:`compare_methods`
returns plain JSON types and can cache them; :func:`summary_table` and :func:`target_check`
compute the numbers the issue asks for (never typed in); :func:`fig11` draws the boxes and
:func:`fig10` films the naive policy against the generated one beside the reference.

A test body whose RL policy is not built yet is measured without ``rl`` and the result says so
(``skipped``); nothing else changes when the set is complete.
"""

from __future__ import annotations

import hashlib
import json
import textwrap
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pdlib.config import atomic_path, get_profile

SET = "walk_morph"
METHODS = ("generated", "rl", "default", "nearest", "linear")
"""the methods compared on each test body, in the order the figures show them"""
SAMPLE_METHOD = {"generated": "diffusion", "nearest": "nearest", "linear": "linear"}
"""methods made from the model's training policies -> ``generate.sample_policy``'s ``method``"""
FIG10_BODIES = ("A+D", "A+J")  # where base/walk falls most on the midpoints (issue 17: 78 % and 81 %)


####################################################################################################
# The test bodies of a set
####################################################################################################


@dataclass(frozen=True)
class HeldOutBody:
    """One body of a set's test split and its RL-trained reference policy (if built)."""

    body: str
    """the body in the kit's body syntax (``"A+D"``, ``"A+3D"``)"""
    job: str
    """the job's name in the set (its file is ``<job>.policy``)"""
    file: str | None
    """the RL policy file, None while the job is not built"""
    sha256: str | None
    """the file's SHA-256 from the manifest"""


def _spec_and_folder(set_name):
    from pdlib.policyset.builder import load_spec, read_manifest

    spec = load_spec(set_name)
    folder = spec.default_out()
    return spec, folder, read_manifest(folder, spec)


def set_test_bodies(set_name=SET) -> list[HeldOutBody]:
    """The bodies of the spec's test split, in the spec's order (one per body: the lowest seed)."""
    spec, folder, man = _spec_and_folder(set_name)
    out, seen = [], set()
    for j in spec.jobs:
        if j.split != "test" or j.body in seen:
            continue
        seen.add(j.body)
        e = man["jobs"].get(j.name)
        present = e is not None and (folder / e["file"]).is_file()
        out.append(HeldOutBody(j.body, j.name, str(folder / e["file"]) if present else None, e["sha256"] if present else None))
    if not out:
        raise ValueError(f"set {spec.name} has no test split: add a [[group]] with split = \"test\" to {spec.path}")
    return out


####################################################################################################
# The morphology model
####################################################################################################


def one_per_body(ps):
    """The lowest-seed policy of each training (body, terrain) (the quick profile's "few policies")."""
    seen, idx = set(), []
    for i, m in enumerate(ps.meta):
        c = m.get("condition", {})
        key = (c.get("body", ps.labels[i]), json.dumps(c.get("terrain"), sort_keys=True))
        if key not in seen:
            seen.add(key)
            idx.append(i)
    return ps.subset(idx)


def _fingerprint(ps) -> list:
    return sorted((label, (m or {}).get("sha256")) for label, m in zip(ps.labels, ps.meta or [None] * len(ps)))


def morphology_model(profile: str | None = None, set_name=SET, out_dir=None, retrain: bool = False,
                     progress: bool = True, log=print, cond: str = "morph", **overrides):  # fmt: skip
    """The DiT conditioned on the 10 body scalars, trained on the set's train split (10 % held out
    for validation, paper Table 1), as a :class:`~pdlib.diffusion.dm.PolicyDiffusion`.
    ``set_name`` may list several sets and ``cond`` be ``"morph_terrain"`` (10 + 2 scalars: the
    terrain model of :mod:`pdlib.figures.terrain`).

    ``quick``: the tiny DiT, 150 steps, one policy per training body; ``full``: the small DiT on
    every training policy until the validation loss plateaus (``dm.TrainConfig.for_profile``;
    ``overrides`` change any field). With ``out_dir``, a checkpoint there made with the same
    config from the same policy files (names and SHA-256) is loaded instead of retrained
    (``retrain`` forces training), and one whose training was interrupted is resumed from it; the
    model then carries ``checkpoint_sha256``."""
    from pdlib.diffusion import dm
    from pdlib.policyset import dataset as policyset

    profile = get_profile(profile)
    ps = policyset.load(set_name, split="train", cond=cond)
    if profile == "quick":
        ps = one_per_body(ps)
    cfg = dm.TrainConfig.for_profile(profile, cond="scalar", **overrides)
    return train_or_load(ps, cfg, out_dir, retrain=retrain, progress=progress, log=log)


def train_or_load(ps, cfg, out_dir=None, retrain: bool = False, progress: bool = True, log=print):
    """A :class:`~pdlib.diffusion.dm.PolicyDiffusion` trained on the policy set ``ps`` with
    ``cfg``; with ``out_dir``, a checkpoint there made with the same config from the same policy
    files (names and SHA-256) is loaded instead (``retrain`` forces training); one written on the
    way by a training that was interrupted is resumed."""
    from pdlib.diffusion import dm, generate

    ckpt = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
    if ckpt is not None and ckpt.is_file() and not retrain:
        pd = generate.load_model(ckpt)
        have = _fingerprint(pd.train_set) + (_fingerprint(pd.val_set) if pd.val_set is not None else [])
        if pd.cfg.state() == cfg.state() and sorted(have) == _fingerprint(ps):
            if pd.finished:
                if log:
                    log(f"diffusion model: loaded {ckpt} (step {pd.step}, {len(pd.train_set)} + "
                        f"{len(pd.val_set) if pd.val_set else 0} policies)")  # fmt: skip
                return pd
            if log:  # an interrupted training: go on from its last checkpoint
                log(f"diffusion model: {ckpt} stopped at step {pd.step} of {cfg.steps}: resuming")
            dm.train(ps, cfg, out_dir=out_dir, resume=True, progress=progress, log=log)
            return generate.load_model(ckpt)
        if log:
            log(f"diffusion model: {ckpt} was made from other policies or settings: training again")
    pd = dm.train(ps, cfg, out_dir=out_dir, progress=progress, log=log)
    return generate.load_model(ckpt) if ckpt is not None else pd


def _as_model(model):
    """A PolicyDiffusion as is, or one loaded from a checkpoint or run folder."""
    from pdlib.diffusion import generate
    from pdlib.diffusion.dm import PolicyDiffusion

    return model if isinstance(model, PolicyDiffusion) else generate.load_model(model)


def model_checksum(pd) -> str:
    """The checkpoint file's SHA-256 (``generate.load_model`` sets it), else a SHA-256 of the EMA
    weights, the step and the training policies' names (a model trained in memory)."""
    sha = getattr(pd, "checkpoint_sha256", None)
    if sha:
        return sha
    h = hashlib.sha256()
    for k, v in sorted(pd.ema.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().numpy().tobytes())
    h.update(json.dumps([pd.step, pd.train_set.labels]).encode())
    return "mem-" + h.hexdigest()


####################################################################################################
# Comparing the methods on the test bodies
####################################################################################################


@dataclass
class RolloutSettings:
    """The settings every method-against-method comparison shares (Figs. 11, 12, 17)."""

    rollouts: int = 200
    """seeded rollouts per body and method (paper Fig. 11: 200 replays)"""
    seconds: float = 10.0
    """length of a rollout, seconds (the set's evaluation: 10 s)"""
    seed: int = 0
    """seed of the rollouts (start frames and start noise); the same for every method"""
    sample_seed: int = 0
    """DDIM seed of the generated policy"""
    ddim_steps: int = 50
    """DDIM steps of the generated policy"""

    def _check(self, methods, known) -> None:
        """ValueError for a method not in ``known``, fewer than 1 rollout or a length <= 0."""
        bad = [m for m in methods if m not in known]
        if bad:
            raise ValueError(f"unknown methods {bad}: choose from {known}")
        if self.rollouts < 1 or not self.seconds > 0:
            raise ValueError(f"rollouts >= 1 and seconds > 0, got {self.rollouts}, {self.seconds}")


@dataclass
class CompareConfig(RolloutSettings):
    """How :func:`compare_methods` measures each (test body, method)."""

    fmd_stride: int = 1
    """frames between the windows of one rollout's FMD (1: every window; 2 halves the FMD time)"""
    bodies: tuple | None = None
    """test bodies to measure (None: the whole test split, 18 for walk_morph)"""
    methods: tuple = METHODS
    """methods to compare, a subset of :data:`METHODS`"""

    @classmethod
    def for_profile(cls, profile: str | None = None, **overrides) -> "CompareConfig":
        """``full``: 200 rollouts of 10 s on every test body; ``quick``: 16 rollouts of 4 s on
        A+D and A+J, FMD every second window."""
        profile = get_profile(profile)
        base = dict(rollouts=16, seconds=4.0, fmd_stride=2, bodies=FIG10_BODIES) if profile == "quick" else {}
        base.update(overrides)
        return cls(**base)

    def __post_init__(self):
        self._check(self.methods, METHODS)
        if self.fmd_stride < 1:
            raise ValueError(f"fmd_stride >= 1, got {self.fmd_stride}")
        if self.bodies is not None:
            self.bodies = tuple(self.bodies)
        self.methods = tuple(self.methods)


class MissingPolicy(LookupError):
    """A method has no policy for a body (the set's RL test policy is not built yet)."""


def method_policy(method: str, tb: HeldOutBody, model, cfg: CompareConfig, cnp: str):
    """``(policy, env_overrides)`` of ``method`` for test body ``tb``; :class:`MissingPolicy` with
    a message naming the job and the command that builds it when the RL policy is missing."""
    from pdlib.diffusion import generate
    from pdlib.rl import policy as P

    if method == "rl":
        if tb.file is None:
            raise MissingPolicy(f"the RL test policy {tb.job} for {tb.body} is not built yet (pdlib set build "
                                f"walk_morph): method 'rl' skipped for {tb.body}")  # fmt: skip
        return P.load(tb.file), {}
    if method == "default":
        return P.load(P.resolve(cnp)), {"morph": tb.body}  # the CNP on another body, unchanged
    return generate.sample_policy(model, tb.body, seed=cfg.sample_seed, ddim_steps=cfg.ddim_steps,
                                  method=SAMPLE_METHOD[method], name=f"{method}-{tb.body}"), {}  # fmt: skip


def _plain(a) -> list:
    """Floats (NaN -> None) for JSON."""
    return [None if not np.isfinite(x) else round(float(x), 6) for x in np.asarray(a, float).reshape(-1)]


def measure(pol, cfg: CompareConfig, encoder=None, fmd_refs: dict | None = None, **env_overrides) -> dict:
    """Per-rollout ``dtw`` (metres), ``fmd``, ``fall`` (0/1) and ``seconds`` survived of ``pol``
    over ``cfg.rollouts`` seeded rollouts, plus ``fall_rate`` and ``wall_s``; plain JSON types
    (NaN as None: a rollout shorter than the FMD window, or one that fell at once)."""
    from pdlib.body import motion as M
    from pdlib.evaluation import evaluate as E
    from pdlib.evaluation import fmd as F

    t0 = time.perf_counter()
    encoder = encoder or F.load_encoder()
    res = E.rollouts(pol, n=cfg.rollouts, seconds=cfg.seconds, seed=cfg.seed, record=True, **env_overrides)
    ecfg = E.env_config_for(pol, **env_overrides)
    keep, sims, refs = E.rollout_clouds(res, ecfg.morph)
    key = (ecfg.motion, ecfg.morph)
    fmd_refs = {} if fmd_refs is None else fmd_refs  # one clip cloud per (motion, body)
    if key not in fmd_refs:
        fmd_refs[key] = F.clip_cloud(M.load_clip(ecfg.motion), ecfg.morph)
    dtw, fmd_v = np.full(cfg.rollouts, np.nan), np.full(cfg.rollouts, np.nan)
    if keep:
        out = E.compare_policies({"m": E.as_rollouts(sims, res["fell"][keep])}, {"m": refs}, encoder=encoder,
                                 fmd_ref=fmd_refs[key], fmd_stride=cfg.fmd_stride)["m"]  # fmt: skip
        dtw[keep], fmd_v[keep] = out["dtw"], out["fmd"]
    return dict(dtw=_plain(dtw), fmd=_plain(fmd_v), fall=[int(f) for f in res["fell"]],
                seconds=_plain(res["seconds"]), fall_rate=float(res["fall_rate"]),
                wall_s=round(time.perf_counter() - t0, 2))  # fmt: skip


def cache_key(model, set_name, cfg: CompareConfig) -> dict:
    """Everything a result depends on: the model's checksum, every setting, the set's spec, the
    RL test policies' SHA-256 (None while missing) and the naive policy's file."""
    from pdlib.rl import policy as P

    spec, _, _ = _spec_and_folder(set_name)
    cnp = spec.jobs[0].cnp
    return dict(set=spec.name, spec_sha256=spec.sha256, model_sha256=model_checksum(model), settings=asdict(cfg),
                rl={tb.body: tb.sha256 for tb in set_test_bodies(set_name)}, cnp=cnp,
                cnp_sha256=P.file_sha256(P.resolve(cnp)))  # fmt: skip


def _key_hash(key: dict) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _entry_path(result_path: Path, key: dict, body: str, method: str) -> Path:
    """Where one (body, method) measurement is kept beside the whole result, under a key of what
    it alone depends on: so a new RL test policy or another list of bodies re-measures only what
    changed. Rollout settings but not the lists of bodies and methods; the model for the methods
    made from it, the file for ``rl`` and ``default``."""
    settings = {k: v for k, v in key["settings"].items() if k not in ("bodies", "methods")}
    made_by = {"rl": key["rl"].get(body), "default": key["cnp_sha256"]}.get(method, key["model_sha256"])
    if method != "generated":
        settings = {k: v for k, v in settings.items() if k not in ("sample_seed", "ddim_steps")}
    e = dict(set=key["set"], spec_sha256=key["spec_sha256"], settings=settings, body=body, method=method, made_by=made_by)
    return result_path.parent / f"{result_path.stem.rsplit('_', 1)[0]}_entries" / f"{body}_{method}_{_key_hash(e)[:16]}.json"


def compare_methods(model, cfg: CompareConfig | None = None, set_name=SET, cache=None, progress: bool = True,
                    log=print) -> dict:  # fmt: skip
    """Every method of ``cfg.methods`` on every test body of ``cfg.bodies``: per-rollout DTW, FMD,
    falls (:func:`measure`), and how each policy was made.

    ``model``: a :class:`~pdlib.diffusion.dm.PolicyDiffusion` (or a checkpoint or run folder).
    ``cache``: a folder; the result is kept there as ``fig11_<key>.json`` under a key of
    :func:`cache_key` and read back when nothing changed. Returns ``{"key", "key_sha256",
    "bodies": {body: {method: measure(...) + {"policy": ...}}}, "skipped": [{"body", "method",
    "reason"}], "wall_s"}`` in plain JSON types."""
    from pdlib.config import progress_bar as tqdm

    from pdlib.evaluation import fmd as F

    cfg = cfg or CompareConfig.for_profile()
    model = _as_model(model)
    spec, _, _ = _spec_and_folder(set_name)
    tbs = {tb.body: tb for tb in set_test_bodies(set_name)}
    bodies = list(cfg.bodies) if cfg.bodies is not None else list(tbs)
    unknown = [b for b in bodies if b not in tbs]
    if unknown:
        raise ValueError(f"{unknown} are not test bodies of {spec.name} (its test split: {', '.join(tbs)})")
    key = cache_key(model, set_name, cfg)
    digest = _key_hash(key)
    path = Path(cache) / f"fig11_{spec.name}_{digest[:16]}.json" if cache is not None else None
    if path is not None and path.is_file():
        got = json.loads(path.read_text())
        if got.get("key_sha256") == digest:
            if log:
                log(f"compare_methods: cached result {path}")
            return got
    t0 = time.perf_counter()
    encoder, fmd_refs = F.load_encoder(), {}
    out = dict(key=key, key_sha256=digest, bodies={b: {} for b in bodies}, skipped=[])
    pairs = [(b, m) for b in bodies for m in cfg.methods]
    bar = tqdm(pairs, desc="fig11", unit="policy", disable=not progress)
    for body, method in bar:
        bar.set_postfix_str(f"{body} {method}")
        entry = None if path is None else _entry_path(path, key, body, method)
        if entry is not None and entry.is_file():
            out["bodies"][body][method] = json.loads(entry.read_text())
            continue
        try:
            pol, over = method_policy(method, tbs[body], model, cfg, key["cnp"])
        except MissingPolicy as e:
            out["skipped"].append(dict(body=body, method=method, reason=str(e)))
            if log:
                log(f"compare_methods: {e}")
            continue
        r = measure(pol, cfg, encoder, fmd_refs, **over)
        r["policy"] = _describe(pol, method, over)
        r = json.loads(json.dumps(r))
        out["bodies"][body][method] = r
        if entry is not None:
            entry.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(entry) as tmp:
                tmp.write_text(json.dumps(r))
    bar.close()
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    out = json.loads(json.dumps(out))  # the same plain types as a cached result (tuples become lists)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(out))
    return out


def _describe(pol, method: str, over: dict) -> dict:
    g = pol.meta.get("generated", {})
    d = dict(name=pol.meta.get("name"), method=method)
    if method == "default":
        d["run_on"] = over.get("morph")
    for k in ("model_sha256", "ddim_steps", "seed", "nearest"):
        if g.get(k) is not None:
            d[k] = g[k]
    return d


####################################################################################################
# The numbers: summary table and the target check
####################################################################################################


def fall_rates(results: dict) -> dict[str, dict[str, float]]:
    """``{body: {method: fall rate in [0, 1]}}`` of a :func:`compare_methods` result."""
    return {b: {m: float(np.mean(r["fall"])) for m, r in ms.items()} for b, ms in results["bodies"].items()}


def _nanmedian(v) -> float | None:
    a = np.asarray(v, float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if len(a) else None


def summary_table(results: dict) -> list[dict]:
    """One row per (body, method): rollouts, fall rate (%), DTW median (m), FMD median; then one
    row per method over all bodies (``body = "all"``): the median of the bodies' fall rates and of
    their DTW and FMD medians (the bodies measured for that method)."""
    rows = []
    for body, ms in results["bodies"].items():
        for m in METHODS:
            if m in ms:
                r = ms[m]
                rows.append(dict(body=body, method=m, rollouts=len(r["fall"]), fall_rate_pct=100 * float(np.mean(r["fall"])),
                                 dtw_median=_nanmedian(r["dtw"]), fmd_median=_nanmedian(r["fmd"])))  # fmt: skip
    for m in METHODS:
        mine = [r for r in rows if r["method"] == m]
        if mine:
            rows.append(dict(body="all", method=m, rollouts=sum(r["rollouts"] for r in mine), bodies=len(mine),
                             fall_rate_pct=float(np.median([r["fall_rate_pct"] for r in mine])),
                             dtw_median=_nanmedian([r["dtw_median"] for r in mine if r["dtw_median"] is not None]),
                             fmd_median=_nanmedian([r["fmd_median"] for r in mine if r["fmd_median"] is not None])))  # fmt: skip
    return rows


def format_table(rows: list[dict]) -> str:
    """The summary table as Markdown."""
    f = lambda x, d: "n/a" if x is None else f"{x:.{d}f}"  # noqa: E731
    lines = ["| body | method | rollouts | fall rate (%) | DTW median (m) | FMD median |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['body']} | {r['method']} | {r['rollouts']} | {r['fall_rate_pct']:.1f} | "
                     f"{f(r['dtw_median'], 3)} | {f(r['fmd_median'], 2)} |")  # fmt: skip
    return "\n".join(lines)


def target_check(rates: dict, method: str = "generated", tol_pp: float = 5.0, naive_above: float = 0.20) -> dict:
    """Issue 17's target on the test bodies, for ``method`` (the generated policy, or a baseline):

    1. ``within_rl``: the median over bodies of ``method``'s fall rate is within ``tol_pp``
       percentage points of the RL test policies' median, over the bodies that have both;
    2. ``below_naive``: on every body where the naive baseline (``default``) falls in more than
       ``naive_above``, ``method`` falls less often than it.

    ``rates``: ``{body: {method: fall rate in [0, 1]}}`` (:func:`fall_rates`). Each part is
    True/False, or None when it cannot be checked (no body with an RL policy; no body where the
    naive one falls that often); ``ok`` is False if a part failed, None if a part could not be
    checked, else True."""
    both = [b for b, r in rates.items() if method in r and "rl" in r]
    within = dict(bodies=both, ok=None)
    if both:
        a, b = float(np.median([rates[x][method] for x in both])), float(np.median([rates[x]["rl"] for x in both]))
        within.update(method_median_pct=100 * a, rl_median_pct=100 * b, diff_pp=100 * (a - b),
                      ok=bool(abs(100 * (a - b)) <= tol_pp + 1e-9))  # fmt: skip
    hard = {x: r for x, r in rates.items() if method in r and "default" in r and r["default"] > naive_above}
    per = {x: dict(default_pct=100 * r["default"], method_pct=100 * r[method], ok=bool(r[method] < r["default"]))
           for x, r in hard.items()}  # fmt: skip
    below = dict(bodies=per, ok=all(v["ok"] for v in per.values()) if per else None)
    parts = [within["ok"], below["ok"]]
    ok = False if False in parts else (None if None in parts else True)
    return dict(method=method, tol_pp=tol_pp, naive_above_pct=100 * naive_above, within_rl=within,
                below_naive=below, ok=ok)  # fmt: skip


def format_check(check: dict) -> str:
    """Lines of prose for a :func:`target_check` result."""
    m, w, b = check["method"], check["within_rl"], check["below_naive"]
    word = {True: "MET", False: "NOT MET", None: "NOT CHECKED"}
    if w["ok"] is None:
        l1 = f"{m} within {check['tol_pp']:g} points of RL: {word[None]} (no test body has its RL policy yet)"
    else:
        l1 = (f"{m} within {check['tol_pp']:g} points of RL: {word[w['ok']]}: median fall rate {w['method_median_pct']:.1f} % "
              f"against RL's {w['rl_median_pct']:.1f} % ({w['diff_pp']:+.1f} pp, {len(w['bodies'])} bodies)")  # fmt: skip
    if b["ok"] is None:
        l2 = f"{m} below naive where naive > {check['naive_above_pct']:g} %: {word[None]} (no such body measured)"
    else:
        det = ", ".join(f"{x} {v['method_pct']:.0f} % vs {v['default_pct']:.0f} %" for x, v in b["bodies"].items())
        l2 = f"{m} below naive where naive > {check['naive_above_pct']:g} %: {word[b['ok']]} ({det})"
    return f"{l1}\n{l2}\noverall: {word[check['ok']]}"


def report(results: dict) -> dict:
    """The JSON summary beside Fig. 11: settings, skipped methods, the table and the checks of the
    generated policy and both baselines (no per-rollout values)."""
    rates = fall_rates(results)
    checks = {m: target_check(rates, m) for m in ("generated", "nearest", "linear")
              if any(m in r for r in rates.values())}  # fmt: skip
    return dict(key=results["key"], skipped=results["skipped"], wall_s=results.get("wall_s"),
                table=summary_table(results), checks=checks)  # fmt: skip


####################################################################################################
# Fig. 11 and Fig. 10
####################################################################################################


def fig11(results: dict, name: str = "fig11_morphology_test", per_row: int = 9):
    """Paper Fig. 11: DTW, FMD and fall rate per test body (stacked panels), the methods side by
    side, at most ``per_row`` bodies per block of three panels (walk_morph: the midpoints A+X,
    then the three-quarter bodies A+3X); saved as ``figures/<name>.png``. Returns ``(figure, path)``."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    groups = {b: {m: {k: np.asarray(r[k], float) for k in ("dtw", "fmd", "fall")} for m, r in ms.items()}
              for b, ms in results["bodies"].items() if ms}  # fmt: skip
    if not groups:
        raise ValueError("no (body, method) was measured: nothing to plot")
    kinds = [m for m in METHODS if any(m in g for g in groups.values())]
    n = max(len(r["fall"]) for ms in results["bodies"].values() for r in ms.values())
    title = f"Test bodies never trained on: {n} rollouts of {results['key']['settings']['seconds']:g} s each (cf. paper Fig. 11)"
    if results["skipped"]:
        missing = sorted({s["body"] for s in results["skipped"] if s["method"] == "rl"})
        if missing:
            title += f"\nno RL test policy yet for {', '.join(missing)}"
    names = list(groups)
    chunks = [names[i : i + per_row] for i in range(0, len(names), per_row)]
    width = max(len(c) for c in chunks)
    fig, axes = plt.subplots(3 * len(chunks), 1, figsize=(max(6.0, 0.3 * len(kinds) * width + 2), 2.6 * 3 * len(chunks)),
                             squeeze=False)  # fmt: skip
    for k, chunk in enumerate(chunks):
        plots.metric_boxes({b: groups[b] for b in chunk}, kinds=kinds, axes=axes[3 * k : 3 * k + 3, 0], legend=k == 0)
    fig.suptitle(title)
    fig.tight_layout()
    return fig, plots.save_figure(fig, name)


def _pad(v: np.ndarray, n: int) -> np.ndarray:
    return v if len(v) >= n else np.concatenate([v, np.repeat(v[-1:], n - len(v), 0)])


def fig10(model, bodies=FIG10_BODIES, seconds: float = 4.0, seed: int = 0, set_name=SET, ddim_steps: int = 50,
          name: str = "fig10_naive_vs_generated", strip_frames: int = 5) -> list[Path]:  # fmt: skip
    """Paper Fig. 10: on each body (one row), the retargeted reference (kinematic), the naive
    policy (the set's CNP run unchanged) and the generated one, from the same start frame;
    ``figures/<name>.mp4`` and a film strip ``figures/<name>.png``."""
    import matplotlib.pyplot as plt

    from pdlib.body import character
    from pdlib.diffusion import generate
    from pdlib.figures import plots
    from pdlib.config import figures_dir
    from pdlib.rl import policy as P
    from pdlib.sim import render

    spec, _, _ = _spec_and_folder(set_name)
    naive = P.load(P.resolve(spec.jobs[0].cnp))
    rows, panels = [], []
    for body in bodies:
        gen = generate.sample_policy(model, body, seed=0, ddim_steps=ddim_steps, name=f"generated-{body}")
        sim_n, ref, fell_n = render.policy_rollout_qpos(naive, seconds, seed=seed, morph=body)
        sim_g, _, fell_g = render.policy_rollout_qpos(gen, seconds, seed=seed)
        mj = character.load_model(body)
        vids = [render.render_qpos(mj, q) for q in (ref, sim_n, sim_g)]
        labels = [f"{body}: reference (retargeted)", "naive: base/walk as is" + (" - fell" if fell_n else ""),
                  "generated (DM)" + (" - fell" if fell_g else "")]  # fmt: skip
        panels.append((body, vids, labels))
        rows.append(render.side_by_side(*vids, labels=labels))
    n = max(len(r) for r in rows)
    frames = np.concatenate([_pad(r, n) for r in rows], axis=1)  # rows stacked: (T, H * bodies, W * 3, 3)
    paths = [render.write_video(figures_dir() / f"{name}.mp4", frames, fps=30)]

    idx = np.linspace(0, n - 1, strip_frames).astype(int)
    H, W = panels[0][1][0].shape[1:3]
    crop = (slice(int(0.10 * H), int(0.97 * H)), slice(int(0.25 * W), int(0.75 * W)))
    fig, axes = plt.subplots(3 * len(panels), strip_frames, figsize=(1.5 * strip_frames, 2.1 * 3 * len(panels)),
                             squeeze=False, layout="constrained")  # fmt: skip  (constrained: no band under the title)
    for p, (body, vids, labels) in enumerate(panels):
        for k, (vid, lab) in enumerate(zip(vids, labels)):
            vid = _pad(vid, n)
            for c, i in enumerate(idx):
                ax = axes[3 * p + k, c]
                ax.imshow(vid[i][crop])
                ax.set_xticks([]), ax.set_yticks([])
                if 3 * p + k == 0:
                    ax.set_title(f"t = {i / 30:.1f} s", fontsize=9)
                if c == 0:
                    ax.set_ylabel(lab.replace(": ", ":\n", 1), fontsize=7)
    fig.suptitle("Naive (base/walk run unchanged) against generated, beside the reference (cf. paper Fig. 10)", fontsize=10)
    paths.insert(0, plots.save_figure(fig, name))
    plt.close(fig)
    return paths


####################################################################################################
# One body, interactively: the notebook's sliders
####################################################################################################


def slider_body(**values):
    """A :class:`~pdlib.body.character.Morphology` from the 10 slider values: the five height
    fractions are divided by their sum (so any slider setting is a body), each then clipped to
    its range; ValueError if the clipped fractions cannot sum to 1."""
    from pdlib.body.character import FRACTIONS, Morphology

    d = dict(asdict(Morphology()), **{k: float(v) for k, v in values.items()})
    s = sum(d[k] for k in FRACTIONS)
    rng = Morphology.ranges()
    for k in FRACTIONS:
        d[k] = float(np.clip(d[k] / s, *rng[k]))
    return Morphology(**d)


def try_body(model, morph, terrain=None, seconds: float = 4.0, seed: int = 0, ddim_steps: int = 50,
             fps: float = 30.0, method: str = "diffusion") -> dict:  # fmt: skip
    """Sample a policy for ``morph`` (and ``terrain``), simulate it for ``seconds`` and render it at
    ``fps`` (30: every control step; 15: every second one, half the rendering time):
    ``{"frames", "picture" (the body in its zero pose, same height), "fell", "fall_s" (None if
    it did not fall), "sample_s", "sim_s", "render_s", "note", "policy"}``. A body-only model is
    asked for the body alone and the policy is run on the terrain anyway (``note`` says so):
    flat-ground policies on rough ground, the comparison of Fig. 12. ``method``: as
    :func:`pdlib.diffusion.generate.sample_policy` (``"nearest"``, ``"linear"``: the baselines)."""
    import mujoco

    from pdlib.body import character
    from pdlib.body.terrain import Terrain
    from pdlib.diffusion import generate
    from pdlib.diffusion.baselines import body_condition_kind
    from pdlib.sim import render
    from pdlib.sim.env import CONTROL_HZ

    model = _as_model(model)
    terr = Terrain.parse(terrain)
    knows_terrain = body_condition_kind(model.train_set.cond_names) == "morph_terrain"
    note = ""
    if not terr.is_flat and not knows_terrain:
        note = ("this model knows the body only (no terrain set is built yet): the policy is sampled for the body "
                "and run on the rough terrain as it is")  # fmt: skip
    t0 = time.perf_counter()
    pol = generate.sample_policy(model, morph, terr if knows_terrain else None, seed=seed, ddim_steps=ddim_steps,
                                 method=method)  # fmt: skip
    t1 = time.perf_counter()
    sim, _, fell = render.policy_rollout_qpos(pol, seconds, seed=seed, terrain=terr)
    t2 = time.perf_counter()
    body = character.get_morphology(morph)
    mj = character.load_model(body, None if terr.is_flat else terr)
    r = render.make_renderer(mj, *render.DEFAULT_SIZE, shadows=False)  # one GL context for both; no shadows: 3x faster
    step = max(1, int(round(CONTROL_HZ / fps)))
    frames = render.render_qpos(mj, sim[::step], renderer=r)
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    cam = render.free_camera(lookat=(0.0, 0.0, 1.0), distance=3.6, azimuth=150.0, elevation=-4.0)
    w = frames.shape[2]
    picture = r.render(data, cam)[:, int(0.3 * w): int(0.7 * w)]
    r.close()
    t3 = time.perf_counter()
    return dict(frames=frames, fps=CONTROL_HZ / step, picture=picture, fell=fell,
                fall_s=(len(sim) - 1) / CONTROL_HZ if fell else None, sample_s=t1 - t0, sim_s=t2 - t1,
                render_s=t3 - t2, note=note, policy=pol)  # fmt: skip


####################################################################################################
# Where it fails (paper Fig. 17): bodies outside the presets' hull
####################################################################################################

FAILURE_BODIES = {
    "short thighs, long shins": "thigh=0.19,shin=0.34",
    "tall and broad": "height=2.0,torso=0.36,shoulder_width=0.58,hip_width=0.30",
    "small, big head": "height=1.40,head=0.29",
    "legs longer than D's": "height=2.0,thigh=0.32,shin=0.32",
    "high heels, long arms": "heel=0.10,upper_arm=0.45,lower_arm=0.45",
}
"""Fig. 17's bodies (kit body syntax: the other parameters from A, height fractions rescaled):
each outside the ten presets' hull or badly balanced, where the set gives the model nothing near"""
FAILURE_METHODS = ("generated", "default", "nearest", "linear")


def hull_distance(model, morph) -> dict:
    """How far ``morph`` is from the model's training bodies, in the condition's min-max units
    (each parameter scaled to [0, 1] over its range): ``{"nearest", "distance"}``, and
    ``"spacing"``, the median distance from each training body to its nearest other one (the set's
    own grain: a test midpoint is about half of it away)."""
    from pdlib.body.character import Morphology, get_morphology

    pd = _as_model(model)
    ps = pd.train_set
    rng = np.array(list(Morphology.ranges().values()), float)
    scale = lambda x: (np.asarray(x, float)[..., :10] - rng[:, 0]) / (rng[:, 1] - rng[:, 0])  # noqa: E731
    train = scale(ps.cond)
    bodies = {tuple(np.round(r, 6)) for r in train}
    pts = np.array(sorted(bodies))
    q = scale(get_morphology(morph).to_array())
    d = np.linalg.norm(pts - q, axis=1)
    dd = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(dd, np.inf)
    i = int(np.argmin(d))
    labels = {tuple(np.round(r, 6)): (m or {}).get("condition", {}).get("body", l)
              for r, l, m in zip(train, ps.labels, ps.meta or [None] * len(ps))}  # fmt: skip
    return dict(nearest=labels[tuple(pts[i])], distance=float(d[i]), spacing=float(np.median(dd.min(1))))


def failure_cases(model, bodies: dict | None = None, cfg: CompareConfig | None = None, cache=None, progress: bool = True,
                  set_name=SET) -> dict:  # fmt: skip
    """Each of ``bodies`` (``{label: body}``, default :data:`FAILURE_BODIES`) with each of
    :data:`FAILURE_METHODS`, measured as Fig. 11 measures a test body (:func:`measure`), cached per
    (body, method) under ``cache``. Returns ``{"settings", "bodies": {label: {"body",
    "hull": hull_distance, method: measure(...)}}}`` in plain JSON types."""
    from pdlib.config import progress_bar as tqdm

    from pdlib.evaluation import fmd as F

    bodies = dict(FAILURE_BODIES if bodies is None else bodies)
    cfg = cfg or CompareConfig.for_profile()
    model = _as_model(model)
    spec, _, _ = _spec_and_folder(set_name)
    key = cache_key(model, set_name, cfg)
    encoder, fmd_refs = F.load_encoder(), {}
    out = dict(settings=asdict(cfg), model_sha256=key["model_sha256"], bodies={})
    bar = tqdm([(lab, m) for lab in bodies for m in FAILURE_METHODS], desc="fig17", unit="policy", disable=not progress)
    for label, method in bar:
        body = bodies[label]
        bar.set_postfix_str(f"{label}: {method}")
        slot = out["bodies"].setdefault(label, dict(body=body, hull=hull_distance(model, body)))
        entry = None if cache is None else _entry_path(Path(cache) / "fig17_x.json", key, body, method)
        if entry is not None and entry.is_file():
            slot[method] = json.loads(entry.read_text())
            continue
        tb = HeldOutBody(body, f"none-{body}", None, None)
        pol, over = method_policy(method, tb, model, cfg, key["cnp"])
        r = measure(pol, cfg, encoder, fmd_refs, **over)
        r["policy"] = _describe(pol, method, over)
        slot[method] = r = json.loads(json.dumps(r))
        if entry is not None:
            entry.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(entry) as tmp:
                tmp.write_text(json.dumps(r))
    bar.close()
    return json.loads(json.dumps(out))


def failure_table(result: dict) -> list[dict]:
    """One row per body: its distance from the training bodies (``distance`` to ``closest_body``,
    and the set's ``spacing``) and each method's fall rate (%), DTW median (m) and FMD median."""
    rows = []
    for label, b in result["bodies"].items():
        row = dict(label=label, body=b["body"], closest_body=b["hull"]["nearest"], distance=b["hull"]["distance"],
                   spacing=b["hull"]["spacing"])  # fmt: skip
        for m in FAILURE_METHODS:
            if m in b:
                row[m] = dict(fall_rate_pct=100 * float(np.mean(b[m]["fall"])), dtw_median=_nanmedian(b[m]["dtw"]),
                              fmd_median=_nanmedian(b[m]["fmd"]))  # fmt: skip
        rows.append(row)
    return rows


def fig17(result: dict, name: str = "fig17_failure_cases"):
    """Paper Fig. 17: each hard body in its zero pose, and the fall rate and DTW of every method on
    it; the distance from the training bodies under each picture. ``figures/<name>.png``."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    rows = failure_table(result)
    pics = plots.morphology_panels({r["label"]: r["body"] for r in rows}, height=300, width=160)
    fig, axes = plt.subplots(2, len(rows), figsize=(2.3 * len(rows), 6.0), squeeze=False,
                             gridspec_kw=dict(height_ratios=[1.3, 1]))  # fmt: skip
    colours = dict(generated="tab:blue", default="tab:red", nearest="tab:green", linear="tab:purple")
    for k, r in enumerate(rows):
        ax = axes[0, k]
        ax.imshow(pics[r["label"]])
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_title(r["label"] + "\n" + "\n".join(textwrap.wrap(r["body"].replace(",", ", "), 24)), fontsize=7)
        ax.set_xlabel(f"{r['distance']:.2f} from {r['closest_body']}\n(training spacing {r['spacing']:.2f})", fontsize=7)
        ax = axes[1, k]
        ms = [m for m in FAILURE_METHODS if m in r]
        vals = [r[m]["fall_rate_pct"] for m in ms]
        ax.bar(range(len(ms)), vals, color=[colours[m] for m in ms])
        for i, v in enumerate(vals):
            ax.text(i, v + 2, f"{v:.0f}", ha="center", fontsize=7)
        ax.set_xticks(range(len(ms)), ms, rotation=45, fontsize=7)
        ax.set_ylim(0, 110)
        if k == 0:
            ax.set_ylabel("fall rate (%)")
    s = result["settings"]
    fig.suptitle(f"Where it fails: bodies outside the presets' hull ({s['rollouts']} rollouts of {s['seconds']:g} s; "
                 "cf. paper Fig. 17)", fontsize=9)  # fmt: skip
    fig.tight_layout()
    return fig, plots.save_figure(fig, name)


####################################################################################################
# The registry's entries (pdlib reproduce --only fig10 / fig11)
####################################################################################################

REPORT = "fig11_morphology_test.json"
"""the summary beside Fig. 11 in ``figures/`` (:func:`report`): what the gallery's line reads"""


def runs_dir() -> Path:
    """``<repo>/runs`` (git-ignored; else ``./runs``): where the model and the cached comparisons
    live, the same folder for ``pdlib reproduce`` and the notebook (which runs in ``notebooks/``)."""
    from pdlib.config import repo_root

    return (repo_root() or Path.cwd()) / "runs"


def model_dir(profile: str) -> Path:
    """Where ``pdlib reproduce`` and notebook 04 keep the morphology model: ``runs/dm_walk_morph_<profile>``."""
    return runs_dir() / f"dm_{SET}_{profile}"


def make_fig11(profile: str) -> list[Path]:
    """Train (or load) the morphology model, compare the methods on the test bodies (cached in
    ``runs/fig11``), draw Fig. 11 and write the report; prints the table and the checks.
    Returns the figure's and the report's paths."""
    import matplotlib.pyplot as plt

    from pdlib.config import figures_dir

    model = morphology_model(profile, out_dir=model_dir(profile))
    res = compare_methods(model, CompareConfig.for_profile(profile), cache=runs_dir() / "fig11")
    fig, png = fig11(res)
    plt.close(fig)
    rep = report(res)
    path = figures_dir() / REPORT
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(rep, indent=1))
    print(format_table(rep["table"]))
    for s in res["skipped"]:
        print("skipped:", s["reason"])
    for c in rep["checks"].values():
        print(format_check(c))
    return [png, path]


FAILURE_REPORT = "fig17_failure_cases.json"


def make_fig17(profile: str) -> list[Path]:
    """Fig. 17 with the morphology model of the profile (``quick``: two of the bodies, Fig. 11's
    quick rollouts), cached in ``runs/fig17``; the figure and a JSON table."""
    import matplotlib.pyplot as plt

    from pdlib.config import figures_dir

    model = morphology_model(profile, out_dir=model_dir(profile))
    bodies = dict(list(FAILURE_BODIES.items())[:2]) if profile == "quick" else FAILURE_BODIES
    cfg = CompareConfig.for_profile(profile, rollouts=8 if profile == "quick" else 100)
    res = failure_cases(model, bodies, cfg, cache=runs_dir() / "fig17")
    fig, png = fig17(res)
    plt.close(fig)
    table = failure_table(res)
    path = figures_dir() / FAILURE_REPORT
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(dict(settings=res["settings"], model_sha256=res["model_sha256"], table=table), indent=1))
    for r in table:
        print(f"{r['label']:26s} {r['distance']:.2f} from {r['closest_body']}: " +
              ", ".join(f"{m} {r[m]['fall_rate_pct']:.0f} %" for m in FAILURE_METHODS if m in r))  # fmt: skip
    return [png, path]


def measured_fig17() -> str:
    """The gallery's line: each body's fall rate under every method."""
    from pdlib.config import figures_dir

    path = figures_dir() / FAILURE_REPORT
    if not path.is_file():
        raise FileNotFoundError(f"{path.name} is not there yet: pdlib reproduce --only fig17")
    rep = json.loads(path.read_text())
    return "falls: " + "; ".join(f"{r['label']}: " + ", ".join(f"{m} {r[m]['fall_rate_pct']:.0f} %" for m in FAILURE_METHODS
                                                        if m in r) for r in rep["table"])  # fmt: skip


def make_fig10(profile: str) -> list[Path]:
    """Fig. 10 with the morphology model of the profile: 4 s (full) or 1 s (quick) on A+D and A+J."""
    model = morphology_model(profile, out_dir=model_dir(profile))
    return fig10(model, seconds=4.0 if profile == "full" else 1.0)


def measured_fig11() -> str:
    """The gallery's line: median fall rates over the test bodies per method and the check."""
    from pdlib.config import figures_dir

    path = figures_dir() / REPORT
    if not path.is_file():
        raise FileNotFoundError(f"{path.name} is not there yet: pdlib reproduce --only fig11")
    rep = json.loads(path.read_text())
    rows = {r["method"]: r for r in rep["table"] if r["body"] == "all"}
    s = rep["key"]["settings"]
    parts = [f"{m} {r['fall_rate_pct']:.1f} %" for m, r in rows.items()]
    gen = rep["checks"].get("generated", {}).get("ok")
    word = {True: "met", False: "not met", None: "not checked"}[gen]
    n_b = max((r.get("bodies", 0) for r in rows.values()), default=0)
    missing = sorted({x["body"] for x in rep["skipped"] if x["method"] == "rl"})
    return (f"median fall rate over {n_b} test bodies ({s['rollouts']} rollouts of {s['seconds']:g} s): " + ", ".join(parts)
            + f"; target (within 5 points of RL, below naive where naive > 20 %): {word}"
            + (f"; no RL test policy yet for {len(missing)} bodies" if missing else ""))  # fmt: skip
