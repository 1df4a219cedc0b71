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
  ``python -m pdlib.fmd --train`` or :func:`train_encoder`. FMD values are therefore on this
  encoder's scale, not the paper's: compare policies with each other (paper Fig. 8), not with
  the paper's numbers.
* An image is ``(3, K, P)``: channels x, y, z; rows the K = 34 frames (at 30 Hz, 1.1 s); columns
  the P = 120 cube corners of :func:`pdlib.motion.point_cloud`. Points are expressed in the
  frame of the window's first pose: the root cube's horizontal position is moved to the origin
  and its heading (yaw) to zero; heights stay absolute, so a fallen character stays different
  from a standing one. Without this the metres walked would dominate every image and the
  latent would encode where the character is, not how it moves. Coordinates are then
  normalised per channel by fixed constants stored with the weights.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from pdlib.metrics import check_cloud, frechet_distance, root_frame  # noqa: F401 (frechet_distance: fmd's API too)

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


_REGEN = ("regenerate it with `python -m pdlib.fmd --train` (about 15 min on one core) or "
          "`pdlib.fmd.train_encoder(path, 'full')`")  # fmt: skip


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


def fmd(sim, ref, encoder: MotionEncoder | None = None, stride: int = 1) -> float:
    """FMD between simulated and reference motion (paper Fig. 7).

    ``sim``: a cloud (T, 120, 3), a list of clouds (all rollouts' windows pooled into one
    distribution), or windows (N, 3, K, 120); ``ref``: the same kinds. Clouds must be at
    ``encoder.cfg.fps`` (30 Hz). ``encoder``: default the shipped one.
    """
    encoder = encoder or load_encoder()
    return frechet_distance(*encoder.stats(sim, stride), *encoder.stats(ref, stride))


####################################################################################################
# The ground-truth set and training
####################################################################################################


def clip_cloud(clip, morph, fps: float = 30.0, speed: float = 1.0, window: int = 34) -> np.ndarray:
    """(T, 120, 3) float32 cloud of ``clip`` retargeted to ``morph`` at ``fps``, played ``speed`` x.

    A cyclic clip is sampled over one cycle plus a window, so that a window starts at every
    phase once; a non-cyclic one over its duration.
    """
    from pdlib import character, motion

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


def ground_truth_set(cfg: FMDConfig, morphs, stride: int) -> WindowSet:
    """The windows of every clip of ``cfg`` on each of ``morphs``, at every speed of ``cfg``."""
    from pdlib import motion

    clips = cfg.clips or tuple(motion.available_clips())
    clouds = []
    for name in clips:
        clip = motion.load_clip(name)
        for key in morphs:
            clouds += [clip_cloud(clip, key, cfg.fps, speed, cfg.window) for speed in cfg.speeds]
    return WindowSet(clouds, cfg.window, stride)


def _lr(step: int, cfg: FMDConfig) -> float:
    warm = max(1, int(0.02 * cfg.steps))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    p = (step - warm) / max(1, cfg.steps - warm)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * p)))


@torch.no_grad()
def reconstruction_loss(encoder: MotionEncoder, windows, batch: int = 256) -> dict:
    """MSE in metres^2 (mean over points, coordinates, frames and windows) and its root, metres.

    ``windows``: an array (N, 3, K, P) or a :class:`WindowSet`.
    """
    se, count = 0.0, 0
    chunks = windows.batches(batch) if isinstance(windows, WindowSet) else (
        windows[s : s + batch] for s in range(0, len(windows), batch))  # fmt: skip
    for w in chunks:
        se += float(((encoder.reconstruct(w) - w).astype(np.float64) ** 2).sum())
        count += w.size
    mse = se / count
    return {"mse_m2": mse, "rms_m": math.sqrt(mse)}


