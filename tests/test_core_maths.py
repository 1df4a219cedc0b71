"""The core maths pinned against hand-computed values, closed forms and plain reference loops.

Each test is written for one family of plausible one-line bugs (``tools/mutations.py`` applies
them one at a time): the PPO clipped surrogate and its ratio, the CNP term, the tracking reward's
kernels, the observation's body offsets, the fall flag, the x0 clamp and the DDIM step, the EMA
update and the DiT's decoder. Everything is small: tiny networks, 1-3 characters, one thread.
"""

import math

import numpy as np
import pytest
import torch

from pdlib.rl import policy as P
from pdlib.rl import ppo
from pdlib.diffusion.ddpm import DiffusionConfig, GaussianDiffusion
from pdlib.sim.env import EnvConfig, ImitationEnv, observe

torch.set_num_threads(1)

SMALL_LAYOUT = [("pi.0.weight", (16, 12)), ("pi.0.bias", (16,)), ("pi.2.weight", (8, 16)), ("pi.2.bias", (8,)),
                ("pi.4.weight", (4, 8)), ("pi.4.bias", (4,))]  # fmt: skip


def _abar(T=300, b0=1e-4, b1=1e-2):
    """Plain-Python alpha_bar_t of the linear schedule (no shared code with pdlib)."""
    out, prod = [], 1.0
    for i in range(T):
        prod *= 1.0 - (b0 + (b1 - b0) * i / (T - 1))
        out.append(prod)
    return out


####################################################################################################
# PPO
####################################################################################################

# (ratio, advantage, per-sample objective min(r A, clip(r) A), its derivative in new_logp), clip 0.2
SURROGATE_CASES = [
    (1.5, +2.0, 1.2 * 2.0, 0.0),  # above the clip, A > 0: clipped, no gradient
    (1.5, -2.0, 1.5 * -2.0, 1.5 * -2.0),  # above the clip, A < 0: the unclipped (pessimistic) term
    (0.5, +2.0, 0.5 * 2.0, 0.5 * 2.0),  # below the clip, A > 0: unclipped
    (0.5, -2.0, 0.8 * -2.0, 0.0),  # below the clip, A < 0: clipped, no gradient
    (1.1, +3.0, 1.1 * 3.0, 1.1 * 3.0),  # inside: r A (d/dlogp r = r)
    (0.9, -1.0, 0.9 * -1.0, 0.9 * -1.0),
]


def test_clipped_surrogate_against_hand_values_on_both_sides_of_the_clip():
    r, adv, obj, dobj = (torch.tensor(c, dtype=torch.float64) for c in zip(*SURROGATE_CASES))
    old = torch.linspace(-3.0, -1.0, len(r), dtype=torch.float64)
    new = (old + torch.log(r)).requires_grad_(True)
    for i in range(len(r)):  # one sample at a time: the loss is minus its objective
        loss = ppo.clipped_surrogate(new[i : i + 1], old[i : i + 1], adv[i : i + 1], 0.2)
        assert float(loss.detach()) == pytest.approx(-float(obj[i]), abs=1e-12), SURROGATE_CASES[i]
    loss = ppo.clipped_surrogate(new, old, adv, 0.2)  # the batch: the mean
    assert float(loss.detach()) == pytest.approx(-float(obj.mean()), abs=1e-12)
    (grad,) = torch.autograd.grad(loss, new)
    assert torch.allclose(grad, -dobj / len(r), atol=1e-12)
    # a wider clip: 1.5 is inside 1 +- 0.6, so the first case is unclipped
    assert float(ppo.clipped_surrogate(new[:1], old[:1], adv[:1], 0.6).detach()) == pytest.approx(-3.0, abs=1e-12)


def test_one_update_raises_the_log_probability_of_a_positive_advantage_action():
    torch.manual_seed(0)
    obs = torch.randn(1, 6)
    for sign in (+1.0, -1.0):
        torch.manual_seed(1)
        actor = P.MLPActor(6, (8,), act_dim=3, action_std=0.1)
        with torch.no_grad():
            act = actor(obs) + 0.1 * torch.randn(1, 3)
            old = actor.dist(obs).log_prob(act).sum(-1)
        opt = torch.optim.Adam(actor.parameters(), lr=1e-3)
        new = actor.dist(obs).log_prob(act).sum(-1)
        ppo.clipped_surrogate(new, old, torch.tensor([sign]), 0.2).backward()
        opt.step()
        with torch.no_grad():
            after = actor.dist(obs).log_prob(act).sum(-1)
        assert sign * float(after - old) > 1e-4, (sign, float(after - old))


