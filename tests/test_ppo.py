import dataclasses
import os
import pickle
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from pdlib.rl import policy as P
from pdlib.rl import ppo
from pdlib.sim.env import EnvConfig


def gae_reference(rew, value, next_value, done, gamma, lam):
    """A plain loop, one environment at a time (CleanRL's form)."""
    T, N = rew.shape
    adv = np.zeros((T, N))
    for n in range(N):
        last = 0.0
        for t in reversed(range(T)):
            nv = next_value[n] if t == T - 1 else value[t + 1, n]
            nonterminal = 1.0 - done[t, n]
            delta = rew[t, n] + gamma * nv * nonterminal - value[t, n]
            last = delta + gamma * lam * nonterminal * last
            adv[t, n] = last
    return adv, adv + value


def test_gae_equals_reference_loop(rng):
    T, N = 17, 5
    rew, value, nv = rng.normal(size=(T, N)), rng.normal(size=(T, N)), rng.normal(size=N)
    done = (rng.random((T, N)) < 0.2).astype(float)
    adv, ret = ppo.gae(rew, value, nv, done, 0.95, 0.9)
    adv_r, ret_r = gae_reference(rew, value, nv, done, 0.95, 0.9)
    assert np.allclose(adv, adv_r, atol=1e-12) and np.allclose(ret, ret_r, atol=1e-12)
    # no discounting, lam = 1, no dones: the advantage is the plain sum of rewards minus V
    adv1, _ = ppo.gae(rew, value, np.zeros(N), np.zeros((T, N)), 1.0, 1.0)
    assert np.allclose(adv1[0], rew.sum(0) - value[0])


@pytest.mark.parametrize("shape", [(128, 28), (1024, 28), (200, 28), (7, 3)])
@pytest.mark.parametrize("full_scale", [False, True])
def test_gaussian_log_prob_is_normal_log_prob_bit_for_bit(shape, full_scale):
    g = torch.Generator().manual_seed(shape[0])
    mu = (torch.randn(shape, generator=g) * 2).requires_grad_()
    a = mu.detach() + 0.05 * torch.randn(shape, generator=g)
    w = torch.randn(shape[0], generator=g)
    scale = torch.full_like(mu, 0.05) if full_scale else 0.05
    ref = torch.distributions.Normal(mu, scale).log_prob(a).sum(-1)
    (gr,) = torch.autograd.grad((ref * w).sum(), mu)
    for _ in range(2):  # the second call takes the cached constants
        new = ppo.gaussian_log_prob(a, mu, 0.05, full_scale=full_scale).sum(-1)
        (gn,) = torch.autograd.grad((new * w).sum(), mu)
        assert torch.equal(new, ref) and torch.equal(gn, gr)


def test_cnp_gradient_closed_form():
    actor = P.CompactActor(223)
    theta_cnp = torch.as_tensor(actor.get_theta()) + 0.1 * torch.randn(actor.num_params())
    lam = 0.02
    loss = ppo.cnp_penalty(actor, theta_cnp, lam)
    loss.backward()
    grad = torch.cat([p.grad.reshape(-1) for p in actor.parameters()])
    expect = 2 * lam * (actor.theta_tensor().detach() - theta_cnp)
    assert torch.allclose(grad, expect, atol=1e-7)
    with torch.no_grad():
        assert float(loss) == pytest.approx(lam * float(((actor.theta_tensor() - theta_cnp) ** 2).sum()), rel=1e-5)


def test_decoupled_cnp_step_is_the_penalty_gradient_times_each_groups_lr():
    actor = P.CompactActor(223)
    theta_cnp = torch.as_tensor(actor.get_theta()) + 0.1 * torch.randn(actor.num_params())
    bias = actor.pi[-1].bias
    opt = torch.optim.Adam([dict(params=[p for p in actor.parameters() if p is not bias]), dict(params=[bias], lr=1e-2)], lr=1e-3)
    before = actor.theta_tensor().detach().clone()
    actor.zero_grad()
    ppo.cnp_penalty(actor, theta_cnp, 0.02).backward()
    grad = torch.cat([p.grad.reshape(-1) for p in actor.parameters()])
    ppo.cnp_step(actor, theta_cnp, 0.02, opt)
    lr = torch.full_like(before, 1e-3)
    lr[-28:] = 1e-2  # the output bias is theta's last 28 numbers
    assert torch.allclose(actor.theta_tensor().detach(), before - lr * grad, atol=1e-7)


