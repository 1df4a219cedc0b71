"""The ``pdlib`` command line (also ``python -m pdlib``).

Each sub-command is a pair: ``_add_<name>(subparsers)`` builds its parser and sets
``func`` to a ``_cmd_<name>(args) -> int`` that does the work by calling the library.
Heavy imports happen inside the commands so that ``pdlib --help`` is instant.

``pdlib bench <target>`` dispatches through :data:`BENCH_TARGETS`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Callable

from pdlib import __version__
from pdlib.config import PROFILES
from pdlib.rl.train_args import (  # noqa: F401  (argument types and the train command; re-exported)
    Parser, add_train_parser, body_arg, motion_arg, nonneg_float, nonneg_int, parse_samples, pos_float, pos_int,
    read_recipe, recipe_argv, recipe_toml, samples_arg, terrain_arg, train_from_args, train_option_names, train_recipe,
    unit_float,
)

####################################################################################################
# info
####################################################################################################


def _cmd_info(args: argparse.Namespace) -> int:
    import platform

    from pdlib.body import motion
    from pdlib.sim import render

    from pdlib import config

    lines = [f"pdlib {__version__}", f"python {platform.python_version()} ({sys.executable})"]
    installed = {}  # {module: version or None}, checked against constraints.txt below
    for mod in ("numpy", "scipy", "torch", "mujoco", "matplotlib", "sklearn", "mediapy", "ipywidgets"):
        try:
            m = __import__(mod)
            installed[mod] = getattr(m, "__version__", "?")
            lines.append(f"{mod} {installed[mod]}")
        except ImportError as e:  # report, do not fail: info is the tool for diagnosing installs
            installed[mod] = None
            lines.append(f"{mod} MISSING ({e})")
    try:
        pins = config.pinned_versions()
    except ValueError as e:
        lines.append(f"constraints: unreadable ({e})")
        pins = {}
    if pins:
        off = config.version_mismatches(installed, pins)
        lines.append(f"versions the figures were made with ({config.CONSTRAINTS_FILE}): "
                     + ("all installed" if not off else "differ: " + "; ".join(off)
                        + f": some rollouts, so fall rates, can differ from figures/; for the exact numbers "
                        f"pip install -e . -c {config.CONSTRAINTS_FILE}"))  # fmt: skip
    lines.append(f"OpenGL backend: {render.gl_backend_report()}")
    try:
        clips = motion.available_clips()
        lines.append(f"motion clips ({len(clips)}) in {motion.motions_dir()}: {', '.join(clips)}")
    except ImportError as e:
        lines.append(f"motion clips: none ({e})")
    print("\n".join(lines))
    return 0


def _add_info(sub) -> None:
    p = sub.add_parser("info", help="versions, OpenGL backend and the motion clips found")
    p.set_defaults(func=_cmd_info)


####################################################################################################
# reproduce
####################################################################################################


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from pdlib.config import NO_PROGRESS_ENV
    from pdlib.figures import reproduce

    if args.no_progress:
        os.environ[NO_PROGRESS_ENV] = "1"  # every bar of every figure, and of the subprocesses
    reproduce.run(profile=args.profile, only=args.only)
    return 0


def _add_reproduce(sub) -> None:
    p = sub.add_parser("reproduce", help="regenerate the figures in figures/")
    p.add_argument("--profile", choices=PROFILES, default=None, help="budget (default $PDLIB_PROFILE or full)")
    p.add_argument("--only", nargs="*", default=None, help="figure names to make (default: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    p.set_defaults(func=_cmd_reproduce)


####################################################################################################
# bench
####################################################################################################

# target name -> function(args) -> dict printed as one JSON line
BENCH_TARGETS: dict[str, Callable[[argparse.Namespace], dict]] = {}


def _cmd_bench(args: argparse.Namespace) -> int:
    result = BENCH_TARGETS[args.target](args)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="micro-benchmarks; --json prints one JSON line")
    p.add_argument("target", choices=sorted(BENCH_TARGETS) or None)
    p.add_argument("--json", action="store_true", help="print one JSON line")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--profile", choices=PROFILES, default=None, help="train: quick 4 iterations, full 40")
    p.add_argument("--iterations", type=pos_int, default=None, help="train: PPO iterations to time")
    p.add_argument("--threads", type=pos_int, default=None, help="threads: physics (sim, train), torch (sample); default: every core")
    p.add_argument("--envs", type=pos_int, default=128, help="sim, train: characters stepped together (pdlib train's default 128)")
    p.set_defaults(func=_cmd_bench)


####################################################################################################
# dm: the policy-space diffusion model (pdlib.diffusion.dm)
####################################################################################################


def _dm_policy_set(args: argparse.Namespace, profile: str):
    """The Policy-set to train on: a built set (its train split; several joined by commas), a
    file written by PolicySet.save_npz, or the SYNTHETIC set."""
    from pdlib.policyset import dataset as policyset

    if args.data.endswith(".npz"):
        return policyset.load_npz(args.data)
    if args.data != "synthetic":
        ps = policyset.load(args.data.split(","), split="train", max_fall_rate=args.max_fall_rate)
        print(f"dm train: {ps.describe()} from {args.data} (train split"
              + (f", fall rate <= {args.max_fall_rate}" if args.max_fall_rate is not None else "") + ")")
        return ps
    n = args.n if args.n is not None else (8 if profile == "quick" else 40)
    ps = policyset.synthetic_policy_set(n, cond_kind=args.cond_kind, seed=args.seed)
    print(f"dm train: using a SYNTHETIC policy set ({n} policies, {args.cond_kind}); real policies come from "
          "the set builder: pass --data walk_morph")  # fmt: skip
    return ps


def _cmd_dm_train(args: argparse.Namespace) -> int:
    import torch

    from pdlib.diffusion import dm
    from pdlib.config import get_profile
    from pdlib.diffusion.ddpm import DiffusionConfig

    profile = get_profile(args.profile)
    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = {k: v for k, v in dict(size=args.size, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                                        seed=args.seed, chunk_size=args.chunk_size,
                                        normalization=args.normalization).items() if v is not None}  # fmt: skip
    cond = args.cond or ("onehot" if args.cond_kind == "motion" else "scalar")
    cfg = dm.TrainConfig.for_profile(profile, cond=cond, diffusion=DiffusionConfig(target=args.target), **overrides)
    out = Path(args.out or f"runs/dm_{profile}")
    ps = None if args.resume else _dm_policy_set(args, profile)
    pd = dm.train(ps, cfg, out_dir=out, resume=args.resume, progress=not args.no_progress)
    last = pd.history[-1] if pd.history else {}
    print(json.dumps({"checkpoint": str(out / "checkpoint.pt"), "step": pd.step, "size": pd.cfg.size,
                      "train_loss": last.get("train_eval"), "val_loss": last.get("val_loss"),
                      "minutes": round(last.get("seconds", 0.0) / 60, 2), "synthetic": pd.train_set.synthetic}))  # fmt: skip
    return 0


def _cmd_dm_sample(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from pdlib.diffusion import dm, memorisation
    from pdlib.config import get_profile

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.morph is not None or args.terrain is not None or args.method is not None:
        return _dm_sample_policy(args)
    if args.model is not None and args.out is not None:
        raise ValueError("without --morph the samples go to samples.npz beside the checkpoint: give MODEL or --out "
                         "(the run folder), not both; with --morph, --out names the policy file")  # fmt: skip
    out = Path(args.model or args.out or f"runs/dm_{get_profile(args.profile)}")
    ckpt = out if out.suffix == ".pt" else out / "checkpoint.pt"
    pd, _ = dm.PolicyDiffusion.load(ckpt)
    at = args.at or "val"
    ref = pd.val_set if (at == "val" and pd.val_set is not None) else pd.train_set
    n = args.n if args.n is not None else 64
    idx = np.arange(n) % len(ref)  # cycle through the reference conditions
    ref = ref.subset(idx)
    theta = pd.sample(pd.cond_of(ref), ddim_steps=args.ddim_steps, eta=args.eta, seed=args.seed)
    err = dm.relative_l2(theta, ref.theta)
    mem = memorisation.memorisation_report(theta, pd.train_set.theta)
    path = ckpt.parent / "samples.npz"
    np.savez(path, theta=theta, cond=ref.cond, cond_names=np.array(ref.cond_names), labels=np.array(ref.labels),
             synthetic=np.array(pd.train_set.synthetic))  # fmt: skip
    mem.pop("nearest_index")
    print(json.dumps({"samples": str(path), "n": int(len(theta)), "at": at, "ddim_steps": args.ddim_steps,
                      "rel_l2_median": float(np.median(err)), "memorisation": mem,
                      "synthetic": pd.train_set.synthetic}))  # fmt: skip
    return 0


def _dm_sample_policy(args: argparse.Namespace) -> int:
    """``pdlib dm sample MODEL --morph BODY [--terrain S,D] --out FILE.policy``: one runnable policy file."""
    from pdlib.diffusion import generate

    if args.morph is None:
        raise ValueError("--terrain and --method make a policy file for a body: give --morph too (e.g. --morph A+3D)")
    if args.model is None:
        raise ValueError("--morph needs MODEL: a checkpoint or a `pdlib dm train --out` folder before the options")
    if args.out is None or not args.out.endswith(".policy"):
        raise ValueError(f"--morph writes one policy file: give --out FILE.policy (got {args.out!r})")
    if args.n is not None or args.at is not None:
        raise ValueError("--n and --at are for sampling at the validation conditions (without --morph)")
    pol = generate.sample_policy(args.model, args.morph, args.terrain, seed=args.seed, ddim_steps=args.ddim_steps,
                                 eta=args.eta, method=args.method or "diffusion")  # fmt: skip
    path = generate.write(args.out, pol)
    print(json.dumps(dict(policy=str(path), **generate.describe(pol))))
    return 0


def _add_dm(sub) -> None:
    p = sub.add_parser("dm", help="policy-space diffusion model: train / sample")
    dsub = p.add_subparsers(dest="dm_command", required=True)

    def common(q, out_help="run folder with checkpoint.pt (default runs/dm_<profile>)"):
        q.add_argument("--profile", choices=PROFILES, default=None, help="budget (default $PDLIB_PROFILE or full)")
        q.add_argument("--out", default=None, help=out_help)
        q.add_argument("--seed", type=nonneg_int, default=0)
        q.add_argument("--threads", type=pos_int, default=None, help="torch CPU threads (default: torch's)")

    t = dsub.add_parser("train", help="train a DiT on a policy set (DDPM, 300 steps)")
    common(t)
    t.add_argument("--size", choices=("tiny", "small", "paper"), default=None, help="DiT size (quick: tiny, full: small)")
    t.add_argument("--resume", action="store_true", help="continue from <out>/checkpoint.pt")
    t.add_argument("--data", default="synthetic",
                   help="a built set (walk_morph; several: walk_morph,walk_terrain), a PolicySet .npz file, or 'synthetic'")
    t.add_argument("--max-fall-rate", type=unit_float, default=None,
                   help="leave out the set's policies that fell more often than this (e.g. 0.2)")
    t.add_argument("--n", type=pos_int, default=None, help="synthetic policies (quick 8, full 40)")
    t.add_argument("--cond-kind", choices=("morph", "morph_terrain", "motion"), default="morph", help="synthetic set's condition")
    t.add_argument("--cond", choices=("scalar", "onehot", "pca", "none"), default=None, help="condition encoding")
    t.add_argument("--target", choices=("x0", "epsilon"), default="x0", help="what the DiT predicts")
    t.add_argument("--steps", type=pos_int, default=None)
    t.add_argument("--batch-size", type=pos_int, default=None)
    t.add_argument("--lr", type=pos_float, default=None)
    t.add_argument("--chunk-size", type=pos_int, default=None, help="split layers into tokens of at most this many numbers")
    t.add_argument("--normalization", choices=("global", "token", "param"), default=None,
                   help="min-max range of the weights: over the whole set (paper), per token or per number")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_dm_train)

    s = dsub.add_parser("sample", help="sample policies by DDIM at the validation (or training) conditions into "
                                       "samples.npz, or with --morph one runnable policy file for a body")
    s.add_argument("model", nargs="?", default=None,
                   help="checkpoint file or run folder (default: --out, or runs/dm_<profile>)")
    common(s, out_help="without --morph: the run folder with checkpoint.pt (default runs/dm_<profile>); "
                       "with --morph: the policy file to write (FILE.policy)")
    s.add_argument("--n", type=pos_int, default=None, help="policies to sample (default 64; not with --morph)")
    s.add_argument("--ddim-steps", type=pos_int, default=50)
    s.add_argument("--eta", type=unit_float, default=0.0, help="DDIM eta: 0 deterministic, 1 DDPM-like")
    s.add_argument("--at", choices=("val", "train"), default=None, help="whose conditions to sample at (default val)")
    s.add_argument("--morph", type=body_arg, default=None,
                   help="write one policy file (--out FILE.policy) for this body: A-J, 'A+3D', 'height=1.75,thigh=0.28'")
    s.add_argument("--terrain", type=terrain_arg, default=None, help="with --morph: 'SCALE,DEPTH[,SEED]' (default flat)")
    s.add_argument("--method", choices=("diffusion", "nearest", "linear"), default=None,
                   help="with --morph: the model (default), or a baseline on its training policies: the nearest "
                        "training body's policy, or a linear regression of theta on the condition")
    s.set_defaults(func=_cmd_dm_sample)


def _bench_sample(args: argparse.Namespace) -> dict:
    """Seconds to sample 64 policies with 50 DDIM steps from the ``small`` DiT (median of 3), with
    ``--threads`` torch threads (default: every core) and, in the same run, with one."""
    import os
    import statistics
    import time

    import torch

    from pdlib.diffusion.ddpm import GaussianDiffusion
    from pdlib.diffusion.dit import build_dit

    n, steps, cond_dim = 64, 50, 10
    threads = args.threads or os.cpu_count() or 1
    before = torch.get_num_threads()
    torch.manual_seed(args.seed)
    model = build_dit("small", cond_dim=cond_dim).eval()  # timing does not depend on the weights
    diffusion = GaussianDiffusion()
    cond = torch.rand(n, cond_dim) * 2 - 1

    def median_of_3(k: int) -> tuple[float, list[float]]:
        # on a busy machine more threads than free cores oversubscribe (measured 25 s instead of
        # 2.6 s beside a training job): measure on a quiet one
        torch.set_num_threads(k)
        runs = []
        for _ in range(3):
            t0 = time.perf_counter()
            diffusion.ddim_sample(model, cond, model.theta_dim, steps=steps, generator=torch.Generator().manual_seed(args.seed))
            runs.append(time.perf_counter() - t0)
        return statistics.median(runs), runs

    try:
        sec, runs = median_of_3(threads)
        sec1, runs1 = median_of_3(1) if threads != 1 else (sec, runs)
    finally:
        torch.set_num_threads(before)
    return {"target": "sample", "n": n, "ddim_steps": steps, "seconds": round(sec, 3), "threads": threads,
            "runs": [round(r, 3) for r in runs], "seconds_1_thread": round(sec1, 3), "size": "small"}  # fmt: skip


BENCH_TARGETS["sample"] = _bench_sample

####################################################################################################
# train / eval: imitation policies (pdlib.rl.ppo, pdlib.evaluation.evaluate)
####################################################################################################


def _cmd_eval(args: argparse.Namespace) -> int:
    from pdlib.evaluation import evaluate
    from pdlib.rl import policy

    over = {k: getattr(args, k) for k in ("morph", "motion", "terrain") if getattr(args, k)}
    if args.save and over:
        raise ValueError(f"--save keeps the policy's own evaluation in its file: drop --{' --'.join(over)} "
                         "(an evaluation on another body, clip or terrain is not its own)")
    pol = policy.load(policy.resolve(args.file))
    summary = evaluate.summary(pol, n=args.rollouts, seconds=args.seconds, seed=args.seed, progress=not args.json,
                               motion_metrics=not args.no_motion_metrics, **over)  # fmt: skip
    summary = dict(policy=str(args.file), **summary)
    if args.save:  # keep the numbers with the policy (its metadata "metrics", rewritten atomically)
        evaluate.store_summary(policy.resolve(args.file), pol, summary, seed=args.seed)
    print(json.dumps(summary) if args.json else "\n".join(f"{k}: {v}" for k, v in summary.items()))
    return 0


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a policy file: fall rate and tracking error over rollouts")
    p.add_argument("file", help="policy file, or a shipped name such as base/walk")
    p.add_argument("--rollouts", type=pos_int, default=256)
    p.add_argument("--seconds", type=pos_float, default=10.0)
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--morph", type=body_arg, default=None, help="run on another body (the naive default-policy baseline)")
    p.add_argument("--motion", type=motion_arg, default=None, help="score against another clip (e.g. a standing policy on walk)")
    p.add_argument("--terrain", type=terrain_arg, default=None, help="run on rough ground: 'SCALE,DEPTH[,SEED]'")
    p.add_argument("--json", action="store_true", help="print one JSON line")
    p.add_argument("--save", action="store_true", help="store the result in the policy file's metadata")
    p.add_argument("--no-motion-metrics", action="store_true", help="skip DTW and FMD (faster)")
    p.set_defaults(func=_cmd_eval)


def _cmd_curve(args: argparse.Namespace) -> int:
    from pdlib.evaluation import evaluate
    from pdlib.config import atomic_path

    rows = evaluate.snapshot_curve(args.run, n=args.rollouts, seconds=args.seconds, seed=args.seed)
    for r in rows:
        print(json.dumps(r))
    if args.into:
        into = Path(args.into)
        data = json.loads(into.read_text()) if into.is_file() else {}
        label = args.label or Path(args.run).name
        data[label] = rows
        with atomic_path(into) as tmp:
            Path(tmp).write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {into} [{label}]")
    return 0


def _add_curve(sub) -> None:
    p = sub.add_parser("curve", help="quality against wall time: evaluate a run's snapshots (JSON lines)")
    p.add_argument("run", help="run folder of `pdlib train` (its snapshots/ and final policy)")
    p.add_argument("--rollouts", type=pos_int, default=64, help="rollouts per snapshot")
    p.add_argument("--seconds", type=pos_float, default=10.0)
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--into", default=None, help="add the rows to this curves JSON ({label: rows})")
    p.add_argument("--label", default=None, help="the rows' label in --into (default: the run folder's name)")
    p.set_defaults(func=_cmd_curve)


####################################################################################################
# policy: check and upgrade policy files (pdlib.rl.policy)
####################################################################################################


def _cmd_policy(args: argparse.Namespace) -> int:
    import warnings

    from pdlib.rl import policy

    for f in args.files:
        path = policy.resolve(f)
        if args.policy_command == "recipe":
            print(f"# pdlib train --recipe FILE --out DIR: reruns {path.name}\n" + recipe_toml(read_recipe(str(path))), end="")
            continue
        if args.policy_command == "upgrade":
            print(f"{path}: {'upgraded to' if policy.upgrade(path) else 'already'} format version {policy.VERSION}")
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", policy.UncheckedMetadataWarning)
                pol = policy.load(path)
            m = pol.meta
            note = " (metadata unchecked: run `pdlib policy upgrade`)" if caught else ""
            print(f"{path}: ok, format {m['format_version']}{note}; {m.get('motion', '?')} on "
                  f"{m.get('name', path.stem)}, {m['num_params']} parameters, obs {m['obs_dim']}, "
                  f"sha256 {policy.file_sha256(path)[:12]}")  # fmt: skip
    return 0


def _add_policy(sub) -> None:
    p = sub.add_parser("policy", help="check or upgrade policy files")
    psub = p.add_subparsers(dest="policy_command", required=True)
    for name, text in (("check", "load each file and check every byte and field (exit 2 on the first bad one)"),
                       ("upgrade", "rewrite version-1 files as version 2 (metadata covered by the checksum)"),
                       ("recipe", "print the training recipe stored in a policy file, as a .toml for --recipe")):  # fmt: skip
        q = psub.add_parser(name, help=text)
        q.add_argument("files", nargs="+", help="policy files or shipped names (base/walk)")
        q.set_defaults(func=_cmd_policy)


####################################################################################################
# export: policies as ONNX models (pdlib.rl.export)
####################################################################################################


def _cmd_export(args: argparse.Namespace) -> int:
    from pdlib.rl import export, policy

    path = policy.resolve(args.file)
    out = export.export_file(path, args.onnx)
    res = {"onnx": str(out), "policy": str(path), "input": export.INPUT, "output": export.OUTPUT}
    if args.check:
        diff = export.max_difference(policy.load(path), out)
        res["max_abs_difference"] = diff
        if not diff <= args.check:
            raise ValueError(f"{out}: onnxruntime's actions differ from torch's by {diff:.3g} > {args.check:g}")
    print(json.dumps(res))
    return 0


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="a policy file (trained or generated) as an ONNX model: obs in, mean action out")
    p.add_argument("file", help="policy file, or a shipped name such as base/walk")
    p.add_argument("--onnx", required=True, metavar="OUT.onnx", help="the ONNX model to write")
    p.add_argument("--check", type=pos_float, nargs="?", const=1e-5, default=None, metavar="TOL",
                   help="run it with onnxruntime on random observations; fail if an action differs from torch's "
                        "by more than TOL (default 1e-5)")
    p.set_defaults(func=_cmd_export)


####################################################################################################
# set: build Policy-sets from a spec (pdlib.policyset.builder)
####################################################################################################


def _cmd_set(args: argparse.Namespace) -> int:
    from pdlib.policyset import builder as sets

    if len(args.spec) > 1:  # several sets, one after the other (a build queue), each as if alone
        clash = [f"--{k}" for k in ("out", "runs", "only") if getattr(args, k, None)]
        if clash:
            raise ValueError(f"{', '.join(clash)} name one set's folders or jobs: give one spec with them")
        specs = [sets.load_spec(s) for s in args.spec]  # every spec checked before the first job starts
        rc = 0
        for spec in specs:
            rc = max(rc, _cmd_set(argparse.Namespace(**{**vars(args), "spec": [str(spec.path)]})))
        return rc
    spec = sets.load_spec(args.spec[0])
    if args.set_command == "build":
        use_ray = args.ray is not None
        man = sets.build(spec, workers=args.workers, ray=use_ray, ray_address=args.ray or None, out=args.out,
                         runs=args.runs, only=args.only, progress=not args.no_progress, threads=args.threads)  # fmt: skip
        done = sum(1 for j in spec.jobs if j.name in man["jobs"])
        print(f"set {spec.name}: {done}/{len(spec.jobs)} jobs done; manifest {Path(args.out or spec.default_out()) / sets.MANIFEST}")
        return 0
    if args.set_command == "pca":
        return _set_pca(spec, args)
    if args.markdown:
        print(sets.report_markdown(spec, out=args.out), end="")
        return 0
    rows = sets.status(spec, out=args.out, runs=args.runs)
    if args.json:
        print(json.dumps(rows))
        return 0
    counts = {k: sum(r["state"] == k for r in rows) for k in ("done", "running", "started", "todo")}
    print(f"set {spec.name} ({spec.path}): " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    for r in rows:
        extra = ""
        if r["state"] == "done":
            num = lambda v, f: "n/a" if v is None else format(v, f)  # noqa: E731
            extra = (f"falls {r['fall_rate']:.3f}  track {r['tracking_error']:.3f} m  dtw_med {num(r['dtw_median'], '.3f')}  "
                     f"fmd {num(r['fmd'], '.1f')}  {r['samples'] / 1e6:.1f}M in {r['train_wall_s'] / 60:.1f} min"
                     + (f" ({r['train_cpu_s'] / 60:.1f} CPU min)" if r.get("train_cpu_s") else "")
                     + ("  FLAGGED" if r["flagged"] else "")
                     + ("  reused" if r.get("reused_from") else ""))  # fmt: skip
        elif "samples" in r:
            extra = f"{r['samples'] / 1e6:.2f}M samples, {r['train_wall_s'] / 60:.1f} min so far"
        print(f"  {r['job']:<22} {r['split']:<5} {r['state']:<8} {extra}")
    _print_reused(rows)
    left = sets.time_left(rows, workers=2)
    if left is not None and left["jobs_left"] > 0:
        print(f"about {left['minutes']:.0f} min left with 2 workers ({2 * left['minutes']:.0f} with 1): "
              f"{left['jobs_left']:.1f} jobs of a median {left['median_job_minutes']:.1f} min")  # fmt: skip
    return 0


def _print_reused(rows: list[dict]) -> None:
    """One line per set that lent files: how many, and the first job's name there (``--json`` names each)."""
    by_set: dict[str, list[tuple[str, str]]] = {}
    for r in rows:
        if r.get("reused_from"):
            by_set.setdefault(r["reused_from"]["set"], []).append((r["job"], r["reused_from"]["job"]))
    for src, pairs in by_set.items():
        job, theirs = pairs[0]
        print(f"reused: {len(pairs)} file(s) of jobs trained the same way in {src} (e.g. {job} = {src}/{theirs}; "
              "--json names each)")