def _train_tpose(tmp_path, tag, cnp=None, **kw):
    cfg = ppo.PPOConfig(**{**dict(samples=8 * 16, num_envs=8, horizon=16, epochs=2, minibatch=32, lr_actor=1e-3), **kw})
    ppo.train(EnvConfig(motion="tpose", episode_seconds=1.0), cfg, tmp_path / tag, cnp=cnp, progress=False)
    return ppo.load_log(tmp_path / tag / "log.csv")[-1]


def test_the_coupled_and_decoupled_cnp_terms_shrink_the_distance_to_the_cnp(tmp_path):
    """From the CNP (same motion: no re-centring) four Adam steps of 1e-3 move theta away; the CNP
    term, in the loss (through Adam) or as its own step (theta -= lr 2 lambda (theta - theta_cnp),
    a factor 1 - 2 lr lambda = 0.5 per step here), keeps it closer. Same seed: the same rollout."""
    cnp, kw = P.resolve("base/tpose"), dict(bias_lr_mult=1.0)
    free = _train_tpose(tmp_path, "free", cnp, cnp_lambda=0.0, **kw)
    coupled = _train_tpose(tmp_path, "coupled", cnp, cnp_lambda=250.0, cnp_decoupled=False, **kw)
    decoupled = _train_tpose(tmp_path, "decoupled", cnp, cnp_lambda=250.0, cnp_decoupled=True, **kw)
    assert free["cnp_dist"] > 0.1 and free["loss_cnp"] == 0.0
    assert coupled["cnp_dist"] < 0.3 * free["cnp_dist"], (coupled["cnp_dist"], free["cnp_dist"])
    assert decoupled["cnp_dist"] < 0.3 * free["cnp_dist"], (decoupled["cnp_dist"], free["cnp_dist"])


def test_with_a_zero_step_size_the_update_sees_the_rollout_policy(tmp_path):
    """Nothing moves the actor: every ratio is exactly 1 (the rollout's log-probabilities are the
    update's), so the approximate KL and the clipped fraction are 0, and the surrogate is minus
    the mean normalised advantage, 0."""
    row = _train_tpose(tmp_path, "still", None, lr_actor=0.0, bias_lr_mult=0.0)
    assert row["approx_kl"] == 0.0 and row["clipfrac"] == 0.0
    assert abs(row["loss_pi"]) < 1e-6


def test_a_last_minibatch_of_one_sample_is_refused_not_turned_into_nan_weights(tmp_path):
    """The advantage of a 1-sample minibatch has no standard deviation: normalised, it is NaN, and
    one Adam step then makes every weight NaN. Such a batch / minibatch split is refused."""
    cfg = ppo.PPOConfig(samples=9, num_envs=3, horizon=3, epochs=1, minibatch=8)
    with pytest.raises(ValueError, match="minibatch of 1 sample"):
        ppo.train(EnvConfig(motion="tpose"), cfg, tmp_path / "one", progress=False)
    assert not (tmp_path / "one").exists()


def test_a_truncated_episode_bootstraps_with_gamma_times_the_value_of_its_last_observation(tmp_path, monkeypatch):
    """A critic that says V = 1000 everywhere: the rewards GAE receives are the tracking rewards
    (in [0, 1]) plus, at the last step of an episode cut off by its time limit, gamma * 1000."""
    class Thousand(ppo.Critic):
        def forward(self, obs):
            return torch.full(obs.shape[:-1], 1000.0) + 0.0 * self.v[0].weight.sum()

    seen = {}

    def spy(rew, value, next_value, done, gamma, lam):
        seen.update(rew=rew.copy(), done=done.copy(), gamma=gamma)
        return real_gae(rew, value, next_value, done, gamma, lam)

    real_gae = ppo.gae
    monkeypatch.setattr(ppo, "Critic", Thousand)
    monkeypatch.setattr(ppo, "gae", spy)
    cfg = ppo.PPOConfig(samples=4 * 16, num_envs=4, horizon=16, epochs=1, minibatch=64, gamma=0.9)
    ppo.train(EnvConfig(motion="tpose", episode_seconds=0.2), cfg, tmp_path / "boot", progress=False)
    rew, done = seen["rew"], seen["done"].astype(bool)
    assert seen["gamma"] == 0.9 and done.sum() >= 4  # 6-step episodes in 16 steps
    assert ((rew[~done] >= 0) & (rew[~done] <= 1)).all()
    boot = rew[done] - 900.0  # truncated: 0.9 * 1000 + reward; fell: reward alone (unlikely here)
    assert (((boot >= 0) & (boot <= 1)) | ((rew[done] >= 0) & (rew[done] <= 1))).all()
    assert ((boot >= 0) & (boot <= 1)).any()