def test_recentre_output_moves_only_the_output_bias_to_the_mean_pose():
    from pdlib.sim.env import ImitationEnv

    env = ImitationEnv(EnvConfig(motion="walk", num_envs=8, nthread=1))
    actor = P.CompactActor(env.obs_dim)
    before = actor.get_theta()
    ppo.recentre_output(actor, env, seed=3)
    after = actor.get_theta()
    assert np.array_equal(before[:-28], after[:-28]) and not np.allclose(before[-28:], after[-28:])
    obs = torch.as_tensor(env.reset(seed=3), dtype=torch.float32)
    with torch.no_grad():
        mean_action = actor(obs).mean(0).numpy()
    mean_pose = env.mean_pose()
    assert np.allclose(mean_action, mean_pose, atol=1e-5)
    env.close()


def test_cnp_recentre_auto_only_for_another_motion(tmp_path):
    """From a CNP of another motion the actor and the CNP anchor start re-centred; from one of
    the same motion (a caricature fine-tune) theta starts exactly at the file's theta."""
    env_cfg = EnvConfig(motion="walk", episode_seconds=1.0)
    first = ppo.train(EnvConfig(motion="tpose", episode_seconds=1.0), tiny_cfg(samples=8 * 16), tmp_path / "tp", progress=False)
    for cnp, same in ((first, False), (None, True)):
        if cnp is None:  # a walk CNP for a walk run
            cnp = ppo.train(env_cfg, tiny_cfg(samples=8 * 16), tmp_path / "w0", progress=False)
        out = ppo.train(env_cfg, tiny_cfg(samples=8 * 16, lr_actor=0.0, bias_lr_mult=0.0), tmp_path / f"ft{same}",
                        cnp=cnp, progress=False)  # fmt: skip
        start, theta_cnp = P.load(out).theta, P.load(cnp).theta
        assert np.array_equal(start[:-28], theta_cnp[:-28])
        assert np.array_equal(start[-28:], theta_cnp[-28:]) == same


def tiny_cfg(**kw):
    return ppo.PPOConfig(**{**dict(samples=2 * 8 * 16, num_envs=8, horizon=16, epochs=2, minibatch=64), **kw})


def test_two_iteration_smoke(tmp_path):
    path = ppo.train(EnvConfig(motion="tpose"), tiny_cfg(), tmp_path / "tp", progress=False)
    pol = P.load(path, expect={"motion": "tpose"})
    log = ppo.load_log(tmp_path / "tp" / "log.csv")
    assert [r["iteration"] for r in log] == [1, 2] and pol.meta["samples"] == 256
    assert [r["diverged"] for r in log] == [0, 0]  # characters whose simulation blew up, per iteration
    assert np.isfinite(pol.theta).all()
    import mujoco
    import torch

    made = pol.meta["made_with"]  # which code and libraries trained it
    assert made["torch"] == torch.__version__ and made["mujoco"] == mujoco.__version__
    assert made["numpy"] == np.__version__ and made["code"].startswith("pdlib ")
    # fine-tune from it as CNP: the actor starts at theta_cnp, the CNP term is active
    walk_cfg = EnvConfig(motion="walk", fall_height=0.25, max_root_drift=0.75, max_pose_error=0.4,
                         max_trunk_drop=0.4, start_sampling="failures")  # training-only terminations and starts
    path2 = ppo.train(walk_cfg, tiny_cfg(), tmp_path / "walk", cnp=path, progress=False)
    pol2 = P.load(path2)
    assert pol2.meta["cnp"] == "tpose" and pol2.meta["cnp_lambda"] == 0.02
    assert pol2.meta["fall_height"] == 0.25 and pol2.meta["max_root_drift"] == 0.75 and pol2.meta["max_pose_error"] == 0.4
    assert pol2.meta["max_trunk_drop"] == 0.4 and pol2.meta["start_sampling"] == "failures"
    from pdlib.evaluation.evaluate import env_config_for

    ev = env_config_for(pol2)  # evaluation keeps one definition of a fall for every policy
    assert ev.fall_height == 0.5 and ev.max_root_drift is None and ev.max_pose_error is None and ev.max_trunk_drop is None
    assert ev.start_sampling == "uniform"
    log2 = ppo.load_log(tmp_path / "walk" / "log.csv")
    # the anchor is the CNP with its output bias re-centred on the walk (another motion), so
    # theta's distance to the anchor is at least that of the other 33,952 numbers
    d = np.linalg.norm(pol2.theta[:-28] - pol.theta[:-28])
    assert 0 < d <= log2[-1]["cnp_dist"] * (1 + 1e-4)


