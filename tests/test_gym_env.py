"""The Gymnasium interface (pdlib.sim.gym_env): Gymnasium's and Stable-Baselines3's env checkers,
spaces from the actuators, the vector env's same-step autoreset, and two RL loops nobody here
wrote (SB3's PPO, a CleanRL-style PPO rollout) running on it unchanged."""

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", minversion="1.0", reason="pip install 'gymnasium>=1.0'")

from gymnasium.vector import AutoresetMode, VectorEnv  # noqa: E402

from pdlib.sim.env import EnvConfig, ImitationEnv  # noqa: E402
from pdlib.sim.gym_env import ENV_ID, ImitationGymEnv, ImitationVecEnv  # noqa: E402

# warnings the checkers give by design: the observation is unbounded, and the action space is
# the actuators' ctrlrange (+-6.2832 rad), not the [-1, 1] box they recommend
EXPECTED = ("symmetric and normalized", "minimum value is -infinity", "maximum value is infinity",
            "different from the unwrapped version",  # check_env on gymnasium.make's wrappers
            "skeleton fallback")  # pdlib.sim.render without OpenGL  # fmt: skip


def _unexpected(record) -> list[str]:
    return [str(w.message) for w in record if not any(e in str(w.message) for e in EXPECTED)]


def _actions(mean_pose) -> np.ndarray:
    """(3, 28): row 0 holds the mean pose, row 1 zero targets, row 2 flails (falls at step 20)."""
    wild = np.full(28, 2.0)
    wild[::2] = -2.0
    return np.stack([mean_pose, np.zeros(28), wild])


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, motion="walk", morph="A", terrain="flat")
    assert isinstance(env.unwrapped, ImitationGymEnv) and env.spec.max_episode_steps is None
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # also makes it with render_mode="rgb_array" and renders
        check_env(env)
    assert _unexpected(record) == []
    env.close()


def test_spaces_match_actuators():
    env = ImitationGymEnv(motion="tpose")
    rng = env.env.models[0].actuator_ctrlrange
    assert env.action_space.dtype == np.float32 and env.action_space.shape == (28,)
    assert np.allclose(env.action_space.low, rng[:, 0]) and np.allclose(env.action_space.high, rng[:, 1])
    assert env.action_space.high.min() > 6.28  # the actuators accept about +-2 pi, not +-pi
    assert env.observation_space == gymnasium.spaces.Box(-np.inf, np.inf, (225,), np.float32)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and info == {}
    venv = ImitationVecEnv(motion="tpose", num_envs=3, nthread=1)
    assert venv.single_action_space == env.action_space
    assert venv.single_observation_space == env.observation_space
    assert venv.action_space.shape == (3, 28) and venv.observation_space.shape == (3, 225)
    assert np.allclose(venv.action_space.low[2], rng[:, 0])
    assert ImitationGymEnv(motion="tpose", reward="amp").observation_space.shape == (223,)
    env.close()
    venv.close()


def test_vector_env_api():
    venv = ImitationVecEnv(motion="tpose", num_envs=2, nthread=1)
    assert isinstance(venv, VectorEnv) and venv.num_envs == 2
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=0)
    assert obs.shape == (2, 225) and obs.dtype == np.float32 and info == {}
    obs, rew, term, trunc, info = venv.step(np.zeros((2, 28)))
    assert rew.shape == (2,) and term.dtype == bool and trunc.dtype == bool
    assert info["diverged"].shape == (2,) and info["_diverged"].all() and "final_obs" not in info
    venv.close()
    assert venv.closed
    venv.close()  # closing twice is allowed
    made = gymnasium.make_vec(ENV_ID, num_envs=2, motion="tpose", nthread=1)  # the vector entry point
    assert isinstance(made, ImitationVecEnv) and made.reset(seed=0)[0].shape == (2, 225)
    made.close()


