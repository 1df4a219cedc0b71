"""DDPM/DDIM maths against closed forms, input-based conditioning, determinism, tiny overfit."""

import math

import numpy as np
import pytest
import torch

from pdlib.diffusion.ddpm import DiffusionConfig, GaussianDiffusion
from pdlib.diffusion.dit import build_dit

torch.set_num_threads(1)  # small matmuls; more threads only oversubscribe a shared CPU

SMALL_LAYOUT = [("pi.0.weight", (16, 12)), ("pi.0.bias", (16,)), ("pi.2.weight", (8, 16)), ("pi.2.bias", (8,)),
                ("pi.4.weight", (4, 8)), ("pi.4.bias", (4,))]  # fmt: skip


def _abar_loop(T=300, b0=1e-4, b1=1e-2):
    """Plain-Python reference: betas linear, abar_t = prod (1 - beta_s)."""
    betas = [b0 + (b1 - b0) * i / (T - 1) for i in range(T)]
    abar, prod = [], 1.0
    for b in betas:
        prod *= 1.0 - b
        abar.append(prod)
    return betas, abar


def test_schedule_is_the_papers_linear_one():
    d = GaussianDiffusion()
    betas, abar = _abar_loop()
    assert d.num_steps == 300
    assert np.allclose(d.betas.numpy(), betas, rtol=0, atol=1e-15)
    assert np.allclose(d.alphas_cumprod.numpy(), abar, rtol=1e-12)
    assert 0.2 < abar[-1] < 0.25  # x_T keeps sqrt(0.22) of the signal with this schedule