####################################################################################################
# Environment: observation, reward kernels, fall flag
####################################################################################################


def _yaw_quat(a):
    return np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])


def _qmul(p, q):
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])  # fmt: skip


def test_observation_against_known_body_positions():
    """Root facing +y (yaw 90 deg) at (1, 2, 0.9) over ground 0.25; body k at the root plus a
    known offset. In the heading frame a world vector (x, y, z) reads (y, -x, z)."""
    to_heading = lambda v: np.array([v[1], -v[0], v[2]])  # noqa: E731
    root = np.array([1.0, 2.0, 0.9])
    off = np.array([[0.1 * k, -0.05 * k + 0.3, 0.02 * k * k - 0.4] for k in range(1, 15)])  # bodies 1..14
    pos = np.vstack([root, root + off])[None]  # (1, 15, 3)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (1, 15, 1))  # the limbs unrotated (world axes) ...
    quat[0, 0] = _yaw_quat(math.pi / 2)  # ... the root turned to face +y
    quat[0, 4] = _yaw_quat(math.pi)  # the right elbow faces -x
    lin = np.zeros((1, 15, 3))
    lin[0, :, 0] = np.arange(15)  # body k moves at k m/s along world x
    ang = np.zeros((1, 15, 3))
    ang[0, :, 1] = -np.arange(15)  # and turns at -k rad/s about world y
    o = observe(pos, quat, lin, ang, np.array([0.25]))[0]
    assert o.shape == (223,)
    assert o[0] == pytest.approx(0.9 - 0.25)  # root height above the ground under it
    np.testing.assert_allclose(o[1:43].reshape(14, 3), [to_heading(v) for v in off], atol=1e-12)
    tn = o[43:133].reshape(15, 6)
    want = np.tile(np.r_[to_heading([1, 0, 0]), to_heading([0, 0, 1])], (15, 1))  # x and z axes
    want[0, :3] = [1, 0, 0]  # the root's own x axis is the heading
    want[4, :3] = to_heading([-1, 0, 0])
    np.testing.assert_allclose(tn, want, atol=1e-12)
    np.testing.assert_allclose(o[133:178].reshape(15, 3), [to_heading([k, 0, 0]) for k in range(15)], atol=1e-12)
    np.testing.assert_allclose(o[178:223].reshape(15, 3), [to_heading([0, -k, 0]) for k in range(15)], atol=1e-12)


@pytest.fixture(scope="module")
def walk3():
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=3, nthread=1))
    env.reset(seed=0)
    yield env
    env.close()


def _sens(env, pos, quat):
    """Sensor rows holding these body positions and orientations (velocities, contacts 0)."""
    n = len(pos)
    body = np.zeros((n, 15, 13))
    body[..., 0:3], body[..., 3:7] = pos, quat
    return np.concatenate([body.reshape(n, -1), np.zeros((n, env.models[0].nsensordata - 15 * 13))], axis=1)