def test_vector_env_same_step_autoreset():
    """A finished row returns the next episode's first observation; its last one is in
    ``final_obs`` (object array, ``_final_obs`` mask), exactly what ImitationEnv reported; rows
    still running have the mask False and None there."""
    cfg = dict(motion="tpose", num_envs=3, nthread=1, episode_seconds=1.0)
    venv = ImitationVecEnv(**cfg)
    ref = ImitationEnv(EnvConfig(**cfg))
    obs, _ = venv.reset(seed=3)
    assert np.array_equal(obs, ref.reset(seed=3))  # Gymnasium's seeding gives the same starts
    act = _actions(venv.env.mean_pose())
    seen_term = seen_trunc = False
    for t in range(30):
        obs, rew, term, trunc, info = venv.step(act)
        r_obs, r_rew, r_term, r_trunc, r_info = ref.step(act)
        assert np.array_equal(obs, r_obs) and np.allclose(rew, r_rew)
        assert np.array_equal(term, r_term) and np.array_equal(trunc, r_trunc)
        done = term | trunc
        if not done.any():
            assert "final_obs" not in info and "_final_obs" not in info
            continue
        assert np.array_equal(info["_final_obs"], done) and np.array_equal(info["_final_info"], done)
        assert info["final_obs"].dtype == object and info["final_obs"].shape == (3,)
        for j, i in enumerate(r_info["final_ids"]):
            assert np.array_equal(info["final_obs"][i], r_info["final_obs"][j])
            assert info["final_info"]["episode_steps"][i] == r_info["episode_steps"][j]
            assert not np.array_equal(info["final_obs"][i], obs[i])  # obs is the new episode's
        assert all(info["final_obs"][i] is None for i in np.flatnonzero(~done))
        assert np.array_equal(info["final_info"]["_diverged"], done)
        if "_low" in info:
            assert np.array_equal(info["_low"], ~done)
        seen_term |= bool(term.any() and not done.all())
        seen_trunc |= bool(trunc.any())
    assert seen_term and seen_trunc  # row 2 fell at step 20, the others were truncated at 30
    venv.close()
    ref.close()


def test_single_env_returns_final_obs_and_waits_for_reset():
    """Single-env semantics: the step that ends an episode returns its last observation (not the
    auto-reset underneath) and the env must be reset before it steps again; seeded runs repeat."""
    runs = []
    for _ in range(2):
        env = ImitationGymEnv(motion="tpose", episode_seconds=1.0)
        ref = ImitationEnv(EnvConfig(motion="tpose", num_envs=1, nthread=1, episode_seconds=1.0))
        obs, _ = env.reset(seed=5)
        assert np.array_equal(obs, ref.reset(seed=5)[0])
        wild = _actions(env.env.mean_pose())[2]
        traj = [obs]
        for t in range(30):
            obs, rew, term, trunc, info = env.step(wild)
            r_obs, r_rew, r_term, r_trunc, r_info = ref.step(wild[None])
            assert isinstance(rew, float) and type(term) is bool and type(trunc) is bool
            assert isinstance(info["diverged"], bool) and rew == pytest.approx(float(r_rew[0]))
            traj.append(obs)
            if term or trunc:
                break
        assert term and not trunc and info["episode_steps"] == t + 1 == 20
        assert np.array_equal(obs, r_info["final_obs"][0]) and not np.array_equal(obs, r_obs[0])
        with pytest.raises(RuntimeError, match="reset"):
            env.step(wild)
        obs, _ = env.reset()
        assert obs in env.observation_space
        runs.append(np.stack(traj))
        env.close()
        ref.close()
    assert np.array_equal(runs[0], runs[1])


@pytest.fixture
def one_torch_thread():
    torch = pytest.importorskip("torch")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield torch
    torch.set_num_threads(n)


def test_sb3_ppo_trains_on_registered_env(one_torch_thread):
    sb3 = pytest.importorskip("stable_baselines3", minversion="2.3", reason="pip install 'stable-baselines3>=2.3'")
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.make(ENV_ID, motion="tpose", episode_seconds=2.0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env)
    assert _unexpected(record) == []
    model = sb3.PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=1, seed=0, device="cpu", verbose=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048 and len(model.ep_info_buffer) > 0  # whole episodes seen
    assert all(0 < ep["l"] <= 60 for ep in model.ep_info_buffer)
    after = list(model.policy.parameters())
    assert all(one_torch_thread.isfinite(p).all() for p in after)
    assert any(not one_torch_thread.equal(a, b) for a, b in zip(before, after))
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action in env.action_space
    env.close()


