"""Bodies and terrains together (paper Sec. 5.2, Fig. 12), measured.

The paper trains one diffusion model on two orthogonal sets: every body on flat ground
(``walk_morph``'s train split) and the default body on 12 rough terrains (``walk_terrain``), each
policy conditioned on its 10 body scalars and 2 terrain scalars (spatial scale, depth). Asked for
a body it never saw on a terrain it never saw, the model should give a policy that falls less
often than the RL policy trained for that body on flat ground: the paper reports that the fall
rate improves in 63.73 % of the terrain x body combinations, by 9.24 points on average.

This module measures that on a grid of unseen terrains x the set's test bodies, method against
method, each over seeded rollouts on the same terrain:

* ``generated``: DDIM sample of the morphology + terrain model for (body, terrain);
* ``rl``: the body's RL test policy of ``walk_morph`` (trained on flat ground), run on the terrain;
* ``morph_only``: the morphology model's policy for the body (it knows no terrain), run on the
  terrain: what adding the terrain policies changes, which the paper does not separate;
* ``linear``: least squares of theta on the 12 scalars over the same training policies (the
  closed-form regression the model behaves like on walk_morph, Fig. 11);
* ``default`` (optional): ``base/walk`` as it is, on that body and terrain.

:func:`compare` caches each (terrain, body, method) in ``runs/fig12``; :func:`summary` gives the
share of combinations where ``generated`` falls less than ``rl`` and the mean improvement (both
computed, never typed in); :func:`fig12` draws the grids and :func:`fig12_video` films the
combination where the model helps most.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pdlib.config import atomic_path, get_profile
from pdlib.figures import morphology as MO

TERRAIN_SET = "walk_terrain"
SETS = (MO.SET, TERRAIN_SET)
METHODS = ("generated", "rl", "morph_only", "linear", "default")
PAPER = dict(improved_pct=63.73, mean_improvement_pp=9.24)
"""paper Sec. 5.2: the share of terrain x morphology combinations whose fall rate improves, and by
how much on average"""

TEST_TERRAINS = ("0.45,0.14,101", "0.45,0.21,102", "0.875,0.14,103", "0.875,0.21,104", "1.3,0.14,105",
                 "1.3,0.21,106")  # fmt: skip
"""the unseen terrains of the full profile (``SCALE,DEPTH,SEED``): scales and depths between the
training set's (scales 0.25, 0.667, 1.083, 1.5; depths 0.1, 0.175, 0.25) and height seeds it never
had (1-12)"""


@dataclass
class TerrainConfig(MO.RolloutSettings):
    """How :func:`compare` measures each (terrain, body, method)."""

    rollouts: int = 64
    """seeded rollouts per combination and method (as Figs. 22-23)"""
    terrains: tuple = TEST_TERRAINS
    """the test terrains, ``"SCALE,DEPTH,SEED"``"""
    bodies: tuple | None = None
    """test bodies (None: walk_morph's whole test split, 18 bodies)"""
    methods: tuple = ("generated", "rl", "morph_only", "linear")
    """a subset of :data:`METHODS`"""

    @classmethod
    def for_profile(cls, profile: str | None = None, **overrides) -> "TerrainConfig":
        """``full``: 64 rollouts of 10 s on 6 terrains x 18 bodies; ``quick``: 8 rollouts of 3 s
        on one terrain x A+D."""
        profile = get_profile(profile)
        base = dict(rollouts=8, seconds=3.0, terrains=TEST_TERRAINS[3:4], bodies=("A+D",)) if profile == "quick" else {}
        base.update(overrides)
        return cls(**base)

    def __post_init__(self):
        from pdlib.body.terrain import Terrain

        self._check(self.methods, METHODS)
        if "generated" not in self.methods:
            raise ValueError("methods must include 'generated' (the model the figure is about)")
        self.terrains = tuple(str(t) for t in self.terrains)
        for t in self.terrains:
            if Terrain.parse(t).is_flat:
                raise ValueError(f"test terrain {t!r} is flat: Fig. 12 is about rough ground (depth > 0)")
        if not self.terrains:
            raise ValueError("no test terrains")
        if self.bodies is not None:
            self.bodies = tuple(self.bodies)
        self.methods = tuple(self.methods)


####################################################################################################
# The model and the comparison
####################################################################################################


def model_dir(profile: str) -> Path:
    """``runs/dm_walk_morph_terrain_<profile>``: where the 10 + 2 model is kept."""
    return MO.runs_dir() / f"dm_walk_morph_terrain_{profile}"


def terrain_model(profile: str | None = None, out_dir=None, retrain: bool = False, progress: bool = True, log=print,
                  sets=SETS, **overrides):  # fmt: skip
    """The DiT conditioned on 10 body + 2 terrain scalars, trained on walk_morph's and
    walk_terrain's train splits together (Table 1's "Morph.+Terr.", 40 + 12), as
    :func:`pdlib.figures.morphology.morphology_model` trains the body-only one (same settings,
    loaded from ``out_dir`` when made from the same files and config)."""
    profile = get_profile(profile)
    return MO.morphology_model(profile, set_name=list(sets), out_dir=out_dir, retrain=retrain, progress=progress,
                               log=log, cond="morph_terrain", **overrides)  # fmt: skip


def _entry_key(method: str, body: str, terrain: str, cfg: TerrainConfig, made_by) -> str:
    settings = dict(rollouts=cfg.rollouts, seconds=cfg.seconds, seed=cfg.seed)
    if method in ("generated", "morph_only"):
        settings.update(sample_seed=cfg.sample_seed, ddim_steps=cfg.ddim_steps)
    e = dict(method=method, body=body, terrain=terrain, settings=settings, made_by=made_by)
    return hashlib.sha256(json.dumps(e, sort_keys=True).encode()).hexdigest()[:16]


def _missing_rl(tb, set_name) -> str:
    return (f"the RL test policy {tb.job} for {tb.body} is not built yet (pdlib set build {set_name}): method 'rl' "
            f"skipped for {tb.body}")  # fmt: skip


def method_policy(method: str, tb, terrain: str, models: dict, cfg: TerrainConfig, cnp: str, set_name=MO.SET):
    """``(policy, env_overrides, made_by)`` of ``method`` for test body ``tb`` on ``terrain``;
    :class:`pdlib.figures.morphology.MissingPolicy` while the RL test policy is not built."""
    from pdlib.diffusion import generate
    from pdlib.rl import policy as P

    if method == "rl":
        if tb.file is None:
            raise MO.MissingPolicy(_missing_rl(tb, set_name))
        return P.load(tb.file), {"terrain": terrain}, tb.sha256
    if method == "default":
        return P.load(P.resolve(cnp)), {"morph": tb.body, "terrain": terrain}, P.file_sha256(P.resolve(cnp))
    if method == "morph_only":
        pd = models["morph"]
        pol = generate.sample_policy(pd, tb.body, seed=cfg.sample_seed, ddim_steps=cfg.ddim_steps, name=f"morph-only-{tb.body}")
        return pol, {"terrain": terrain}, MO.model_checksum(pd)
    pd = models["terrain"]
    if method == "linear":
        pol = generate.sample_policy(pd, tb.body, terrain, method="linear", name=f"linear-{tb.body}")
        return pol, {}, MO.model_checksum(pd)
    pol = generate.sample_policy(pd, tb.body, terrain, seed=cfg.sample_seed, ddim_steps=cfg.ddim_steps,
                                 name=f"generated-{tb.body}")  # fmt: skip
    return pol, {}, MO.model_checksum(pd)  # the policy's own metadata holds the terrain


def _made_by(method: str, tb, models: dict, cnp: str):
    """What a method's policy for ``tb`` is made from (the cache key's part): the model's checksum,
    the RL file's SHA-256 (None while it is not built) or the naive policy's."""
    from pdlib.rl import policy as P

    if method == "rl":
        return tb.sha256 if tb.file is not None else None
    if method == "default":
        return P.file_sha256(P.resolve(cnp))
    return MO.model_checksum(models["morph" if method == "morph_only" else "terrain"])


def compare(models: dict, cfg: TerrainConfig | None = None, cache=None, progress: bool = True, log=print,
            set_name=MO.SET) -> dict:
    """Every method on every (terrain, test body): per-rollout falls and seconds survived.

    ``models``: ``{"terrain": the 10 + 2 model, "morph": the body-only model}`` (the latter only
    for ``morph_only``). ``cache``: a folder; each (terrain, body, method) is kept there under a
    key of the rollout settings and what made its policy (model checksum or file SHA-256), so a
    rerun or a newly built RL policy measures only what is new. Returns plain JSON types:
    ``{"settings", "results": {terrain: {body: {method: {"fall", "seconds", "fall_rate",
    "tracking_error", "wall_s"}}}}, "skipped", "wall_s"}``."""
    from pdlib.config import progress_bar as tqdm

    from pdlib.evaluation import evaluate as E
    from pdlib.policyset.builder import load_spec

    cfg = cfg or TerrainConfig.for_profile()
    tbs = {tb.body: tb for tb in MO.set_test_bodies(set_name)}
    bodies = list(cfg.bodies) if cfg.bodies is not None else list(tbs)
    unknown = [b for b in bodies if b not in tbs]
    if unknown:
        raise ValueError(f"{unknown} are not test bodies of {set_name} (its test split: {', '.join(tbs)})")
    if "morph_only" in cfg.methods and "morph" not in models:
        raise ValueError("method 'morph_only' needs models['morph'] (the body-only morphology model)")
    cnp = load_spec(set_name).jobs[0].cnp
    out = dict(settings=asdict(cfg), results={t: {b: {} for b in bodies} for t in cfg.terrains}, skipped=[])
    t0 = time.perf_counter()
    combos = [(t, b, m) for t in cfg.terrains for b in bodies for m in cfg.methods]
    bar = tqdm(combos, desc="fig12", unit="policy", disable=not progress)
    for terrain, body, method in bar:
        bar.set_postfix_str(f"{terrain} {body} {method}")
        made_by = _made_by(method, tbs[body], models, cnp)
        if method == "rl" and made_by is None:
            out["skipped"].append(dict(terrain=terrain, body=body, method=method, reason=_missing_rl(tbs[body], set_name)))
            continue
        entry = None
        if cache is not None:
            entry = Path(cache) / f"{body}_{method}_{terrain.replace(',', '_')}_{_entry_key(method, body, terrain, cfg, made_by)}.json"
            if entry.is_file():  # read back without sampling or loading the policy
                out["results"][terrain][body][method] = json.loads(entry.read_text())
                continue
        pol, over, _ = method_policy(method, tbs[body], terrain, models, cfg, cnp, set_name)
        res = E.rollouts(pol, n=cfg.rollouts, seconds=cfg.seconds, seed=cfg.seed, **over)
        r = dict(fall=[int(f) for f in res["fell"]], seconds=MO._plain(res["seconds"]), fall_rate=float(res["fall_rate"]),
                 tracking_error=float(res["mean_tracking_error"]), wall_s=round(float(res["wall_s"]), 2),
                 policy=dict(name=pol.meta.get("name"), made_by=made_by))  # fmt: skip
        out["results"][terrain][body][method] = r
        if entry is not None:
            entry.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(entry) as tmp:
                tmp.write_text(json.dumps(r))
    bar.close()
    if out["skipped"] and log:
        missing = sorted({s["body"] for s in out["skipped"]})
        log(f"fig12: no RL test policy yet for {', '.join(missing)} (pdlib set build {set_name}): 'rl' skipped there")
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return json.loads(json.dumps(out))


####################################################################################################
# The numbers
####################################################################################################


def summary(result: dict, method: str = "generated", against: str = "rl") -> dict:
    """The paper's two numbers for ``method`` against ``against`` over the combinations that have
    both: ``improved_pct`` (share where ``method`` falls less often), ``mean_improvement_pp``
    (mean of ``against``'s fall rate minus ``method``'s over all those combinations, in points),
    ``mean_improvement_when_improved_pp``, ``worse_pct``, ``ties_pct``, ``combinations``, the
    paper's values and each method's median fall rate. None where nothing can be compared."""
    diffs, rates = [], {}
    for t, bs in result["results"].items():
        for b, ms in bs.items():
            for m, r in ms.items():
                rates.setdefault(m, []).append(r["fall_rate"])
            if method in ms and against in ms:
                diffs.append(100 * (ms[against]["fall_rate"] - ms[method]["fall_rate"]))
    d = np.asarray(diffs, float)
    out = dict(method=method, against=against, combinations=len(d), paper=PAPER,
               median_fall_rate_pct={m: 100 * float(np.median(v)) for m, v in rates.items()})  # fmt: skip
    if not len(d):
        out.update(improved_pct=None, mean_improvement_pp=None, mean_improvement_when_improved_pp=None,
                   worse_pct=None, ties_pct=None)  # fmt: skip
        return out
    out.update(improved_pct=100 * float(np.mean(d > 0)), mean_improvement_pp=float(d.mean()),
               mean_improvement_when_improved_pp=float(d[d > 0].mean()) if (d > 0).any() else None,
               worse_pct=100 * float(np.mean(d < 0)), ties_pct=100 * float(np.mean(d == 0)))  # fmt: skip
    return out


def format_summary(s: dict) -> str:
    """One line of prose for :func:`summary`, beside the paper's numbers."""
    if s["improved_pct"] is None:
        return f"{s['method']} against {s['against']}: NOT CHECKED (no combination has both)"
    return (f"{s['method']} against {s['against']} over {s['combinations']} terrain x body combinations: falls less "
            f"often in {s['improved_pct']:.1f} % (paper {s['paper']['improved_pct']} %), mean improvement "
            f"{s['mean_improvement_pp']:+.1f} points (paper +{s['paper']['mean_improvement_pp']}); worse in "
            f"{s['worse_pct']:.1f} %, equal in {s['ties_pct']:.1f} %")  # fmt: skip


def rate_grid(result: dict, method: str) -> tuple[np.ndarray, list[str], list[str]]:
    """``(rates (bodies, terrains) in %, NaN where not measured, bodies, terrains)``."""
    terrains = list(result["results"])
    bodies = list(next(iter(result["results"].values())))
    g = np.full((len(bodies), len(terrains)), np.nan)
    for j, t in enumerate(terrains):
        for i, b in enumerate(bodies):
            r = result["results"][t][b].get(method)
            if r is not None:
                g[i, j] = 100 * r["fall_rate"]
    return g, bodies, terrains


####################################################################################################
# Fig. 12: the grids and the video
####################################################################################################


def fig12(result: dict, name: str = "fig12_terrain_morphology"):
    """Fall rate of each method on each (test body, unseen terrain), and ``rl - generated`` (the
    improvement, points); the title holds :func:`summary` beside the paper's numbers. Saved as
    ``figures/<name>.png``; returns ``(figure, path)``."""
    import matplotlib.pyplot as plt

    from pdlib.figures import plots

    methods = [m for m in METHODS if any(m in ms for bs in result["results"].values() for ms in bs.values())]
    grids = {m: rate_grid(result, m) for m in methods}
    _, bodies, terrains = grids["generated"]
    panels = methods + (["rl - generated"] if "rl" in methods else [])
    import textwrap

    fig, axes = plt.subplots(1, len(panels), figsize=(len(panels) * max(2.6, 0.55 * len(terrains) + 1.0),
                                                      2.4 + 0.28 * len(bodies)), squeeze=False)  # fmt: skip
    labels = {"generated": "generated (body + terrain model)", "rl": "RL test policy (flat ground)",
              "morph_only": "generated (body-only model)", "linear": "linear regression (12 scalars)",
              "default": "base/walk as is"}  # fmt: skip
    tlabels = [t.rsplit(",", 1)[0].replace(",", "\n") for t in terrains]
    for ax, p in zip(axes[0], panels):
        if p == "rl - generated":
            g = grids["rl"][0] - grids["generated"][0]
            lim = max(10.0, float(np.nanmax(np.abs(g))) if np.isfinite(g).any() else 10.0)
            im = ax.imshow(g, cmap="RdYlGn", vmin=-lim, vmax=lim, aspect="auto")
            ax.set_title("improvement\n(RL - generated, points)", fontsize=8)
            fmt = "{:+.0f}"
        else:
            g = grids[p][0]
            im = ax.imshow(g, cmap="Reds", vmin=0, vmax=100, aspect="auto")
            ax.set_title("\n".join(textwrap.wrap(labels[p], 24)) + "\nfall rate (%)", fontsize=8)
            fmt = "{:.0f}"
        for i in range(g.shape[0]):
            for j in range(g.shape[1]):
                if np.isfinite(g[i, j]):
                    ax.text(j, i, fmt.format(g[i, j]), ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(terrains)), tlabels, fontsize=6)
        ax.set_yticks(range(len(bodies)), bodies if ax is axes[0, 0] else [""] * len(bodies), fontsize=7)
        if ax is axes[0, 0]:
            ax.set_xlabel("terrain: scale (m) / depth", fontsize=7)
        fig.colorbar(im, ax=ax, shrink=0.6)
    s = result["settings"]
    head = (f"Bodies never trained on, on terrains never trained on ({s['rollouts']} rollouts of {s['seconds']:g} s "
            f"each; cf. paper Fig. 12)")  # fmt: skip
    width = int(12 * fig.get_figwidth())
    fig.suptitle("\n".join([head] + textwrap.wrap(format_summary(summary(result)), width)), fontsize=8)
    fig.tight_layout()
    return fig, plots.save_figure(fig, name)