def test_each_reward_kernel_on_a_state_with_a_known_error(walk3):
    """On the reference the reward is 1; one known error in one term gives that term's kernel:
    pose 0.65 mean_j exp(-2 |e_j|), velocity 0.1 mean_j exp(-0.1 e_j^2), end effectors
    0.15 mean_e exp(-5 |e_e|), root 0.1 exp(-10 |e_p|^2 - 5 e_rot^2)."""
    from pdlib.body import character as C

    env = walk3
    idx = env.start_idx + 5
    pos, quat = env._ref("pos", idx).copy(), env._ref("quat", idx).copy()
    qpos, qvel = env._ref("qpos", idx).copy(), env._ref("qvel", idx).copy()
    zero = np.zeros(3)

    def reward(pos=pos, quat=quat, qpos=qpos, qvel=qvel, ground=zero):
        return env.tracking_reward(_sens(env, pos, quat), qpos, qvel, idx, ground)

    np.testing.assert_allclose(reward(), 1.0, atol=1e-12)
    knee = 7 + C.JOINT_NAMES.index("left_knee")
    q = qpos.copy()
    q[:, knee] += 0.3
    np.testing.assert_allclose(reward(qpos=q), 0.35 + 0.65 * (27 + math.exp(-2 * 0.3)) / 28, atol=1e-12)
    q[:, knee] += 2 * math.pi  # the same configuration
    np.testing.assert_allclose(reward(qpos=q), 0.35 + 0.65 * (27 + math.exp(-2 * 0.3)) / 28, atol=1e-9)
    q = qpos.copy()
    q[:, 7 + C.JOINT_NAMES.index("right_shoulder_z")] -= 0.5  # one hinge of a ball joint
    np.testing.assert_allclose(reward(qpos=q), 0.35 + 0.65 * (27 + math.exp(-2 * 0.5)) / 28, atol=1e-12)
    v = qvel.copy()
    v[:, 6 + C.JOINT_NAMES.index("chest_x")] += 2.0
    np.testing.assert_allclose(reward(qvel=v), 0.9 + 0.1 * (27 + math.exp(-0.1 * 4.0)) / 28, atol=1e-12)
    p = pos.copy()
    p[:, C.BODY_NAMES.index("right_wrist")] += [0.06, 0.0, -0.08]  # 0.1 m off (root-relative too)
    np.testing.assert_allclose(reward(pos=p), 0.85 + 0.15 * (3 + math.exp(-5 * 0.1)) / 4, atol=1e-12)
    p = pos + [0.1, -0.2, 0.0]  # the whole body moved: only the root term sees it
    np.testing.assert_allclose(reward(pos=p), 0.9 + 0.1 * math.exp(-10 * 0.05), atol=1e-12)
    p = pos + [0.0, 0.0, 0.15]  # lifted 0.15 m ...
    np.testing.assert_allclose(reward(pos=p), 0.9 + 0.1 * math.exp(-10 * 0.15**2), atol=1e-12)
    np.testing.assert_allclose(reward(pos=p, ground=np.full(3, 0.15)), 1.0, atol=1e-12)  # ... onto a 0.15 m step
    qu = quat.copy()
    qu[:, 0] = [_qmul(_yaw_quat(0.2), q0) for q0 in quat[:, 0]]  # the root turned by 0.2 rad
    np.testing.assert_allclose(reward(quat=qu), 0.9 + 0.1 * math.exp(-5 * 0.2**2), atol=1e-9)
    # the "rotation" pose term: one hinge of a ball joint off by e turns the joint by e
    env.cfg.pose_reward = "rotation"
    try:
        q = qpos.copy()
        q[:, 7 + C.JOINT_NAMES.index("chest_x")] += 0.4
        np.testing.assert_allclose(reward(qpos=q), 0.35 + 0.65 * (11 + math.exp(-2 * 0.4)) / 12, atol=1e-9)
        q = qpos.copy()
        q[:, knee] -= 0.3
        np.testing.assert_allclose(reward(qpos=q), 0.35 + 0.65 * (11 + math.exp(-2 * 0.3)) / 12, atol=1e-9)
    finally:
        env.cfg.pose_reward = "hinge"


@pytest.mark.parametrize("lift,low", [(0.0, False), (0.3, False), (0.7, True), (1.2, True), (-0.8, False)])
def test_the_fall_flag_is_relative_to_the_reference_height(lift, low):
    """A character standing on the T-pose reference is 'low' exactly when the reference's root is
    more than fall_height (0.5 m) above it: here the reference table is lifted by ``lift``."""
    env = ImitationEnv(EnvConfig(motion="tpose", num_envs=2, nthread=1, fall_height=0.5))
    for ref in env._refs.values():
        ref.pos[:, 0, 2] += lift
    env.reset(seed=0)
    h0 = env.sim_state()[0][:, 2].copy()
    _, _, term, _, info = env.step(np.tile(env._ref("qpos", env.start_idx)[0, 7:], (2, 1)))
    assert np.abs(env.step_poses["pos"][:, 0, 2] - h0).max() < 0.02  # it stood still (the sensors agree)
    assert info["low"].tolist() == [low, low] and term.tolist() == [low, low]
    env.close()


####################################################################################################
# Diffusion: the x0 clamp, the DDIM step, the loss's input
####################################################################################################


