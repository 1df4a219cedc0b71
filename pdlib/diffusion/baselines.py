"""Two baselines the paper does not have, to tell what the diffusion model adds (paper Sec. 6).

* :func:`nearest`: the policy of the nearest training body (and terrain), in the min-max
  normalised condition space: what a lookup table of trained policies would give.
* :class:`LinearRegression`: ``theta = W [1, c]``, a least-squares fit of every weight on the
  condition scalars (10 body parameters, + 2 terrain ones), over the same training policies
  as the diffusion model: what the simplest continuous model of the policy manifold gives.

Both return ``theta`` vectors in the set's layout. :func:`runnable_policy` turns any such
``theta`` (a baseline's, or one the diffusion model sampled, :mod:`pdlib.diffusion.generate`) into a
:class:`~pdlib.rl.policy.Policy` that ``pdlib eval`` and :mod:`pdlib.sim.render` run like a trained
one: the motion, reward, observation size, action noise and simulation settings of a training
policy, the body and terrain asked for, and how it was made under ``generated``.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np

from pdlib.policyset.dataset import PolicySet

TERRAIN_NAMES = ("spatial_scale", "depth")
# what a generated policy takes from its training policy: how it is simulated and scored
TEMPLATE_KEYS = ("motion", "reward", "pose_reward", "substeps", "fall_height", "cnp", "cnp_lambda")


####################################################################################################
# The condition space
####################################################################################################


def cond_bounds(ps: PolicySet) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` per condition column: the set's ``cond_ranges`` (the parameters' own
    ranges) when it has them, else its min and max (a constant column gets a width of 1)."""
    if ps.cond.shape[1] == 0:
        raise ValueError("this policy set has no condition columns: a baseline needs the body (and terrain) scalars")
    if ps.cond_ranges is not None:
        lo = np.array([a for a, _ in ps.cond_ranges], np.float64)
        hi = np.array([b for _, b in ps.cond_ranges], np.float64)
    else:
        lo, hi = ps.cond.min(0).astype(np.float64), ps.cond.max(0).astype(np.float64)
        hi = np.where(hi > lo, hi, lo + 1.0)
    return lo, hi


