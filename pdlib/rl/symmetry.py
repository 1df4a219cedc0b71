"""Permutation symmetry of hidden units: why weight space needs a common neighbour policy.

Reordering the units of a hidden layer -- the rows of its weight and bias and, consistently, the
columns of the next layer's weight -- gives a network that computes exactly the same function
but whose flat ``theta`` is a different point of weight space. The compact actor's two hidden
layers have 128! x 32! such orderings, all equally good solutions, so two independent trainings
from random initialisations have no reason to end near each other, or to let their differences
mean anything. Starting every policy at the same CNP and pulling it back (paper Sec. 3.1) picks
one ordering for all of them. :func:`permute_hidden` makes the point concrete on a real policy.

    # Eq. (perm): h1' = P1 h1, h2' = P2 h2:  W1' = P1 W1, b1' = P1 b1, W2' = P2 W2 P1^T,
    #             b2' = P2 b2, W3' = W3 P2^T, b3' = b3   =>   pi'(obs) = pi(obs) for every obs
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from pdlib.rl.policy import MLPActor, Policy


def random_permutations(actor: MLPActor, seed: int = 0) -> list[np.ndarray]:
    """One random permutation of every hidden layer's units (128 and 32 for the compact actor)."""
    rng = np.random.default_rng(seed)
    return [rng.permutation(h) for h in actor.hidden]


@torch.no_grad()
def permute_hidden(actor, perms: list | None = None, seed: int = 0):
    """A copy of ``actor`` (an :class:`MLPActor` or a :class:`Policy`) with the units of every hidden
    layer reordered by ``perms`` (one index array per hidden layer; default
    :func:`random_permutations` of ``seed``): the same actions for every observation, another theta.

    Needs ReLU hidden layers between plain Linear layers (the compact and big actors). An
    input normaliser, if any, acts on the observation and is kept as it is."""
    if isinstance(actor, Policy):
        return Policy(permute_hidden(actor.actor, perms, seed), copy.deepcopy(actor.meta))
    if not isinstance(actor, MLPActor):
        raise TypeError(f"permute_hidden takes an MLPActor or a Policy, got {type(actor).__name__}")
    perms = random_permutations(actor, seed) if perms is None else [np.asarray(p, dtype=int) for p in perms]
    if len(perms) != len(actor.hidden):
        raise ValueError(f"give one permutation per hidden layer ({len(actor.hidden)}), got {len(perms)}")
    for h, p in zip(actor.hidden, perms):
        if p.shape != (h,) or not np.array_equal(np.sort(p), np.arange(h)):
            raise ValueError(f"a permutation of a {h}-unit layer must hold each of 0..{h - 1} once, got {p[:8]}...")
    out = copy.deepcopy(actor)
    linears = [m for m in out.pi if isinstance(m, torch.nn.Linear)]  # hidden layers, then the output
    for i, p in enumerate(perms):
        idx = torch.as_tensor(p, dtype=torch.long)
        linears[i].weight.copy_(linears[i].weight[idx])  # rows: the units of this layer
        linears[i].bias.copy_(linears[i].bias[idx])
        linears[i + 1].weight.copy_(linears[i + 1].weight[:, idx])  # columns: what the next layer reads
    return out
