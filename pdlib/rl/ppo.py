"""PPO with GAE and clipping, plus the paper's CNP regularization (Sec. 3.1).

Background. PPO (Schulman et al. 2017) improves a stochastic policy from batches of its own
experience by maximising a clipped surrogate objective; GAE (Schulman et al. 2016) estimates
advantages. The paper adds a Gaussian prior around a *common neighbour policy* (CNP)::

    # Eq. (CNP): L = L_RL + lambda * ||theta - theta_cnp||^2, lambda = 0.02 (paper Sec. 3.1)

and starts the actor at theta_cnp, so the penalty starts at zero and policies for nearby tasks
stay numerically close: the property the diffusion model relies on. The critic is separate, may
normalise its input, and is not part of theta.

Key equations::

    delta_t = r_t + gamma * V(s_{t+1}) * (1 - done_t) - V(s_t)
    A_t     = delta_t + gamma * lam * (1 - done_t) * A_{t+1}                 # GAE
    L_clip  = -E[min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A)]
    truncated episodes bootstrap: r_T += gamma * V(s_final)

Pseudocode: for each iteration: roll out ``horizon`` steps of ``num_envs`` characters; compute
GAE; for ``epochs`` passes over shuffled minibatches: step the actor on L_clip + CNP and the
critic on the value error (when the job has a core to spare, ``PPOConfig.overlap_critic``, the
critic's steps run on a second thread beside the actor's and on into the next rollout, whose
values are computed once the steps are done); log; checkpoint (atomic) so a killed run resumes
where it stopped.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import json
import math
import pickle
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pdlib.rl import policy as P
from pdlib.config import atomic_path, loaded_code_version, software_versions
from pdlib.sim.env import DEFAULT_HEADING, LEGACY_HEADING, EnvConfig, ImitationEnv

loaded_code_version()  # the code this process trains with: asked once, when it is loaded (config.software_versions)


####################################################################################################
# Config
####################################################################################################


@dataclass
class PPOConfig:
    """Hyper-parameters of :func:`train`. Every field: meaning, unit, typical range."""

    samples: int = 20_000_000
    """total environment steps (30-Hz control steps over all characters); 1e5 .. 1e8"""
    num_envs: int = 128
    """characters simulated in parallel; 16 .. 4096"""
    horizon: int = 32
    """control steps per character per iteration (batch = num_envs * horizon); 16 .. 256"""
    epochs: int = 5
    """passes over each batch; 1 .. 10"""
    minibatch: int = 1024
    """samples per gradient step; 256 .. 8192"""
    gamma: float = 0.95
    """discount per 30-Hz step (DeepMimic: 0.95); 0.9 .. 0.99"""
    lam: float = 0.95
    """GAE lambda; 0.9 .. 0.99"""
    clip: float = 0.2
    """PPO ratio clip epsilon; 0.1 .. 0.3"""
    lr_actor: float = 1e-4
    """Adam step size of the actor weights; 1e-5 .. 1e-3"""
    bias_lr_mult: float = 10.0
    """step-size multiplier for the output layer's bias (the mean pose): Adam moves a number
    about lr per step, so at 1e-4 the pose would need ~15k steps to cross the 1.57 rad from
    the T-pose's arms to a walk's; the weights stay at lr_actor (measured on walk: 5e-4 for
    all parameters gave an approximate KL of 0.2-0.35 and 57 % clipped ratios)"""
    lr_critic: float = 1e-3
    """Adam step size of the critic; 1e-4 .. 3e-3"""
    max_grad_norm: float = 1.0
    """gradient clipping (global L2 norm)"""
    action_std: float = 0.05
    """fixed standard deviation of the Gaussian actions, radians (paper: fixed); 0.03 .. 0.3
    (measured: with 0.1 rad of noise even the exact T-pose targets fall within 1.3 s)"""
    cnp_lambda: float = 0.02
    """weight of lambda * ||theta - theta_cnp||^2 (paper Sec. 3.1: 0.02; 0 = no CNP term)"""
    cnp_decoupled: bool = True
    """apply the CNP term's gradient 2 lambda (theta - theta_cnp) as its own plain step of size
    lr (AdamW's decoupling, Loshchilov & Hutter 2019) instead of adding it to the loss that Adam
    normalises. Through Adam, the penalty's steady gradient wins every parameter whose PPO
    gradient is noise, and each such parameter is pulled back a full lr per step whatever
    lambda is (measured on walk from the T-pose CNP, lambda 0.02: 58 % falls at 30 and at 45
    min, a plateau; lambda 0 at 10 min: see README)"""
    cnp_recentre: str = "auto"
    """shift the CNP's 28 output biases so its mean action over the new clip's reference states
    is the clip's mean pose, and anchor the CNP term there ("auto": only when the CNP was
    trained on another motion; "always"; "never"). Measured on walk from the T-pose CNP:
    without it the shoulders stayed at the T-pose (bias moved 0.03 of 1.3 rad in 8 min, also
    with lambda = 0) and 98-100 % of rollouts fell after 21 min"""
    arch: str = "compact"
    """actor size: "compact" (128-32, paper) or "big" (1024-512 with input norm, AMP)"""
    critic_hidden: tuple = (256, 128)
    """critic MLP widths (not part of theta)"""
    torch_threads: int = 1
    """torch CPU threads; 1 leaves the other cores to the MuJoCo rollout pool (measured:
    2 torch threads beside a busy core were 15x slower per update on the 2-core machine)"""
    seed: int = 0
    """seed of weights (without CNP), start frames and action noise"""
    lr_anneal: bool = False
    """decay every step size (the actor's groups and the critic's) linearly from its value to 0
    over the ``samples`` budget, as CleanRL's ``anneal_lr`` (per iteration, from the samples done,
    so a resume continues the same schedule); False = constant. Measured on walk fine-tuned to D
    over 3M samples: 23.4 % falls against 12.1 % at a constant step (docs/training-notes.md)"""
    weight_avg: float = 0.0
    """if > 0: the policy file holds an exponential moving average of the actor's weights over
    iterations, ``avg = weight_avg * avg + (1 - weight_avg) * theta`` after each update (Polyak
    averaging; the average starts at the first weights), instead of the last update's weights.
    Training itself is unchanged (it goes on from the raw weights; the checkpoint keeps both), so
    the log and the checkpoint's actor are bit for bit those of a run without it. 0 = off;
    0.9 .. 0.999 (0.99: a half-life of 69 iterations). Measured on walk fine-tuned to D: the same
    9-18 % plateau of falls as the last weights, lagging them while the run improves
    (docs/training-notes.md)"""
    critic_warmup: int = 0
    """iterations at the start of a run in which only the critic learns (the actor's steps are
    skipped; its samples still count), so that a fine-tune's first advantages come from a critic
    fitted to its CNP's returns instead of a random one; 0 = off; 5 .. 50. Measured on walk
    fine-tuned to D: 20 iterations gave 12.9-19.1 % falls at 3-5.25M samples, the plateau (docs/training-notes.md)"""
    kl_target: float | None = None
    """adaptive actor step size (as rl_games, which ASE/AMP use): divided by 1.5 when the
    approximate KL of a minibatch exceeds 2x this, multiplied by 1.5 (up to ``lr_actor``) below
    half; None = fixed (default). Measured on walk: the KL sums 28 dimensions of a 0.05-rad
    Gaussian over unnormalised inputs (falling characters reach 70 rad/s), and targets of 0.01
    and 0.05 both drove the step size to its 1e-5 floor, where nothing was learned"""
    amp_grad_penalty: float = 5.0
    """AMP reward only: gradient-penalty weight w_gp (paper Sec. 6.2 lowers it for slow motions)"""
    max_wall_s: float = float("inf")
    """stop after this many seconds of training wall time (the samples budget still applies)"""
    snapshot_every_s: float = 0.0
    """if > 0: also keep ``snapshots/<name>_<wall seconds>s.policy`` this often (for curves of
    quality against wall time); 0 = none"""
    checkpoint_every: int = 1
    """iterations between checkpoints (1: a kill loses no finished iteration but, with
    ``overlap_critic``, the last one, whose files wait for its critic steps)"""
    overlap_critic: str = "auto"
    """run the critic's minibatch steps on a second thread beside the actor's and on into the
    next rollout, where they fill the moments a core waits for the serial part of a step
    ("on", "off"; "auto": on when the rollout pool has two or more threads, i.e. the job has a
    core to spare). The rollout no longer needs the critic: its values are computed after it,
    once the steps are done, with the same calls as before, and the iteration's checkpoint is
    written then. The two networks share nothing but the batch and its shuffled order, so the
    policy, the critic, the log and the checkpoint are the same bit for bit either way (a test
    checks); only the wall time differs"""

    @property
    def batch(self) -> int:
        return self.num_envs * self.horizon


####################################################################################################
# Maths
####################################################################################################


def gae(rew: np.ndarray, value: np.ndarray, next_value: np.ndarray, done: np.ndarray, gamma: float, lam: float):
    """Advantages and returns, vectorised over envs. Shapes: (T, N); ``next_value`` (N,).

    ``done[t]`` = 1 when the episode ended at step t (terminated or truncated; a truncated
    step's reward already carries its bootstrap). Returns ``(adv, ret)`` of shape (T, N).
    """
    T = len(rew)
    adv = np.zeros_like(rew)
    last = np.zeros_like(next_value)
    for t in reversed(range(T)):
        nv = next_value if t == T - 1 else value[t + 1]
        nonterminal = 1.0 - done[t]
        delta = rew[t] + gamma * nv * nonterminal - value[t]
        last = delta + gamma * lam * nonterminal * last
        adv[t] = last
    return adv, adv + value


def recentre_output(actor: P.MLPActor, env: ImitationEnv, seed: int = 0) -> torch.Tensor:
    """Shift ``actor``'s output bias so its mean action over ``env``'s reference start states
    (one reset: a random clip frame per character) equals the clip's mean pose. Only the last
    28 numbers of theta change; returns the shift (radians)."""
    obs = torch.as_tensor(env.reset(seed=seed), dtype=torch.float32)
    with torch.no_grad():
        shift = torch.as_tensor(env.mean_pose(), dtype=torch.float32) - actor(obs).mean(0)
        actor.pi[-1].bias.add_(shift)
    return shift


def clipped_surrogate(new_logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's clipped surrogate loss (Schulman et al. 2017, Eq. 7), to minimise::

        ratio = exp(new_logp - old_logp)
        L     = -mean(min(ratio * A, clip(ratio, 1 - clip, 1 + clip) * A))

    ``new_logp``, ``old_logp``, ``adv``: (B,) log-probabilities of the taken actions under the
    policy being updated and the one that collected them, and their (normalised) advantages."""
    ratio = torch.exp(new_logp - old_logp)
    return -torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()


_LOGP_CONSTANTS: dict = {}


def gaussian_log_prob(value: torch.Tensor, mu: torch.Tensor, std: float, full_scale: bool = False) -> torch.Tensor:
    """``torch.distributions.Normal(mu, scale).log_prob(value)``, bit for bit (values and
    gradients): the same operations in the same order, without a distribution object (and its
    argument checks) per call. ``scale`` is the number ``std`` (``full_scale=False``, broadcast as
    ``Normal`` broadcasts a number) or ``torch.full_like(mu, std)`` (``True``, as
    :meth:`policy.MLPActor.dist`); the tensors that depend on it alone (``2 var``, ``log scale``)
    are made once per shape by a real ``Normal`` and kept."""
    key = (tuple(mu.shape), mu.dtype, mu.device, float(std), full_scale)
    c = _LOGP_CONSTANTS.get(key)
    if c is None:
        with torch.no_grad():
            zero = torch.zeros(mu.shape, dtype=mu.dtype, device=mu.device)
            d = torch.distributions.Normal(zero, torch.full_like(zero, std) if full_scale else float(std))
            c = _LOGP_CONSTANTS[key] = (2 * d.scale**2, d.scale.log())
    two_var, log_scale = c
    return -((value - mu) ** 2) / two_var - log_scale - math.log(math.sqrt(2 * math.pi))


def cnp_step(actor: P.MLPActor, theta_cnp: torch.Tensor, lam: float, opt: torch.optim.Optimizer) -> None:
    """The decoupled CNP step: theta <- theta - lr * 2 lambda (theta - theta_cnp), each tensor
    with its own parameter group's lr (the gradient of :func:`cnp_penalty`, outside Adam)."""
    with torch.no_grad():
        lr_of = {id(p): g["lr"] for g in opt.param_groups for p in g["params"]}
        i = 0
        for p in actor.parameters():  # theta's order (MLPActor.theta_tensor)
            n = p.numel()
            p.sub_(lr_of[id(p)] * 2.0 * lam * (p - theta_cnp[i : i + n].view_as(p)))
            i += n


def cnp_penalty(actor: P.MLPActor, theta_cnp: torch.Tensor | None, lam: float) -> torch.Tensor:
    """Eq. (CNP): lambda * ||theta - theta_cnp||^2 (paper Sec. 3.1); 0 without a CNP."""
    if theta_cnp is None or lam == 0.0:
        return torch.zeros(())
    return lam * torch.sum((actor.theta_tensor() - theta_cnp) ** 2)


class Critic(nn.Module):
    """Value function V(s): its own input normalisation; not part of the policy vector."""

    def __init__(self, obs_dim: int, hidden=(512, 256)):
        super().__init__()
        self.norm = P.RunningNorm(obs_dim)
        layers, d = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        layers.append(nn.Linear(d, 1))
        self.v = nn.Sequential(*layers)

    def forward(self, obs):
        return self.v(self.norm(obs)).squeeze(-1)


class _CriticSteps(threading.Thread):
    """The critic's Adam steps over one iteration's minibatches (``mbs``, index tensors): on
    its own thread beside the actor's steps and the next rollout (:meth:`start`, then
    :meth:`join`, which raises again what the thread raised) or inline (:meth:`steps`). torch
    releases the GIL in its kernels, so the two overlap on two cores; beside the rollout the
    thread fills the moments where MuJoCo's threads leave a core idle (the serial part of a step).
    It runs at the process's own priority: at the lowest (nice 19) it was within noise of it
    (1.02-1.03x, session 24) and starved beside other busy processes."""

    def __init__(self, critic, opt, v_in, ret, mbs, max_grad_norm, losses: list):
        super().__init__(name="pdlib-critic", daemon=True)
        self.critic, self.opt, self.v_in, self.ret, self.mbs = critic, opt, v_in, ret, mbs
        self.max_grad_norm, self.losses, self.error = max_grad_norm, losses, None

    def steps(self):
        for mb in self.mbs:
            loss_v = ((self.critic.v(self.v_in[mb]).squeeze(-1) - self.ret[mb]) ** 2).mean()  # critic(b_obs[mb])
            self.opt.zero_grad()
            loss_v.backward()
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.opt.step()
            self.losses.append(float(loss_v.detach()))

    def run(self):  # the thread
        try:
            self.steps()
        except BaseException as e:  # noqa: BLE001 -- handed to the training thread by join
            self.error = e

    def join(self, timeout=None):
        super().join(timeout)
        if self.error is not None:
            raise self.error


####################################################################################################
# Training
####################################################################################################

LOG_FIELDS = ["iteration", "samples", "wall_s", "samples_per_s", "mean_reward", "episode_len",
              "episodes", "loss_pi", "loss_v", "loss_cnp", "cnp_dist", "approx_kl", "clipfrac", "lr_actor",
              "loss_d", "d_ref", "d_pi", "diverged"]  # fmt: skip


@dataclass
class TrainState:
    iteration: int = 0
    samples: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    """CPU seconds of the training process (every thread), summed over resumes: unlike
    ``wall_s``, not inflated by a paused or shared machine"""
    log: list = field(default_factory=list)
    resumes: list = field(default_factory=list)
    """one ``{"iteration", "exact"}`` per resume: where the run was continued from a checkpoint,
    and whether it continued bit for bit (checkpoints before the environment's state was saved in
    them restart every character)"""


def _atomic_torch_save(obj, path: Path):
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _write_log(path: Path, rows: list[dict]):
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
        w.writeheader()
        w.writerows(rows)


class _LogWriter:
    """``log.csv`` kept equal to :func:`_write_log` of all rows, but written in O(new rows): the
    first write of a :func:`train` call rewrites the file atomically (on a resume that also
    repairs a file left behind, or with a torn last row, by a kill); later writes append the new
    rows with one ``write`` call. If the file's size is not what this writer left (the file was
    replaced, removed or truncated), it is rewritten in full again."""

    def __init__(self, path: Path):
        self.path, self.rows, self.size = path, None, None

    def write(self, rows: list[dict]) -> None:
        size = self.path.stat().st_size if self.path.is_file() else None
        if self.rows is None or size != self.size or len(rows) < self.rows:
            _write_log(self.path, rows)
        elif len(rows) > self.rows:
            buf = io.StringIO()
            csv.DictWriter(buf, fieldnames=LOG_FIELDS).writerows(rows[self.rows :])
            with open(self.path, "ab") as f:
                f.write(buf.getvalue().encode())
        self.rows, self.size = len(rows), self.path.stat().st_size


def _state_dict(st: TrainState) -> dict:
    """``dataclasses.asdict(st)`` without its deep copy of the log, and the log pickled here:
    ``torch.save``'s own pickler walks every row's objects in Python (36 ms of a 46 ms checkpoint
    after 1790 iterations), ``pickle.dumps`` of the same rows takes 1 ms. :func:`_load_state` reads
    both this and the older form (the rows themselves)."""
    d = {f.name: getattr(st, f.name) for f in dataclasses.fields(st)}
    d["log"] = pickle.dumps(d["log"], protocol=pickle.HIGHEST_PROTOCOL)
    return d


def _load_state(d: dict) -> TrainState:
    """The :class:`TrainState` of a checkpoint's ``state`` (either form of :func:`_state_dict`)."""
    d = dict(d)
    if isinstance(d.get("log"), bytes):
        d["log"] = pickle.loads(d["log"])
    return TrainState(**d)


PHASES = ("physics", "sensing", "obs_reward", "policy_forward", "gae", "actor_update", "critic_update",
          "log_checkpoint", "other")  # fmt: skip
"""The parts of a training run's wall time that ``timing`` reports (``pdlib bench train``)."""


def train(env_cfg: EnvConfig, cfg: PPOConfig, out_dir: str | Path, cnp: str | Path | None = None,
          resume: bool = True, progress: bool = True, meta: dict | None = None, name: str | None = None,
          timing: dict | None = None) -> Path:
    """Train an imitation policy; returns the path of ``<out_dir>/<name>.policy``.

    ``cnp`` is a policy file whose theta initialises the actor and anchors the CNP term
    (``None``: random init, no CNP term -- how the T-pose CNP itself is trained). With
    ``resume`` and a ``checkpoint.pt`` in ``out_dir``, training continues from it. A ``timing``
    dict is filled with the seconds of each of :data:`PHASES` of the training loop (they sum to
    its wall time), ``samples`` and ``cpu`` (the process's CPU seconds over the same loop, every
    thread: MuJoCo's, torch's and the critic's).
    """
    if cfg.batch % cfg.minibatch == 1:  # its advantage would be normalised by the std of one number: NaN
        raise ValueError(f"num_envs * horizon = {cfg.batch} leaves a last minibatch of 1 sample (minibatch "
                         f"{cfg.minibatch}), whose normalised advantage is NaN: change num_envs, horizon or minibatch")
    if cfg.critic_warmup < 0:
        raise ValueError(f"critic_warmup must be >= 0 iterations (0 = off), not {cfg.critic_warmup}")
    if not 0.0 <= cfg.weight_avg < 1.0:
        raise ValueError(f"weight_avg must be in [0, 1) (0 = off, 0.99 a half-life of 69 iterations), not {cfg.weight_avg}")
    if cfg.overlap_critic not in ("auto", "on", "off"):
        raise ValueError(f"overlap_critic must be 'auto', 'on' or 'off', not {cfg.overlap_critic!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = name or env_cfg.motion
    ckpt_path, log_path = out / "checkpoint.pt", out / "log.csv"
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    env_cfg = dataclasses.replace(env_cfg, num_envs=cfg.num_envs, seed=cfg.seed)
    if env_cfg.heading is None:  # a fine-tuned policy sees what its CNP saw (EnvConfig.heading)
        frame = P.load(P.resolve(cnp)).meta.get("heading", LEGACY_HEADING) if cnp is not None else DEFAULT_HEADING
        env_cfg = dataclasses.replace(env_cfg, heading=frame)
    env = ImitationEnv(env_cfg)
    obs_dim = env.obs_dim
    actor = P.make_actor(cfg.arch, obs_dim, cfg.action_std)
    theta_cnp, cnp_meta = None, None
    if cnp is not None:
        pol = P.load(P.resolve(cnp))
        if pol.actor.num_params() != actor.num_params() or pol.actor.obs_dim != obs_dim:
            raise ValueError(f"CNP {cnp} has {pol.actor.num_params()} parameters for obs {pol.actor.obs_dim}; "
                             f"this run needs {actor.num_params()} for obs {obs_dim} (same arch and reward)")  # fmt: skip
        actor.set_theta(pol.theta)
        if cfg.cnp_recentre == "always" or (cfg.cnp_recentre == "auto" and pol.motion != env_cfg.motion):
            recentre_output(actor, env)
        theta_cnp = actor.theta_tensor().detach().clone()
        cnp_meta = pol.meta.get("name", Path(str(cnp)).stem)
    else:  # from scratch: the output bias starts at the clip's mean pose, the rest is random
        with torch.no_grad():
            actor.pi[-1].bias.copy_(torch.as_tensor(env.mean_pose(), dtype=torch.float32))
    theta_avg = actor.theta_tensor().detach().clone() if cfg.weight_avg > 0 else None
    critic = Critic(obs_dim, cfg.critic_hidden)
    amp = None
    if env_cfg.reward == "amp":
        from pdlib.rl.amp import AMP, AMPConfig

        amp = AMP(list(env._refs.values()), AMPConfig(grad_penalty=cfg.amp_grad_penalty), seed=cfg.seed)
    out_bias = actor.pi[-1].bias
    others = [p for p in actor.parameters() if p is not out_bias]
    opt_pi = torch.optim.Adam([dict(params=others), dict(params=[out_bias], lr=cfg.lr_actor * cfg.bias_lr_mult)],
                              lr=cfg.lr_actor, foreach=True)  # fmt: skip
    opt_v = torch.optim.Adam(critic.parameters(), lr=cfg.lr_critic, foreach=True)
    st = TrainState()
    gen = torch.Generator().manual_seed(cfg.seed + 1)

    run_config = _run_config(env_cfg, cfg, obs_dim, cnp)
    obs = None
    if resume and ckpt_path.is_file():
        ck = torch.load(ckpt_path, weights_only=False)
        _check_resume(ck.get("run_config"), run_config, out)
        actor.load_state_dict(ck["actor"])
        critic.load_state_dict(ck["critic"])
        opt_pi.load_state_dict(ck["opt_pi"])
        opt_v.load_state_dict(ck["opt_v"])
        if cfg.kl_target is None:  # a fixed step size is this run's config (a resume may lower it)
            opt_pi.param_groups[0]["lr"], opt_pi.param_groups[1]["lr"] = cfg.lr_actor, cfg.lr_actor * cfg.bias_lr_mult
            opt_v.param_groups[0]["lr"] = cfg.lr_critic
        st = _load_state(ck["state"])
        if ck.get("theta_cnp") is not None:
            theta_cnp = ck["theta_cnp"]
        if amp is not None and ck.get("amp") is not None:
            amp.load_state_dict(ck["amp"])
        if theta_avg is not None:  # a checkpoint without an average (made with weight_avg 0): start it here
            theta_avg = ck["theta_avg"] if ck.get("theta_avg") is not None else actor.theta_tensor().detach().clone()
        exact = ck.get("env") is not None
        if exact:  # every character where it was, the generators where they were: bit for bit
            obs = env.load_state_dict(ck["env"])
            gen.set_state(ck["gen_state"])
            ep_len = np.asarray(ck["ep_len"], dtype=float).copy()
        else:  # an older checkpoint (before 2026-12-17): reseeded generators, the characters restart below
            env.rng = np.random.default_rng(ck["env_rng_seed"])
            gen.manual_seed(int(ck["gen_seed"]))
        st.resumes.append(dict(iteration=st.iteration, exact=exact))
    if obs is None:  # a new run, or an older checkpoint: every character starts afresh
        obs = env.reset(seed=cfg.seed + 7919 * st.iteration)
        ep_len = np.zeros(cfg.num_envs)
    T, N = cfg.horizon, cfg.num_envs
    buf_obs = np.zeros((T, N, obs_dim), np.float32)
    buf_act = np.zeros((T, N, P.ACT_DIM), np.float32)
    buf_logp, buf_val = np.zeros((T, N), np.float32), np.zeros((T, N), np.float32)
    buf_rew, buf_done = np.zeros((T, N), np.float32), np.zeros((T, N), np.float32)
    buf_term, buf_boot = np.zeros((T, N), bool), np.zeros((T, N), np.float32)
    buf_next = np.zeros((T, N, obs_dim), np.float32)  # the true next observation (before a reset)

    bar = None
    if progress:
        from pdlib.config import progress_bar as tqdm

        bar = tqdm(total=cfg.samples, initial=st.samples, unit="sample", unit_scale=True, desc=name, smoothing=0.1)
    log_writer = _LogWriter(log_path)
    if st.resumes:  # a kill between the checkpoint and the writes after it (below) left log.csv and the
        # policy file one iteration behind the checkpoint: write both from it now, before a budget the
        # checkpoint already meets ends the run without another iteration (and so without writing them)
        log_writer.write(st.log)
        _save_policy(out / f"{name}.policy", actor, env_cfg, cfg, st, cnp_meta, meta, theta_avg=theta_avg)
    overlap = cfg.overlap_critic == "on" or (cfg.overlap_critic == "auto" and env.cfg.nthread >= 2)
    pending, due = None, None  # the critic's steps still running beside the rollout, the checkpoint waiting for them

    def finish(job: _CriticSteps | None, d: dict | None) -> tuple[None, None]:
        """The end of the last iteration: wait for its critic steps (``job``, if they ran beside
        the rollout), complete its log row, and write what ``d`` says is due."""
        t0 = time.perf_counter()
        if job is not None:
            job.join()
            st.log[-1]["loss_v"] = round(float(np.mean(job.losses)), 6)
        t1 = time.perf_counter()
        tm["critic_update"] += t1 - t0
        if d is not None and "env" in d:
            # The checkpoint first: it holds the log too, so a kill between the writes leaves log.csv
            # one row behind (or with a torn last row: rewritten on resume), never ahead of what resumes
            _atomic_torch_save(dict(actor=actor.state_dict(), critic=critic.state_dict(), opt_pi=opt_pi.state_dict(),
                                    opt_v=opt_v.state_dict(), state=_state_dict(st), theta_cnp=theta_cnp,
                                    amp=amp.state_dict() if amp is not None else None, run_config=run_config,
                                    theta_avg=theta_avg,
                                    env_rng_seed=d["env_rng_seed"], gen_seed=d["gen_seed"],
                                    env=d["env"], gen_state=d["gen_state"], ep_len=d["ep_len"]), ckpt_path)  # fmt: skip
            log_writer.write(st.log)
            _save_policy(out / f"{name}.policy", actor, env_cfg, cfg, st, cnp_meta, meta, last=d["last"], theta_avg=theta_avg)
        if d is not None and d["snapshot"]:  # each time the wall clock passed a multiple of the interval
            (out / "snapshots").mkdir(exist_ok=True)  # (whatever files a copied or resumed run folder holds)
            _save_policy(out / "snapshots" / f"{name}_{int(st.wall_s):05d}s.policy", actor, env_cfg, cfg, st, cnp_meta, meta,
                         theta_avg=theta_avg)
        tm["log_checkpoint"] += time.perf_counter() - t1
        return None, None

    tm = dict.fromkeys(PHASES, 0.0)
    # t_loop, cpu_loop: this call's own clocks (the timing= breakdown); t_start, cpu_start: the run's,
    # counting what a resumed checkpoint had already spent (the log's wall_s, the file's cpu_s)
    t_loop, samples0, cpu_loop = time.perf_counter(), st.samples, time.process_time()
    t_start = time.perf_counter() - st.wall_s
    cpu_start = time.process_time() - st.cpu_s
    while st.samples < cfg.samples and st.wall_s < cfg.max_wall_s:
        t_iter = time.perf_counter()
        finished_len, n_diverged, boots = [], 0, []
        if cfg.lr_anneal:
            frac = 1.0 - st.samples / cfg.samples
            opt_pi.param_groups[0]["lr"] = frac * cfg.lr_actor
            opt_pi.param_groups[1]["lr"] = frac * cfg.lr_actor * cfg.bias_lr_mult
        # ---- rollout ------------------------------------------------------------------------------
        for t in range(T):
            t0 = time.perf_counter()
            o = torch.as_tensor(obs)
            with torch.no_grad():
                mu = actor(o)
                a = mu + cfg.action_std * torch.randn(mu.shape, generator=gen)
                logp = gaussian_log_prob(a, mu, cfg.action_std).sum(-1)  # Normal(mu, std).log_prob(a)
            t1 = time.perf_counter()
            tm["policy_forward"] += t1 - t0
            a_np = a.numpy()
            nobs, rew, term, trunc, info = env.step(a_np)
            tm["obs_reward"] += time.perf_counter() - t1
            buf_next[t] = nobs
            n_diverged += int(info["diverged"].sum())
            buf_boot[t] = 0.0
            if "final_ids" in info:
                ids = info["final_ids"]
                buf_next[t, ids] = info["final_obs"]
                tr = trunc[ids]
                if tr.any():  # truncated: bootstrap from the value of the last observation (below)
                    boots.append((t, ids[tr], info["final_obs"][tr]))
            done = term | trunc
            buf_obs[t], buf_act[t], buf_logp[t] = obs, a_np, logp.numpy()
            buf_rew[t], buf_done[t], buf_term[t] = rew, done, term
            ep_len += 1
            ended = np.flatnonzero(done)
            finished_len.extend(ep_len[ended].tolist())
            ep_len[ended] = 0.0
            obs = nobs
        if pending is not None:  # the last iteration's critic steps, beside this rollout; then its files
            pending, due = finish(pending, due)
        # the rollout's values, with the critic it would have used during it: one call per
        # step, of the same rows as a call inside the loop, so the same numbers bit for bit
        t0 = time.perf_counter()
        with torch.no_grad():
            for t in range(T):
                buf_val[t] = critic(torch.as_tensor(buf_obs[t])).numpy()
            for t, ids, final_obs in boots:
                buf_boot[t, ids] = cfg.gamma * critic(torch.as_tensor(final_obs)).numpy()
        tm["policy_forward"] += time.perf_counter() - t0
        amp_stats = {}
        if amp is not None:  # Eq. (AMP): the discriminator's reward for each transition
            flat_s, flat_n = buf_obs.reshape(T * N, -1), buf_next.reshape(T * N, -1)
            buf_rew[:] = amp.reward(flat_s, flat_n).reshape(T, N) * (~buf_term)
            amp_stats = amp.update(flat_s[~buf_term.reshape(-1)], flat_n[~buf_term.reshape(-1)])
        t0 = time.perf_counter()
        with torch.no_grad():
            next_v = critic(torch.as_tensor(obs)).numpy()
        adv, ret = gae(buf_rew + buf_boot, buf_val, next_v, buf_done, cfg.gamma, cfg.lam)
        tm["gae"] += time.perf_counter() - t0
        # ---- update -------------------------------------------------------------------------------
        b_obs = torch.as_tensor(buf_obs.reshape(T * N, obs_dim))
        b_act = torch.as_tensor(buf_act.reshape(T * N, -1))
        b_logp = torch.as_tensor(buf_logp.reshape(-1))
        b_adv = torch.as_tensor(adv.reshape(-1), dtype=torch.float32)
        b_ret = torch.as_tensor(ret.reshape(-1), dtype=torch.float32)
        critic.norm.update(b_obs)
        if actor.norm is not None:
            actor.norm.update(b_obs)
        # each network's input normalised once per iteration, not per minibatch: the norms are
        # elementwise and change only above, so norm(b_obs)[mb] == norm(b_obs[mb]) bit for bit
        with torch.no_grad():
            v_in = critic.norm(b_obs)
            pi_in = actor.norm(b_obs) if actor.norm is not None else b_obs
        stats = dict(loss_pi=[], loss_v=[], loss_cnp=[], approx_kl=[], clipfrac=[])
        rng = np.random.default_rng(cfg.seed + st.iteration)
        # every epoch's shuffled order first: the actor's and the critic's steps walk the same
        # minibatches, each network on its own (nothing of one enters the other's loss or step)
        order = []
        for _ in range(cfg.epochs):
            idx = np.arange(T * N) if not order else order[-1].copy()
            rng.shuffle(idx)
            order.append(idx)
        mbs = [torch.as_tensor(idx[s : s + cfg.minibatch]) for idx in order for s in range(0, T * N, cfg.minibatch)]
        if cfg.lr_anneal:  # here, not above: the last iteration's critic steps may run until the join
            opt_v.param_groups[0]["lr"] = frac * cfg.lr_critic
        critic_job = _CriticSteps(critic, opt_v, v_in, b_ret, mbs, cfg.max_grad_norm, stats["loss_v"])
        if overlap:
            critic_job.start()
        t0 = time.perf_counter()
        for mb in mbs if st.iteration >= cfg.critic_warmup else ():  # critic_warmup: the critic alone
            mu = actor.pi(pi_in[mb])  # actor(b_obs[mb])
            new_logp = gaussian_log_prob(b_act[mb], mu, actor.action_std, full_scale=True).sum(-1)  # actor.dist
            a_mb = b_adv[mb]
            a_mb = (a_mb - a_mb.mean()) / (a_mb.std() + 1e-8)
            loss_pi = clipped_surrogate(new_logp, b_logp[mb], a_mb, cfg.clip)
            with torch.set_grad_enabled(not cfg.cnp_decoupled):  # decoupled: only logged
                loss_cnp = cnp_penalty(actor, theta_cnp, cfg.cnp_lambda)  # Eq. (CNP)
            opt_pi.zero_grad()
            (loss_pi if cfg.cnp_decoupled else loss_pi + loss_cnp).backward()
            nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)
            opt_pi.step()
            if cfg.cnp_decoupled and theta_cnp is not None:
                cnp_step(actor, theta_cnp, cfg.cnp_lambda, opt_pi)
            with torch.no_grad():
                lr_ = new_logp - b_logp[mb]
                ratio = torch.exp(lr_)
                kl = float(((torch.exp(lr_) - 1) - lr_).mean())
                stats["approx_kl"].append(kl)
                stats["clipfrac"].append(float(((ratio - 1).abs() > cfg.clip).float().mean()))
            if cfg.kl_target is not None:  # adaptive step size (rl_games' "adaptive" schedule)
                for g, top in zip(opt_pi.param_groups, (cfg.lr_actor, cfg.lr_actor * cfg.bias_lr_mult)):
                    if kl > 2.0 * cfg.kl_target:
                        g["lr"] = max(g["lr"] / 1.5, 1e-6)
                    elif kl < 0.5 * cfg.kl_target:
                        g["lr"] = min(g["lr"] * 1.5, top)
            stats["loss_pi"].append(float(loss_pi.detach()))
            stats["loss_cnp"].append(float(loss_cnp.detach()))
        if theta_avg is not None:
            with torch.no_grad():
                theta_avg.mul_(cfg.weight_avg).add_(actor.theta_tensor(), alpha=1.0 - cfg.weight_avg)
        t1 = time.perf_counter()
        tm["actor_update"] += t1 - t0
        if overlap:
            pending = critic_job  # joined after the next rollout, or below if this iteration is the last
        else:
            critic_job.steps()
        tm["critic_update"] += time.perf_counter() - t1
        # ---- log and checkpoint ---------------------------------------------------------------------
        t_log = time.perf_counter()
        st.iteration += 1
        st.samples += T * N
        wall_before, st.wall_s = st.wall_s, time.perf_counter() - t_start
        st.cpu_s = time.process_time() - cpu_start
        cnp_dist = float(torch.linalg.norm(actor.theta_tensor().detach() - theta_cnp)) if theta_cnp is not None else 0.0
        row = dict(
            iteration=st.iteration, samples=st.samples, wall_s=round(st.wall_s, 2),
            samples_per_s=round(T * N / (time.perf_counter() - t_iter), 1),
            mean_reward=round(float(np.mean(buf_rew)), 5),
            episode_len=round(float(np.mean(finished_len)), 2) if finished_len else "",
            episodes=len(finished_len), diverged=n_diverged, cnp_dist=round(cnp_dist, 5),
            lr_actor=opt_pi.param_groups[0]["lr"],
            **{k: round(float(np.mean(v)), 6) for k, v in stats.items() if v and (k != "loss_v" or pending is None)},
            **{k: round(v, 5) for k, v in amp_stats.items()},
        )  # fmt: skip
        st.log.append(row)
        if bar is not None:
            bar.update(T * N)
            bar.set_postfix(rew=row["mean_reward"], ep_len=row["episode_len"], refresh=False)
        ends = st.samples >= cfg.samples or st.wall_s >= cfg.max_wall_s  # this iteration is the run's last
        # What the files need of the environment and the generators is taken now, before the next
        # rollout moves them; the networks, optimizers and log do not change before the next
        # update, so the files wait for the critic's steps where those still run.
        # The two seeds are what an older checkpoint resumed from; they are still drawn (and
        # kept), so that a run that is never interrupted gives the same policy as before.
        due = dict(last=ends, snapshot=cfg.snapshot_every_s > 0
                   and st.wall_s // cfg.snapshot_every_s > wall_before // cfg.snapshot_every_s)  # fmt: skip
        if st.iteration % cfg.checkpoint_every == 0 or ends:
            due.update(env_rng_seed=int(env.rng.integers(2**62)), gen_seed=int(torch.randint(2**62, (1,), generator=gen)),
                       env=env.state_dict(), gen_state=gen.get_state(), ep_len=ep_len.copy())  # fmt: skip
        tm["log_checkpoint"] += time.perf_counter() - t_log
        if pending is None or ends:
            pending, due = finish(pending, due)
    if bar is not None:
        bar.close()
    if timing is not None:
        tm["physics"], tm["sensing"] = env.seconds_physics, env.seconds_sensing
        tm["obs_reward"] -= env.seconds_physics + env.seconds_sensing  # env.step's own Python and numpy
        total = time.perf_counter() - t_loop
        tm["other"] = total - sum(v for k, v in tm.items() if k != "other")
        timing.update({k: round(v, 3) for k, v in tm.items()}, total=round(total, 3), samples=st.samples - samples0,
                      cpu=round(time.process_time() - cpu_loop, 3))
    env.close()
    return out / f"{name}.policy"


def _run_config(env_cfg: EnvConfig, cfg: PPOConfig, obs_dim: int, cnp) -> dict:
    """What a run folder's checkpoint was made for: a resume must train the same thing."""
    m = env_cfg.to_meta()
    cnp_sha = P.file_sha256(P.resolve(cnp)) if cnp is not None else None
    return dict(motion=m["motion"], morphology=m["morphology"], terrain=m["terrain"], arch=cfg.arch, reward=m["reward"],
                pose_reward=m["pose_reward"], obs_dim=obs_dim, cnp_sha256=cnp_sha, seed=cfg.seed,
                heading=m["heading"])  # fmt: skip


def _check_resume(saved: dict | None, now: dict, out: Path) -> None:
    """Refuse to resume a run folder's checkpoint made for another motion, body, terrain,
    architecture, reward, CNP or seed, naming what differs."""
    if saved is None:  # a checkpoint from before run configs were recorded: nothing to compare
        return
    diff = [k for k in now if k in saved and saved[k] != now[k]]
    if diff:
        what = "; ".join(f"{k}: checkpoint {_brief(saved[k])}, now {_brief(now[k])}" for k in diff)
        raise ValueError(f"{out} holds a checkpoint of another run ({what}): use another --out, or --restart to "
                         "start this folder over")  # fmt: skip


def _brief(v) -> str:
    t = json.dumps(v) if not isinstance(v, str) else v
    return t if len(t) <= 40 else t[:37] + "..."


def _save_policy(path, actor, env_cfg: EnvConfig, cfg: PPOConfig, st: TrainState, cnp_name, extra,
                 last: bool = False, theta_avg: torch.Tensor | None = None):
    """Write the policy file as training stands (with ``theta_avg``, the averaged weights of
    ``PPOConfig.weight_avg`` in place of the actor's). It is rewritten every iteration, so its
    ``made_with`` (two git calls, about 18 ms) is asked at most once a minute, and afresh for the
    ``last`` write of a run."""
    if theta_avg is not None:
        actor = copy.deepcopy(actor).set_theta(theta_avg.numpy())
    meta = dict(
        name=Path(path).stem, **env_cfg.to_meta(),  # the environment, read back by EnvConfig.from_meta
        cnp=cnp_name, cnp_lambda=cfg.cnp_lambda if cnp_name else 0.0,
        seed=cfg.seed, samples=st.samples, iterations=st.iteration, wall_s=round(st.wall_s, 1),
        cpu_s=round(st.cpu_s, 1), resumes=list(st.resumes),
        ppo={k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()},
        last_log=st.log[-1] if st.log else {}, made_with=software_versions(max_age_s=0.0 if last else 60.0),
    )  # fmt: skip
    meta.update(extra or {})
    P.save(path, actor, meta)


def load_log(path: str | Path) -> list[dict]:
    """Rows of a training ``log.csv`` as dicts of floats."""
    with open(path) as f:
        return [{k: (float(v) if v not in ("", None) else float("nan")) for k, v in r.items()} for r in csv.DictReader(f)]