def _set_pca(spec, args: argparse.Namespace) -> int:
    from pdlib.policyset import dataset
    from pdlib.policyset import pca as PC
    from pdlib.policyset.builder import MANIFEST

    folder = Path(args.out or spec.default_out())
    if not (folder / MANIFEST).is_file():
        raise FileNotFoundError(f"set {spec.name} has no built job yet ({folder}): build some with "
                                f"`pdlib set build {spec.name}`")  # fmt: skip
    ps = dataset.load([folder], split=None)  # every built job, train and test, whatever its falls
    built = len(ps)
    if args.like:  # the same (motion, seed) pairs as another set's built jobs: like with like
        ps = PC.subset_like(ps, dataset.load([args.like], split=None))
        if len(ps) < 2:
            raise ValueError(f"set {spec.name} has {len(ps)} built job of the motions and seeds built in "
                             f"{args.like}: PCA needs at least 2")  # fmt: skip
    r = dict(set=spec.name, built=built, jobs=len(spec.jobs), like=args.like, **PC.set_report(ps, k=args.k))
    if args.json:
        print(json.dumps(r))
        return 0
    n = ", ".join(f"{m} {c}" for m, c in r["motions"].items())
    comps = r["components_for"]
    like = f"; on the {r['policies']} of the motions and seeds built in {args.like}" if args.like else ""
    print(f"set {spec.name}: {r['built']} of {r['jobs']} jobs built{like} ({n})")
    print(f"  first {r['k']} components: {100 * r['share_k']:.1f} % of the variance; "
          f"{100 * r['threshold']:.0f} % at {comps} components (of at most {r['max_components']})")
    if r["between_share"] is not None:
        print(f"  the motions' means: {100 * r['between_share']:.1f} % of the variance; any {r['k']} components "
              f"hold at most {100 * r['bound_k']:.1f} % (Ky Fan)")
    sil = r["silhouette_2d"]
    print(f"  2-D silhouette by motion: {'n/a (one policy per motion or one motion)' if sil is None else f'{sil:.3f}'}")
    return 0


