"""Policies: the compact actor whose weights *are* the motion, the big baseline, policy files.

Paper Sec. 3.2: an MLP with two hidden layers and ReLU outputs the mean of a Gaussian over the
28 PD targets; the standard deviation is fixed and there is no input normalisation, so the
weights and biases alone represent the motion. AMP's actor had 1024 and 512 hidden units and
running input standardisation (about 770k numbers); the compact one has 128 and 32 (about
33.7k), a 95 % reduction.

``theta`` is one flat float32 vector in the fixed layer order of :meth:`CompactActor.layout`
(``pi.0.weight (128, D_obs)``, ``pi.0.bias``, ``pi.2.weight (32, 128)``, ``pi.2.bias``,
``pi.4.weight (28, 32)``, ``pi.4.bias``), each weight row-major.

A policy file is one binary file (format version 2)::

    b"PDLIBPOL" | uint32 version | uint64 n_json | JSON metadata (utf-8) | float32 arrays | SHA-256

The last 32 bytes are the SHA-256 of every byte before them: header, metadata and weights, i.e.
everything that decides behaviour (the motion, body, terrain and ``substeps`` the policy is
evaluated with come from the metadata). The JSON names the architecture and the arrays (name,
size, and their own SHA-256), and carries the motion, morphology, terrain, CNP id, lambda, seed,
samples, wall time, pdlib version, the training recipe and metrics; :func:`validate_meta` checks
it against :data:`META_SCHEMA` (types, ranges, known keys). Writes are atomic (a temp file, then
rename); :func:`load` raises :class:`PolicyFileError`, naming the field, on a corrupt, truncated,
malformed or mismatched file.

Version-1 files (no checksum over the metadata) still load, their weights checked as before,
with a :class:`UncheckedMetadataWarning`; ``pdlib policy upgrade FILE...`` rewrites them.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

MAGIC = b"PDLIBPOL"
VERSION = 2
READABLE_VERSIONS = (1, 2)
DIGEST_BYTES = 32  # the SHA-256 trailer of a version-2 file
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

    @staticmethod
    def layout_of(obs_dim: int, hidden, act_dim: int = ACT_DIM) -> list[tuple[str, tuple[int, ...]]]:
        """The :meth:`layout` of an actor with these sizes, without building it."""
        out, d, k = [], obs_dim, 0
        for h in list(hidden) + [act_dim]:
            out += [(f"pi.{k}.weight", (h, d)), (f"pi.{k}.bias", (h,))]
            d, k = h, k + 2
        return out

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


class UncheckedMetadataWarning(UserWarning):
    """A version-1 policy file: its weights are checked, its metadata is not."""


####################################################################################################
# Metadata schema
####################################################################################################


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _pos_int(v):
    return None if _is_int(v) and v > 0 else "a positive integer"


def _nonneg_int(v):
    return None if _is_int(v) and v >= 0 else "an integer >= 0"


def _pos_num(v):
    return None if _is_num(v) and v > 0 else "a finite number > 0"


def _nonneg_num(v):
    return None if _is_num(v) and v >= 0 else "a finite number >= 0"


def _opt_pos_num(v):
    return None if v is None or (_is_num(v) and v > 0) else "null or a finite number > 0"


def _str(v):
    return None if isinstance(v, str) else "a string"


def _opt_str(v):
    return None if v is None or isinstance(v, str) else "null or a string"


def _dict(v):
    return None if isinstance(v, dict) else "an object"


def _one_of(*choices):
    return lambda v: None if v in choices else f"one of {list(choices)}"


def _hidden(v):
    return None if isinstance(v, list) and v and all(_is_int(h) and h > 0 for h in v) else "a list of positive integers"


def _layout(v):
    ok = isinstance(v, list) and all(
        isinstance(r, list) and len(r) == 2 and isinstance(r[0], str) and isinstance(r[1], list)
        and all(_is_int(d) and d > 0 for d in r[1]) for r in v)  # fmt: skip
    return None if ok else "a list of [name, [positive sizes]]"


def _arrays_field(v):
    ok = isinstance(v, list) and v and all(
        isinstance(r, list) and len(r) == 2 and r[0] in ("theta", "obs_mean", "obs_var") and _is_int(r[1]) and r[1] >= 0
        for r in v) and len({r[0] for r in v}) == len(v) and v[0][0] == "theta"  # fmt: skip
    return None if ok else "a list of [name, size] with theta first (names: theta, obs_mean, obs_var)"


def _sha(v):
    ok = isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v)
    return None if ok else "64 lowercase hex digits"


def _motion(v):
    if not isinstance(v, str):
        return "a string"
    from pdlib.body import motion as M

    return None if M.is_known_motion(v) else f"a known motion ({', '.join(M.known_motions())}) or a time warp of one (walk@1.15x)"


def _morphology(v):
    from pdlib.body.character import Morphology

    if not isinstance(v, dict):
        return "an object of the 10 body parameters"
    unknown = sorted(set(v) - set(Morphology.names()))
    if unknown:
        return f"an object of the 10 body parameters (unknown key {unknown[0]!r})"
    try:
        Morphology(**v)
    except (TypeError, ValueError) as e:
        return f"a valid Morphology ({e})"
    return None


def _terrain(v):
    from pdlib.body.terrain import Terrain

    if not isinstance(v, dict):
        return "an object {spatial_scale, depth, seed}"
    unknown = sorted(set(v) - {"spatial_scale", "depth", "seed"})
    if unknown:
        return f"an object {{spatial_scale, depth, seed}} (unknown key {unknown[0]!r})"
    if "seed" in v and not _is_int(v["seed"]):
        return "a terrain whose seed is an integer"
    if not all(_is_num(v.get(k, 0.0)) for k in ("spatial_scale", "depth")):
        return "a terrain of finite numbers"
    try:
        Terrain(**v)
    except (TypeError, ValueError) as e:
        return f"a valid Terrain ({e})"
    return None


def _resumes(v) -> str | None:
    ok = isinstance(v, list) and all(isinstance(r, dict) and set(r) == {"iteration", "exact"} and _is_int(r["iteration"])
                                     and r["iteration"] >= 0 and isinstance(r["exact"], bool) for r in v)  # fmt: skip
    return None if ok else "a list of {iteration: integer >= 0, exact: true/false}"


def _made_with(v) -> str | None:
    ok = isinstance(v, dict) and all(isinstance(k, str) and isinstance(x, str) for k, x in v.items())
    return None if ok else "an object of strings (code, python, numpy, torch, mujoco)"


# key -> (required, check(value) -> None if valid, else what it must be)
META_SCHEMA: dict = {
    "format_version": (True, _pos_int), "pdlib_version": (False, _str),
    "arch": (True, _one_of("compact", "big", "custom")), "obs_dim": (True, _pos_int), "hidden": (True, _hidden),
    "act_dim": (True, _one_of(ACT_DIM)), "action_std": (True, _pos_num), "layout": (True, _layout),
    "num_params": (True, _pos_int), "arrays": (True, _arrays_field), "sha256": (True, _sha),
    "name": (False, _str), "motion": (False, _motion), "morphology": (False, _morphology),
    "terrain": (False, _terrain), "reward": (False, _one_of("tracking", "amp")),
    "pose_reward": (False, _one_of("hinge", "rotation")), "heading": (False, _one_of("swing_twist", "x_axis")),
    "substeps": (False, lambda v: None if _is_int(v) and 1 <= v <= 40 else "an integer in [1, 40]"),
    "fall_height": (False, _pos_num), "max_root_drift": (False, _opt_pos_num),
    "max_pose_error": (False, _opt_pos_num), "max_trunk_drop": (False, _opt_pos_num),
    "start_sampling": (False, _one_of("uniform", "failures")),
    "cnp": (False, _opt_str), "cnp_lambda": (False, _nonneg_num), "seed": (False, _nonneg_int),
    "samples": (False, _nonneg_int), "iterations": (False, _nonneg_int), "wall_s": (False, _nonneg_num),
    "cpu_s": (False, _nonneg_num), "resumes": (False, _resumes),
    "ppo": (False, _dict), "last_log": (False, _dict), "metrics": (False, _dict),
    "recipe": (False, _dict), "set": (False, _dict), "generated": (False, _dict), "extra": (False, _dict),
    "made_with": (False, _made_with),
}  # fmt: skip
"""Every key a policy file's metadata may hold. ``recipe``: the training options that made it
(``pdlib train --recipe``); ``set``: its set and job; ``generated``: how a diffusion model sampled
it; ``extra``: anything else a caller stores; ``made_with``: the code (commit) and the versions of
Python, NumPy, PyTorch and MuJoCo that trained or generated it (files from before session 15 lack
it)."""


def validate_meta(meta, where: str = "policy file") -> dict:
    """Check metadata against :data:`META_SCHEMA` and its internal consistency; returns it.

    Raises :class:`PolicyFileError` naming the first field that is missing, unknown or invalid."""
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{where}: metadata must be a JSON object, got {type(meta).__name__}")
    for key in meta:
        if key not in META_SCHEMA:
            raise PolicyFileError(f"{where}: unknown metadata key {key!r} (known: {', '.join(sorted(META_SCHEMA))})")
    for key, (required, check) in META_SCHEMA.items():
        if key not in meta:
            if required:
                raise PolicyFileError(f"{where}: metadata field {key!r} is missing")
            continue
        problem = check(meta[key])
        if problem is not None:
            raise PolicyFileError(f"{where}: metadata field {key!r} must be {problem}, got {_short(meta[key])}")
    # consistency: the layout is the one the architecture implies, sizes add up
    expect = MLPActor.layout_of(meta["obs_dim"], meta["hidden"], meta["act_dim"])
    if [[n, list(s)] for n, s in expect] != meta["layout"]:
        raise PolicyFileError(f"{where}: metadata field 'layout' does not match obs_dim {meta['obs_dim']} and "
                              f"hidden {meta['hidden']}")  # fmt: skip
    n_theta = sum(math.prod(s) for _, s in expect)
    if meta["num_params"] != n_theta:
        raise PolicyFileError(f"{where}: metadata field 'num_params' is {meta['num_params']}, the layout has {n_theta}")
    sizes = dict(meta["arrays"])
    if sizes["theta"] != n_theta:
        raise PolicyFileError(f"{where}: metadata field 'arrays' gives theta {sizes['theta']} numbers, "
                              f"the layout has {n_theta}")  # fmt: skip
    norm = {k for k in sizes if k != "theta"}
    if norm and (norm != {"obs_mean", "obs_var"} or sizes["obs_mean"] != meta["obs_dim"] or sizes["obs_var"] != meta["obs_dim"]):
        raise PolicyFileError(f"{where}: metadata field 'arrays': obs_mean and obs_var must both have obs_dim "
                              f"({meta['obs_dim']}) numbers")  # fmt: skip
    if meta["arch"] in ARCHS and tuple(meta["hidden"]) != ARCHS[meta["arch"]]:
        raise PolicyFileError(f"{where}: metadata field 'hidden' is {meta['hidden']}, arch {meta['arch']!r} has "
                              f"{list(ARCHS[meta['arch']])}")  # fmt: skip
    if "reward" in meta:
        want = 225 if meta["reward"] == "tracking" else 223
        if meta["obs_dim"] != want:
            raise PolicyFileError(f"{where}: metadata field 'obs_dim' is {meta['obs_dim']}, reward "
                                  f"{meta['reward']!r} observes {want} numbers")  # fmt: skip
    return meta


def _short(v) -> str:
    t = json.dumps(v, default=str)
    return t if len(t) <= 60 else t[:57] + "..."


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
    header = json.loads(json.dumps(header, default=_json_default))  # plain JSON types, as load sees them
    validate_meta(header, where=f"{path} (not written)")
    js = json.dumps(header, sort_keys=True).encode()
    from pdlib.config import atomic_path

    path = Path(path)
    body = MAGIC + struct.pack("<IQ", VERSION, len(js)) + js + blob
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(body + hashlib.sha256(body).digest())
        f.flush()
        os.fsync(f.fileno())
    return path


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a whole file (hex), as set manifests record it."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def upgrade(path: str | Path) -> bool:
    """Rewrite a version-1 policy file as version 2 (weights and metadata unchanged, the whole
    file now checksummed); returns False if it already was version 2."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UncheckedMetadataWarning)
        meta, _ = _read(path)
        if meta["format_version"] == VERSION:
            return False
        pol = load(path)
    save(path, pol.actor, {k: v for k, v in pol.meta.items() if k != "format_version"})
    return True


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
    return _parse(path.read_bytes(), path)


