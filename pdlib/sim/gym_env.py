"""The imitation environment behind Gymnasium's interfaces, for RL libraries written elsewhere.

Two classes over :class:`pdlib.sim.env.ImitationEnv` (which they wrap, unchanged):

* :class:`ImitationGymEnv`, a ``gymnasium.Env`` of one character, registered as
  ``pdlib/Imitation-v0`` when this module is imported::

      import gymnasium
      import pdlib.sim.gym_env  # registers pdlib/Imitation-v0

      env = gymnasium.make("pdlib/Imitation-v0", motion="walk", morph="A", terrain="flat")
      envs = gymnasium.make_vec("pdlib/Imitation-v0", num_envs=64, motion="walk")  # ImitationVecEnv

  Single-environment semantics: after ``terminated`` or ``truncated`` the caller calls
  ``reset()``; the batched environment underneath restarts a finished character at once, so the
  step that ends an episode returns that episode's last observation, not the restart.
* :class:`ImitationVecEnv`, a ``gymnasium.vector.VectorEnv`` of N characters simulated together,
  with ``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP``: a row that finishes returns the
  *next* episode's first observation, and its last one is in ``info["final_obs"]`` (an object
  array of length ``num_envs``, ``info["_final_obs"]`` the bool mask), its last step's info in
  ``info["final_info"]`` / ``info["_final_info"]``, as ``gymnasium.vector.SyncVectorEnv`` does.

Observation: ``Box(-inf, inf, (D,), float32)``, D = 225 for the tracking reward (223 for
``reward="amp"``), see :mod:`pdlib.sim.env`. Action: 28 PD targets in radians, ``Box`` with the
actuators' ``ctrlrange`` (+-6.2832 rad, about +-2 pi; MuJoCo clamps to it). Episodes end on a fall
(``terminated``) and are truncated by the environment itself at ``episode_seconds`` (or at the end
of a non-looping clip), so the registration sets no ``max_episode_steps`` (no second time limit).

Seeding follows Gymnasium: ``reset(seed=s)`` seeds ``np_random``, which also draws the start
frames (and start noise) of the environment underneath; ``reset()`` continues that generator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.utils import seeding
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as _e:  # pragma: no cover - exercised only without gymnasium
    raise ImportError(f"pdlib.sim.gym_env needs gymnasium>=1.0 ({_e}): pip install 'gymnasium>=1.0'") from None

from pdlib.sim.env import CONTROL_HZ, EnvConfig, ImitationEnv

ENV_ID = "pdlib/Imitation-v0"
_FINAL_KEYS = ("final_obs", "final_ids", "episode_steps")  # ImitationEnv's bookkeeping of finished rows


def observation_space(obs_dim: int) -> spaces.Box:
    """``Box(-inf, inf, (obs_dim,), float32)``: one character's observation."""
    return spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)


def action_space(model) -> spaces.Box:
    """One character's action space: a ``float32`` Box with the actuators' ``ctrlrange`` of a
    MuJoCo ``model`` (unbounded for an actuator without ``ctrllimited``)."""
    rng = np.asarray(model.actuator_ctrlrange, dtype=np.float64)
    lim = np.asarray(model.actuator_ctrllimited, dtype=bool)
    low = np.where(lim, rng[:, 0], -np.inf).astype(np.float32)
    high = np.where(lim, rng[:, 1], np.inf).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def _config(cfg: EnvConfig | None, kw: dict) -> EnvConfig:
    if cfg is not None and kw:
        raise TypeError(f"pass an EnvConfig or keyword arguments, not both (got {sorted(kw)})")
    return cfg if cfg is not None else EnvConfig(**kw)


####################################################################################################
# One character: gymnasium.Env
####################################################################################################


