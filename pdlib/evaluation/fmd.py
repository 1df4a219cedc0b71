"""Fréchet Motion Distance: windows of poses as images, a motion autoencoder, the Fréchet formula.

Paper Sec. 4 (Fig. 7): every motion is cut by a sliding window into patches of K = 34 poses;
each patch is an image whose RGB channels are replaced by the x, y, z coordinates of the
motion; an autoencoder fine-tuned on the whole Ground-Truth-set maps each image to a latent
vector; the motion becomes a cloud of latent points, summarised by a Gaussian (mu, Sigma), and
two motions are compared by the Fréchet distance between their Gaussians.

What pdlib does differently, and why:

* The paper fine-tunes an ImageNet ResNet34. ImageNet weights cannot be downloaded here, so
  :class:`MotionAutoencoder` is a small ResNet-style convolutional autoencoder (residual
  blocks along the window's frames, 64-d latent) trained from scratch on pdlib's ground truth: all 15 DeepMimic clips retargeted to the 10 presets A-J
  (validation: the same clips on the unseen midpoint characters A+B .. A+J, the paper's test
  characters). The shipped weights are ``pdlib/data/fmd/encoder.pt`` with its training record
  ``encoder.json`` (reconstruction loss, seed, wall time); retrain with
  ``python -m pdlib.evaluation.fmd_train --train`` or :func:`pdlib.evaluation.fmd_train.train_encoder`. FMD values are therefore on this
  encoder's scale, not the paper's: compare policies with each other (paper Fig. 8), not with
  the paper's numbers.
* An image is ``(3, K, P)``: channels x, y, z; rows the K = 34 frames (at 30 Hz, 1.1 s); columns
  the P = 120 cube corners of :func:`pdlib.body.motion.point_cloud`. Points are expressed in the
  frame of the window's first pose: the root cube's horizontal position is moved to the origin
  and its heading (yaw) to zero; heights stay absolute, so a fallen character stays different
  from a standing one. Without this the metres walked would dominate every image and the
  latent would encode where the character is, not how it moves. Coordinates are then
  normalised per channel by fixed constants stored with the weights.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from pdlib.evaluation.metrics import check_cloud, root_frame

FORMAT = "pdlib-fmd-1"
POINTS = 120  # 15 bodies x 8 cube corners (motion.point_cloud)
CORNERS = 8

####################################################################################################
# Config
####################################################################################################


@dataclass
class FMDConfig:
    """The FMD encoder: window, network size, ground-truth set and training budget."""

    window: int = 34
    """K, poses per image (paper: 34, the size with the lowest reconstruction loss)."""
    fps: float = 30.0
    """Frame rate of the windows, Hz: clips are resampled to it; rollouts must be recorded at it."""
    latent: int = 64
    """Dimension of the latent vector whose Gaussian the FMD compares (16 .. 256)."""
    width: int = 96
    """Feature channels of the stem and every residual block (multiple of 8; 16 .. 256)."""
    clips: tuple[str, ...] = ()
    """Ground-truth clips; empty = all of ``motion.available_clips()`` (15)."""
    morphs: tuple[str, ...] = ("A", "B", "C", "D", "E", "F", "G", "H", "I", "J")
    """Training characters: every preset (the paper's Ground-Truth-set is every clip on every body)."""
    val_morphs: tuple[str, ...] = ("A+B", "A+C", "A+D", "A+E", "A+F", "A+G", "A+H", "A+I", "A+J")
    """Validation characters, never trained on: the midpoints A+X of paper Fig. 11's test set."""
    speeds: tuple[float, ...] = (0.8, 1.0, 1.25)
    """Playback speeds of each clip (x real time): rollouts a little slower or faster than the
    clip stay in the encoder's training distribution."""
    stride: int = 1
    """Frames between the starts of training windows (1: every phase of the clip)."""
    val_stride: int = 6
    """Frames between the starts of validation windows."""
    steps: int = 6000
    """Optimiser steps (AdamW), each on ``batch_size`` random training windows."""
    batch_size: int = 64
    """Windows per step."""
    lr: float = 2e-3
    """Peak learning rate; linear warm-up over 2 % of the steps, cosine decay to 5 % (1e-4 .. 5e-3)."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    val_every: int = 500
    """Steps between validation losses (history rows)."""
    max_seconds: float = 900.0
    """Wall-clock cap on the optimisation, seconds; training stops early when reached."""
    seed: int = 0
    """Seed of the initialisation and of the batch order (training is bitwise reproducible
    for a fixed seed and thread count)."""
    threads: int = 1
    """torch CPU threads while training (restored afterwards)."""

    @classmethod
    def for_profile(cls, profile: str | None = None, **overrides) -> "FMDConfig":
        """``quick``: 2 clips, 2 bodies, a tiny net, seconds; ``full``: the shipped encoder (~15 min)."""
        from pdlib.config import get_profile

        profile = get_profile(profile)
        if profile == "quick":
            base = dict(clips=("walk", "run"), morphs=("A", "B"), val_morphs=("A+B",), speeds=(1.0,),
                        width=16, latent=16, steps=30, batch_size=16, val_every=15, stride=2, max_seconds=60.0)  # fmt: skip
        else:
            base = {}
        base.update(overrides)
        return cls(**base)

    def state(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_state(cls, s: dict) -> "FMDConfig":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in s.items()})


####################################################################################################
# Windows: point clouds -> images (3, K, P)
####################################################################################################


def motion_windows(pc, window: int = 34, stride: int = 1) -> np.ndarray:
    """(N, 3, K, P) float32 images of clouds (T, P, 3), in each window's first-pose frame, metres.

    Window ``s`` holds frames ``s .. s+K-1``; its points are moved by ``-(x_root, y_root, 0)``
    of frame ``s`` and turned by ``-heading`` of frame ``s`` about z (see the module notes).
    """
    pc = check_cloud(pc, "point cloud", min_frames=window)
    if pc.shape[1] < CORNERS:
        raise ValueError(f"point cloud has {pc.shape[1]} points; the root cube's 8 corners come first")
    ws = WindowSet([pc], window, stride)
    return ws.windows(np.arange(len(ws)))


def _as_windows(x, window: int, stride: int) -> np.ndarray:
    """Windows (N, 3, K, P) from a cloud (T, P, 3), a list of clouds, or windows as given."""
    if isinstance(x, (list, tuple)):
        parts = [motion_windows(c, window, stride) for c in x if len(c) >= window]
        if not parts:
            raise ValueError(f"no cloud in the list has the {window} frames a window needs")
        return np.concatenate(parts)
    a = np.asarray(x)
    if a.ndim == 4:
        if a.shape[1] != 3 or a.shape[2] != window:
            raise ValueError(f"windows must have shape (N, 3, {window}, P), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("windows have NaN or infinite values")
        return a.astype(np.float32)
    return motion_windows(a, window, stride)


####################################################################################################
# The network: a small ResNet-style autoencoder
####################################################################################################


class ResBlock(nn.Module):
    """Two convolutions (kernel 3 along time) with GroupNorm, SiLU and a skip (1x1 where shapes change).

    ``stride=2`` halves the frames (encoder); ``size`` first upsamples to exactly that many
    frames (decoder, nearest neighbour).
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1, size: int | None = None):
        super().__init__()
        self.size = size
        self.conv1 = nn.Conv1d(c_in, c_out, 3, stride, 1)
        self.norm1 = nn.GroupNorm(8, c_out)
        self.conv2 = nn.Conv1d(c_out, c_out, 3, 1, 1)
        self.norm2 = nn.GroupNorm(8, c_out)
        self.skip = nn.Identity() if (c_in == c_out and stride == 1) else nn.Conv1d(c_in, c_out, 1, stride)

    def forward(self, x):  # (B, C, frames)
        if self.size is not None:
            x = F.interpolate(x, size=self.size, mode="nearest")
        h = F.silu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        return F.silu(h + self.skip(x))


