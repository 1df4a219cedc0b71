"""Policies: the compact actor whose weights *are* the motion, the big baseline, policy files.

Paper Sec. 3.2: an MLP with two hidden layers and ReLU outputs the mean of a Gaussian over the
28 PD targets; the standard deviation is fixed and there is no input normalisation, so the
weights and biases alone represent the motion. AMP's actor had 1024 and 512 hidden units and
running input standardisation (about 770k numbers); the compact one has 128 and 32 (about
33.7k), a 95 % reduction.

``theta`` is one flat float32 vector in the fixed layer order of :meth:`CompactActor.layout`
(``pi.0.weight (128, D_obs)``, ``pi.0.bias``, ``pi.2.weight (32, 128)``, ``pi.2.bias``,
``pi.4.weight (28, 32)``, ``pi.4.bias``), each weight row-major.

A policy file is one binary file::

    b"PDLIBPOL" | uint32 version | uint64 n_json | JSON metadata (utf-8) | float32 arrays

The JSON names the architecture, the arrays (name, size) and their SHA-256, and carries the
motion, morphology, terrain, CNP id, lambda, seed, samples, wall time, pdlib version and
metrics. Writes are atomic (a temp file, then rename); :func:`load` checks everything and
raises :class:`PolicyFileError` on a corrupt, truncated or mismatched file.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

MAGIC = b"PDLIBPOL"
VERSION = 1
ACT_DIM = 28

####################################################################################################
# Networks
####################################################################################################


class RunningNorm(nn.Module):
    """Running mean / variance input standardisation (the big baseline only)."""

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-8):
        super().__init__()
        self.eps = eps  # variance floor: features that barely vary are not blown up
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.tensor(1e-4))
        self.clip = clip

    @torch.no_grad()
    def update(self, x: torch.Tensor):
        b_mean, b_var, n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta, tot = b_mean - self.mean, self.count + n
        self.mean += delta * n / tot
        self.var = (self.var * self.count + b_var * n + delta**2 * self.count * n / tot) / tot
        self.count = tot

    def forward(self, x):
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)


class MLPActor(nn.Module):
    """obs -> hidden ReLU layers -> 28 mean PD targets (radians); fixed std."""

    def __init__(self, obs_dim: int = 223, hidden=(128, 32), act_dim: int = ACT_DIM, normalize: bool = False,
                 action_std: float = 0.1):  # fmt: skip
        super().__init__()
        self.obs_dim, self.hidden, self.act_dim = obs_dim, tuple(hidden), act_dim
        layers, d = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        layers.append(nn.Linear(d, act_dim))
        self.pi = nn.Sequential(*layers)
        # a small last layer: the untrained policy asks for the zero pose (standing straight)
        nn.init.orthogonal_(self.pi[-1].weight, gain=0.01)
        nn.init.zeros_(self.pi[-1].bias)
        self.norm = RunningNorm(obs_dim) if normalize else None
        self.action_std = float(action_std)  # radians, fixed (not learned: paper Sec. 3.2)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.norm(obs) if self.norm is not None else obs
        return self.pi(x)  # (B, 28) mean action

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mu = self(obs)
        return torch.distributions.Normal(mu, torch.full_like(mu, self.action_std))

    # theta views --------------------------------------------------------------------------------
    def layout(self) -> list[tuple[str, tuple[int, ...]]]:
        """``[(name, shape), ...]`` of the parameters, in theta's order."""
        return [(n, tuple(p.shape)) for n, p in self.named_parameters()]

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def get_theta(self) -> np.ndarray:
        """The flat float32 parameter vector (a copy)."""
        return torch.cat([p.detach().reshape(-1) for p in self.parameters()]).cpu().numpy().astype(np.float32)

    def theta_tensor(self) -> torch.Tensor:
        """The parameters as one differentiable flat tensor (for the CNP term)."""
        return torch.cat([p.reshape(-1) for p in self.parameters()])

    @torch.no_grad()
    def set_theta(self, theta) -> "MLPActor":
        theta = torch.as_tensor(np.asarray(theta, dtype=np.float32))
        if theta.ndim != 1 or theta.numel() != self.num_params():
            raise ValueError(f"theta has {theta.numel()} numbers, this actor has {self.num_params()} "
                             f"(layout {self.layout()})")  # fmt: skip
        if not torch.isfinite(theta).all():
            raise ValueError("theta has non-finite values")
        i = 0
        for p in self.parameters():
            n = p.numel()
            p.copy_(theta[i : i + n].reshape(p.shape))
            i += n
        return self

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True, generator=None) -> np.ndarray:
        """Numpy in, numpy out: mean action, or a sample."""
        o = torch.as_tensor(obs, dtype=torch.float32)
        mu = self(o)
        if not deterministic:
            mu = mu + self.action_std * torch.randn(mu.shape, generator=generator)
        return mu.numpy()