def _parse(raw: bytes, path: str | Path = "<bytes>") -> tuple[dict, bytes]:
    """(metadata, weight bytes) of a policy file's bytes, everything checked."""
    fix = f"{path} is not a valid pdlib policy file"
    if len(raw) < len(MAGIC) + 12 or raw[: len(MAGIC)] != MAGIC:
        raise PolicyFileError(f"{fix}: bad magic bytes (expected {MAGIC!r}); was it written by pdlib.rl.policy.save?")
    version, n_json = struct.unpack("<IQ", raw[len(MAGIC) : len(MAGIC) + 12])
    if version not in READABLE_VERSIONS:
        raise PolicyFileError(f"{fix}: format version {version}, this pdlib reads versions {list(READABLE_VERSIONS)} "
                              "(a newer pdlib wrote it? upgrade pdlib)")  # fmt: skip
    start = len(MAGIC) + 12
    if version >= 2:  # the trailer covers every byte before it: check it before trusting any of them
        if len(raw) < start + DIGEST_BYTES or hashlib.sha256(raw[:-DIGEST_BYTES]).digest() != raw[-DIGEST_BYTES:]:
            raise PolicyFileError(f"{fix}: checksum mismatch, the file is corrupt or truncated (header, metadata "
                                  "or weights); retrain it or copy it again (training checkpoints are kept separately)")  # fmt: skip
        raw = raw[:-DIGEST_BYTES]
    else:
        warnings.warn(f"{path}: policy format version 1: its weights are checked but its metadata is not; "
                      f"rewrite it with `pdlib policy upgrade {path}`", UncheckedMetadataWarning, stacklevel=3)  # fmt: skip
    if start + n_json > len(raw):
        raise PolicyFileError(f"{fix}: truncated inside the metadata ({len(raw)} bytes)")
    try:
        meta = json.loads(raw[start : start + n_json])
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise PolicyFileError(f"{fix}: corrupt metadata ({e})") from e
    validate_meta(meta, where=str(path))
    if meta["format_version"] != version:
        raise PolicyFileError(f"{path}: metadata field 'format_version' is {meta['format_version']}, the header "
                              f"says {version}")  # fmt: skip
    blob = raw[start + n_json :]
    expect = 4 * sum(n for _, n in meta["arrays"])
    if len(blob) != expect:
        raise PolicyFileError(f"{fix}: truncated or padded: {len(blob)} bytes of weights, expected {expect}; "
                              "re-save or retrain it (training checkpoints are kept separately)")  # fmt: skip
    if hashlib.sha256(blob).hexdigest() != meta.get("sha256"):
        raise PolicyFileError(f"{fix}: checksum mismatch, the weights are corrupt")
    return meta, blob