class MotionAutoencoder(nn.Module):
    """Images (B, 3, K, P) -> latent (B, latent) -> images (B, 3, K, P).

    The stem is a convolution whose kernel is one row of the image wide, ``(1, P)``: each pose
    (a row: P points x 3 channels) becomes a feature vector of ``width``, so the image becomes
    a sequence (B, width, K). Three residual stages follow along time, the last two halving it
    (K = 34 -> 17 -> 9), then a linear layer to the latent. The decoder mirrors it
    (nearest-neighbour upsampling to 17 and 34 frames) and a transposed ``(1, P)`` convolution
    gives the image back.

    Why not 3x3 convolutions over (frames, points), like an ImageNet ResNet: the columns are
    cube corners in body-tree order, so neighbouring columns are not neighbouring in space,
    and on a CPU small 2-D convolutions are slow; for the same wall time this design reached
    a validation RMS of 5.1 cm against 7.7 cm (75 s runs on three bodies, one thread).
    """

    def __init__(self, cfg: FMDConfig):
        super().__init__()
        K, w = cfg.window, cfg.width
        self.sizes = (K, math.ceil(K / 2), math.ceil(math.ceil(K / 2) / 2))  # (34, 17, 9) frames
        self.stem = nn.Conv2d(3, w, (1, POINTS))  # (B, w, K, 1): one feature vector per pose
        self.enc = nn.Sequential(ResBlock(w, w), ResBlock(w, w, stride=2), ResBlock(w, w, stride=2))  # (B, w, 9)
        self.to_latent = nn.Linear(w * self.sizes[2], cfg.latent)  # (B, latent)
        self.from_latent = nn.Linear(cfg.latent, w * self.sizes[2])
        self.dec = nn.Sequential(ResBlock(w, w, size=self.sizes[1]), ResBlock(w, w, size=self.sizes[0]),
                                 ResBlock(w, w))  # (B, w, K)  # fmt: skip
        self.head = nn.ConvTranspose2d(w, 3, (1, POINTS))  # (B, 3, K, P)
        self.width = w

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        h = self.stem(x)[..., 0]  # (B, w, K)
        return self.to_latent(self.enc(h).flatten(1))  # (B, latent)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        h = self.dec(self.from_latent(z).view(-1, self.width, self.sizes[2]))  # (B, w, K)
        return self.head(h[..., None])  # (B, 3, K, P)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x))