class _Const(torch.nn.Module):
    """A network that ignores its input and outputs ``value`` (D,) for every sample."""

    def __init__(self, value):
        super().__init__()
        self.value, self.calls = value, []

    def forward(self, x, t):
        self.calls.append(int(t[0]))
        return self.value.to(x.dtype).expand(len(x), -1).clone()


def test_the_predicted_x0_is_clamped_for_a_model_that_outputs_plus_minus_3():
    c, dim = 2, 6
    three = torch.tensor([3.0, -3.0, 0.5, -0.5, 3.0, -3.0], dtype=torch.float64)
    clamped = three.clamp(-1, 1)
    x = torch.randn(4, c + dim, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    t = torch.tensor([0, 10, 150, 299])
    abar = torch.tensor(_abar(), dtype=torch.float64)[t][:, None]
    d = GaussianDiffusion(DiffusionConfig(target="x0"))
    x0, eps = d.predict(_Const(three), x, t, c)
    assert torch.equal(x0, clamped.expand(4, -1))
    assert torch.allclose(eps, (x[:, c:] - abar.sqrt() * clamped) / (1 - abar).sqrt(), atol=1e-12)
    x0, _ = GaussianDiffusion(DiffusionConfig(target="x0", clip_x0=False)).predict(_Const(three), x, t, c)
    assert torch.equal(x0, three.expand(4, -1))
    # epsilon target: the implied x0 is clamped, the predicted noise is the network's
    de = GaussianDiffusion(DiffusionConfig(target="epsilon"))
    e_out = torch.tensor([1.0, -2.0, 0.3, 0.0, 5.0, -5.0], dtype=torch.float64)
    x0, eps = de.predict(_Const(e_out), x, t, c)
    raw = (x[:, c:] - (1 - abar).sqrt() * e_out) / abar.sqrt()
    assert torch.equal(eps, e_out.expand(4, -1)) and torch.allclose(x0, raw.clamp(-1, 1), atol=1e-12)
    # one DDIM step from T-1 jumps to alpha_bar = 1: the sample is the clamped x0
    cond = torch.zeros(3, c, dtype=torch.float64)
    out = d.ddim_sample(_Const(three), cond, dim, steps=1, generator=torch.Generator().manual_seed(0))
    assert torch.equal(out, clamped.expand(3, -1))


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_ddim_steps_follow_the_closed_form(eta):
    """Every intermediate DDIM state against a plain loop of Song et al. Eq. (12, 16) with
    alpha_bar from :func:`_abar`: x_next = sqrt(a_next) x0 + sqrt(1 - a_next - s^2) eps + s z. The
    last step (to alpha_bar = 1) is not needed: a wrong alpha_bar_prev shows at the first step."""
    steps, dim, c = 10, 5, 1
    d = GaussianDiffusion()
    x0 = torch.tensor([0.8, -0.3, 0.0, 0.5, -0.9], dtype=torch.float64)
    model = _Const(x0)
    x_T = torch.randn(2, dim, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    seen = []
    d.ddim_sample(model, torch.zeros(2, c, dtype=torch.float64), dim, steps=steps, eta=eta, x_T=x_T,
                  generator=torch.Generator().manual_seed(2), callback=lambda i, t, x, x0h: seen.append(x[:, c:].clone()))  # fmt: skip
    ts = [round(299 - 299 * i / (steps - 1)) for i in range(steps)]  # 299, 266, ..., 33, 0
    assert model.calls == ts
    abar, g = _abar(), torch.Generator().manual_seed(2)
    x = x_T.clone()
    for i in range(steps - 1):
        assert torch.allclose(seen[i], x, atol=1e-12), i
        a, a_next = abar[ts[i]], abar[ts[i + 1]]
        eps = (x - math.sqrt(a) * x0) / math.sqrt(1 - a)
        s = eta * math.sqrt((1 - a_next) / (1 - a)) * math.sqrt(1 - a / a_next)
        x = math.sqrt(a_next) * x0 + math.sqrt(1 - a_next - s * s) * eps
        if s > 0:
            x = x + s * torch.randn(x.shape, generator=g, dtype=x.dtype)
    assert torch.allclose(seen[-1], x, atol=1e-12)


def test_the_loss_shows_the_network_the_clean_condition_and_the_noised_theta():
    class Spy(torch.nn.Module):
        def forward(self, x, t):
            self.x, self.t = x.clone(), t.clone()
            return torch.full((len(x), 3), 0.25, dtype=x.dtype)

    g = torch.Generator().manual_seed(0)
    x0, cond = torch.rand(4, 3, generator=g, dtype=torch.float64), torch.rand(4, 2, generator=g, dtype=torch.float64)
    noise, t = torch.randn(4, 3, generator=g, dtype=torch.float64), torch.tensor([0, 7, 150, 299])
    a = torch.tensor(_abar(), dtype=torch.float64)[t][:, None]
    xt = a.sqrt() * x0 + (1 - a).sqrt() * noise
    for target, goal in (("x0", x0), ("epsilon", noise)):
        spy = Spy()
        out = GaussianDiffusion(DiffusionConfig(target=target)).losses(spy, x0, cond, t=t, noise=noise)
        assert torch.allclose(spy.x, torch.cat([cond, xt], 1), atol=1e-12) and torch.equal(spy.t, t)
        assert torch.allclose(out["loss"], ((0.25 - goal) ** 2).mean(1), atol=1e-12)


####################################################################################################
# Diffusion model training: EMA and the step-size schedule
####################################################################################################


def test_the_ema_step_is_decay_times_ema_plus_one_minus_decay_times_model():
    from pdlib.diffusion.dm import _ema_update

    model, ema = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(1.0)
        for p in ema.parameters():
            p.fill_(0.0)
    _ema_update(ema, model, 0.9)
    assert all(torch.allclose(p, torch.full_like(p, 0.1)) for p in ema.parameters())
    _ema_update(ema, model, 0.75)
    assert all(torch.allclose(p, torch.full_like(p, 0.75 * 0.1 + 0.25)) for p in ema.parameters())


def test_dm_train_keeps_the_ema_with_its_warm_up():
    """After one optimiser step the EMA is d * init + (1 - d) * model, d = min(decay, 2 / 11)."""
    from pdlib.diffusion.dm import PolicyDiffusion, TrainConfig, train
    from pdlib.policyset.dataset import synthetic_policy_set

    ps = synthetic_policy_set(4, seed=0, layout=SMALL_LAYOUT)
    cfg = TrainConfig(size="tiny", steps=1, batch_size=4, val_fraction=0.0, ema_decay=0.999, val_every=10**6,
                      val_t_points=1, ckpt_every=10**9)  # fmt: skip
    init = PolicyDiffusion(cfg, *ps.split(cfg.val_fraction, seed=cfg.seed)).model.state_dict()
    pd = train(ps, cfg, progress=False, log=None)
    d = 2 / 11
    moved = 0
    for (name, pe), pm in zip(pd.ema.named_parameters(), pd.model.parameters()):
        assert torch.allclose(pe, d * init[name] + (1 - d) * pm.detach(), atol=1e-6), name
        moved += int(not torch.equal(pm.detach(), init[name]))
    assert moved > 0


def test_the_step_size_warms_up_linearly_then_decays_on_a_cosine():
    from pdlib.diffusion.dm import TrainConfig, _lr_at

    cfg = TrainConfig(lr=1e-3, lr_warmup=10, steps=110, lr_final_frac=0.1)
    assert _lr_at(cfg, 0) == pytest.approx(1e-4) and _lr_at(cfg, 4) == pytest.approx(5e-4)
    assert _lr_at(cfg, 10) == pytest.approx(1e-3)
    assert _lr_at(cfg, 60) == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5))  # half way: the mean
    assert _lr_at(cfg, 35) == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi / 4))))
    assert _lr_at(cfg, 110) == pytest.approx(1e-4) and _lr_at(cfg, 500) == pytest.approx(1e-4)