def best_combination(result: dict) -> tuple[str, str] | None:
    """``(terrain, body)`` where ``rl`` falls most often relative to ``generated`` (ties: the first)."""
    best, where = -np.inf, None
    for t, bs in result["results"].items():
        for b, ms in bs.items():
            if "rl" in ms and "generated" in ms:
                d = ms["rl"]["fall_rate"] - ms["generated"]["fall_rate"]
                if d > best:
                    best, where = d, (t, b)
    return where


def fig12_video(models: dict, terrain: str, body: str, seconds: float = 4.0, seed: int = 0, ddim_steps: int = 50,
                name: str = "fig12_terrain_morphology", set_name=MO.SET) -> Path:  # fmt: skip
    """``figures/<name>.mp4``: on ``terrain``, body ``body``: the RL test policy trained on flat
    ground (left) and the generated one (right), from the same start."""
    from pdlib.body import character
    from pdlib.body.terrain import Terrain
    from pdlib.config import figures_dir
    from pdlib.policyset.builder import load_spec
    from pdlib.sim import render

    tbs = {tb.body: tb for tb in MO.set_test_bodies(set_name)}
    cfg = TerrainConfig(rollouts=1, seconds=seconds, terrains=(terrain,), bodies=(body,), sample_seed=0, ddim_steps=ddim_steps)
    cnp = load_spec(set_name).jobs[0].cnp
    vids, labels = [], []
    mj = character.load_model(body, Terrain.parse(terrain))
    for method, label in (("rl", "RL, trained on flat ground"), ("generated", "generated for this body and terrain")):
        try:
            pol, over, _ = method_policy(method, tbs[body], terrain, models, cfg, cnp, set_name)
        except MO.MissingPolicy:  # no RL test policy yet: the naive baseline stands in, labelled
            (pol, over, _), label = method_policy("default", tbs[body], terrain, models, cfg, cnp), "base/walk as is"
        sim, _, fell = render.policy_rollout_qpos(pol, seconds, seed=seed, **({"terrain": terrain} | over))
        vids.append(render.render_qpos(mj, sim))
        labels.append(f"{body} on {terrain.rsplit(',', 1)[0]}: {label}" + (" - fell" if fell else ""))
    n = max(len(v) for v in vids)
    frames = render.side_by_side(*[MO._pad(v, n) for v in vids], labels=labels)
    return render.write_video(figures_dir() / f"{name}.mp4", frames, fps=30)


