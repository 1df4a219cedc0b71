"""A policy-space diffusion model: fit on a Policy-set, checkpoint, sample (paper Sec. 3.3).

:class:`PolicyDiffusion` bundles everything a trained model needs to turn a condition into a
policy, and stores all of it in one checkpoint: the tokeniser's layout, the min-max normaliser
fitted on the training ``theta``, the condition encoder (scalars, one-hot or PCA), the DiT and
its EMA copy, the diffusion config, and the training/validation curves.

:func:`train` is the one readable loop: DDPM loss on random ``t``, AdamW, gradient clipping,
EMA, validation loss on a fixed grid of ``t`` and noise (so the curve is not noisy), atomic
checkpoints, optional stop at a validation plateau. The paper reports (Sec. 6.1) that the
validation loss falls together with the training loss; the history records both.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from pdlib.diffusion.conditions import CondEncoding, condition_from_state, make_condition
from pdlib.diffusion.ddpm import DiffusionConfig, GaussianDiffusion
from pdlib.diffusion.dit import DiT, DiTConfig, dit_config
from pdlib.policyset.dataset import PolicySet
from pdlib.diffusion.tokens import LayerTokenizer, MinMaxNormalizer

CHECKPOINT_FORMAT = "pdlib-dm-1"

####################################################################################################
# Config
####################################################################################################


@dataclass
class TrainConfig:
    """How to fit a policy-space diffusion model. ``for_profile`` gives the quick/full budgets."""

    size: str = "small"
    """DiT size from :data:`pdlib.diffusion.dit.SIZES`: "tiny" (CI), "small" (CPU default), "paper" (GPU)."""
    cond: CondEncoding = "scalar"
    """Condition encoding: "scalar" (min-max), "onehot" (motion type), "pca" (k PCs of theta), "none"."""
    pca_k: int = 12
    """Principal components kept by the PCA condition (paper: 12, >80 % of the variance)."""
    pca_by: str = "policy"
    """What the PCA condition gives each training policy: "policy" (its own scores) or "motion"
    (its motion's mean scores, :class:`~pdlib.diffusion.conditions.PCACondition`)."""
    pca_scale: str = "component"
    """How PCA scores are normalised: "component" (each by its own min-max, the paper) or
    "common" (one factor for all: :data:`~pdlib.diffusion.conditions.PCA_SCALE`)."""
    cond_noise: float = 0.0
    """Std of Gaussian noise added to each training example's encoded condition (0: none, the
    paper). It smooths the model in the condition: at a condition between training ones the
    model has learnt ``p(theta | c)`` as a mixture of the training policies near ``c``, weighted
    by a Gaussian kernel of this width (encoded conditions lie in [-1, 1] per column)."""
    chunk_size: int | None = None
    """Largest layer token in numbers; None = one token per weight matrix / bias (paper)."""
    normalization: str = "global"
    """Min-max granularity: "global" (paper: over the whole training set), "token" or "param"
    (each number's own range: :class:`~pdlib.diffusion.tokens.MinMaxNormalizer`)."""
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    """Noise schedule and target (paper: 300 steps, linear 1e-4..1e-2)."""
    steps: int = 6000
    """Optimiser steps (each a batch of ``batch_size`` policies at random t)."""
    batch_size: int = 32
    """Policies per step, drawn with replacement (so 4 policies still make a batch of 32)."""
    lr: float = 1e-3
    """AdamW peak learning rate (1e-4 .. 2e-3; HyperDiffusion uses 2e-4 at width 2880)."""
    lr_warmup: int = 100
    """Linear warm-up steps, then cosine decay to ``lr_final_frac * lr`` at ``steps``."""
    lr_final_frac: float = 0.1
    """Final learning rate as a fraction of ``lr`` (0..1; 1 = constant)."""
    weight_decay: float = 0.0
    """AdamW weight decay (0: the policies are few and we want to fit them)."""
    grad_clip: float = 1.0
    """Clip the global gradient norm to this (<= 0 disables)."""
    ema_decay: float = 0.999
    """EMA decay of the weights used for validation and sampling (0.99 .. 0.9999)."""
    val_fraction: float = 0.1
    """Share of policies held out for validation (paper Table 1: 10 %)."""
    val_every: int = 100
    """Steps between validation evaluations (and history rows)."""
    val_t_points: int = 10
    """Diffusion steps in the fixed validation grid (evenly spaced over 0..T-1)."""
    ckpt_every: int = 1000
    """Steps between checkpoints (one is always written at the end)."""
    plateau_patience: int = 0
    """Stop when the validation loss has not improved by ``plateau_tol`` for this many
    evaluations (0: never stop early)."""
    plateau_tol: float = 0.02
    """Relative improvement that counts as progress for the plateau test (0.02 = 2 %)."""
    seed: int = 0
    """Seed of the split, the initialisation and the training noise."""

    def __post_init__(self):
        if isinstance(self.diffusion, dict):  # as from_state and the figures' settings give it
            self.diffusion = DiffusionConfig(**self.diffusion)
        if not (np.isfinite(self.cond_noise) and self.cond_noise >= 0):
            raise ValueError(f"cond_noise is a standard deviation (>= 0), got {self.cond_noise!r}")

    @classmethod
    def for_profile(cls, profile: str, **overrides) -> "TrainConfig":
        """``quick``: the tiny model, 150 steps (11 s on 11 motion policies of D = 33,980, one core);
        ``full``: ``small`` until validation plateaus."""
        if profile == "quick":
            base = dict(size="tiny", steps=150, batch_size=8, val_every=25, ckpt_every=150, lr_warmup=20)
        elif profile == "full":
            base = dict(size="small", steps=8000, batch_size=32, val_every=100, ckpt_every=1000, plateau_patience=10)
        else:
            raise ValueError(f"unknown profile {profile!r}: choose 'quick' or 'full'")
        base.update(overrides)
        return cls(**base)

    def state(self) -> dict:
        return asdict(self)

    @classmethod
    def from_state(cls, s: dict) -> "TrainConfig":
        return cls(**s)


####################################################################################################
# The model bundle
####################################################################################################


def _ps_state(ps: PolicySet) -> dict:
    return {"theta": torch.from_numpy(ps.theta), "cond": torch.from_numpy(ps.cond), "cond_names": ps.cond_names,
            "labels": ps.labels, "layout": [[n, list(s)] for n, s in ps.layout], "synthetic": ps.synthetic,
            "cond_ranges": ps.cond_ranges, "meta": json.dumps(ps.meta) if ps.meta is not None else None}  # fmt: skip


def _ps_from_state(s: dict) -> PolicySet:
    layout = [(n, tuple(sh)) for n, sh in s["layout"]]
    meta = json.loads(s["meta"]) if s.get("meta") else None
    return PolicySet(s["theta"].numpy(), s["cond"].numpy(), s["cond_names"], s["labels"], layout, s["synthetic"],
                     s.get("cond_ranges"), meta)  # fmt: skip


class PolicyDiffusion:
    """Tokeniser + normaliser + condition encoder + DiT (and EMA) + diffusion, as one object."""

    def __init__(self, cfg: TrainConfig, train_set: PolicySet, val_set: PolicySet | None = None, dit_cfg: DiTConfig | None = None):
        self.cfg = cfg
        self.train_set = train_set
        self.val_set = val_set if val_set is not None and len(val_set) else None
        self.tokenizer = LayerTokenizer(train_set.layout, cfg.chunk_size)
        self.normalizer = MinMaxNormalizer(cfg.normalization).fit(train_set.theta, self.tokenizer)
        self.condition = make_condition(cfg.cond, cfg.pca_k, cfg.pca_by, cfg.pca_scale).fit(train_set)
        out_tanh = cfg.diffusion.target == "x0"  # tanh bounds the output: right for x0, wrong for eps
        self.dit_cfg = dit_cfg or dit_config(cfg.size, chunk_size=cfg.chunk_size, out_tanh=out_tanh)
        torch.manual_seed(cfg.seed)
        self.model = DiT(self.dit_cfg, train_set.layout, self.condition.dim)
        self.ema = copy.deepcopy(self.model).requires_grad_(False)
        self.diffusion = GaussianDiffusion(cfg.diffusion)
        self.history: list[dict] = []
        self.step = 0
        self.finished = False
        """True once training ended (its step budget or a validation plateau): a checkpoint written
        on the way (every ``ckpt_every`` steps) is not a finished model"""

    # ---- data in the model's units -------------------------------------------------------

    @property
    def cond_dim(self) -> int:
        return self.condition.dim

    def x0_of(self, ps: PolicySet) -> torch.Tensor:
        """Normalised ``theta`` of a policy set, ``(N, D)`` float32 in ``[-1, 1]`` on the training set."""
        return self.normalizer.normalize(self.tokenizer.check_theta(torch.from_numpy(ps.theta)))

    def cond_of(self, ps: PolicySet) -> torch.Tensor:
        """Encoded condition of a policy set, ``(N, C)`` float32."""
        return torch.from_numpy(self.condition.encode(ps))

    def cond_from_raw(self, raw) -> torch.Tensor:
        """Raw condition values (physical units, one-hot rows, or PCA scores) -> ``(N, C)``."""
        return torch.from_numpy(self.condition.encode_raw(raw))

    # ---- sampling -------------------------------------------------------------------------

    def sample(
        self,
        cond,
        ddim_steps: int = 50,
        eta: float = 0.0,
        seed: int = 0,
        use_ema: bool = True,
        callback: Callable | None = None,
    ) -> np.ndarray:
        """``theta (N, D)`` float32 for encoded conditions ``cond (N, C)`` by DDIM."""
        cond = torch.as_tensor(np.asarray(cond, np.float32))
        if cond.ndim != 2 or cond.shape[1] != self.cond_dim:
            raise ValueError(
                f"cond must have shape (N, {self.cond_dim}) ({', '.join(self.condition.names) or 'no condition'}); "
                f"got {tuple(cond.shape)}. Encode raw values with cond_from_raw()"
            )
        if not torch.isfinite(cond).all():
            raise ValueError("cond contains NaN or inf")
        model = (self.ema if use_ema else self.model).eval()
        g = torch.Generator().manual_seed(seed)
        x0 = self.diffusion.ddim_sample(model, cond, self.tokenizer.dim, steps=ddim_steps, eta=eta, generator=g, callback=callback)
        return self.normalizer.denormalize(x0).numpy()

    # ---- losses on a fixed grid -------------------------------------------------------------

    @torch.no_grad()
    def eval_loss(self, ps: PolicySet, use_ema: bool = True, max_policies: int = 64) -> dict[str, float]:
        """Mean loss over ``val_t_points`` fixed ``t`` and fixed noise (seeded): a smooth curve."""
        ps = ps.subset(np.arange(min(len(ps), max_policies)))
        model = (self.ema if use_ema else self.model).eval()
        x0, cond = self.x0_of(ps), self.cond_of(ps)
        ts = torch.linspace(0, self.diffusion.num_steps - 1, self.cfg.val_t_points).round().long()
        g = torch.Generator().manual_seed(12345)
        loss = x0_mse = 0.0
        for t_int in ts:
            t = torch.full((len(ps),), int(t_int), dtype=torch.long)
            noise = torch.randn(x0.shape, generator=g)
            out = self.diffusion.losses(model, x0, cond, t=t, noise=noise)
            loss += out["loss"].mean().item() / len(ts)
            x0_mse += out["x0_mse"].mean().item() / len(ts)
        return {"loss": loss, "x0_mse": x0_mse}

    # ---- checkpoints ------------------------------------------------------------------------

    def state(self, optimizer: torch.optim.Optimizer | None = None) -> dict:
        return {
            "format": CHECKPOINT_FORMAT,
            "train_cfg": self.cfg.state(),
            "dit_cfg": asdict(self.dit_cfg),
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict(),
            "optimizer": optimizer.state_dict() if optimizer is not None else None,
            "normalizer": self.normalizer.state(),
            "condition": self.condition.state(),
            "history": self.history,
            "step": self.step,
            "finished": self.finished,
            "train_set": _ps_state(self.train_set),
            "val_set": _ps_state(self.val_set) if self.val_set is not None else None,
        }

    def save(self, path, optimizer: torch.optim.Optimizer | None = None) -> Path:
        """Write a checkpoint atomically: a temporary file in the same folder, then ``os.replace``."""
        from pdlib.config import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            torch.save(self.state(optimizer), tmp)
        return path

    @classmethod
    def load(cls, path) -> tuple["PolicyDiffusion", dict | None]:
        """``(model, optimizer state or None)`` from a checkpoint; ValueError if corrupt."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no checkpoint at {path}: train one with `pdlib dm train --out {path.parent}`")
        try:
            s = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # truncated zip, bad pickle, wrong file: all mean the same to the user
            raise ValueError(
                f"checkpoint {path} is corrupt or truncated ({type(e).__name__}: {e}); delete it and retrain, "
                "or restore a copy"
            ) from None
        if not isinstance(s, dict) or s.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a pdlib diffusion checkpoint (expected format {CHECKPOINT_FORMAT!r})")
        try:
            cfg = TrainConfig.from_state(s["train_cfg"])
            obj = cls.__new__(cls)
            obj.cfg = cfg
            obj.train_set = _ps_from_state(s["train_set"])
            obj.val_set = _ps_from_state(s["val_set"]) if s["val_set"] is not None else None
            obj.tokenizer = LayerTokenizer(obj.train_set.layout, cfg.chunk_size)
            obj.normalizer = MinMaxNormalizer.from_state(s["normalizer"])
            obj.condition = condition_from_state(s["condition"])
            obj.dit_cfg = DiTConfig(**s["dit_cfg"])
            obj.model = DiT(obj.dit_cfg, obj.train_set.layout, obj.condition.dim)
            obj.model.load_state_dict(s["model"])
            obj.ema = copy.deepcopy(obj.model).requires_grad_(False)
            obj.ema.load_state_dict(s["ema"])
            obj.diffusion = GaussianDiffusion(cfg.diffusion)
            obj.history = list(s["history"])
            obj.step = int(s["step"])
            # written before the flag: finished if it reached its budget (or could stop at a plateau)
            obj.finished = bool(s.get("finished", obj.step >= cfg.steps or cfg.plateau_patience > 0))
        except (KeyError, TypeError, RuntimeError) as e:
            raise ValueError(f"checkpoint {path} is incomplete or from another version ({e}); retrain") from None
        return obj, s.get("optimizer")


####################################################################################################
# Training loop
####################################################################################################


def _lr_at(cfg: TrainConfig, step: int) -> float:
    if step < cfg.lr_warmup:
        return cfg.lr * (step + 1) / cfg.lr_warmup
    p = min(1.0, (step - cfg.lr_warmup) / max(1, cfg.steps - cfg.lr_warmup))
    return cfg.lr * (cfg.lr_final_frac + (1 - cfg.lr_final_frac) * 0.5 * (1 + math.cos(math.pi * p)))


@torch.no_grad()
def _ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    for pe, pm in zip(ema.parameters(), model.parameters()):
        pe.lerp_(pm, 1.0 - decay)


def train(
    ps: PolicySet,
    cfg: TrainConfig,
    out_dir=None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = print,
) -> PolicyDiffusion:
    """Fit a :class:`PolicyDiffusion` on ``ps`` (split by ``cfg.val_fraction``); checkpoint into ``out_dir``."""
    from pdlib.config import progress_bar as tqdm

    ckpt = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        if not resume:
            (Path(out_dir) / "log.jsonl").unlink(missing_ok=True)  # a fresh run starts a fresh log
    opt_state = None
    if resume:
        if ckpt is None or not ckpt.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint at {ckpt}; run without --resume to start")
        pd, opt_state = PolicyDiffusion.load(ckpt)
        pd.cfg.steps = max(cfg.steps, pd.step)  # a resumed run may be given a larger budget
        pd.finished = False
        cfg = pd.cfg
    else:
        train_set, val_set = ps.split(cfg.val_fraction, seed=cfg.seed)
        pd = PolicyDiffusion(cfg, train_set, val_set)

    model, ema, diffusion = pd.model.train(), pd.ema, pd.diffusion
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if opt_state is not None:
        opt.load_state_dict(opt_state)
    x0_all, cond_all = pd.x0_of(pd.train_set), pd.cond_of(pd.train_set)  # (N, D), (N, C)
    g = torch.Generator().manual_seed(cfg.seed * 1000003 + pd.step)
    if log:
        by = f", by {pd.condition.by}" if getattr(pd.condition, "by", None) else ""
        log(f"dm train: {pd.train_set.describe()} (+{len(pd.val_set) if pd.val_set else 0} val); the model reads "
            f"{pd.condition.dim} condition columns ({cfg.cond}{by}); DiT {cfg.size} {sum(p.numel() for p in model.parameters()):,} params; target {cfg.diffusion.target}")  # fmt: skip

    best, stale, t0, running = float("inf"), 0, time.time(), []
    wall0 = pd.history[-1]["seconds"] if pd.history else 0.0
    bar = tqdm(total=cfg.steps, initial=pd.step, disable=not progress, desc="dm train", unit="step")
    while pd.step < cfg.steps:
        idx = torch.randint(0, len(x0_all), (cfg.batch_size,), generator=g)
        for group in opt.param_groups:
            group["lr"] = _lr_at(cfg, pd.step)
        cond = cond_all[idx]
        if cfg.cond_noise > 0:
            cond = cond + cfg.cond_noise * torch.randn(cond.shape, generator=g)
        loss = diffusion.losses(model, x0_all[idx], cond, generator=g)["loss"].mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        pd.step += 1
        _ema_update(ema, model, min(cfg.ema_decay, (1 + pd.step) / (10 + pd.step)))  # EMA warm-up
        running.append(loss.item())
        bar.update(1)

        if pd.step % cfg.val_every == 0 or pd.step == cfg.steps:
            row = {"step": pd.step, "seconds": wall0 + time.time() - t0, "train_loss": float(np.mean(running))}
            tr = pd.eval_loss(pd.train_set)
            row.update(train_eval=tr["loss"], train_x0_mse=tr["x0_mse"])
            if pd.val_set is not None:
                va = pd.eval_loss(pd.val_set)
                row.update(val_loss=va["loss"], val_x0_mse=va["x0_mse"])
            pd.history.append(row)
            running = []
            bar.set_postfix(loss=f"{row['train_loss']:.2e}", val=f"{row.get('val_loss', float('nan')):.2e}")
            if out_dir is not None:
                with open(Path(out_dir) / "log.jsonl", "a") as f:
                    f.write(json.dumps(row) + "\n")
            key = row.get("val_loss", row["train_eval"])
            if key < best * (1 - cfg.plateau_tol):
                best, stale = key, 0
            else:
                stale += 1
            if cfg.plateau_patience and stale >= cfg.plateau_patience:
                if log:
                    log(f"dm train: validation plateau at step {pd.step} (no {cfg.plateau_tol:.0%} gain in "
                        f"{stale} evaluations), {row['seconds'] / 60:.1f} min")  # fmt: skip
                break
        if ckpt is not None and pd.step % cfg.ckpt_every == 0:
            pd.save(ckpt, opt)
    bar.close()
    pd.finished = True
    if ckpt is not None:
        pd.save(ckpt, opt)
    pd.model.eval()
    return pd


def relative_l2(theta, ref) -> np.ndarray:
    """(N,) ``||theta - ref|| / ||ref||`` per row."""
    theta, ref = np.asarray(theta, np.float64), np.asarray(ref, np.float64)
    return np.linalg.norm(theta - ref, axis=1) / np.linalg.norm(ref, axis=1)