####################################################################################################
# The encoder bundle: network + normalisation + config
####################################################################################################


class MotionEncoder:
    """A trained autoencoder with its fixed normalisation; turns clouds into latent statistics."""

    def __init__(self, cfg: FMDConfig, net: MotionAutoencoder, mean: np.ndarray, std: np.ndarray,
                 report: dict | None = None):  # fmt: skip
        self.cfg, self.net = cfg, net.eval()
        self.mean = np.asarray(mean, dtype=np.float32).reshape(3)  # metres, per channel x, y, z
        self.std = np.asarray(std, dtype=np.float32).reshape(3)
        self.report = report or {}

    def normalise(self, windows: np.ndarray) -> torch.Tensor:
        return torch.from_numpy((windows - self.mean[:, None, None]) / self.std[:, None, None])

    def denormalise(self, x: torch.Tensor) -> np.ndarray:
        return x.numpy() * self.std[:, None, None] + self.mean[:, None, None]

    @torch.no_grad()
    def encode(self, x, stride: int = 1, batch: int = 512) -> np.ndarray:
        """(N, latent) latent vectors of a cloud (T, P, 3), a list of clouds, or windows (N, 3, K, P)."""
        w = _as_windows(x, self.cfg.window, stride)
        if w.shape[3] != POINTS:
            raise ValueError(f"the encoder takes clouds of {POINTS} points (motion.point_cloud), got {w.shape[3]}")
        return np.concatenate([self.net.encode(self.normalise(w[s : s + batch])).numpy()
                               for s in range(0, len(w), batch)]).astype(np.float64)  # fmt: skip

    @torch.no_grad()
    def reconstruct(self, windows: np.ndarray) -> np.ndarray:
        """Windows (N, 3, K, P) in metres through the autoencoder, back in metres."""
        return self.denormalise(self.net(self.normalise(np.asarray(windows, dtype=np.float32))))

    def stats(self, x, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Mean (latent,) and covariance (latent, latent) of the latent vectors of ``x``."""
        z = self.encode(x, stride)
        if len(z) < 2:
            raise ValueError(f"{len(z)} window(s): a covariance needs at least 2 (a longer cloud or a smaller stride)")
        return z.mean(0), np.cov(z, rowvar=False)

    # Files ---------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the weights (float16, to stay small) and the normalisation to ``path``; JSON record beside it."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().to(torch.float16) for k, v in self.net.state_dict().items()}
        blob = {"format": FORMAT, "cfg": self.cfg.state(), "state": state, "mean": self.mean.tolist(),
                "std": self.std.tolist(), "report": self.report}  # fmt: skip
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(blob, tmp)
        tmp.replace(path)
        path.with_suffix(".json").write_text(json.dumps({"cfg": self.cfg.state(), **self.report}, indent=2) + "\n")
        return path


def default_path() -> Path:
    """``pdlib/data/fmd/encoder.pt``: the encoder shipped in the package."""
    from pdlib.config import data_dir

    return data_dir() / "fmd" / "encoder.pt"


_REGEN = ("regenerate it with `python -m pdlib.evaluation.fmd_train --train` (about 15 min on one core) or "
          "`pdlib.evaluation.fmd_train.train_encoder(path, 'full')`")  # fmt: skip


def load_encoder(path: str | Path | None = None) -> MotionEncoder:
    """Load an encoder written by :meth:`MotionEncoder.save` (default: the shipped one)."""
    path = Path(path) if path is not None else default_path()
    if not path.is_file():
        raise FileNotFoundError(f"no FMD encoder at {path}: {_REGEN}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(blob, dict) or blob.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} file")
        cfg = FMDConfig.from_state(blob["cfg"])
        net = MotionAutoencoder(cfg)
        net.load_state_dict({k: v.float() for k, v in blob["state"].items()})
        return MotionEncoder(cfg, net, blob["mean"], blob["std"], blob.get("report"))
    except Exception as e:  # a truncated zip, a pickle error, missing keys, wrong shapes
        why = (str(e).strip().splitlines() or [""])[0][:160]
        raise ValueError(f"FMD encoder file {path} is corrupt or from another version: {_REGEN} "
                         f"[{type(e).__name__}: {why}]") from e  # fmt: skip


####################################################################################################
# The Fréchet distance (paper Sec. 4)
####################################################################################################


def frechet_distance(mu1, S1, mu2, S2) -> float:
    """Fréchet distance between Gaussians N(mu1, S1) and N(mu2, S2).

    # Eq. (FMD): FMD = ||mu_g - mu_r||^2 + tr(S_g + S_r - 2 (S_g S_r)^(1/2))  (paper Sec. 4)
    The trace of the square root is taken without ``scipy.linalg.sqrtm``: S_g S_r has the
    eigenvalues of the symmetric PSD matrix R = S_g^(1/2) S_r S_g^(1/2), so
    tr((S_g S_r)^(1/2)) = sum_i sqrt(lambda_i(R)), with S_g^(1/2) and the lambda_i from symmetric
    eigendecompositions (negative round-off clipped to 0). This is exact for singular covariances
    too (a rollout with fewer windows than latent dimensions), where sqrtm warns "Matrix is
    singular" and pytorch-fid adds ``eps * I`` to both.
    The result is clamped at 0 against round-off.
    """
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    S1, S2 = np.atleast_2d(np.asarray(S1, np.float64)), np.atleast_2d(np.asarray(S2, np.float64))
    d = len(mu1)
    if mu2.shape != (d,) or S1.shape != (d, d) or S2.shape != (d, d):
        raise ValueError(f"expected mu (d,) and Sigma (d, d) twice; got {mu1.shape}, {S1.shape}, {mu2.shape}, {S2.shape}")
    if not all(np.isfinite(a).all() for a in (mu1, mu2, S1, S2)):
        raise ValueError("means and covariances must be finite")
    w, V = np.linalg.eigh(0.5 * (S1 + S1.T))
    root1 = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T  # S1^(1/2)
    R = root1 @ S2 @ root1
    lam = np.linalg.eigvalsh(0.5 * (R + R.T))
    tr_covmean = float(np.sum(np.sqrt(np.clip(lam, 0.0, None))))
    diff = mu1 - mu2
    return max(0.0, float(diff @ diff + np.trace(S1) + np.trace(S2) - 2.0 * tr_covmean))


def fmd(sim, ref, encoder: MotionEncoder | None = None, stride: int = 1, ref_stride: int | None = None) -> float:
    """FMD between simulated and reference motion (paper Fig. 7): the one definition in pdlib.

    ``sim``: a cloud (T, 120, 3), a list of clouds (all their windows pooled into one
    distribution: a policy's FMD over its rollouts), or windows (N, 3, K, 120); ``ref``: the same
    kinds. Clouds must be at ``encoder.cfg.fps`` (30 Hz). ``stride``: frames between the windows
    taken from ``sim`` (and from ``ref`` unless ``ref_stride`` is given). ``encoder``: default
    the shipped one. :func:`fmd_per_rollout` gives one value per rollout instead.
    """
    encoder = encoder or load_encoder()
    return frechet_distance(*encoder.stats(sim, stride), *encoder.stats(ref, stride if ref_stride is None else ref_stride))


def fmd_per_rollout(sims, refs, encoder: MotionEncoder | None = None, stride: int = 1) -> np.ndarray:
    """(R,) :func:`fmd` of each rollout's own windows against its reference (the box plots of
    paper Fig. 11 show one value per replay). ``refs``: one cloud shared by every rollout, or a
    list with one per rollout. A rollout with fewer than 2 windows (shorter than the window plus
    ``stride`` frames: no covariance) gets NaN."""
    encoder = encoder or load_encoder()
    sims = list(sims)
    ref_list = refs if isinstance(refs, (list, tuple)) or np.ndim(refs) == 4 else [refs] * len(sims)
    cache: dict[int, tuple] = {}  # one statistics per distinct reference array
    out = []
    for pc, r in zip(sims, ref_list):
        if len(pc) < encoder.cfg.window + stride:
            out.append(np.nan)
            continue
        if id(r) not in cache:
            cache[id(r)] = encoder.stats(r, stride=stride)
        out.append(frechet_distance(*encoder.stats(pc, stride=stride), *cache[id(r)]))
    return np.array(out)


####################################################################################################
# Clouds of clips and windows of many clouds (the encoder's training is in fmd_train)
####################################################################################################


def clip_cloud(clip, morph, fps: float = 30.0, speed: float = 1.0, window: int = 34) -> np.ndarray:
    """(T, 120, 3) float32 cloud of ``clip`` retargeted to ``morph`` at ``fps``, played ``speed`` x.

    A cyclic clip is sampled over one cycle plus a window, so that a window starts at every
    phase once; a non-cyclic one over its duration.
    """
    from pdlib.body import character, motion

    clip = motion.load_clip(clip) if isinstance(clip, str) else clip
    morph = character.get_morphology(morph)
    span = clip.duration / speed + ((window - 1) / fps if clip.loop else 0.0)  # seconds of output
    t = np.arange(int(span * fps + 1e-9) + 1) / fps * speed  # clip time of each output frame
    return motion.point_cloud(motion.retarget(clip, morph).sample(t), morph).astype(np.float32)


class WindowSet:
    """Windows of many clouds, cut on demand: the clouds stay (sum T, P, 3), not (N, 3, K, P).

    All clouds are stacked frame-wise; ``starts`` are the global frame indices where a window
    may begin (never across two clouds). ``windows(idx)`` builds the images of windows ``idx``
    exactly as :func:`motion_windows` does.
    """

    def __init__(self, clouds: list[np.ndarray], window: int, stride: int):
        clouds = [c for c in clouds if len(c) >= window]
        if not clouds:
            raise ValueError(f"no cloud has the {window} frames a window needs")
        self.window = window
        self.frames = np.concatenate(clouds).astype(np.float32)  # (sum T, P, 3)
        centre, heading = root_frame(self.frames.astype(np.float64))
        self.centre, self.heading = centre.astype(np.float32), heading  # (sum T, 3), (sum T,)
        offsets = np.cumsum([0] + [len(c) for c in clouds])
        self.starts = np.concatenate([o + np.arange(0, len(c) - window + 1, stride)
                                      for o, c in zip(offsets, clouds)])  # (N,)  # fmt: skip

    def __len__(self) -> int:
        return len(self.starts)

    def windows(self, idx) -> np.ndarray:
        """(len(idx), 3, K, P) float32 images of windows ``idx``, metres."""
        s = self.starts[np.asarray(idx)]
        w = self.frames[s[:, None] + np.arange(self.window)]  # (B, K, P, 3)
        w = w - np.concatenate([self.centre[s, :2], np.zeros((len(s), 1), np.float32)], 1)[:, None, None, :]
        c, sn = np.cos(-self.heading[s])[:, None, None], np.sin(-self.heading[s])[:, None, None]
        x, y = w[..., 0].copy(), w[..., 1].copy()
        w[..., 0], w[..., 1] = c * x - sn * y, sn * x + c * y  # turn by -heading about z
        return np.ascontiguousarray(w.transpose(0, 3, 1, 2), dtype=np.float32)

    def batches(self, size: int = 256):
        for s in range(0, len(self), size):
            yield self.windows(np.arange(s, min(s + size, len(self))))

    def channel_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-channel mean and std (3,) in metres over all windows (the fixed normalisation)."""
        n, tot, sq = 0, np.zeros(3), np.zeros(3)
        for w in self.batches(1024):
            w = w.astype(np.float64)
            tot += w.sum(axis=(0, 2, 3))
            sq += (w**2).sum(axis=(0, 2, 3))
            n += w.size // 3
        mean = tot / n
        return mean, np.sqrt(sq / n - mean**2)