def test_cleanrl_style_loop_on_vector_env(one_torch_thread):
    """The rollout half of CleanRL's ppo_continuous_action, written against the Gymnasium 1.x
    vector API: RecordEpisodeStatistics, sampled actions, final_obs bootstrapping, GAE."""
    torch = one_torch_thread
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    num_envs, num_steps, gamma, lam = 4, 100, 0.99, 0.95
    envs = RecordEpisodeStatistics(ImitationVecEnv(motion="tpose", num_envs=num_envs, nthread=1, episode_seconds=1.0))
    obs_dim = envs.single_observation_space.shape[0]
    act_dim = envs.single_action_space.shape[0]
    torch.manual_seed(0)
    actor = torch.nn.Sequential(torch.nn.Linear(obs_dim, 32), torch.nn.Tanh(), torch.nn.Linear(32, act_dim))
    critic = torch.nn.Sequential(torch.nn.Linear(obs_dim, 32), torch.nn.Tanh(), torch.nn.Linear(32, 1))
    log_std = torch.nn.Parameter(torch.full((act_dim,), -0.5))
    low, high = envs.single_action_space.low, envs.single_action_space.high

    obs_buf = torch.zeros(num_steps, num_envs, obs_dim)
    logp_buf, rew_buf, val_buf = (torch.zeros(num_steps, num_envs) for _ in range(3))
    done_buf = torch.zeros(num_steps, num_envs)
    obs, _ = envs.reset(seed=1)
    episodes = []
    for step in range(num_steps):
        o = torch.as_tensor(obs)
        with torch.no_grad():
            dist = torch.distributions.Normal(actor(o), log_std.exp())
            a = dist.sample()
            obs_buf[step], logp_buf[step], val_buf[step] = o, dist.log_prob(a).sum(-1), critic(o)[:, 0]
        obs, rew, term, trunc, info = envs.step(np.clip(a.numpy(), low, high))
        rew = torch.as_tensor(rew, dtype=torch.float32)
        if "_final_obs" in info:  # bootstrap truncated episodes from their last observation
            for i in np.flatnonzero(info["_final_obs"] & trunc):
                with torch.no_grad():
                    rew[i] += gamma * critic(torch.as_tensor(info["final_obs"][i]))[0]
        if "_episode" in info:
            episodes += [(info["episode"]["r"][i], info["episode"]["l"][i]) for i in np.flatnonzero(info["_episode"])]
        rew_buf[step], done_buf[step] = rew, torch.as_tensor(term | trunc, dtype=torch.float32)
    with torch.no_grad():
        next_val = critic(torch.as_tensor(obs))[:, 0]
    adv = torch.zeros_like(rew_buf)
    last = torch.zeros(num_envs)
    for t in reversed(range(num_steps)):
        nv = next_val if t == num_steps - 1 else val_buf[t + 1]
        nonterm = 1.0 - done_buf[t]
        delta = rew_buf[t] + gamma * nv * nonterm - val_buf[t]
        last = delta + gamma * lam * nonterm * last
        adv[t] = last
    returns = adv + val_buf
    assert torch.isfinite(returns).all()
    # one PPO-style gradient step on the batch
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters(), log_std], lr=1e-3)
    b_obs = obs_buf.reshape(-1, obs_dim)
    dist = torch.distributions.Normal(actor(b_obs), log_std.exp())
    pg_loss = -(adv.reshape(-1) * dist.log_prob(dist.sample()).sum(-1)).mean()
    loss = pg_loss + ((critic(b_obs)[:, 0] - returns.reshape(-1)) ** 2).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    assert torch.isfinite(loss)
    # 100 steps of 30-step (1 s) episodes: every row finished some, each within the time limit
    assert len(episodes) >= num_envs and all(1 <= n <= 30 and 0 <= r <= n for r, n in episodes)
    envs.close()