def CompactActor(obs_dim: int = 223, action_std: float = 0.1) -> MLPActor:
    """The paper's compact policy: obs -> 128 -> 32 -> 28, ReLU, no input normalisation."""
    return MLPActor(obs_dim, (128, 32), normalize=False, action_std=action_std)


def BigActor(obs_dim: int = 223, action_std: float = 0.1) -> MLPActor:
    """AMP's policy size: obs -> 1024 -> 512 -> 28 with running input standardisation."""
    return MLPActor(obs_dim, (1024, 512), normalize=True, action_std=action_std)


ARCHS = {"compact": (128, 32), "big": (1024, 512)}


def make_actor(arch: str, obs_dim: int, action_std: float = 0.1) -> MLPActor:
    if arch not in ARCHS:
        raise ValueError(f"unknown architecture {arch!r}: use one of {sorted(ARCHS)}")
    return (CompactActor if arch == "compact" else BigActor)(obs_dim, action_std)


def reduction(small: MLPActor, big: MLPActor) -> float:
    """Fraction of parameters removed going from ``big`` to ``small`` (paper: 95 % or more)."""
    return 1.0 - small.num_params() / big.num_params()


####################################################################################################
# Policy files
####################################################################################################


class PolicyFileError(ValueError):
    """A policy file that is corrupt, truncated, or does not match what was asked for."""


@dataclass
class Policy:
    """An actor and its metadata, as stored in a policy file."""

    actor: MLPActor
    meta: dict = field(default_factory=dict)

    @property
    def theta(self) -> np.ndarray:
        return self.actor.get_theta()

    @property
    def motion(self) -> str:
        return self.meta.get("motion", "walk")


def _arrays(actor: MLPActor) -> dict[str, np.ndarray]:
    out = {"theta": actor.get_theta()}
    if actor.norm is not None:
        out["obs_mean"] = actor.norm.mean.numpy().astype(np.float32)
        out["obs_var"] = actor.norm.var.numpy().astype(np.float32)
    return out


def save(path: str | Path, actor: MLPActor, meta: dict | None = None) -> Path:
    """Write ``actor`` and ``meta`` to ``path`` atomically; returns the path."""
    from pdlib import __version__

    arch = "compact" if actor.hidden == ARCHS["compact"] else "big" if actor.hidden == ARCHS["big"] else "custom"
    arrays = _arrays(actor)
    blob = b"".join(a.tobytes() for a in arrays.values())
    header = dict(meta or {})
    header.update(
        format_version=VERSION, pdlib_version=__version__, arch=arch, obs_dim=actor.obs_dim,
        hidden=list(actor.hidden), act_dim=actor.act_dim, action_std=actor.action_std,
        layout=[[n, list(s)] for n, s in actor.layout()], num_params=actor.num_params(),
        arrays=[[k, int(v.size)] for k, v in arrays.items()], sha256=hashlib.sha256(blob).hexdigest(),
    )  # fmt: skip
    js = json.dumps(header, sort_keys=True, default=_json_default).encode()
    from pdlib.config import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(MAGIC + struct.pack("<IQ", VERSION, len(js)) + js + blob)
        f.flush()
        os.fsync(f.fileno())
    return path


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"cannot store {type(o).__name__} in policy metadata")