class ImitationGymEnv(gymnasium.Env):
    """One character imitating a clip, as a ``gymnasium.Env`` (see the module docstring).

    ``motion``, ``morph``, ``terrain``, ``episode_seconds`` as :class:`pdlib.sim.env.EnvConfig`;
    ``seed`` seeds ``np_random`` before the first ``reset`` (``None``: Gymnasium's default, from
    entropy); ``nthread`` threads of MuJoCo's rollout pool (1: one character needs no more);
    any other :class:`~pdlib.sim.env.EnvConfig` field (``reward``, ``init_noise``, ...) by keyword.
    ``render_mode="rgb_array"``: ``render()`` returns an (H, W, 3) uint8 frame of the current
    state through :mod:`pdlib.sim.render` (MuJoCo's renderer, or its matplotlib skeleton without
    OpenGL).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(CONTROL_HZ)}

    def __init__(self, motion: str = "walk", morph="A", terrain="flat", *, seed: int | None = None,
                 nthread: int = 1, episode_seconds: float = 10.0, render_mode: str | None = None,
                 **config: Any):  # fmt: skip
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if "num_envs" in config:
            raise TypeError("ImitationGymEnv is one character; use ImitationVecEnv for num_envs > 1")
        cfg = EnvConfig(motion=motion, morph=morph, terrain=terrain, num_envs=1, nthread=nthread,
                        episode_seconds=episode_seconds, seed=0 if seed is None else seed, **config)  # fmt: skip
        self.env = ImitationEnv(cfg)
        self.render_mode = render_mode
        self.observation_space = observation_space(self.env.obs_dim)
        self.action_space = action_space(self.env.models[0])
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._needs_reset = True
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """``(obs (D,) float32, info {})``; ``options`` are accepted and ignored."""
        super().reset(seed=seed)
        self.env.rng = self.np_random  # one generator: start frames follow Gymnasium's seeding
        obs = self.env.reset()[0]
        self._needs_reset = False
        return obs, {}

    def step(self, action):
        """``(obs, reward float, terminated bool, truncated bool, info)``. ``info`` holds the
        environment's per-step flags for this character (``diverged``, ``low``, ``touched``, ...;
        see :meth:`pdlib.sim.env.ImitationEnv.step`) and, at the end of an episode, ``episode_steps``."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step(), and again after an episode ends (terminated or truncated)")
        act = np.asarray(action, dtype=np.float64).reshape(1, -1)
        obs, rew, term, trunc, raw = self.env.step(act)
        terminated, truncated = bool(term[0]), bool(trunc[0])
        info = {k: _item(v[0]) for k, v in raw.items() if k not in _FINAL_KEYS}
        if terminated or truncated:
            # the batched env already restarted this character: report the episode's last
            # observation, and wait for the caller's reset()
            obs = raw["final_obs"]  # (1, D): the one row that finished
            info["episode_steps"] = int(raw["episode_steps"][0])
            self._needs_reset = True
        return obs[0], float(rew[0]), terminated, truncated, info

    def render(self):
        """An (H, W, 3) uint8 frame of the character now (``render_mode="rgb_array"``), else None.

        After the step that ends an episode the character underneath has already restarted, so
        that frame shows the next start state."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() was called with render_mode=None; pass render_mode='rgb_array' to make()")
            return None
        import mujoco

        from pdlib.sim import render as R

        model = self.env.models[0]
        if self._renderer is None:
            self._renderer = R.make_renderer(model)
            self._data = mujoco.MjData(model)
        qpos, qvel = self.env.sim_state()
        self._data.qpos[:], self._data.qvel[:] = qpos[0], qvel[0]
        mujoco.mj_forward(model, self._data)
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
        return self._renderer.render(self._data, cam if cam >= 0 else None)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "env", None) is not None:
            self.env.close()
            self.env = None


def _item(v):
    """A numpy scalar as a Python one; arrays (e.g. ``touched``, one flag per body) stay arrays."""
    v = np.asarray(v)
    return v.item() if v.ndim == 0 else v.copy()


####################################################################################################
# N characters: gymnasium.vector.VectorEnv
####################################################################################################


class ImitationVecEnv(VectorEnv):
    """N characters simulated together, as a ``gymnasium.vector.VectorEnv`` with same-step
    autoreset (see the module docstring). ``ImitationVecEnv(cfg)`` or
    ``ImitationVecEnv(motion=..., num_envs=..., ...)`` with :class:`~pdlib.sim.env.EnvConfig` fields;
    ``self.env`` is the :class:`~pdlib.sim.env.ImitationEnv` underneath.

    ``reset(seed)``: one generator draws every row's start frame, so ``seed`` is an int (or a list
    of ints, hashed into one seed). ``info`` of ``step``: the per-row flags of
    :meth:`pdlib.sim.env.ImitationEnv.step` (``diverged``, ``low``, ...), each with its ``_key`` mask
    (False for rows that just restarted, whose last step's flags are in ``final_info``).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": [], "render_fps": int(CONTROL_HZ)}

    def __init__(self, cfg: EnvConfig | None = None, **kw: Any):
        cfg = _config(cfg, kw)
        self.env = ImitationEnv(cfg)
        self.num_envs = cfg.num_envs
        self.single_observation_space = observation_space(self.env.obs_dim)
        self.single_action_space = action_space(self.env.models[0])
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = dict(type(self).metadata)
        self.render_mode = None
        self._np_random, self._np_random_seed = seeding.np_random(cfg.seed)
        self.env.rng = self._np_random

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """``(obs (N, D) float32, info {})``: every row starts a new episode. ``options`` are
        accepted and ignored (no partial reset: with same-step autoreset none is needed)."""
        if isinstance(seed, (list, tuple, np.ndarray)):
            self.np_random = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(s) for s in seed])))
        else:
            super().reset(seed=seed)
        self.env.rng = self.np_random
        return self.env.reset(), {}

    def step(self, actions):
        """``(obs (N, D), rewards (N,) float64, terminations (N,), truncations (N,), info)``."""
        obs, rew, term, trunc, raw = self.env.step(np.asarray(actions))
        done = term | trunc
        info: dict[str, Any] = {}
        rows = {k: np.asarray(v) for k, v in raw.items() if k not in _FINAL_KEYS}
        if not done.all():
            for k, v in rows.items():
                info[k], info[f"_{k}"] = _masked(v, ~done), ~done
        if done.any():
            ids = raw["final_ids"]
            final_obs = np.full(self.num_envs, None, dtype=object)
            for j, i in enumerate(ids):
                final_obs[i] = raw["final_obs"][j]
            final_info: dict[str, Any] = {}
            for k, v in rows.items():
                final_info[k], final_info[f"_{k}"] = _masked(v, done), done.copy()
            steps = np.zeros(self.num_envs, dtype=np.int64)
            steps[ids] = raw["episode_steps"]
            final_info["episode_steps"], final_info["_episode_steps"] = steps, done.copy()
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            info["final_info"], info["_final_info"] = final_info, done.copy()
        return obs, rew.astype(np.float64), term, trunc, info

    def close_extras(self, **kwargs: Any):
        if self.env is not None:
            self.env.close()
            self.env = None


def _masked(v: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A copy of the per-row array ``v`` with the rows outside ``mask`` zeroed (as Gymnasium's
    info arrays hold zeros where their ``_key`` mask is False)."""
    out = v.copy()
    out[~mask] = 0
    return out


####################################################################################################
# Registration
####################################################################################################


def register() -> None:
    """Register ``pdlib/Imitation-v0`` (:class:`ImitationGymEnv`; keyword arguments ``motion``,
    ``morph``, ``terrain``, ...). Called on ``import pdlib.sim.gym_env``; calling it again is a no-op."""
    if ENV_ID in gymnasium.registry:
        return
    # no max_episode_steps: the environment truncates itself at episode_seconds (a TimeLimit
    # wrapper with a fixed count would disagree with any other episode_seconds)
    # gymnasium.make_vec(ENV_ID, num_envs=N) builds ImitationVecEnv (one batched simulation), not
    # N single environments in a SyncVectorEnv
    gymnasium.register(id=ENV_ID, entry_point="pdlib.sim.gym_env:ImitationGymEnv",
                       vector_entry_point="pdlib.sim.gym_env:ImitationVecEnv", nondeterministic=False,
                       kwargs={"motion": "walk", "morph": "A", "terrain": "flat"})  # fmt: skip


register()