def test_killed_run_resumes_without_losing_iterations(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "pdlib", "train", "--motion", "tpose", "--cnp", "none", "--samples", "100k",
           "--num-envs", "8", "--out", str(out), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / "log.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 4):
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = ppo.load_log(log)
    assert len(before) >= 3
    cpu_before = P.load(out / "tpose.policy").meta["cpu_s"]  # saved with the last checkpoint
    # resume with a budget a few iterations beyond where it stopped
    done = int(before[-1]["samples"])
    target = done + 3 * 8 * 32
    subprocess.run(cmd[:-6] + [f"{target}", "--num-envs", "8", "--out", str(out), "--no-progress"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)  # fmt: skip
    after = ppo.load_log(log)
    assert [r["iteration"] for r in after] == list(range(1, len(after) + 1))
    same = [{k: (v if v == v else None) for k, v in r.items()} for r in after[: len(before)]]  # NaN -> None
    assert same == [{k: (v if v == v else None) for k, v in r.items()} for r in before]  # kept as they were
    assert after[-1]["samples"] == target
    meta = P.load(out / "tpose.policy").meta
    assert 0 < cpu_before < meta["cpu_s"]  # CPU seconds carried over the resume and summed


def _train_in_steps(out, stops, reward="tracking"):
    for n in stops:
        path = ppo.train(EnvConfig(motion="walk", init_noise=0.05, reward=reward), tiny_cfg(samples=n * 8 * 16), out,
                         progress=False)  # fmt: skip
    return P.load(path), ppo.load_log(out / "log.csv")


def _same_rows(a, b):
    keep = [k for k in ppo.LOG_FIELDS if k not in ("wall_s", "samples_per_s")]
    return [[r[k] if r[k] == r[k] else None for k in keep] for r in a] == [[r[k] if r[k] == r[k] else None for k in keep] for r in b]


@pytest.mark.parametrize("reward", ["tracking", "amp"])
def test_a_resumed_run_gives_the_policy_of_the_uninterrupted_run(tmp_path, reward):
    """Stopped after 2 and 3 of 5 iterations and resumed each time, a run ends with the same
    theta and log as the same run done in one go (episodes end and restart in between: the
    characters, the reset, action and discriminator generators carry over)."""
    whole, log_w = _train_in_steps(tmp_path / "whole", [5], reward)
    parts, log_p = _train_in_steps(tmp_path / "parts", [2, 3, 5], reward)
    assert np.array_equal(whole.theta, parts.theta)
    assert sum(r["episodes"] for r in log_w) > 0 and _same_rows(log_w, log_p)
    assert whole.meta["resumes"] == [] and parts.meta["resumes"] == [dict(iteration=2, exact=True), dict(iteration=3, exact=True)]


def test_the_critic_on_its_own_thread_changes_nothing_learned(tmp_path, monkeypatch):
    """The critic's steps beside the actor's and the next rollout on a second thread, or after the
    actor's on this one: every checkpoint the run writes (networks, optimiser states, environment,
    generators, log) the same bit for bit, and so the policy (the walk from a CNP, 4 iterations,
    episodes truncated at 0.3 s so that values of final observations are bootstrapped)."""
    import io

    import torch

    cnp = ppo.train(EnvConfig(motion="tpose"), tiny_cfg(samples=8 * 16), tmp_path / "tp", progress=False)
    save = ppo._atomic_torch_save
    runs = {}
    for mode in ("on", "off"):
        written = []

        def keep(obj, path, written=written):  # each checkpoint as it is written (a copy: tensors change later)
            buf = io.BytesIO()
            torch.save(obj, buf)
            written.append(torch.load(io.BytesIO(buf.getvalue()), weights_only=False))
            save(obj, path)

        monkeypatch.setattr(ppo, "_atomic_torch_save", keep)
        out = tmp_path / mode
        path = ppo.train(EnvConfig(motion="walk", init_noise=0.05, nthread=2, episode_seconds=0.3),
                         tiny_cfg(samples=4 * 8 * 16, overlap_critic=mode), out, cnp=cnp, progress=False)  # fmt: skip
        runs[mode] = (P.load(path).theta, written, ppo.load_log(out / "log.csv"))
    (th_on, cks_on, log_on), (th_off, cks_off, log_off) = runs["on"], runs["off"]
    assert np.array_equal(th_on, th_off) and _same_rows(log_on, log_off) and len(log_on) == 4
    assert all(r["loss_v"] > 0 for r in log_on)
    assert len(cks_on) == len(cks_off) == 4

    def same(a, b):  # nested dicts, lists, tensors and arrays alike
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        if isinstance(a, (list, tuple)):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        if isinstance(a, torch.Tensor):
            return torch.equal(a, b)
        if isinstance(a, np.ndarray):
            return np.array_equal(a, b)
        return a == b

    for ck_on, ck_off in zip(cks_on, cks_off):
        for part in ("actor", "critic", "opt_pi", "opt_v", "env", "gen_state", "ep_len", "env_rng_seed", "gen_seed"):
            assert same(ck_on[part], ck_off[part]), part
        st_on, st_off = ppo._load_state(ck_on["state"]), ppo._load_state(ck_off["state"])
        untimed = [[{k: v for k, v in r.items() if k not in ("wall_s", "samples_per_s")} for r in st.log] for st in (st_on, st_off)]
        assert st_on.iteration == st_off.iteration and untimed[0] == untimed[1]
    with pytest.raises(ValueError, match="overlap_critic"):
        ppo.train(EnvConfig(motion="walk"), tiny_cfg(overlap_critic="yes"), tmp_path / "bad", progress=False)


@pytest.mark.parametrize("mode", ["on", "off"])
def test_the_values_of_truncated_episodes_are_bootstrapped(tmp_path, monkeypatch, mode):
    """Episodes cut by the time limit add gamma V(last observation) to their last reward (the
    values computed after the rollout): with a critic whose value is 10 everywhere, exactly the
    steps that end an episode carry 0.95 * 10 more than a reward (in [0, 1]) can be."""
    seen = []
    gae = ppo.gae

    def spy(rew, value, next_value, done, gamma, lam):
        seen.append((rew.copy(), value.copy(), next_value.copy(), done.copy()))
        return gae(rew, value, next_value, done, gamma, lam)

    class Ten(ppo.Critic):  # the rollout's values; its training steps use self.v, unchanged
        def forward(self, obs):
            return super().forward(obs) * 0.0 + 10.0

    monkeypatch.setattr(ppo, "gae", spy)
    monkeypatch.setattr(ppo, "Critic", Ten)
    ppo.train(EnvConfig(motion="walk", episode_seconds=0.2, nthread=2), tiny_cfg(samples=8 * 16, overlap_critic=mode),
              tmp_path / "run", cnp="base/walk", progress=False)  # fmt: skip
    ((rew, value, next_value, done),) = seen
    assert rew.shape == (16, 8) and np.all(value == 10.0) and np.all(next_value == 10.0)
    boot = rew > 5.0
    assert boot.sum() >= 16 and np.array_equal(boot, done == 1)  # 0.2 s = 6 steps: each character ends twice or more
    assert np.allclose(rew[boot] - 9.5, np.clip(rew[boot] - 9.5, 0, 1))


def test_a_kill_after_the_checkpoint_leaves_no_file_behind_it(tmp_path):
    """Killed after the checkpoint of iteration 3 and before its log row and policy file, a run
    resumed with a budget the checkpoint already meets writes both from the checkpoint (before,
    it ended at once and kept iteration 2's log and policy: CI, session 18)."""
    out = tmp_path / "run"
    _train_in_steps(out, [2])
    log2, pol2 = (out / "log.csv").read_bytes(), (out / "walk.policy").read_bytes()
    third, log3 = _train_in_steps(out, [3])
    (out / "log.csv").write_bytes(log2)  # the files as the kill left them
    (out / "walk.policy").write_bytes(pol2)
    pol, log = _train_in_steps(out, [3])
    assert _same_rows(log, log3) and len(log) == 3
    assert np.array_equal(pol.theta, third.theta) and pol.meta["samples"] == 3 * 8 * 16


def test_a_checkpoint_without_the_environment_state_still_resumes(tmp_path):
    """Checkpoints written before 2026-12-17 kept two seeds, not the environment: they resume by
    restarting every character, and the policy file says so."""
    out = tmp_path / "old"
    _train_in_steps(out, [2])
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    for k in ("env", "gen_state", "ep_len"):
        del ck[k]
    torch.save(ck, out / "checkpoint.pt")
    pol, log = _train_in_steps(out, [3])
    assert [r["iteration"] for r in log] == [1, 2, 3] and pol.meta["resumes"] == [dict(iteration=2, exact=False)]


def test_a_checkpoint_that_keeps_its_log_rows_unpickled_still_resumes_exactly(tmp_path):
    """Checkpoints keep the log pickled by pickle itself (torch.save's pickler took 36 ms per
    checkpoint for 1790 rows); those written before, with the rows themselves, resume the same."""
    whole, log_w = _train_in_steps(tmp_path / "whole", [3])
    out = tmp_path / "old"
    _train_in_steps(out, [2])
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert isinstance(ck["state"]["log"], bytes)
    ck["state"]["log"] = pickle.loads(ck["state"]["log"])  # the older form
    assert [r["iteration"] for r in ck["state"]["log"]] == [1, 2]
    torch.save(ck, out / "checkpoint.pt")
    pol, log = _train_in_steps(out, [3])
    assert np.array_equal(pol.theta, whole.theta) and _same_rows(log, log_w)
    assert pol.meta["resumes"] == [dict(iteration=2, exact=True)]


def test_resume_takes_the_new_step_size(tmp_path):
    """A plateaued run can be continued with a smaller fixed step size (``pdlib train --lr-actor``)."""
    out = tmp_path / "tp"
    ppo.train(EnvConfig(motion="tpose"), tiny_cfg(), out, progress=False)
    ppo.train(EnvConfig(motion="tpose"), tiny_cfg(samples=4 * 8 * 16, lr_actor=3e-5), out, progress=False)
    log = ppo.load_log(out / "log.csv")
    assert [r["lr_actor"] for r in log] == [1e-4, 1e-4, 3e-5, 3e-5]
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert [g["lr"] for g in ck["opt_pi"]["param_groups"]] == pytest.approx([3e-5, 3e-4])


def test_train_cli_rejects_a_step_size_that_is_not_positive(tmp_path, capsys):
    from pdlib import cli

    assert cli.main(["train", "--motion", "tpose", "--lr-actor", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--lr-actor: '0' is not a finite number > 0" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_a_copied_run_folder_resumes_its_snapshot_schedule(tmp_path):
    """Snapshots come each time the wall clock passes a multiple of the interval: a run folder
    copied without its snapshots (to branch a run) does not write a burst of them on resume."""
    out = tmp_path / "tp"
    ppo.train(EnvConfig(motion="tpose"), tiny_cfg(), out, progress=False)
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    ck["state"]["wall_s"] = 1000.5  # as if it had trained 1000 s, with snapshots every 100 s deleted
    torch.save(ck, out / "checkpoint.pt")
    ppo.train(EnvConfig(motion="tpose"), tiny_cfg(samples=4 * 8 * 16, snapshot_every_s=100.0), out, progress=False)
    assert not (out / "snapshots").exists() or not list((out / "snapshots").glob("*.policy"))
    assert ppo.load_log(out / "log.csv")[-1]["wall_s"] < 1100  # no multiple of 100 s was passed


def test_resume_refuses_a_run_folder_of_another_run(tmp_path, capsys):
    """`pdlib train --motion walk` into a T-pose run folder must not continue the T-pose run."""
    from pdlib import cli

    out = tmp_path / "tp"
    base = ["train", "--motion", "tpose", "--cnp", "none", "--samples", "256", "--num-envs", "8", "--out", str(out),
            "--no-progress"]  # fmt: skip
    assert cli.main(base) == 0
    before = (out / "log.csv").read_text()
    capsys.readouterr()
    walk = [a if a != "tpose" else "walk" for a in base]
    assert cli.main(walk) == 2
    err = capsys.readouterr().err
    assert "holds a checkpoint of another run" in err and "motion: checkpoint tpose, now walk" in err
    assert cli.main(base + ["--arch", "big"]) == 2
    assert "arch: checkpoint compact, now big" in capsys.readouterr().err
    assert cli.main(base + ["--morph", "D"]) == 2
    assert "morphology" in capsys.readouterr().err
    assert (out / "log.csv").read_text() == before and not (out / "walk.policy").exists()
    assert cli.main(walk + ["--restart"]) == 0  # starting over is explicit
    assert (out / "walk.policy").exists()


def test_a_recipe_reruns_the_policy_that_recorded_it(tmp_path, capsys):
    from pdlib import cli

    args = ["train", "--motion", "tpose", "--cnp", "none", "--samples", "512", "--num-envs", "8", "--seed", "3",
            "--out", str(tmp_path / "a"), "--no-progress"]  # fmt: skip
    assert cli.main(args) == 0
    first = P.load(tmp_path / "a" / "tpose.policy")
    assert first.meta["recipe"]["seed"] == 3 and first.meta["recipe"]["code_version"].startswith("pdlib ")
    capsys.readouterr()
    assert cli.main(["policy", "recipe", str(tmp_path / "a" / "tpose.policy")]) == 0
    (tmp_path / "r.toml").write_text(capsys.readouterr().out)
    assert cli.main(["train", "--recipe", str(tmp_path / "r.toml"), "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    assert np.array_equal(P.load(tmp_path / "b" / "tpose.policy").theta, first.theta)  # seeded: the same policy
    # the policy file itself is a recipe; options typed after it win
    assert cli.main(["train", "--recipe", str(tmp_path / "a" / "tpose.policy"), "--seed", "4", "--out",
                     str(tmp_path / "c"), "--no-progress"]) == 0  # fmt: skip
    assert P.load(tmp_path / "c" / "tpose.policy").meta["seed"] == 4
    (tmp_path / "bad.toml").write_text('motion = "tpose"\nwings = 2\n')
    capsys.readouterr()
    assert cli.main(["train", "--recipe", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "d")]) == 2
    assert "unknown train options ['wings']" in capsys.readouterr().err and not (tmp_path / "d").exists()


def test_every_shipped_policy_has_a_recipe_of_known_options():
    from pdlib import cli

    base = P.shipped_policies_dir() / "base"
    names = sorted(f.stem for f in base.glob("*.policy"))
    assert names and all((base / f"{n}.recipe.toml").is_file() for n in names)
    for n in names:
        rec = cli.read_recipe(str(base / f"{n}.recipe.toml"))  # raises on an unknown option
        stages = rec.pop("stage", [{}])
        for st in stages:
            args = cli.build_parser().parse_args(["train", "--out", "x"] + cli.recipe_argv({**rec, **st}))
            meta = P.read_meta(base / f"{n}.policy")
            assert args.motion == meta["motion"] and args.arch == meta["arch"]
        assert cli.parse_samples(stages[-1].get("samples", rec.get("samples"))) >= meta["samples"] * 0.999


def test_a_staged_recipe_runs_its_stages_in_one_run_folder(tmp_path, capsys):
    from pdlib import cli

    (tmp_path / "r.toml").write_text('motion = "tpose"\ncnp = "none"\nnum_envs = 8\n'
                                     "[[stage]]\nsamples = 512\n[[stage]]\nsamples = 1024\nlr_actor = 3e-5\n")
    assert cli.main(["train", "--recipe", str(tmp_path / "r.toml"), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    log = ppo.load_log(tmp_path / "run" / "log.csv")
    assert [r["lr_actor"] for r in log] == [1e-4, 1e-4, 3e-5, 3e-5] and log[-1]["samples"] == 1024


def test_lr_anneal_decays_every_step_size_linearly_to_zero(tmp_path):
    """``lr_anneal``: iteration i of I runs at (1 - i / I) of each configured step size, the
    actor's two groups and the critic's (whose steps may run beside the next rollout)."""
    out = tmp_path / "anneal"
    ppo.train(EnvConfig(motion="tpose", nthread=2), tiny_cfg(samples=4 * 8 * 16, lr_anneal=True, overlap_critic="on"),
              out, progress=False)  # fmt: skip
    assert [r["lr_actor"] for r in ppo.load_log(out / "log.csv")] == pytest.approx([1e-4, 0.75e-4, 0.5e-4, 0.25e-4])
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert [g["lr"] for g in ck["opt_pi"]["param_groups"]] == pytest.approx([0.25e-4, 0.25e-3])
    assert ck["opt_v"]["param_groups"][0]["lr"] == pytest.approx(0.25e-3)


def test_weight_avg_puts_the_moving_average_in_the_policy_file_and_trains_the_same(tmp_path):
    """``weight_avg``: the policy file holds avg_k = d avg_{k-1} + (1 - d) theta_k from the first
    weights (here the CNP's), the raw theta_k of the same run without it; the checkpoint's actor
    and the log are that run's, and a resumed run carries the average through its checkpoint."""
    env, it = EnvConfig(motion="walk", init_noise=0.05, nthread=2), 8 * 16
    raw = []
    for n in (1, 2, 3):  # the raw weights after each iteration (a resumed run is the same run)
        ppo.train(env, tiny_cfg(samples=n * it, overlap_critic="on"), tmp_path / "raw", cnp="base/walk", progress=False)
        raw.append(P.load(tmp_path / "raw" / "walk.policy").theta)
    cfg = tiny_cfg(samples=3 * it, weight_avg=0.5, overlap_critic="on")
    whole = P.load(ppo.train(env, cfg, tmp_path / "avg", cnp="base/walk", progress=False))
    avg = P.load(P.resolve("base/walk")).theta.astype(np.float64)
    for th in raw:
        avg = 0.5 * avg + 0.5 * th
    assert np.allclose(whole.theta, avg, atol=1e-6) and not np.allclose(whole.theta, raw[-1], atol=1e-4)
    assert whole.meta["ppo"]["weight_avg"] == 0.5
    ck = torch.load(tmp_path / "avg" / "checkpoint.pt", weights_only=False)
    assert np.array_equal(torch.cat([v.reshape(-1) for v in ck["actor"].values()]).numpy(), raw[-1])
    assert _same_rows(ppo.load_log(tmp_path / "avg" / "log.csv"), ppo.load_log(tmp_path / "raw" / "log.csv"))
    for n in (1, 2, 3):
        ppo.train(env, dataclasses.replace(cfg, samples=n * it), tmp_path / "parts", cnp="base/walk", progress=False)
    assert np.array_equal(P.load(tmp_path / "parts" / "walk.policy").theta, whole.theta)
    with pytest.raises(ValueError, match="weight_avg must be in"):
        ppo.train(env, tiny_cfg(weight_avg=1.0), tmp_path / "bad", progress=False)


def test_critic_warmup_trains_the_critic_alone_for_its_iterations(tmp_path):
    """``critic_warmup=2``: the first iteration's rollout and critic loss are the plain run's, the
    actor stays the CNP through the two warm-up iterations (whose log rows carry no actor losses)
    and moves in the third; a negative count is refused."""
    env, it = EnvConfig(motion="walk", nthread=1), 8 * 16
    cnp = P.load(P.resolve("base/walk")).theta
    warm = ppo.train(env, tiny_cfg(samples=2 * it, critic_warmup=2), tmp_path / "w", cnp="base/walk", progress=False)
    assert np.array_equal(P.load(warm).theta, cnp)
    plain = ppo.train(env, tiny_cfg(samples=it), tmp_path / "p", cnp="base/walk", progress=False)
    assert not np.array_equal(P.load(plain).theta, cnp)
    lw, lp = ppo.load_log(tmp_path / "w" / "log.csv"), ppo.load_log(tmp_path / "p" / "log.csv")
    assert lw[0]["mean_reward"] == lp[0]["mean_reward"] and lw[0]["loss_v"] == lp[0]["loss_v"]
    assert all(r["loss_pi"] != r["loss_pi"] for r in lw) and lp[0]["loss_pi"] == lp[0]["loss_pi"]  # NaN: not logged
    third = ppo.train(env, tiny_cfg(samples=3 * it, critic_warmup=2), tmp_path / "w", cnp="base/walk", resume=True,
                      progress=False)  # fmt: skip
    assert not np.array_equal(P.load(third).theta, cnp)
    with pytest.raises(ValueError, match="critic_warmup must be >= 0"):
        ppo.train(env, tiny_cfg(critic_warmup=-1), tmp_path / "bad", progress=False)