def _add_set(sub) -> None:
    p = sub.add_parser("set", help="build a Policy-set from a spec (many resumable training jobs) or show its status")
    ssub = p.add_subparsers(dest="set_command", required=True)
    for name, text in (("build", "run every job of the set that is not finished (resumable: rerun after a kill)"),
                       ("status", "done / running / started / to-do, with each finished job's metrics"),
                       ("pca", "the PCA of the built policies (Figs. 3, 5): the first 12 components' share, the "
                               "components reaching 80 %, the 2-D silhouette by motion")):  # fmt: skip
        q = ssub.add_parser(name, help=text)
        q.add_argument("spec", nargs="+", help="a set spec (.toml) or a shipped one's name (walk_morph); several: "
                                                "one after the other (a build queue)")
        q.add_argument("--out", default=None, help="the set's folder (default: pdlib/data/policies/<name> for a "
                                                   "shipped spec, else <spec folder>/<name>)")
        q.add_argument("--runs", default=None, help="where the jobs' run folders go (default runs/sets/<name>)")
        if name == "build":
            q.add_argument("--workers", type=pos_int, default=1, help="jobs run at once; the cores are split between them")
            q.add_argument("--threads", type=pos_int, default=None,
                           help="MuJoCo threads per job (default: the cores over --workers; the policies do not depend on it)")
            q.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                           help="run the jobs as Ray tasks: a local Ray, or the cluster at ADDRESS (e.g. auto)")
            q.add_argument("--only", nargs="+", default=None, metavar="JOB", help="build just these jobs")
            q.add_argument("--no-progress", action="store_true")
        elif name == "status":
            q.add_argument("--json", action="store_true", help="print the rows as one JSON list")
            q.add_argument("--markdown", action="store_true",
                           help="print the build sessions and the finished jobs as markdown tables")
        else:
            q.add_argument("--json", action="store_true", help="print one JSON object per set")
            q.add_argument("--k", type=pos_int, default=12, help="the components whose share is reported (paper: 12)")
            q.add_argument("--like", default=None, metavar="SET",
                           help="only the jobs whose motion and seed SET has built (compare two sets on the same jobs)")
        q.set_defaults(func=_cmd_set)


