"""The ``pdlib train`` options: argument types, the option list, recipes, and running a parsed
command. The CLI (:mod:`pdlib.cli`) and the set builder (:mod:`pdlib.policyset.builder`, whose every job is a
``pdlib train`` run) both use this module, so neither imports the other.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

####################################################################################################
# Argument types: every value is checked while parsing, before a command creates anything
####################################################################################################


def _number(text: str, kind=float, low=None, high=None, low_open=False, what="a number"):
    try:
        v = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    if low is not None and (v <= low if low_open else v < low) or high is not None and v > high:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return v


def pos_int(text):
    return _number(text, int, 1, what="a positive integer")


def nonneg_int(text):
    return _number(text, int, 0, what="an integer >= 0")


def pos_float(text):
    return _number(text, float, 0.0, low_open=True, what="a finite number > 0")


def nonneg_float(text):
    return _number(text, float, 0.0, what="a finite number >= 0")


def unit_float(text):
    return _number(text, float, 0.0, 1.0, what="a number in [0, 1]")


def samples_arg(text):
    try:
        return parse_samples(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--samples ")) from None


def _checked_by(parse):
    """An argparse type that keeps the text but checks it with ``parse`` (a ValueError: one line)."""

    def check(text):
        try:
            parse(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text

    return check


def body_arg(text):
    """A body in the kit's syntax (``character.get_morphology``), kept as text."""
    from pdlib.body import character

    return _checked_by(character.get_morphology)(text)


def terrain_arg(text):
    """A terrain, ``"flat"`` or ``"SCALE,DEPTH[,SEED]"`` (``Terrain.parse``), kept as text."""
    from pdlib.body.terrain import Terrain

    return _checked_by(Terrain.parse)(text)


def motion_arg(text):
    from pdlib.body import motion

    known = motion.known_motions()
    if text not in known:
        raise argparse.ArgumentTypeError(f"unknown motion {text!r}: use one of {', '.join(known)}")
    return text


class Parser(argparse.ArgumentParser):
    """Errors in one line on stderr (exit status 2), never the usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_samples(text: str) -> int:
    """``"20M"``, ``"500k"``, ``"1e6"`` or ``"4096"`` -> an int number of samples."""
    t = str(text).strip().lower().replace("_", "")
    mult = {"k": 1_000, "m": 1_000_000, "g": 1_000_000_000}.get(t[-1:], 1)
    try:
        n = int(float(t[:-1] if mult > 1 else t) * mult)
    except ValueError:
        raise ValueError(f"--samples {text!r}: use a number such as 4096, 500k or 20M") from None
    if n < 1:
        raise ValueError(f"--samples must be positive, got {text!r}")
    return n


# options of `pdlib train` that say where and how verbosely, not what is trained (not in a recipe)
_NOT_RECIPE = ("command", "func", "out", "restart", "no_progress", "debug", "recipe", "threads")


def train_recipe(args: argparse.Namespace) -> dict:
    """The options of a ``pdlib train`` call that decide what it trains: its recipe, stored in
    the policy's metadata (``recipe``) with the code version that ran it."""
    from pdlib.config import loaded_code_version

    rec = {k: v for k, v in vars(args).items() if k not in _NOT_RECIPE}
    rec["code_version"] = loaded_code_version()  # the code that runs, not the checkout now
    return rec


def read_recipe(path: str) -> dict:
    """The train options of a recipe: a ``.toml`` file of ``pdlib train`` options, or a policy file
    (its metadata's ``recipe``). Unknown option names are an error naming them."""
    import tomllib

    from pdlib.rl import policy

    p = Path(path)
    if p.suffix == ".toml":
        if not p.is_file():
            raise FileNotFoundError(f"no recipe file {p}")
        try:
            rec = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"recipe {p} is not valid TOML ({e})") from None
    else:
        meta = policy.load(policy.resolve(path)).meta
        if "recipe" not in meta:
            raise ValueError(f"{path} holds no recipe (trained before recipes were recorded): see its .recipe.toml")
        rec = dict(meta["recipe"])
    rec.pop("code_version", None)
    stages = rec.pop("stage", None)
    known = train_option_names() - {"out", "restart", "no_progress"}
    for where, d in [("", rec)] + [(f" [[stage]] {i + 1}", st) for i, st in enumerate(stages or [])]:
        if not isinstance(d, dict):
            raise ValueError(f"recipe {path}{where}: must be a table of train options")
        unknown = sorted(k for k in d if k.replace("-", "_") not in known)
        if unknown:
            raise ValueError(f"recipe {path}{where}: unknown train options {unknown} (known: {', '.join(sorted(known))})")
    out = {k.replace("-", "_"): v for k, v in rec.items()}
    if stages is not None:
        if not isinstance(stages, list) or not stages:
            raise ValueError(f"recipe {path}: 'stage' must be a list of tables ([[stage]])")
        out["stage"] = [{k.replace("-", "_"): v for k, v in st.items()} for st in stages]
    return out