####################################################################################################
# The DiT: timestep encoding, and a depth-0 model computed by hand
####################################################################################################


def test_timestep_encoding_is_the_sinusoidal_closed_form():
    from pdlib.diffusion.dit import timestep_encoding

    t = torch.tensor([0, 1, 17, 299])
    enc = timestep_encoding(t, 8)
    for n, tn in enumerate(t.tolist()):
        for k in range(4):
            f = 10000.0 ** (-k / 4)
            assert float(enc[n, k]) == pytest.approx(math.cos(tn * f), abs=2e-4)
            assert float(enc[n, 4 + k]) == pytest.approx(math.sin(tn * f), abs=2e-4)


def _ln(x, mod):
    mu, var = x.mean(-1, keepdim=True), x.var(-1, unbiased=False, keepdim=True)
    return (x - mu) / torch.sqrt(var + mod.eps) * mod.weight + mod.bias


@pytest.mark.parametrize("chunk", [None, 5])
def test_a_depth_0_dit_decodes_each_layer_token_from_itself(chunk):
    """No blocks: layer token i is encoded, normalised (ln_in), given its position embedding,
    normalised again (ln_f) and decoded by its own decoder; the condition and timestep tokens,
    which sit before it in the sequence, are never decoded."""
    from pdlib.diffusion.dit import build_dit
    from pdlib.diffusion.tokens import LayerTokenizer

    torch.manual_seed(0)
    c = 3
    model = build_dit("tiny", SMALL_LAYOUT, cond_dim=c, depth=0, chunk_size=chunk)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.5)  # position embedding and LayerNorm gains too
    tok = LayerTokenizer(SMALL_LAYOUT, chunk)
    w_enc = [w[k] for w in model.theta_enc.weights for k in range(w.shape[0])]
    w_dec = [w[k] for w in model.theta_dec.weights for k in range(w.shape[0])]
    assert len(w_enc) == len(w_dec) == tok.num_tokens == model.seq_len - c - 1
    x = torch.randn(2, c + tok.dim)
    pieces = []
    for i, piece in enumerate(tok.split(x[:, c:])):
        h = _ln(piece @ w_enc[i], model.ln_in) + model.pos_emb[0, c + 1 + i]
        pieces.append(torch.tanh(_ln(h, model.ln_f) @ w_dec[i]))
    want = tok.join(pieces)
    with torch.no_grad():
        got = model(x, torch.tensor([5, 250]))
        assert torch.allclose(got, want, atol=1e-5)
        x2 = x.clone()
        x2[:, :c] += 1.0  # another condition, another timestep: the same output at depth 0
        assert torch.allclose(model(x2, torch.tensor([100, 0])), got, atol=1e-6)