####################################################################################################
# The registry's entry (pdlib reproduce --only fig12)
####################################################################################################

REPORT = "fig12_terrain_morphology.json"


def runs_cache() -> Path:
    return MO.runs_dir() / "fig12"


def make_fig12(profile: str) -> list[Path]:
    """Train (or load) the body + terrain model and the body-only one, measure the grid (cached in
    ``runs/fig12``), draw Fig. 12, film the best combination and write the report."""
    import matplotlib.pyplot as plt

    from pdlib.config import figures_dir

    models = dict(terrain=terrain_model(profile, out_dir=model_dir(profile)),
                  morph=MO.morphology_model(profile, out_dir=MO.model_dir(profile)))  # fmt: skip
    cfg = TerrainConfig.for_profile(profile)
    res = compare(models, cfg, cache=runs_cache())
    fig, png = fig12(res)
    plt.close(fig)
    rep = dict(settings=res["settings"], skipped=res["skipped"], summary=summary(res),
               morph_only=summary(res, "morph_only") if "morph_only" in cfg.methods else None,
               linear=summary(res, "linear") if "linear" in cfg.methods else None,
               rates={m: rate_grid(res, m)[0].round(2).tolist() for m in cfg.methods},
               bodies=rate_grid(res, "generated")[1], terrains=list(res["results"]),
               model_sha256=MO.model_checksum(models["terrain"]))  # fmt: skip
    rep = json.loads(json.dumps(rep).replace("NaN", "null"))
    path = figures_dir() / REPORT
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(rep, indent=1))
    print(format_summary(rep["summary"]))
    for k in ("morph_only", "linear"):
        if rep[k]:
            print(format_summary(rep[k]))
    paths = [png, path]
    where = best_combination(res) or (cfg.terrains[0], (cfg.bodies or (MO.FIG10_BODIES[0],))[0])
    paths.append(fig12_video(models, *where, seconds=4.0 if profile == "full" else 1.0))
    return paths


def measured_fig12() -> str:
    """The gallery's line: the paper's two numbers as measured."""
    from pdlib.config import figures_dir

    path = figures_dir() / REPORT
    if not path.is_file():
        raise FileNotFoundError(f"{path.name} is not there yet: pdlib reproduce --only fig12")
    return format_summary(json.loads(path.read_text())["summary"])