def load(path: str | Path, expect: dict | None = None) -> Policy:
    """Read a policy file; ``expect`` (e.g. ``{"motion": "walk", "obs_dim": 225}``) must match."""
    return loads(*_read(path), path=path, expect=expect)


def loads(meta_or_raw, blob: bytes | None = None, path: str | Path = "<bytes>", expect: dict | None = None) -> Policy:
    """A :class:`Policy` from a policy file's bytes (or from the checked ``(meta, blob)`` of
    :func:`_parse`)."""
    meta = meta_or_raw
    if blob is None:
        meta, blob = _parse(meta_or_raw, path)
    arrays, i = {}, 0
    for name, n in meta["arrays"]:
        arrays[name] = np.frombuffer(blob, dtype=np.float32, count=n, offset=4 * i).copy()
        i += n
    actor = MLPActor(meta["obs_dim"], tuple(meta["hidden"]), meta["act_dim"], normalize="obs_mean" in arrays,
                     action_std=meta["action_std"])  # fmt: skip
    if not all(np.isfinite(a).all() for a in arrays.values()):
        raise PolicyFileError(f"{path}: the weights hold non-finite values")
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
    root = shipped_policies_dir()
    names = sorted(str(q.relative_to(root))[: -len(".policy")] for q in root.rglob("*.policy"))
    stem = Path(str(path_or_name)).name
    close = [n for n in names if n.split("/")[-1].startswith(stem)] + difflib.get_close_matches(str(path_or_name), names, n=5, cutoff=0.5)
    close = list(dict.fromkeys(close))[:5]
    folders = sorted({n.split("/")[0] for n in names})
    hint = f"did you mean {', '.join(close)}? " if close else ""
    raise FileNotFoundError(f"no policy file {path_or_name!r} (nor {cand}); {hint}{len(names)} shipped policies in "
                            f"{', '.join(f + '/' for f in folders)} (ls {root})")  # fmt: skip


