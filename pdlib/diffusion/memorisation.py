"""Memorisation check: are sampled policies new, or copies of training policies?

A question HyperDiffusion's users raised: a diffusion model trained on few examples may simply
return its training set. For each sampled ``theta`` we take the Euclidean distance to its
nearest training ``theta`` and compare it with the distances *among* training policies (each
training policy to its nearest other training policy). Samples much closer to a training policy
than training policies are to each other are near-copies.

Read it together with the condition: sampling *at* a training condition should land near that
policy (that is the model working), sampling at a new condition should not land on any of them.
"""

from __future__ import annotations

import numpy as np
import torch


def _cdist(a, b) -> torch.Tensor:
    a = torch.as_tensor(np.asarray(a), dtype=torch.float64)
    b = torch.as_tensor(np.asarray(b), dtype=torch.float64)
    return torch.cdist(a, b)  # (M, N)


def nearest_training(samples, train) -> tuple[np.ndarray, np.ndarray]:
    """``(distance (M,), index (M,))`` of each sample's nearest training ``theta``."""
    d = _cdist(samples, train)
    dist, idx = d.min(1)
    return dist.numpy(), idx.numpy()


def training_nn_distances(train) -> np.ndarray:
    """(N,) distance of each training ``theta`` to its nearest *other* training ``theta``."""
    d = _cdist(train, train)
    d.fill_diagonal_(float("inf"))
    return d.min(1).values.numpy()


def memorisation_report(samples, train) -> dict:
    """Summary numbers (plain floats) of the nearest-training-neighbour distances.

    ``ratio`` = median sample-to-train distance / median train-to-train distance: about 0 means
    copies; about 1 or more means samples sit as far from the training set as its members sit
    from each other. ``frac_closer`` is the share of samples closer to a training policy than
    the closest pair of training policies.
    """
    s_dist, s_idx = nearest_training(samples, train)
    t_dist = training_nn_distances(train) if len(train) > 1 else np.array([np.nan])
    norm = float(np.median(np.linalg.norm(np.asarray(train, np.float64), axis=1)))
    return {
        "n_samples": int(len(s_dist)),
        "n_train": int(len(train)),
        "sample_nn_median": float(np.median(s_dist)),
        "train_nn_median": float(np.median(t_dist)),
        "train_nn_min": float(np.min(t_dist)),
        "ratio": float(np.median(s_dist) / np.median(t_dist)),
        "frac_closer": float(np.mean(s_dist < np.min(t_dist))),
        "theta_norm_median": norm,
        "nearest_index": s_idx.tolist(),
    }