def _bench_sim(args: argparse.Namespace) -> dict:
    from pdlib import bench

    return bench.sim(num_envs=args.envs, seed=args.seed, threads=args.threads)


BENCH_TARGETS["sim"] = _bench_sim


def _bench_train(args: argparse.Namespace) -> dict:
    from pdlib import bench
    from pdlib.config import get_profile

    its = args.iterations or (4 if get_profile(args.profile) == "quick" else 40)
    return bench.train(iterations=its, seed=args.seed, threads=args.threads, num_envs=args.envs)


BENCH_TARGETS["train"] = _bench_train


def _bench_workers(args: argparse.Namespace) -> dict:
    from pdlib import bench

    return bench.workers(iterations=args.iterations or 20, seed=args.seed)


def _bench_ray(args: argparse.Namespace) -> dict:
    from pdlib import bench

    return bench.ray_overhead(seed=args.seed)


BENCH_TARGETS["workers"] = _bench_workers  # one training process on every core vs one per core
BENCH_TARGETS["ray"] = _bench_ray  # seconds Ray adds to one set job
BENCH_TARGETS["sb3"] = lambda args: __import__("pdlib.bench", fromlist=["sb3"]).sb3(seed=args.seed)  # SB3 on Imitation-v0


####################################################################################################
# entry point
####################################################################################################

