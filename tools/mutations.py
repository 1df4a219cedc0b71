"""A round of plausible one-line bugs over the core maths, and whether the tests catch each one.

Each mutation is ``(id, file, exact old substring, replacement, what)``: the old text must occur
exactly once in the file. The driver applies one mutation, runs the test files that could catch
it (``-x``: it stops at the first failure), records caught / not caught and the first failing
test, and restores the file byte-exactly in a ``finally``. Tests that already fail without any
mutation are found by a baseline run first and deselected.

    python tools/mutations.py                     # every mutation, with tests/test_core_maths.py
    python tools/mutations.py --without-new       # the same round without it (the "before" count)
    python tools/mutations.py --only P01 E02      # some of them
    python tools/mutations.py --root /tmp/copy    # mutate a copy of the tree (others keep working)
    python tools/mutations.py --tests tests/test_core_maths.py --keep-going   # every test each bug fails

Each test run is ``nice -n 19 python -m pytest -x -q -p no:cacheprovider -o addopts="" FILES``;
the results go to ``--out`` (JSON) and a table on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

NEW = "tests/test_core_maths.py"

# test files that could plausibly catch a bug in each module (the new file is put first)
TESTS = {
    "pdlib/rl/ppo.py": ["tests/test_ppo.py", "tests/test_policy.py"],
    "pdlib/sim/env.py": ["tests/test_env.py", "tests/test_evaluate.py"],
    "pdlib/diffusion/ddpm.py": ["tests/test_diffusion.py"],
    "pdlib/diffusion/dm.py": ["tests/test_diffusion.py"],
    "pdlib/diffusion/dit.py": ["tests/test_dit.py", "tests/test_diffusion.py"],
    "pdlib/diffusion/tokens.py": ["tests/test_tokens.py", "tests/test_dit.py", "tests/test_diffusion.py"],
    "pdlib/evaluation/metrics.py": ["tests/test_metrics.py", "tests/test_evaluate.py"],
    "pdlib/diffusion/conditions.py": ["tests/test_tokens.py", "tests/test_diffusion.py"],
    "pdlib/rl/policy.py": ["tests/test_policy.py", "tests/test_tokens.py", "tests/test_ppo.py"],
}

# fmt: off
MUTATIONS = [
    # ---- PPO ------------------------------------------------------------------------------------
    ("P01", "pdlib/rl/ppo.py", "return -torch.min(ratio * adv,", "return -torch.max(ratio * adv,",
     "surrogate: min -> max (issue)"),
    ("P02", "pdlib/rl/ppo.py", "ratio = torch.exp(new_logp - old_logp)", "ratio = torch.exp(old_logp - new_logp)",
     "probability ratio inverted, old/new (issue)"),
    ("P03", "pdlib/rl/ppo.py", "(loss_pi if cfg.cnp_decoupled else loss_pi + loss_cnp).backward()",
     "(loss_pi if cfg.cnp_decoupled else loss_pi - loss_cnp).backward()", "coupled CNP term with the wrong sign (issue)"),
    ("P04", "pdlib/rl/ppo.py", "ratio.clamp(1 - clip, 1 + clip) * adv", "ratio.clamp(1 + clip, 1 - clip) * adv",
     "clip bounds swapped (clamp(min > max))"),
    ("P05", "pdlib/rl/ppo.py", "logp = torch.distributions.Normal(mu, cfg.action_std).log_prob(a).sum(-1)",
     "logp = torch.distributions.Normal(mu, cfg.action_std).log_prob(a).mean(-1)",
     "rollout log-prob: mean over dimensions, not sum"),
    ("P06", "pdlib/rl/ppo.py", "delta = rew[t] + gamma * nv * nonterminal - value[t]", "delta = rew[t] + gamma * nv - value[t]",
     "GAE: bootstraps across episode ends"),
    ("P07", "pdlib/rl/ppo.py", "last = delta + gamma * lam * nonterminal * last", "last = delta + gamma * nonterminal * last",
     "GAE: lambda dropped"),
    ("P08", "pdlib/rl/ppo.py", "p.sub_(lr_of[id(p)] * 2.0 * lam", "p.add_(lr_of[id(p)] * 2.0 * lam",
     "decoupled CNP step away from the CNP"),
    ("P09", "pdlib/rl/ppo.py", "if cfg.cnp_decoupled and theta_cnp is not None:", "if cfg.cnp_decoupled and theta_cnp is None:",
     "decoupled CNP step never applied"),
    ("P10", "pdlib/rl/ppo.py", "return lam * torch.sum((actor.theta_tensor() - theta_cnp) ** 2)",
     "return lam * torch.sum((actor.theta_tensor() - theta_cnp).abs())", "CNP penalty L1 instead of squared L2"),
    ("P11", "pdlib/rl/ppo.py", "buf_boot[t, ids[tr]] = cfg.gamma * critic(", "buf_boot[t, ids[tr]] = critic(",
     "truncation bootstrap without gamma"),
    ("P12", "pdlib/rl/ppo.py", "a_mb = (a_mb - a_mb.mean()) / (a_mb.std() + 1e-8)", "a_mb = a_mb - a_mb.mean() / (a_mb.std() + 1e-8)",
     "advantage normalisation: operator precedence"),
    # ---- environment ----------------------------------------------------------------------------
    ("E01", "pdlib/sim/env.py", "rel = (pos[:, 1:] - pos[:, :1]) @ RhT", "rel = (pos[:, :-1] - pos[:, :1]) @ RhT",
     "observation body offsets shifted by one body (issue)"),
    ("E02", "pdlib/sim/env.py", 'info["low"] = height < self._ref("pos", idx)[:, 0, 2] - self.cfg.fall_height',
     'info["low"] = height < self.cfg.fall_height', "fall test absolute, not relative to the reference (issue)"),
    ("E03", "pdlib/sim/env.py", "pose = np.exp(-2.0 * np.abs(wrap_angle(", "pose = np.exp(-0.5 * np.abs(wrap_angle(",
     "pose kernel scale 2 -> 0.5 (issue)"),
    ("E04", "pdlib/sim/env.py", "vel = np.exp(-0.1 * (qvel", "vel = np.exp(-1.0 * (qvel", "velocity kernel scale 0.1 -> 1"),
    ("E05", "pdlib/sim/env.py", "ee = pos[:, self.key_idx] - pos[:, :1]", "ee = pos[:, self.key_idx] - r_pos[:, :1]",
     "end effectors relative to the reference's root"),
    ("E06", "pdlib/sim/env.py", "+ (pos[:, 0, 2] - ground - self._ref(", "+ (pos[:, 0, 2] - self._ref(",
     "root height term ignores the ground"),
    ("E07", "pdlib/sim/env.py", "root_rot_err = (2 * np.arccos(dq)) ** 2", "root_rot_err = np.arccos(dq) ** 2",
     "root rotation error: half angle"),
    ("E08", "pdlib/sim/env.py", "return 0.65 * pose + 0.10 * vel + 0.15 * ee_r", "return 0.65 * pose + 0.15 * vel + 0.10 * ee_r",
     "reward weights of velocity and end effectors swapped"),
    ("E09", "pdlib/sim/env.py", "= c, s, -s, c, 1.0", "= c, -s, s, c, 1.0", "heading frame rotated the wrong way"),
    ("E10", "pdlib/sim/env.py", "mats[..., :, 2] @ RhT", "mats[..., :, 1] @ RhT", "observation normal: y axis, not z"),
    ("E11", "pdlib/sim/env.py", "height = (pos[:, 0, 2] - ground)[:, None]", "height = pos[:, 0, 2][:, None]",
     "observed root height ignores the ground"),
    ("E12", "pdlib/sim/env.py", "cols.append(2 * np.arccos(", "cols.append(np.arccos(",
     "joint rotation error: half angle"),
    ("E13", "pdlib/sim/env.py", "np.abs(wrap_angle(qpos[:, 7:] - r_q[:, 7:]))", "np.abs(qpos[:, 7:] - r_q[:, 7:])",
     "pose error not wrapped"),
    # ---- diffusion --------------------------------------------------------------------------------
    ("D01", "pdlib/diffusion/ddpm.py", "x0 = out.clamp(-1.0, 1.0) if self.cfg.clip_x0 else out", "x0 = out",
     "x0 clamp removed (issue)"),
    ("D02", "pdlib/diffusion/ddpm.py", "ab_prev = float(ab_all[ts[i + 1]])", "ab_prev = float(ab_all[ts[i]])",
     "DDIM alpha_bar_prev index: the current step (issue)"),
    ("D03", "pdlib/diffusion/ddpm.py", "ab_prev = float(ab_all[ts[i + 1]])", "ab_prev = float(ab_all[ts[i + 1] - 1])",
     "DDIM alpha_bar_prev index off by one"),
    ("D04", "pdlib/diffusion/ddpm.py", "sigma = eta * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)) ** 0.5",
     "sigma = eta * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev))", "DDIM sigma without the square root"),
    ("D05", "pdlib/diffusion/ddpm.py", "dir_xt = max(1.0 - ab_prev - sigma**2, 0.0) ** 0.5",
     "dir_xt = max(1.0 - ab - sigma**2, 0.0) ** 0.5", "DDIM direction with alpha_bar_t"),
    ("D06", "pdlib/diffusion/ddpm.py", "return x0, self.eps_from_x0(xt, t, x0)", "return x0, self.eps_from_x0(xt, t, out)",
     "eps from the unclamped x0"),
    ("D07", "pdlib/diffusion/ddpm.py", "out = model(torch.cat([cond, xt], dim=1), t)", "out = model(torch.cat([cond, x0], dim=1), t)",
     "training shows the network the clean theta"),
    ("D08", "pdlib/diffusion/ddpm.py", "return ab.sqrt() * x0 + (1.0 - ab).sqrt() * noise", "return ab * x0 + (1.0 - ab).sqrt() * noise",
     "q_sample without sqrt(alpha_bar)"),
    # ---- diffusion model training -------------------------------------------------------------------
    ("M01", "pdlib/diffusion/dm.py", "pe.lerp_(pm, 1.0 - decay)", "pe.lerp_(pm, decay)", "EMA weights swapped (issue)"),
    ("M02", "pdlib/diffusion/dm.py", "_ema_update(ema, model, min(cfg.ema_decay,", "_ema_update(ema, model, max(cfg.ema_decay,",
     "EMA warm-up: max instead of min"),
    ("M03", "pdlib/diffusion/dm.py", "0.5 * (1 + math.cos(math.pi * p))", "0.5 * (1 - math.cos(math.pi * p))",
     "cosine schedule rises instead of decaying"),
    # ---- DiT ------------------------------------------------------------------------------------------
    ("T01", "pdlib/diffusion/dit.py", "h = self.ln_f(h[:, self.num_cond_tokens + 1 :])", "h = self.ln_f(h[:, self.num_cond_tokens :])",
     "decoder reads from the timestep token on (issue)"),
    ("T02", "pdlib/diffusion/dit.py", "freqs = torch.exp(-math.log(max_period)", "freqs = torch.exp(math.log(max_period)",
     "timestep frequencies grow instead of decaying"),
    ("T03", "pdlib/diffusion/dit.py", "parts.append(self.ln_in(torch.cat([t_tok, theta_toks], dim=1)))",
     "parts.append(torch.cat([t_tok, theta_toks], dim=1))", "ln_in dropped"),
    ("T04", "pdlib/diffusion/dit.py", "return x + self.mlp(self.ln2(x))", "return self.mlp(self.ln2(x))", "MLP residual dropped"),
    ("T05", "pdlib/diffusion/dit.py", "return self.resid_drop(self.proj(y.transpose(1, 2).reshape(n, s, d)))",
     "return self.resid_drop(self.proj(y.reshape(n, s, d)))", "attention heads merged without the transpose"),
    # ---- tokens, metrics, conditions, policy ------------------------------------------------------------
    ("K01", "pdlib/diffusion/tokens.py", "specs.append(TokenSpec(label, name, start + off, min(step, n - off)))",
     "specs.append(TokenSpec(label, name, start + off, step))", "last chunk keeps the full chunk size"),
    ("K02", "pdlib/diffusion/tokens.py", "y = 2.0 * (x.double() - self.lo) / (self.hi - self.lo) - 1.0",
     "y = 2.0 * (x.double() - self.lo) / (self.hi - self.lo)", "min-max normalisation to [0, 2]"),
    ("X01", "pdlib/evaluation/metrics.py", "best = np.minimum(np.minimum(Dk1[:, lo - 1 : hi], Dk1[:, lo : hi + 1]), Dk2[:, lo - 1 : hi])",
     "best = np.minimum(Dk1[:, lo - 1 : hi], Dk1[:, lo : hi + 1])", "DTW without the diagonal move"),
    ("X02", "pdlib/evaluation/metrics.py", "return float(_accumulate(cost[None])[0] / min(cost.shape))",
     "return float(_accumulate(cost[None])[0] / max(cost.shape))", "DTW divided by the longer length"),
    ("C01", "pdlib/diffusion/conditions.py", "return (np.asarray(theta, np.float64) - self.mean) @ self.components.T",
     "return np.asarray(theta, np.float64) @ self.components.T", "PCA scores not centred"),
    ("Y01", "pdlib/rl/policy.py", 'out += [(f"pi.{k}.weight", (h, d)), (f"pi.{k}.bias", (h,))]',
     'out += [(f"pi.{k}.weight", (d, h)), (f"pi.{k}.bias", (h,))]', "theta layout: weight shapes transposed"),
    ("Y02", "pdlib/rl/policy.py", "b_var * n + delta**2 * self.count * n / tot", "b_var * n", "running variance without the mean-shift term"),
]
# fmt: on


def _write(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)


def _pytest(root: Path, files: list[str], deselect: list[str], timeout: float, first_fail: bool = True):
    cmd = ["nice", "-n", "19", sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider", "-o", "addopts="]
    cmd += (["-x"] if first_fail else []) + files + [a for d in deselect for a in ("--deselect", d)]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    t0 = time.time()
    try:
        p = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return 124, ["(timeout)"], time.time() - t0
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", p.stdout, re.M)
    return p.returncode, failed, time.time() - t0


def apply_and_test(root: Path, mut, files: list[str], deselect: list[str], timeout: float, first_fail: bool = True) -> dict:
    mid, rel, old, new, what = mut
    path = root / rel
    original = path.read_bytes()
    text = original.decode()
    if text.count(old) != 1:
        return dict(id=mid, file=rel, what=what, error=f"old text found {text.count(old)} times")
    mutated = text.replace(old, new).encode()
    try:
        _write(path, mutated)
        rc, failed, secs = _pytest(root, files, deselect, timeout, first_fail)
    finally:
        now = path.read_bytes()
        if now == mutated:
            _write(path, original)
        elif now.decode().count(new) == 1:  # someone else edited the file meanwhile: undo only ours
            _write(path, now.decode().replace(new, old).encode())
            print(f"warning: {rel} changed during {mid}; reverted the mutation only", file=sys.stderr)
        else:
            raise RuntimeError(f"{rel} changed during {mid} and the mutation is not there: check it by hand")
    return dict(id=mid, file=rel, what=what, caught=rc != 0, rc=rc, by=failed[0] if failed else None,
                failed=failed, seconds=round(secs, 1), files=files)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1]), help="repository root to mutate")
    ap.add_argument("--without-new", action="store_true", help=f"leave {NEW} out (the count before it)")
    ap.add_argument("--only", nargs="*", help="mutation ids")
    ap.add_argument("--out", default=None, help="JSON results file")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per test run (a hang counts as caught)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run that finds failing tests")
    ap.add_argument("--tests", nargs="*", help="run these test files for every mutation (instead of the per-module sets)")
    ap.add_argument("--keep-going", action="store_true", help="no -x: record every failing test, not just the first")
    a = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a kill still restores the file (finally)
    root = Path(a.root)
    muts = [m for m in MUTATIONS if not a.only or m[0] in a.only]
    extra = [] if a.without_new else [NEW]
    sets = {m[0]: list(a.tests) if a.tests else extra + TESTS[m[1]] for m in muts}
    deselect: list[str] = []
    if not a.no_baseline:  # tests that fail with no mutation at all cannot catch anything
        union = sorted({f for fs in sets.values() for f in fs})
        rc, deselect, secs = _pytest(root, union, [], a.timeout * 3, first_fail=False)
        print(f"baseline ({secs:.0f} s): {'all pass' if rc == 0 else 'deselecting ' + ', '.join(deselect)}", flush=True)
        if rc not in (0, 1) or (rc == 1 and not deselect):
            print("baseline run failed to run; fix that first", file=sys.stderr)
            return 2
    results = []
    for m in muts:
        r = apply_and_test(root, m, sets[m[0]], deselect, a.timeout, first_fail=not a.keep_going)
        results.append(r)
        mark = "ERROR " + r["error"] if "error" in r else ("caught" if r["caught"] else "MISSED")
        by = ", ".join(f.split("::")[-1] for f in r.get("failed", [])) if a.keep_going else (r.get("by") or "")
        print(f"{r['id']}  {m[1]:<20} {mark:<7} {r.get('seconds', 0):>6}s  {by}  -- {m[4]}", flush=True)
    ok = [r for r in results if "error" not in r]
    n_caught = sum(r["caught"] for r in ok)
    print(f"\ncaught {n_caught} of {len(ok)} ({'without' if a.without_new else 'with'} {NEW})")
    if a.out:
        Path(a.out).write_text(json.dumps(dict(with_new=not a.without_new, deselected=deselect, results=results), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