def test_a_transformer_block_is_pre_layernorm_gpt2_computed_by_hand():
    """x + attn(ln1 x), then + mlp(ln2 x); attention: qkv = [q | k | v] of heads in order,
    softmax(q k^T / sqrt(d_head)) v per head, heads concatenated, then the output projection."""
    from pdlib.diffusion.dit import Block

    torch.manual_seed(0)
    w, heads, dh = 16, 4, 4
    blk = Block(w, heads, 2.0, 0.0).eval()
    with torch.no_grad():
        for p in blk.parameters():
            p.normal_(0.0, 0.3)
    x = torch.randn(2, 5, w)
    h = _ln(x, blk.ln1)
    qkv = h @ blk.attn.qkv.weight.T + blk.attn.qkv.bias
    q, k, v = qkv[..., :w], qkv[..., w : 2 * w], qkv[..., 2 * w :]
    outs = []
    for i in range(heads):
        sl = slice(i * dh, (i + 1) * dh)
        att = torch.softmax(q[..., sl] @ k[..., sl].transpose(1, 2) / math.sqrt(dh), dim=-1)
        outs.append(att @ v[..., sl])
    y = x + torch.cat(outs, -1) @ blk.attn.proj.weight.T + blk.attn.proj.bias
    m1, m2 = blk.mlp[0], blk.mlp[2]
    hid = _ln(y, blk.ln2) @ m1.weight.T + m1.bias
    want = y + (0.5 * hid * (1 + torch.erf(hid / math.sqrt(2)))) @ m2.weight.T + m2.bias  # exact GELU
    with torch.no_grad():
        assert torch.allclose(blk(x), want, atol=1e-5)


####################################################################################################
# The big actor's running input normalisation
####################################################################################################


def test_running_norm_equals_the_statistics_of_all_batches_seen():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 2.0, size=(50, 4)), rng.normal(-3.0, 0.5, size=(30, 4))
    norm = P.RunningNorm(4)
    norm.update(torch.as_tensor(a, dtype=torch.float64))
    norm.update(torch.as_tensor(b, dtype=torch.float64))
    both = np.vstack([a, b])
    assert torch.allclose(norm.mean.double(), torch.as_tensor(both.mean(0)), atol=1e-5)
    assert torch.allclose(norm.var.double(), torch.as_tensor(both.var(0)), rtol=1e-4)