COMMANDS = [_add_info, _add_reproduce, add_train_parser, _add_eval, _add_curve, _add_policy, _add_export, _add_set, _add_bench,
            _add_dm]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="pdlib", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"pdlib {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse: a bad command line (one line already on stderr), --help, --version
        return int(e.code or 0)
    if getattr(args, "recipe", None):
        try:  # the recipe's options first, the ones typed here after them (argparse: the last one wins)
            rec = read_recipe(args.recipe)
        except (ValueError, FileNotFoundError) as e:
            print(f"pdlib train: error: {_one_line(e)}", file=sys.stderr)
            return 2
        i = argv.index("train") + 1
        stages = rec.pop("stage", None) or [{}]
        for k, stage in enumerate(stages):  # a staged recipe: each stage resumes the run folder of the last
            try:
                args = build_parser().parse_args(argv[:i] + recipe_argv({**rec, **stage}) + argv[i:])
            except SystemExit as e:
                return int(e.code or 0)
            if len(stages) > 1:
                print(f"pdlib train: recipe stage {k + 1}/{len(stages)}", file=sys.stderr)
            rc = _run(args)
            if rc != 0 or k == len(stages) - 1:
                return rc
    return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, ImportError, OSError) as e:
        # Bad input and missing pieces get one clear line, not a traceback.
        if args.debug:
            raise
        print(f"pdlib {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pdlib {args.command}: interrupted (what was finished is kept; rerun to resume)", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - a bug of ours: still one line, the traceback on request
        if args.debug:
            raise
        print(f"pdlib {args.command}: internal error: {type(e).__name__}: {_one_line(e)} (rerun with "
              "pdlib --debug ... for the traceback, and please report it)", file=sys.stderr)  # fmt: skip
        return 2


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


if __name__ == "__main__":
    raise SystemExit(main())
