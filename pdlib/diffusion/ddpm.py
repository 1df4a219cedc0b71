"""Gaussian diffusion on normalised policy parameters: DDPM training, DDIM sampling (Sec. 3.3).

The paper trains with DDPM (Ho et al. 2020) using 300 steps and a linear beta schedule from
1e-4 to 1e-2, and samples with DDIM (Song et al. 2021). This module holds the maths only; the
network is any ``model(x, t) -> (N, D)`` where ``x = [cond | theta_t]`` is ``(N, C + D)``.

Input-based conditioning (paper Sec. 3.3, Fig. 2): the condition is concatenated with the input
and "the corresponding part of the generated content is refreshed at every step". The generated
content here is ``x = [cond | theta_t]``; the sampler overwrites ``x[:, :C]`` with the given
condition before every network call, and training shows the network the clean condition at every
``t``, so what the network sees at sampling time is exactly what it saw in training. The loss is
taken on the ``theta`` part only.

Key equations (``abar_t = prod_{s<=t} (1 - beta_s)``; t is 0-based here, 0..T-1)::

    q(x_t | x_0)       = N(sqrt(abar_t) x_0, (1 - abar_t) I)                      Ho Eq. (4)
    q(x_{t-1}|x_t,x_0) = N(c0_t x_0 + ct_t x_t, betatilde_t I)                    Ho Eq. (6-7)
        c0_t = beta_t sqrt(abar_{t-1}) / (1 - abar_t)
        ct_t = (1 - abar_{t-1}) sqrt(alpha_t) / (1 - abar_t)
        betatilde_t = beta_t (1 - abar_{t-1}) / (1 - abar_t)
    DDIM:  x_prev = sqrt(abar_prev) x0_hat + sqrt(1 - abar_prev - sigma^2) eps_hat + sigma z
        sigma = eta sqrt((1 - abar_prev) / (1 - abar_t)) sqrt(1 - abar_t / abar_prev)  Song Eq. (16)

Note on this schedule: ``abar`` after 300 steps is about 0.22, so ``x_T`` still holds
``sqrt(0.22) = 0.47`` of the signal; sampling nevertheless starts from ``N(0, I)`` as in the paper.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable, Literal

import torch

Target = Literal["x0", "epsilon"]

####################################################################################################
# Config
####################################################################################################


@dataclass
class DiffusionConfig:
    """The noise process. Defaults are the paper's (Sec. 3.3)."""

    num_steps: int = 300
    """T, number of diffusion steps (paper: 300; typical 100-1000)."""
    beta_start: float = 1e-4
    """beta at the first step (paper: 1e-4)."""
    beta_end: float = 1e-2
    """beta at the last step, linear in between (paper: 1e-2)."""
    target: Target = "x0"
    """What the network predicts: "x0" (the clean theta, as HyperDiffusion's START_X; output in
    [-1, 1] so the decoder's tanh fits) or "epsilon" (the noise). Default "x0", chosen by the
    validation x0-MSE (comparable between targets): ``small`` DiT, 36 + 4 synthetic policies,
    same budget, 1100 steps: x0 target 4.7e-4, epsilon target 0.35 (its eps-MSE stuck at 0.99,
    i.e. it learns to predict almost no noise: a per-token linear decoder cannot copy 28,544
    noise values through a width-128 bottleneck, while x0 is a smooth function of the condition)."""
    clip_x0: bool = True
    """Clip the predicted x0 to [-1, 1] during sampling (the range of the normalised weights)."""

    def __post_init__(self):
        if self.target not in ("x0", "epsilon"):
            raise ValueError(f"target must be 'x0' or 'epsilon', got {self.target!r}")
        if not (0 < self.beta_start <= self.beta_end < 1):
            raise ValueError(f"need 0 < beta_start <= beta_end < 1, got {self.beta_start}, {self.beta_end}")
        if self.num_steps < 2:
            raise ValueError(f"num_steps must be >= 2, got {self.num_steps}")


####################################################################################################
# Gaussian diffusion
####################################################################################################


