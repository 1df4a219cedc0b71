"""Adversarial motion prior (Peng et al. 2021): the reward the paper trains its policies with.

A discriminator ``D`` scores transitions ``(s_t, s_{t+1})`` of the 223-number observation:
reference transitions (from the clip, through the same observation function) toward +1,
the policy's toward -1, with the least-squares GAN loss and a gradient penalty on the reference
samples::

    # Eq. (AMP): L_D = E_ref[(D - 1)^2] + E_pi[(D + 1)^2] + w_gp * E_ref[||grad D||^2]
    # reward:   r = max(0, 1 - 0.25 * (D(s, s') - 1)^2)                     (Peng et al. 2021)

The paper (Sec. 6.2) lowers ``w_gp`` for slow motions. The discriminator is not part of the
policy vector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from pdlib.sim.env import OBS_DIM, Reference
from pdlib.rl.policy import RunningNorm


@dataclass
class AMPConfig:
    """Discriminator settings."""

    hidden: tuple = (256, 128)
    """discriminator MLP widths"""
    lr: float = 1e-4
    """Adam step size"""
    grad_penalty: float = 5.0
    """w_gp, weight of the gradient penalty on reference samples (ASE: 5; lower for slow motions)"""
    steps_per_iter: int = 4
    """discriminator minibatch steps per PPO iteration"""
    minibatch: int = 512
    """samples of each kind per discriminator step"""


class Discriminator(nn.Module):
    def __init__(self, obs_dim: int = OBS_DIM, hidden=(256, 128)):
        super().__init__()
        self.norm = RunningNorm(2 * obs_dim, eps=1e-2)  # a floor keeps the gradient penalty sane
        layers, d = [], 2 * obs_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        layers.append(nn.Linear(d, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, s: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(torch.cat([s, s_next], dim=-1))).squeeze(-1)


class AMP:
    """Discriminator, its optimiser, and the reference transitions it learns from."""

    def __init__(self, refs: list[Reference], cfg: AMPConfig | None = None, seed: int = 0):
        self.cfg = cfg or AMPConfig()
        self.disc = Discriminator(OBS_DIM, self.cfg.hidden)
        self.opt = torch.optim.Adam(self.disc.parameters(), lr=self.cfg.lr)
        # all consecutive pairs of reference observations, over every body in the batch
        a = [torch.as_tensor(r.obs[:-1], dtype=torch.float32) for r in refs]
        b = [torch.as_tensor(r.obs[1:], dtype=torch.float32) for r in refs]
        self.ref_s, self.ref_next = torch.cat(a), torch.cat(b)  # (M, 223) each
        self.disc.norm.update(torch.cat([self.ref_s, self.ref_next], dim=1))
        self.rng = np.random.default_rng(seed)

    @torch.no_grad()
    def reward(self, s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        d = self.disc(torch.as_tensor(s[:, :OBS_DIM]), torch.as_tensor(s_next[:, :OBS_DIM]))
        return torch.clamp(1 - 0.25 * (d - 1) ** 2, min=0.0).numpy()  # Eq. (AMP) reward

    def update(self, s: np.ndarray, s_next: np.ndarray) -> dict:
        """A few discriminator steps on policy transitions (n, 223) against reference ones."""
        s_t = torch.as_tensor(s[:, :OBS_DIM])
        n_t = torch.as_tensor(s_next[:, :OBS_DIM])
        self.disc.norm.update(torch.cat([s_t, n_t], dim=1))
        out = dict(loss_d=[], d_ref=[], d_pi=[])
        for _ in range(self.cfg.steps_per_iter):
            i = torch.as_tensor(self.rng.integers(len(s_t), size=self.cfg.minibatch))
            j = torch.as_tensor(self.rng.integers(len(self.ref_s), size=self.cfg.minibatch))
            rs, rn = self.ref_s[j].clone().requires_grad_(True), self.ref_next[j].clone().requires_grad_(True)
            d_ref = self.disc(rs, rn)
            d_pi = self.disc(s_t[i], n_t[i])
            grad = torch.autograd.grad(d_ref.sum(), (rs, rn), create_graph=True)
            gp = sum((g**2).sum(-1) for g in grad).mean()
            loss = ((d_ref - 1) ** 2).mean() + ((d_pi + 1) ** 2).mean() + self.cfg.grad_penalty * gp  # Eq. (AMP)
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            out["loss_d"].append(float(loss.detach()))
            out["d_ref"].append(float(d_ref.detach().mean()))
            out["d_pi"].append(float(d_pi.detach().mean()))
        return {k: float(np.mean(v)) for k, v in out.items()}

    def state_dict(self) -> dict:
        return dict(disc=self.disc.state_dict(), opt=self.opt.state_dict(), rng=self.rng.bit_generator.state)

    def load_state_dict(self, d: dict):
        self.disc.load_state_dict(d["disc"])
        self.opt.load_state_dict(d["opt"])
        if "rng" in d:  # older checkpoints (before 2026-12-17) did not keep the minibatch generator
            self.rng.bit_generator.state = d["rng"]