def read_meta(path: str | Path) -> dict:
    """The JSON metadata of a policy file (checks the header only)."""
    return _read(path)[0]


def _read(path: str | Path) -> tuple[dict, bytes]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no policy file at {path}")
    raw = path.read_bytes()
    fix = f"{path} is not a valid pdlib policy file"
    if len(raw) < len(MAGIC) + 12 or raw[: len(MAGIC)] != MAGIC:
        raise PolicyFileError(f"{fix}: bad magic bytes (expected {MAGIC!r}); was it written by pdlib.policy.save?")
    version, n_json = struct.unpack("<IQ", raw[len(MAGIC) : len(MAGIC) + 12])
    if version != VERSION:
        raise PolicyFileError(f"{fix}: format version {version}, this pdlib reads version {VERSION}")
    start = len(MAGIC) + 12
    if start + n_json > len(raw):
        raise PolicyFileError(f"{fix}: truncated inside the metadata ({len(raw)} bytes)")
    try:
        meta = json.loads(raw[start : start + n_json])
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PolicyFileError(f"{fix}: corrupt metadata ({e})") from e
    blob = raw[start + n_json :]
    expect = 4 * sum(n for _, n in meta.get("arrays", []))
    if len(blob) != expect:
        raise PolicyFileError(f"{fix}: truncated or padded: {len(blob)} bytes of weights, expected {expect}; "
                              "re-save or retrain it (training checkpoints are kept separately)")  # fmt: skip
    if hashlib.sha256(blob).hexdigest() != meta.get("sha256"):
        raise PolicyFileError(f"{fix}: checksum mismatch, the weights are corrupt")
    return meta, blob


def load(path: str | Path, expect: dict | None = None) -> Policy:
    """Read a policy file; ``expect`` (e.g. ``{"motion": "walk", "obs_dim": 225}``) must match."""
    meta, blob = _read(path)
    arrays, i = {}, 0
    for name, n in meta["arrays"]:
        arrays[name] = np.frombuffer(blob, dtype=np.float32, count=n, offset=4 * i).copy()
        i += n
    actor = MLPActor(meta["obs_dim"], tuple(meta["hidden"]), meta["act_dim"], normalize="obs_mean" in arrays,
                     action_std=meta.get("action_std", 0.1))  # fmt: skip
    if [[n, list(s)] for n, s in actor.layout()] != meta["layout"]:
        raise PolicyFileError(f"{path}: layout in the file does not match its architecture")
    if arrays["theta"].size != actor.num_params():
        raise PolicyFileError(f"{path}: theta has {arrays['theta'].size} numbers, expected {actor.num_params()}")
    actor.set_theta(arrays["theta"])
    if actor.norm is not None:
        actor.norm.mean.copy_(torch.from_numpy(arrays["obs_mean"]))
        actor.norm.var.copy_(torch.from_numpy(arrays["obs_var"]))
    for k, v in (expect or {}).items():
        if meta.get(k) != v:
            raise PolicyFileError(f"{path}: {k} is {meta.get(k)!r}, expected {v!r}")
    actor.eval()
    return Policy(actor, meta)


def file_size_mb(actor: MLPActor) -> float:
    return 4 * actor.num_params() / 2**20


def shipped_policies_dir() -> Path:
    from pdlib.config import data_dir

    return data_dir() / "policies"


def resolve(path_or_name: str | Path) -> Path:
    """A policy file path, or a shipped policy's name (``"base/walk"``)."""
    p = Path(path_or_name)
    if p.is_file():
        return p
    cand = shipped_policies_dir() / f"{path_or_name}.policy"
    if cand.is_file():
        return cand
    raise FileNotFoundError(f"no policy file {path_or_name!r} (nor {cand}); shipped ones: "
                            f"{sorted(str(q.relative_to(shipped_policies_dir()))[:-7] for q in shipped_policies_dir().rglob('*.policy'))}")  # fmt: skip