####################################################################################################
# The layout of theta: how the flat parameter vector cuts into layers (pdlib.diffusion.tokens)
####################################################################################################

Layout = list[tuple[str, tuple[int, ...]]]


def actor_layout(obs_dim: int = 225, arch: str = "compact") -> Layout:
    """The layout of a policy actor, derived from the network itself (as HyperDiffusion's
    ``parameter_sizes``), never from a table: ``arch`` "compact" (the paper's 128-32, Sec. 3.2;
    33,724 numbers at 223 inputs, 33,980 at the 225 of the shipped tracking policies) or "big"
    (AMP's 1024-512, the baseline of Fig. 4, about 770k: what ``chunk_size`` exists for)."""
    if arch not in ARCHS:
        raise ValueError(f"unknown architecture {arch!r}: use one of {sorted(ARCHS)}")
    return [(n, tuple(sh)) for n, sh in MLPActor.layout_of(obs_dim, ARCHS[arch])]


def layout_size(layout: Layout) -> int:
    """How many numbers a ``theta`` of this layout holds (33,724 for the compact actor)."""
    return sum(math.prod(shape) for _, shape in layout)


def check_layout(layout: Layout) -> Layout:
    """``layout`` as a list of ``(str, tuple[int, ...])``; ValueError if it cannot be one."""
    out: Layout = []
    names = set()
    for entry in layout:
        try:
            name, shape = entry
            shape = tuple(int(s) for s in shape)
        except (TypeError, ValueError):
            raise ValueError(f"layout entries must be (name, shape) pairs, got {entry!r}") from None
        if not shape or any(s <= 0 for s in shape):
            raise ValueError(f"layout entry {name!r} has shape {shape}: every dimension must be >= 1")
        if name in names:
            raise ValueError(f"layout names must be unique; {name!r} appears twice")
        names.add(name)
        out.append((str(name), shape))
    if not out:
        raise ValueError("layout is empty: give at least one (name, shape) pair")
    return out