def recipe_argv(rec: dict) -> list[str]:
    """Train options as command-line flags (so they are checked as if typed)."""
    out = []
    for k, v in rec.items():
        flag = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            out += [flag] if v else []
        elif v is not None:
            out += [flag, str(v)]
    return out


def recipe_toml(rec: dict) -> str:
    """A recipe as the text of a ``.toml`` file (what ``pdlib train --recipe`` reads)."""
    lines = []
    for k, v in rec.items():
        if v is None:
            continue
        lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines) + "\n"


def train_from_args(args: argparse.Namespace, meta: dict | None = None):
    """Run ``pdlib train`` with parsed arguments (the CLI and the set builder both call this);
    returns the policy file's path."""
    from pdlib.sim import env
    from pdlib.rl import ppo

    if args.lr_actor is not None and not args.lr_actor > 0:
        raise ValueError(f"--lr-actor must be > 0, got {args.lr_actor}")
    from pdlib.rl import policy

    cnp = None if args.cnp in (None, "none") else args.cnp
    if cnp == "tpose":
        cnp = "base/tpose"
    if cnp is not None:
        policy.resolve(cnp)  # a missing CNP is an error before the run folder exists
    env_cfg = env.EnvConfig(motion=args.motion, morph=args.morph, terrain=args.terrain, reward=args.reward,
                            pose_reward=args.pose_reward, fall_height=args.fall_height,
                            max_root_drift=args.max_root_drift, max_pose_error=args.max_pose_error,
                            max_trunk_drop=args.max_trunk_drop, heading=args.heading,
                            **({} if args.threads is None else dict(nthread=args.threads)))  # fmt: skip
    cfg = ppo.PPOConfig(samples=parse_samples(args.samples), seed=args.seed, arch=args.arch,
                        num_envs=args.num_envs, cnp_lambda=args.cnp_lambda if cnp else 0.0, cnp_recentre=args.cnp_recentre,
                        cnp_decoupled=not args.cnp_in_adam,
                        max_wall_s=60.0 * args.max_minutes if args.max_minutes else float("inf"),
                        snapshot_every_s=60.0 * args.snapshot_minutes,
                        **({} if args.lr_actor is None else dict(lr_actor=args.lr_actor)))  # fmt: skip
    meta = dict(meta or {}, recipe=train_recipe(args))
    return ppo.train(env_cfg, cfg, args.out, cnp=cnp, resume=not args.restart, progress=not args.no_progress,
                     name=args.name, meta=meta)  # fmt: skip


def train_option_names() -> set[str]:
    """The option names (argparse dests, with underscores) of ``pdlib train``."""
    sub = argparse.ArgumentParser().add_subparsers()
    add_train_parser(sub)
    p = sub.choices["train"]
    return {a.dest for a in p._actions if a.dest not in ("help",)} - set(_NOT_RECIPE) | {"out", "restart", "no_progress",
                                                                                   "threads"}