def train_encoder(out_path: str | Path | None = None, profile: str | None = None, cfg: FMDConfig | None = None,
                  log=lambda msg: print(msg, flush=True)) -> MotionEncoder:  # fmt: skip
    """Train the FMD autoencoder on the ground-truth set and save it to ``out_path`` (None: don't save).

    ``profile``: "quick" (seconds, for tests) or "full" (the shipped encoder); ``cfg`` overrides
    it. The record (losses before/after, train and validation reconstruction loss in m^2 and
    RMS metres, seed, wall time, parameter count) is kept in ``encoder.report`` and the JSON.
    """
    cfg = cfg or FMDConfig.for_profile(profile)
    t_start = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        train = ground_truth_set(cfg, cfg.morphs, cfg.stride)  # N windows (3, K, P), metres
        val = ground_truth_set(cfg, cfg.val_morphs, cfg.val_stride)
        t_data = time.perf_counter() - t_start
        mean, std = train.channel_stats()  # (3,) fixed normalisation constants, metres
        torch.manual_seed(cfg.seed)
        rng = np.random.default_rng(cfg.seed)
        net = MotionAutoencoder(cfg)
        enc = MotionEncoder(cfg, net, mean, std)
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        history, step, t_opt = [], 0, time.perf_counter()
        net.train()
        for step in range(cfg.steps):
            for g in opt.param_groups:
                g["lr"] = _lr(step, cfg)
            xb = enc.normalise(train.windows(rng.integers(0, len(train), cfg.batch_size)))  # (B, 3, K, P)
            loss = F.mse_loss(net(xb), xb)  # normalised units
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            last = step + 1 == cfg.steps or time.perf_counter() - t_opt > cfg.max_seconds
            if (step + 1) % cfg.val_every == 0 or last:
                net.eval()
                row = {"step": step + 1, "train_batch_loss": loss.item(), "val_mse_m2": reconstruction_loss(enc, val)["mse_m2"],
                       "seconds": round(time.perf_counter() - t_start, 1)}  # fmt: skip
                history.append(row)
                net.train()
                if log:
                    log(f"fmd step {row['step']}/{cfg.steps}  batch {row['train_batch_loss']:.4f}  "
                        f"val {row['val_mse_m2']:.2e} m^2  ({row['seconds']} s)")  # fmt: skip
            if last:
                break
        net.eval()
        # Round the weights to the float16 that is saved, so the losses reported are the file's.
        with torch.no_grad():
            for p in net.parameters():
                p.copy_(p.to(torch.float16).float())
        enc.report = {
            "format": FORMAT,
            "train": reconstruction_loss(enc, train),
            "val": reconstruction_loss(enc, val),
            "baseline_mse_m2": float((std.astype(np.float64) ** 2).mean()),  # predicting each channel's mean
            "windows": {"train": len(train), "val": len(val)},
            "steps_done": step + 1,
            "params": sum(p.numel() for p in net.parameters()),
            "seed": cfg.seed,
            "threads": cfg.threads,
            "wall_s": round(time.perf_counter() - t_start, 1),
            "data_s": round(t_data, 1),
            "torch": str(torch.__version__),
            "history": history,
        }
    finally:
        torch.set_num_threads(threads)
    if out_path is not None:
        enc.save(out_path)
    return enc


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m pdlib.fmd", description="train or inspect the FMD motion encoder")
    p.add_argument("--train", action="store_true", help="train the encoder and write it")
    p.add_argument("--out", default=None, help=f"output path (default: {default_path()})")
    p.add_argument("--profile", choices=("quick", "full"), default=None, help="budget (default: $PDLIB_PROFILE or full)")
    args = p.parse_args(argv)
    if args.train:
        enc = train_encoder(args.out or default_path(), args.profile)
        r = enc.report
        print(f"train RMS {r['train']['rms_m'] * 100:.2f} cm, val RMS {r['val']['rms_m'] * 100:.2f} cm, "
              f"{r['wall_s']} s")  # fmt: skip
    else:
        enc = load_encoder(args.out)
        print(json.dumps({k: v for k, v in enc.report.items() if k != "history"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
