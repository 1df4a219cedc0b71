"""Training the FMD motion encoder of :mod:`pdlib.evaluation.fmd` on pdlib's ground truth.

The Ground-Truth-set is every DeepMimic clip retargeted to the presets A-J (validation: the same
clips on the midpoints A+B .. A+J), cut into windows (:class:`pdlib.evaluation.fmd.WindowSet`);
the autoencoder learns to reconstruct them (Adam, cosine step size). The shipped weights,
``pdlib/data/fmd/encoder.pt``, come from ``python -m pdlib.evaluation.fmd_train --train``.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from pdlib.evaluation.fmd import (FORMAT, FMDConfig, MotionAutoencoder, MotionEncoder, WindowSet, clip_cloud, default_path,
                                  load_encoder)


def ground_truth_set(cfg: FMDConfig, morphs, stride: int) -> WindowSet:
    """The windows of every clip of ``cfg`` on each of ``morphs``, at every speed of ``cfg``."""
    from pdlib.body import motion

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

    p = argparse.ArgumentParser(prog="python -m pdlib.evaluation.fmd_train", description="train or inspect the FMD motion encoder")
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