def add_train_parser(sub) -> None:
    """Add the ``train`` sub-command (its options) to ``sub``, an argparse subparsers object."""
    from pdlib.config import dataclass_fields

    E, T = dataclass_fields("pdlib.sim.env", "EnvConfig"), dataclass_fields("pdlib.rl.ppo", "PPOConfig")
    p = sub.add_parser("train", help="train an imitation policy with PPO (+ CNP); resumable")
    p.add_argument("--motion", type=motion_arg, default=E["motion"][0], help="clip name or 'tpose'")
    p.add_argument("--morph", type=body_arg, default=E["morph"][0],
                   help="body: preset letter A-J, 'A+X', 'A+3X' or 'height=1.8,thigh=0.28'")
    p.add_argument("--terrain", type=terrain_arg, default=E["terrain"][0], help="'flat' or 'SCALE,DEPTH[,SEED]'")
    p.add_argument("--cnp", default="tpose", help="CNP policy file or shipped name ('tpose' = base/tpose; 'none')")
    p.add_argument("--cnp-lambda", type=nonneg_float, default=T["cnp_lambda"][0], help=T["cnp_lambda"][1])
    p.add_argument("--cnp-recentre", default=T["cnp_recentre"][0], choices=["auto", "always", "never"],
                   help="shift the CNP's output bias to the clip's mean pose (auto: if the CNP's motion differs)")
    p.add_argument("--cnp-in-adam", action="store_true",
                   help="add the CNP term to Adam's loss instead of a decoupled step (measured: worse, see README)")
    p.add_argument("--pose-reward", default=E["pose_reward"][0], choices=["hinge", "rotation"],
                   help="pose term: per-hinge errors, or per-joint rotation angles as DeepMimic (used for dance_a)")
    p.add_argument("--fall-height", type=pos_float, default=E["fall_height"][0], metavar="M",
                   help="end a training episode when the root is M metres below the reference's "
                        "(evaluation always uses 0.5)")
    p.add_argument("--max-root-drift", type=pos_float, default=E["max_root_drift"][0], metavar="M",
                   help="also end a training episode when the root strays M metres from the reference path "
                        "(used for cartwheel; evaluation never does)")
    p.add_argument("--max-pose-error", type=pos_float, default=E["max_pose_error"][0], metavar="M",
                   help="also end a training episode when the pose error (the evaluation's tracking error) "
                        "exceeds M metres (evaluation never does)")
    p.add_argument("--max-trunk-drop", type=pos_float, default=E["max_trunk_drop"][0], metavar="M",
                   help="also end a training episode when the root, chest or neck is M metres below the "
                        "reference's height for it (tried for cartwheel; evaluation never does)")
    p.add_argument("--heading", default=E["heading"][0], choices=["swing_twist", "x_axis"],
                   help="heading frame of the observations (default: the CNP's, else swing_twist; "
                        "x_axis is the frame of the policies shipped before it was recorded)")
    p.add_argument("--samples", type=samples_arg, default=T["samples"][0], help="environment steps, e.g. 500k, 20M")
    p.add_argument("--seed", type=nonneg_int, default=T["seed"][0], help=T["seed"][1])
    p.add_argument("--arch", default=T["arch"][0], choices=["compact", "big"], help=T["arch"][1])
    p.add_argument("--reward", default=E["reward"][0], choices=["tracking", "amp"], help=E["reward"][1])
    p.add_argument("--num-envs", type=pos_int, default=T["num_envs"][0], help=T["num_envs"][1])
    p.add_argument("--threads", type=pos_int, default=None,
                   help="threads of the physics pool (default: every core; the set builder splits the cores)")
    p.add_argument("--lr-actor", type=pos_float, default=None,
                   help="actor step size (default 1e-4, PPOConfig; the output bias gets x bias_lr_mult); "
                        "on resume it replaces the checkpoint's")
    p.add_argument("--max-minutes", type=pos_float, default=None, help="stop after this much training wall time")
    p.add_argument("--snapshot-minutes", type=nonneg_float, default=0.0, help="keep a policy snapshot this often")
    p.add_argument("--name", default=None, help="policy file name (default: the motion)")
    p.add_argument("--out", required=True, help="run folder (checkpoint.pt, log.csv, <name>.policy)")
    p.add_argument("--recipe", default=None, metavar="FILE",
                   help="take every option from a recipe (a .toml of train options, or a policy file, whose "
                        "metadata holds the recipe that made it); options given here override it")
    p.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    print(f"wrote {train_from_args(args)}")
    return 0


def parse_train_args(argv: list[str]) -> argparse.Namespace:
    """``pdlib train`` options (without the word ``train``) parsed as the CLI parses them."""
    sub = Parser(prog="pdlib").add_subparsers(dest="command", required=True, parser_class=Parser)
    add_train_parser(sub)
    ns = sub.choices["train"].parse_args(argv)
    ns.command, ns.debug = "train", False
    return ns