def _normalise(ps: PolicySet, cond) -> np.ndarray:
    """Raw conditions ``(N, C)`` (or one row) -> ``[-1, 1]`` on :func:`cond_bounds`, float64."""
    c = np.asarray(cond, np.float64)
    c = c[None] if c.ndim == 1 else c
    if c.ndim != 2 or c.shape[1] != ps.cond.shape[1]:
        raise ValueError(f"a condition has {ps.cond.shape[1]} columns ({', '.join(ps.cond_names)}), got shape {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError("the condition contains NaN or inf")
    lo, hi = cond_bounds(ps)
    return 2.0 * (c - lo) / (hi - lo) - 1.0


def body_condition_kind(cond_names) -> str | None:
    """``"morph"`` (the 10 body parameters), ``"morph_terrain"`` (+ spatial scale, depth) or
    None (another condition: motion one-hot, PCA, ...)."""
    from pdlib.body.character import Morphology

    names, body = set(cond_names), set(Morphology.names())
    if names == body and len(cond_names) == len(body):
        return "morph"
    if names == body | set(TERRAIN_NAMES) and len(cond_names) == len(body) + 2:
        return "morph_terrain"
    return None


def condition_row(cond_names, morph, terrain=None) -> np.ndarray:
    """The raw condition ``(C,)`` float64 of a body (kit body syntax or a Morphology) and a
    terrain (``"SCALE,DEPTH"``, a Terrain, or None for flat), in the columns ``cond_names``.

    ValueError if the columns are not the body scalars (+ terrain), or if the terrain is rough
    and the columns have no terrain (a model of flat-ground policies cannot be asked for one)."""
    from pdlib.body.character import get_morphology
    from pdlib.body.terrain import Terrain

    kind = body_condition_kind(cond_names)
    if kind is None:
        raise ValueError(f"the condition columns are {list(cond_names)[:4]}{'...' if len(cond_names) > 4 else ''}, not "
                         "the 10 body parameters (+ spatial_scale, depth): a body cannot be turned into this "
                         "condition (train on a body set, e.g. --data walk_morph)")  # fmt: skip
    body = get_morphology(morph)
    terr = Terrain.parse(terrain)
    if kind == "morph" and not terr.is_flat:
        raise ValueError(f"terrain {terrain!r}: this model knows the body only (its training policies ran on flat "
                         "ground); a rough terrain needs a model trained on a terrain set (morph_terrain)")  # fmt: skip
    values = dict(dataclasses.asdict(body), spatial_scale=terr.spatial_scale, depth=terr.depth)
    return np.array([values[n] for n in cond_names], np.float64)


####################################################################################################
# Baseline 1: the nearest training policy
####################################################################################################


def nearest(train_set: PolicySet, cond_row) -> tuple[int, np.ndarray]:
    """``(index, theta)`` of the training policy whose condition is nearest to ``cond_row`` (raw
    units), by Euclidean distance in the min-max normalised condition space (every parameter's
    range mapped to [-1, 1], so metres and fractions weigh alike). Ties: the lowest index."""
    if len(train_set) == 0:
        raise ValueError("the training set is empty")
    q = _normalise(train_set, cond_row)
    if q.shape[0] != 1:
        raise ValueError(f"nearest takes one condition row, got {q.shape[0]}")
    d = np.linalg.norm(_normalise(train_set, train_set.cond) - q, axis=1)
    i = int(np.argmin(d))
    return i, train_set.theta[i].copy()


####################################################################################################
# Baseline 2: linear regression of theta on the condition
####################################################################################################


class LinearRegression:
    """``theta = W [1, c]`` with ``c`` the min-max normalised condition (as :func:`nearest`),
    fitted by least squares (``numpy.linalg.lstsq``) on the training policies. ``ridge > 0``
    adds ``ridge * ||W_c||^2`` (the intercept is not penalised). With fewer policies than
    condition columns + 1 the fit is not unique: lstsq gives the one of least norm."""

    def __init__(self, ridge: float = 0.0):
        if not (math.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"ridge must be a finite number >= 0, got {ridge}")
        self.ridge = float(ridge)
        self.W: np.ndarray | None = None  # (1 + C, D)
        self.cond_names: list[str] = []

    @classmethod
    def fit(cls, train_set: PolicySet, ridge: float = 0.0) -> "LinearRegression":
        """A fitted model (``LinearRegression.fit(ps)``)."""
        self = cls(ridge)
        if len(train_set) == 0:
            raise ValueError("the training set is empty")
        x = self._design(train_set, train_set.cond)  # (N, 1 + C)
        y = train_set.theta.astype(np.float64)  # (N, D)
        if self.ridge > 0:  # augmented rows: min ||X W - Y||^2 + ridge ||W[1:]||^2
            c = x.shape[1] - 1
            x = np.vstack([x, np.hstack([np.zeros((c, 1)), math.sqrt(self.ridge) * np.eye(c)])])
            y = np.vstack([y, np.zeros((c, y.shape[1]))])
        self.W = np.linalg.lstsq(x, y, rcond=None)[0]
        self.cond_names, self._bounds = list(train_set.cond_names), cond_bounds(train_set)
        return self

    @staticmethod
    def _design(ps: PolicySet, cond) -> np.ndarray:
        c = _normalise(ps, cond)
        return np.hstack([np.ones((len(c), 1)), c])

    def predict(self, cond) -> np.ndarray:
        """``theta`` float32 for raw conditions: ``(D,)`` for one row, ``(N, D)`` for ``(N, C)``."""
        if self.W is None:
            raise ValueError("LinearRegression is not fitted: use LinearRegression.fit(train_set)")
        one = np.asarray(cond).ndim == 1
        c = np.asarray(cond, np.float64)
        c = c[None] if one else c
        if c.ndim != 2 or c.shape[1] != self.W.shape[0] - 1:
            raise ValueError(f"a condition has {self.W.shape[0] - 1} columns, got shape {c.shape}")
        if not np.isfinite(c).all():
            raise ValueError("the condition contains NaN or inf")
        lo, hi = self._bounds
        x = np.hstack([np.ones((len(c), 1)), 2.0 * (c - lo) / (hi - lo) - 1.0])
        out = (x @ self.W).astype(np.float32)
        return out[0] if one else out


####################################################################################################
# theta -> a runnable policy
####################################################################################################


def _manifest_entry(ps: PolicySet, index: int) -> dict:
    if ps.synthetic:
        raise ValueError("this model was trained on the SYNTHETIC policy set: its theta are not trained policies and "
                         "have no motion, reward or observation size, so it cannot make a runnable policy; train "
                         "one on a built set (pdlib dm train --data walk_morph)")  # fmt: skip
    if ps.meta is None:
        raise ValueError("the training policies carry no metadata (a set from arrays or an .npz file): their motion, "
                         "reward and observation size are unknown, so no runnable policy can be made; train on a "
                         "built set (pdlib dm train --data walk_morph)")  # fmt: skip
    return ps.meta[index]


def _template(ps: PolicySet, index: int, several_motions: bool = False) -> tuple[dict, dict | None, dict]:
    """(the training policy's metadata or a stand-in from its manifest entry, its input
    normalisation arrays or None, where it came from). A set of several motions is refused unless
    ``several_motions`` (the caller then says which motion the policy imitates)."""
    from pdlib.rl import policy as P

    e = _manifest_entry(ps, index)
    motions = {m.get("condition", {}).get("motion") for m in ps.meta} - {None}
    if len(motions) > 1 and not several_motions:
        raise ValueError(f"the training policies imitate several motions ({', '.join(sorted(motions))}): a policy "
                         "for a body needs a set of one motion")  # fmt: skip
    source = dict(job=e.get("job"), set=e.get("set"), file=e.get("file"), sha256=e.get("sha256"))
    path = Path(e.get("folder", ".")) / e.get("file", "")
    if e.get("file") and path.is_file() and P.file_sha256(path) == e.get("sha256"):
        pol = P.load(path)
        meta = {k: pol.meta[k] for k in TEMPLATE_KEYS + ("obs_dim", "action_std") if k in pol.meta}
        norm = None
        if pol.actor.norm is not None:
            norm = dict(mean=pol.actor.norm.mean.clone(), var=pol.actor.norm.var.clone())
        return meta, norm, dict(source, read="file")
    # the checkpoint travelled without its set: what the manifest entry and the layout tell
    from pdlib.rl.ppo import PPOConfig

    motion = e.get("condition", {}).get("motion")
    if motion is None:
        raise FileNotFoundError(f"the training policy {path} is not there (or changed) and its manifest entry names no "
                                "motion: put the set's files back where the model was trained from")  # fmt: skip
    obs_dim = ps.layout[0][1][1]
    if ps.layout[0][1][0] == P.ARCHS["big"][0]:  # the big actor's first layer
        raise FileNotFoundError(f"the training policies are big actors, whose input normalisation is not part of theta, "
                                f"and the template's file {path} is not there (or changed) to copy it from")  # fmt: skip
    meta = dict(motion=motion, obs_dim=obs_dim, action_std=PPOConfig().action_std,
                reward="tracking" if obs_dim == 225 else "amp")  # fmt: skip
    warnings.warn(f"{path} is not there (or changed): the generated policy takes motion {motion!r} from the manifest "
                  "and the training defaults for the rest (substeps, action_std)", stacklevel=3)  # fmt: skip
    return meta, None, dict(source, read="manifest entry (file missing)")


def runnable_policy(train_set: PolicySet, theta, morph, terrain=None, generated: dict | None = None,
                    template: int | None = None, name: str = "generated", motion: str | None = None):  # fmt: skip
    """A :class:`~pdlib.rl.policy.Policy` of ``theta`` (the set's layout) for body ``morph`` and
    ``terrain`` (None: flat), with the motion, reward, observation size, action std and simulation
    settings of a training policy: ``template`` (an index of ``train_set``; default the policy
    of the nearest training condition). ``generated`` (how the theta was made) is stored under
    the metadata key ``generated``, with the template added. ``motion``: the motion the policy
    imitates (needed for a set of several motions; default the template's).

    The big actor's input normalisation is not part of ``theta``: it is copied from the
    template. ValueError for a synthetic set or one without metadata (:func:`policyset.load`
    gives it), FileNotFoundError for a big-actor layout whose template file is gone."""
    import torch

    from pdlib.rl import policy as P
    from pdlib.body.character import get_morphology
    from pdlib.body.terrain import Terrain

    _manifest_entry(train_set, 0)  # synthetic / no metadata: refuse before anything else
    body, terr = get_morphology(morph), Terrain.parse(terrain)
    if template is None:
        kind = body_condition_kind(train_set.cond_names)
        template = nearest(train_set, condition_row(train_set.cond_names, body, terr))[0] if kind else 0
    if not 0 <= template < len(train_set):
        raise ValueError(f"template {template} is not an index of the {len(train_set)} training policies")
    meta, norm, source = _template(train_set, template, several_motions=motion is not None)
    if motion is not None:  # a set of several motions (the motion model): the caller's clock
        meta = dict(meta, motion=motion)

    lay = train_set.layout
    shapes = [tuple(s) for _, s in lay]
    if len(lay) < 2 or len(lay) % 2 or any(len(s) != 2 for s in shapes[0::2]):
        raise ValueError(f"the set's layout ({lay[0][0]}, ...) is not an MLP actor's (pi.0.weight, pi.0.bias, ...)")
    obs_dim, hidden, act_dim = shapes[0][1], tuple(s[0] for s in shapes[0:-2:2]), shapes[-2][0]
    if [(n, tuple(s)) for n, s in P.MLPActor.layout_of(obs_dim, hidden, act_dim)] != [(n, tuple(s)) for n, s in lay]:
        raise ValueError(f"the set's layout ({lay[0][0]}, ...) is not an MLP actor's (pi.0.weight, pi.0.bias, ...)")
    if meta.get("obs_dim", obs_dim) != obs_dim:
        raise ValueError(f"the training policy observes {meta['obs_dim']} numbers, the set's layout {obs_dim}")
    actor = P.MLPActor(obs_dim, hidden, act_dim, normalize=norm is not None, action_std=meta.get("action_std", 0.05))
    actor.set_theta(np.asarray(theta, np.float32).reshape(-1))
    if norm is not None:
        with torch.no_grad():
            actor.norm.mean.copy_(norm["mean"])
            actor.norm.var.copy_(norm["var"])
    actor.eval()
    out = {k: v for k, v in meta.items() if k in TEMPLATE_KEYS}
    out.update(name=name, morphology=dataclasses.asdict(body), terrain=terr.to_dict(),
               generated=dict(generated or {}, template=source))  # fmt: skip
    return P.Policy(actor, out)