def _at(a: torch.Tensor, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Gather schedule values at steps ``t (N,)`` and shape them to broadcast against ``like``."""
    return a.to(like.device)[t].to(like.dtype).reshape(-1, *([1] * (like.ndim - 1)))


class GaussianDiffusion:
    """Schedules in float64, the forward process, the DDPM posterior, the loss and the samplers."""

    def __init__(self, cfg: DiffusionConfig | None = None):
        self.cfg = cfg = cfg or DiffusionConfig()
        T = cfg.num_steps
        self.betas = torch.linspace(cfg.beta_start, cfg.beta_end, T, dtype=torch.float64)  # (T,)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, 0)  # abar_t
        self.alphas_cumprod_prev = torch.cat([torch.ones(1, dtype=torch.float64), self.alphas_cumprod[:-1]])
        ab, ab_prev = self.alphas_cumprod, self.alphas_cumprod_prev
        # Posterior q(x_{t-1} | x_t, x_0), Ho et al. 2020 Eq. (6-7).
        self.posterior_variance = self.betas * (1.0 - ab_prev) / (1.0 - ab)
        self.posterior_mean_coef_x0 = self.betas * ab_prev.sqrt() / (1.0 - ab)
        self.posterior_mean_coef_xt = (1.0 - ab_prev) * self.alphas.sqrt() / (1.0 - ab)

    @property
    def num_steps(self) -> int:
        return self.cfg.num_steps

    # ---- forward process --------------------------------------------------------------------

    def q_mean_variance(self, x0: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance of ``q(x_t | x_0)``, Ho Eq. (4)."""
        ab = _at(self.alphas_cumprod, t, x0)
        return ab.sqrt() * x0, (1.0 - ab).expand_as(x0)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise``, ``(N, D)``."""
        ab = _at(self.alphas_cumprod, t, x0)
        return ab.sqrt() * x0 + (1.0 - ab).sqrt() * noise

    def q_posterior(self, x0: torch.Tensor, xt: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance of ``q(x_{t-1} | x_t, x_0)``, Ho Eq. (6-7)."""
        mean = _at(self.posterior_mean_coef_x0, t, xt) * x0 + _at(self.posterior_mean_coef_xt, t, xt) * xt
        return mean, _at(self.posterior_variance, t, xt).expand_as(xt)

    def x0_from_eps(self, xt: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        ab = _at(self.alphas_cumprod, t, xt)
        return (xt - (1.0 - ab).sqrt() * eps) / ab.sqrt()

    def eps_from_x0(self, xt: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        ab = _at(self.alphas_cumprod, t, xt)
        return (xt - ab.sqrt() * x0) / (1.0 - ab).sqrt()

    # ---- the network's view -----------------------------------------------------------------

    def predict(self, model, x: torch.Tensor, t: torch.Tensor, cond_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(x0_hat, eps_hat)`` of the theta part from one network call on the content ``x = [cond | theta_t]``.

        ``x`` is passed to the network as is (the sampler's own buffer, no copy).
        """
        out = model(x, t)  # (N, D)
        xt = x[:, cond_dim:]
        if self.cfg.target == "x0":
            x0 = out.clamp(-1.0, 1.0) if self.cfg.clip_x0 else out
            return x0, self.eps_from_x0(xt, t, x0)
        x0 = self.x0_from_eps(xt, t, out)
        if self.cfg.clip_x0:
            x0 = x0.clamp(-1.0, 1.0)
        return x0, out

    def losses(
        self,
        model,
        x0: torch.Tensor,
        cond: torch.Tensor,
        t: torch.Tensor | None = None,
        noise: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """DDPM training loss (Ho et al. 2020, "simple" MSE), per sample.

        Returns ``{"loss": MSE on the configured target, "x0_mse": MSE of the implied x0}``, each
        ``(N,)``. ``x0_mse`` is comparable between targets, which is how the default is chosen.
        """
        n = x0.shape[0]
        if t is None:
            t = torch.randint(0, self.num_steps, (n,), generator=generator, device=x0.device)
        if noise is None:
            noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype, device=x0.device)
        xt = self.q_sample(x0, t, noise)
        out = model(torch.cat([cond, xt], dim=1), t)  # (N, D): the clean condition at every t
        if self.cfg.target == "x0":
            loss = (out - x0).pow(2).mean(1)
            x0_hat = out
        else:
            loss = (out - noise).pow(2).mean(1)
            x0_hat = self.x0_from_eps(xt, t, out).clamp(-1.0, 1.0)
        return {"loss": loss, "x0_mse": (x0_hat - x0).pow(2).mean(1).detach()}

    # ---- samplers ---------------------------------------------------------------------------

    def ddim_timesteps(self, steps: int) -> list[int]:
        """``steps`` descending step indices from T-1 to 0, evenly spaced."""
        if not (1 <= steps <= self.num_steps):
            raise ValueError(f"DDIM steps must be in 1..{self.num_steps}, got {steps}")
        ts = torch.linspace(self.num_steps - 1, 0, steps).round().long().tolist()
        return list(dict.fromkeys(ts))  # unique, order kept

    @torch.no_grad()
    def ddim_sample(
        self,
        model,
        cond: torch.Tensor,
        dim: int,
        steps: int = 50,
        eta: float = 0.0,
        generator: torch.Generator | None = None,
        x_T: torch.Tensor | None = None,
        callback: Callable[[int, int, torch.Tensor, torch.Tensor], None] | None = None,
    ) -> torch.Tensor:
        """DDIM (Song et al. 2021) from ``N(0, I)`` to normalised ``theta (N, dim)``.

        ``cond (N, C)`` is the normalised condition; ``eta=0`` is deterministic DDIM, ``eta=1``
        recovers DDPM-like ancestral noise. ``callback(i, t, x, x0_hat)`` is called at every step,
        after the network call, with the full generated content ``x = [cond | theta_t]`` and the
        predicted clean ``theta`` (both normalised).
        """
        n, c = cond.shape
        x = torch.empty(n, c + dim, dtype=cond.dtype, device=cond.device)
        x[:, c:] = x_T if x_T is not None else torch.randn(n, dim, generator=generator, dtype=cond.dtype)
        ts = self.ddim_timesteps(steps)
        ab_all = self.alphas_cumprod
        for i, t_int in enumerate(ts):
            x[:, :c] = cond  # input-based conditioning: refresh the condition part (Sec. 3.3)
            t = torch.full((n,), t_int, dtype=torch.long, device=cond.device)
            x0, eps = self.predict(model, x, t, c)
            if callback is not None:
                callback(i, t_int, x, x0)
            ab = float(ab_all[t_int])
            ab_prev = float(ab_all[ts[i + 1]]) if i + 1 < len(ts) else 1.0
            # Song et al. 2021 Eq. (16): sigma interpolates between DDIM (eta=0) and DDPM (eta=1).
            sigma = eta * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)) ** 0.5
            dir_xt = max(1.0 - ab_prev - sigma**2, 0.0) ** 0.5
            x_new = ab_prev**0.5 * x0 + dir_xt * eps
            if sigma > 0:
                x_new = x_new + sigma * torch.randn(x0.shape, generator=generator, dtype=x0.dtype)
            x[:, c:] = x_new
        x[:, :c] = cond
        return x[:, c:].clone()

    @torch.no_grad()
    def ddpm_sample(
        self,
        model,
        cond: torch.Tensor,
        dim: int,
        generator: torch.Generator | None = None,
        callback: Callable[[int, int, torch.Tensor, torch.Tensor], None] | None = None,
    ) -> torch.Tensor:
        """Ancestral DDPM sampling over all T steps (slow; kept as the reference sampler)."""
        n, c = cond.shape
        x = torch.empty(n, c + dim, dtype=cond.dtype)
        x[:, c:] = torch.randn(n, dim, generator=generator, dtype=cond.dtype)
        for i, t_int in enumerate(range(self.num_steps - 1, -1, -1)):
            x[:, :c] = cond  # input-based conditioning: refresh the condition part (Sec. 3.3)
            t = torch.full((n,), t_int, dtype=torch.long)
            x0, _ = self.predict(model, x, t, c)
            if callback is not None:
                callback(i, t_int, x, x0)
            mean, var = self.q_posterior(x0, x[:, c:], t)
            z = torch.randn(mean.shape, generator=generator, dtype=mean.dtype) if t_int > 0 else 0.0
            x[:, c:] = mean + var.sqrt() * z
        return x[:, c:].clone()

    def state(self) -> dict:
        return asdict(self.cfg)