def test_q_sample_matches_closed_form_and_moments():
    d = GaussianDiffusion()
    _, abar = _abar_loop()
    x0 = torch.linspace(-1, 1, 7, dtype=torch.float64)[None].repeat(4, 1)
    t = torch.tensor([0, 50, 150, 299])
    noise = torch.randn(4, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    xt = d.q_sample(x0, t, noise)
    for i, ti in enumerate(t.tolist()):
        ref = math.sqrt(abar[ti]) * x0[i] + math.sqrt(1 - abar[ti]) * noise[i]
        assert torch.allclose(xt[i], ref, atol=1e-12)
    # Monte-Carlo moments of q(x_t | x_0) agree with the mean and variance it reports
    n = 200_000
    x0b = torch.full((n, 1), 0.7, dtype=torch.float64)
    tb = torch.full((n,), 120)
    s = d.q_sample(x0b, tb, torch.randn(n, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(1)))
    mean, var = d.q_mean_variance(x0b[:1], tb[:1])
    assert abs(s.mean().item() - mean.item()) < 4 * math.sqrt(var.item() / n)
    assert abs(s.var().item() / var.item() - 1) < 0.02


def test_posterior_matches_bayes_rule():
    """q(x_{t-1} | x_t, x_0) from the product of two Gaussians, not from Ho et al.'s coefficients."""
    d = GaussianDiffusion()
    betas, abar = _abar_loop()
    x0 = torch.tensor([[0.3, -0.8]], dtype=torch.float64)
    xt = torch.tensor([[1.1, 0.2]], dtype=torch.float64)
    for ti in [1, 2, 77, 299]:
        t = torch.tensor([ti])
        mean, var = d.q_posterior(x0, xt, t)
        a_prev, b = abar[ti - 1], betas[ti]
        # prior q(x_{t-1}|x0) = N(sqrt(a_prev) x0, 1 - a_prev); likelihood q(x_t|x_{t-1}) = N(sqrt(1-b) x_{t-1}, b)
        prec = 1 / (1 - a_prev) + (1 - b) / b
        ref_var = 1 / prec
        ref_mean = ref_var * (math.sqrt(a_prev) * x0 / (1 - a_prev) + math.sqrt(1 - b) * xt / b)
        assert torch.allclose(var, torch.full_like(var, ref_var), rtol=1e-10)
        assert torch.allclose(mean, ref_mean, rtol=1e-10)
    # t = 0: the posterior collapses onto x0
    mean, var = d.q_posterior(x0, xt, torch.tensor([0]))
    assert torch.allclose(mean, x0) and var.abs().max() < 1e-12


def test_eps_and_x0_conversions_invert():
    d = GaussianDiffusion()
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.rand(5, 9, generator=g) * 2 - 1, torch.randn(5, 9, generator=g)
    t = torch.tensor([0, 3, 100, 200, 299])
    xt = d.q_sample(x0, t, eps)
    assert torch.allclose(d.x0_from_eps(xt, t, eps), x0, atol=1e-5)
    assert torch.allclose(d.eps_from_x0(xt, t, x0), eps, atol=1e-4)


class Oracle(torch.nn.Module):
    """A perfect denoiser for a data distribution that is a single point ``x_star``."""

    def __init__(self, x_star, cond_dim, target, diffusion):
        super().__init__()
        self.x_star, self.c, self.target, self.d = x_star, cond_dim, target, diffusion

    def forward(self, x, t):
        xt = x[:, self.c :]
        x0 = self.x_star.expand_as(xt)
        return x0 if self.target == "x0" else self.d.eps_from_x0(xt, t, x0)


@pytest.mark.parametrize("target", ["x0", "epsilon"])
@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_ddim_with_an_oracle_returns_the_data(target, eta):
    d = GaussianDiffusion(DiffusionConfig(target=target))
    x_star = torch.linspace(-0.9, 0.9, 11)[None]
    cond = torch.zeros(3, 2)
    out = d.ddim_sample(Oracle(x_star, 2, target, d), cond, 11, steps=25, eta=eta, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out, x_star.expand(3, -1), atol=1e-4)
    loss = d.losses(Oracle(x_star, 2, target, d), x_star.expand(3, -1), cond)["loss"]
    assert loss.max() < 1e-8


def test_ddim_timesteps():
    d = GaussianDiffusion()
    ts = d.ddim_timesteps(50)
    assert len(ts) == 50 and ts[0] == 299 and ts[-1] == 0 and all(a > b for a, b in zip(ts, ts[1:]))
    assert d.ddim_timesteps(300) == list(range(299, -1, -1))
    with pytest.raises(ValueError, match="DDIM steps"):
        d.ddim_timesteps(0)


def test_condition_part_is_refreshed_at_every_step():
    """The network sees the given condition at every DDIM and DDPM step, even if it overwrites its input."""
    torch.manual_seed(0)
    model = build_dit("tiny", SMALL_LAYOUT, cond_dim=3).eval()
    d = GaussianDiffusion()
    cond = torch.tensor([[0.5, -0.25, 1.0], [-1.0, 0.0, 0.75]])
    seen = []

    def pre_hook(module, inputs):
        x = inputs[0]
        seen.append(x[:, :3].clone())
        x[:, :3] = 99.0  # a hostile network scribbles on the condition part of the content

    handle = model.register_forward_pre_hook(pre_hook)
    d.ddim_sample(model, cond, model.theta_dim, steps=17, generator=torch.Generator().manual_seed(0))
    assert len(seen) == 17 and all(torch.equal(s, cond) for s in seen)
    seen.clear()
    d.ddpm_sample(model, cond, model.theta_dim, generator=torch.Generator().manual_seed(0))
    assert len(seen) == 300 and all(torch.equal(s, cond) for s in seen)
    handle.remove()
    # the callback gets the same full content [cond | theta_t] at every step
    calls = []
    d.ddim_sample(model, cond, model.theta_dim, steps=5, callback=lambda i, t, x, x0: calls.append(torch.equal(x[:, :3], cond)))
    assert calls == [True] * 5


def test_sampling_is_deterministic_for_a_seed():
    torch.manual_seed(0)
    model = build_dit("tiny", SMALL_LAYOUT, cond_dim=2).eval()
    d = GaussianDiffusion()
    cond = torch.zeros(4, 2)
    for eta in (0.0, 0.5):
        a = d.ddim_sample(model, cond, model.theta_dim, steps=10, eta=eta, generator=torch.Generator().manual_seed(7))
        b = d.ddim_sample(model, cond, model.theta_dim, steps=10, eta=eta, generator=torch.Generator().manual_seed(7))
        c = d.ddim_sample(model, cond, model.theta_dim, steps=10, eta=eta, generator=torch.Generator().manual_seed(8))
        assert torch.equal(a, b) and not torch.equal(a, c)


def test_tiny_model_overfits_four_policies():
    """4 policies with distinct conditions, sampled back at those conditions within 1 % relative L2.

    A small layout keeps CI fast; the same check on the full 33,724-number compact layout is a
    measured figure (see notebook 03 and the report).
    """
    from pdlib.diffusion.dm import TrainConfig, relative_l2, train
    from pdlib.policyset.dataset import synthetic_policy_set

    ps = synthetic_policy_set(4, seed=0, layout=SMALL_LAYOUT)
    assert len({tuple(c) for c in ps.cond.tolist()}) == 4
    cfg = TrainConfig(size="tiny", steps=1200, batch_size=16, lr=2e-3, lr_final_frac=0.01, lr_warmup=20,
                      val_fraction=0.0, ema_decay=0.995, val_every=1200, ckpt_every=10**9)  # fmt: skip
    pd = train(ps, cfg, progress=False, log=None)
    theta = pd.sample(pd.cond_of(pd.train_set), ddim_steps=50)
    err = relative_l2(theta, pd.train_set.theta)
    assert err.max() < 0.01, err
    # and the condition matters: sampled at a swapped condition, a policy is *not* recovered
    swapped = pd.sample(pd.cond_of(pd.train_set)[[1, 0, 3, 2]], ddim_steps=50)
    assert relative_l2(swapped, pd.train_set.theta).min() > 0.05


def test_condition_noise_is_seeded_validated_and_optional():
    """``cond_noise`` perturbs only the training conditions: reproducible for a seed, a different
    fit from the noiseless one, off by default (old configs load without it), never negative."""
    from dataclasses import asdict

    from pdlib.diffusion.dm import TrainConfig, train
    from pdlib.policyset.dataset import synthetic_policy_set

    ps = synthetic_policy_set(4, seed=0, layout=SMALL_LAYOUT)
    kw = dict(size="tiny", steps=20, batch_size=8, val_fraction=0.0, val_every=20, ckpt_every=10**9, lr_warmup=5)
    fits = [train(ps, TrainConfig(cond_noise=n, **kw), progress=False, log=None) for n in (0.3, 0.3, 0.0)]
    loss = [pd.history[-1]["train_loss"] for pd in fits]
    assert loss[0] == loss[1] and loss[0] != loss[2]
    state = asdict(TrainConfig(**kw))
    del state["cond_noise"]  # a checkpoint written before the option existed
    assert TrainConfig.from_state(state).cond_noise == 0.0
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="cond_noise"):
            TrainConfig(cond_noise=bad)


def test_the_noise_schedule_can_be_given_as_a_dict():
    """``TrainConfig(diffusion={...})`` (as a figure's settings give it) is the DiffusionConfig of
    those fields, round-trips through ``state``, and is validated as one."""
    from pdlib.diffusion.ddpm import DiffusionConfig
    from pdlib.diffusion.dm import TrainConfig

    cfg = TrainConfig(diffusion=dict(beta_end=0.1))
    assert cfg.diffusion == DiffusionConfig(beta_end=0.1) and cfg.diffusion.num_steps == 300
    assert TrainConfig.from_state(cfg.state()) == cfg
    with pytest.raises(ValueError, match="beta"):
        TrainConfig(diffusion=dict(beta_end=1.5))
