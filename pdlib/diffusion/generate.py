"""Generated policies as files: a diffusion model's sample for a body (and terrain), runnable.

``pdlib dm sample MODEL --morph A+3D --out walk_A+3D.policy`` (or ``--morph
height=1.75,thigh=0.28``, ``--terrain 0.5,0.8``) calls :func:`sample_policy` and :func:`write`:
the body (kit body syntax, :func:`pdlib.body.character.get_morphology`) and terrain become the raw
condition vector in the model's columns, the model's condition encoder maps it, DDIM samples
``theta``, and :func:`pdlib.diffusion.baselines.runnable_policy` makes it a normal policy file (the motion,
reward, observation size and simulation settings of the training policies; the body and terrain
asked for; under ``generated`` the condition, the checkpoint's SHA-256, the DDIM steps, eta and
seed). ``pdlib eval``, ``pdlib export`` and :mod:`pdlib.sim.render` take it like a trained one.

``method="nearest"`` / ``"linear"`` make the two baselines of :mod:`pdlib.diffusion.baselines` for the
same body from the same training policies, as files of the same kind.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from pdlib.diffusion import baselines as B

METHODS = ("diffusion", "nearest", "linear")


def checkpoint_path(model) -> Path:
    """A checkpoint file, or a run folder holding ``checkpoint.pt``."""
    p = Path(model)
    if p.is_dir():
        p = p / "checkpoint.pt"
    if not p.is_file():
        raise FileNotFoundError(f"no checkpoint at {p}: give a checkpoint file or a `pdlib dm train --out` folder")
    return p


def load_model(model):
    """A :class:`~pdlib.diffusion.dm.PolicyDiffusion` from a checkpoint or run folder, with
    ``checkpoint_path`` and ``checkpoint_sha256`` (of the file) set on it."""
    from pdlib.diffusion.dm import PolicyDiffusion

    path = checkpoint_path(model)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    pd, _ = PolicyDiffusion.load(path)
    pd.checkpoint_path, pd.checkpoint_sha256 = str(path), sha
    return pd


def _model(model):
    from pdlib.diffusion.dm import PolicyDiffusion

    return model if isinstance(model, PolicyDiffusion) else load_model(model)


def sample_policy(model, morph, terrain=None, seed: int = 0, ddim_steps: int = 50, eta: float = 0.0,
                  method: str = "diffusion", name: str = "generated"):  # fmt: skip
    """A runnable :class:`~pdlib.rl.policy.Policy` for body ``morph`` (body syntax or a Morphology)
    on ``terrain`` (``"SCALE,DEPTH[,SEED]"``, a Terrain, or None: flat), sampled by DDIM from
    ``model`` (a PolicyDiffusion, a checkpoint, or a run folder).

    ``method``: ``"diffusion"`` (the model), or a baseline fitted on the model's own training
    set: ``"nearest"`` (the nearest training body's policy) or ``"linear"`` (least squares of
    theta on the condition). ValueError for a model that is not conditioned on body scalars, one
    trained on the synthetic set, and a rough terrain for a body-only model."""
    import numpy as np

    from pdlib.body.character import get_morphology
    from pdlib.body.terrain import Terrain

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}")
    pd = _model(model)
    ps = pd.train_set
    B._manifest_entry(ps, 0)  # a synthetic set, or one without metadata: refuse first
    body, terr = get_morphology(morph), Terrain.parse(terrain)
    if method == "diffusion" and pd.condition.kind != "scalar":
        raise ValueError(f"this model's condition encoding is {pd.condition.kind!r}: a policy for a body needs a model "
                         "trained with the scalar body condition (pdlib dm train --cond scalar on a body set)")  # fmt: skip
    raw = B.condition_row(ps.cond_names, body, terr)  # (C,) in the model's columns
    info = dict(method=method, condition=dict(zip(ps.cond_names, raw.tolist())),
                body=morph if isinstance(morph, str) else None,
                model=getattr(pd, "checkpoint_path", None), model_sha256=getattr(pd, "checkpoint_sha256", None),
                model_step=pd.step, train_policies=len(ps))  # fmt: skip
    if method == "diffusion":
        theta = pd.sample(pd.cond_from_raw(raw[None]), ddim_steps=ddim_steps, eta=eta, seed=seed)[0]
        info.update(ddim_steps=int(ddim_steps), eta=float(eta), seed=int(seed), model_size=pd.cfg.size)
    elif method == "nearest":
        i, theta = B.nearest(ps, raw)
        info.update(nearest=ps.labels[i])
    else:
        theta = B.LinearRegression.fit(ps).predict(raw)
    if not np.isfinite(theta).all():
        raise ValueError("the sampled theta holds non-finite values (a diverged model?)")
    return B.runnable_policy(ps, theta, body, terr, generated=info, name=name)


def write(path, pol) -> Path:
    """Save a generated :class:`~pdlib.rl.policy.Policy` as a policy file (atomically); its
    ``name`` becomes the file's stem. Returns the path."""
    from pdlib.config import software_versions
    from pdlib.rl import policy as P

    path = Path(path)
    if path.suffix != ".policy":
        raise ValueError(f"{path}: a policy file's name ends in .policy")
    meta = {k: v for k, v in pol.meta.items() if k not in ("format_version",)}
    meta["name"] = path.stem
    meta["made_with"] = software_versions()  # the code that sampled it, not the training policies'
    path.parent.mkdir(parents=True, exist_ok=True)
    return P.save(path, pol.actor, meta)


def describe(pol) -> dict:
    """The one-line summary ``pdlib dm sample --morph`` prints: body, terrain, how it was made."""
    g = pol.meta.get("generated", {})
    keep = ("method", "body", "model_sha256", "ddim_steps", "eta", "seed", "nearest")
    return dict({k: g[k] for k in keep if g.get(k) is not None}, motion=pol.meta.get("motion"),
                terrain=pol.meta.get("terrain"), template=g.get("template", {}).get("job"))  # fmt: skip

