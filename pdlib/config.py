"""Run profiles and project paths.

One code path, two budgets: the ``quick`` profile (CI, a first look: minutes) and the ``full``
profile (the reproduction). Choose with the environment variable ``PDLIB_PROFILE`` or the
``--profile`` flag of the CLI. Everything that has a budget reads it from here.
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
from pathlib import Path

PROFILES = ("quick", "full")


def get_profile(profile: str | None = None) -> str:
    """The active profile: ``profile`` if given, else ``$PDLIB_PROFILE``, else ``"full"``."""
    p = profile or os.environ.get("PDLIB_PROFILE", "full")
    if p not in PROFILES:
        raise ValueError(f"unknown profile {p!r}: choose one of {PROFILES} (env PDLIB_PROFILE)")
    return p


def repo_root() -> Path | None:
    """The source checkout this package runs from, or None for an installed wheel."""
    root = Path(__file__).resolve().parent.parent
    return root if (root / "pyproject.toml").is_file() else None


QUICK_FIGURES = "runs/figures_quick"
"""where the quick profile's figures go (under the checkout, git-ignored), so that a smoke run
never overwrites the full profile's committed ones in ``figures/``"""


def figures_dir() -> Path:
    """Where figures are written: ``$PDLIB_FIGURES``; else, in the quick profile,
    ``<repo>/runs/figures_quick``; else ``<repo>/figures`` (outside a checkout: the same under
    the current folder)."""
    env = os.environ.get("PDLIB_FIGURES")
    if env:
        d = Path(env)
    else:
        base = repo_root() or Path.cwd()
        d = base / QUICK_FIGURES if get_profile() == "quick" else base / "figures"
    d.mkdir(parents=True, exist_ok=True)
    return d


@contextlib.contextmanager
def profile_scope(profile: str):
    """Within the block, ``$PDLIB_PROFILE`` is ``profile`` (what :func:`get_profile` and
    :func:`figures_dir` read); restored after."""
    profile = get_profile(profile)
    old = os.environ.get("PDLIB_PROFILE")
    os.environ["PDLIB_PROFILE"] = profile
    try:
        yield profile
    finally:
        if old is None:
            os.environ.pop("PDLIB_PROFILE", None)
        else:
            os.environ["PDLIB_PROFILE"] = old


NO_PROGRESS_ENV = "PDLIB_NO_PROGRESS"
"""set to 1 (``pdlib reproduce --no-progress`` does, for itself and its subprocesses): no progress
bar anywhere in pdlib, whatever a caller asks (logs of long runs on a cluster or in the background)"""


def progress_bar(*args, disable: bool = False, **kwargs):
    """``tqdm.auto.tqdm(*args, **kwargs)``, disabled when ``disable`` or ``$PDLIB_NO_PROGRESS``
    is set: every progress bar of pdlib is made here."""
    from tqdm.auto import tqdm

    return tqdm(*args, disable=disable or os.environ.get(NO_PROGRESS_ENV, "") not in ("", "0"), **kwargs)


# What a "-dirty" code version means: local changes to the code that makes policies. A set build
# writes new policies and its manifest into the checkout it runs from, and the docs change beside
# it; those are outputs, not code, and do not make the build's code dirty.
CODE_PATHS = ("pdlib", "tools", "pyproject.toml", ":(exclude)pdlib/data/policies")


def code_version(root: Path | None = None) -> str:
    """``pdlib <version>`` and, in a git checkout, the commit, with ``-dirty`` where the code
    (:data:`CODE_PATHS`: the package, its tools and its build file, not the shipped policies, the
    docs or the notebooks) has uncommitted changes."""
    import subprocess

    from pdlib import __version__

    root = repo_root() if root is None else Path(root)
    if root is None or not (root / ".git").exists():
        return f"pdlib {__version__}"

    def git(*a: str) -> str:
        return subprocess.run(["git", "-C", str(root), *a], capture_output=True, text=True, timeout=10).stdout.strip()

    try:
        rev = git("describe", "--always")
        if rev and git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS):
            rev += "-dirty"
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"pdlib {__version__}" + (f" ({rev})" if rev else "")


@functools.lru_cache(maxsize=1)
def loaded_code_version() -> str:
    """:func:`code_version` when this process first asked: the code it runs. The training
    modules ask when they are imported (``pdlib.rl.ppo``), so a set build's worker that lives
    across commits keeps saying the commit whose code it loaded."""
    return code_version()


_CHECKOUT_ASKED: list = []  # [(time.monotonic(), code_version())] of the last software_versions() call


def software_versions(max_age_s: float = 0.0) -> dict:
    """What made a file, as policy files record it (``made_with``): ``code``, the code this
    process runs (:func:`loaded_code_version`), and ``checkout``, the checkout's version when the
    file is written, where it has moved on since (a set build's worker lives across commits);
    and the versions of Python, NumPy, PyTorch and MuJoCo (read once per process).
    ``max_age_s``: the checkout's version may be the one asked at most that long ago (a file
    rewritten every training iteration need not ask git each time)."""
    now_t = time.monotonic()
    if _CHECKOUT_ASKED and now_t - _CHECKOUT_ASKED[0][0] <= max_age_s:
        now = _CHECKOUT_ASKED[0][1]
    else:
        now = code_version()
        _CHECKOUT_ASKED[:] = [(now_t, now)]
    loaded = loaded_code_version()
    return {"code": loaded, **({"checkout": now} if now != loaded else {}), **_library_versions()}


@functools.lru_cache(maxsize=1)
def _library_versions() -> dict:
    import platform

    import mujoco
    import numpy
    import torch

    return {"python": platform.python_version(), "numpy": numpy.__version__, "torch": torch.__version__,
            "mujoco": mujoco.__version__}  # fmt: skip


CONSTRAINTS_FILE = "constraints.txt"
"""The library versions of the last full reproduction, pinned for ``pip install -c`` (repo root)"""


def pinned_versions(path: str | Path | None = None) -> dict[str, str]:
    """``{package: version}`` of the ``name==version`` lines of :data:`CONSTRAINTS_FILE` (default:
    the checkout's; ``{}`` where there is none, e.g. an installed wheel). Other lines are refused."""
    if path is None:
        root = repo_root()
        if root is None or not (root / CONSTRAINTS_FILE).is_file():
            return {}
        path = root / CONSTRAINTS_FILE
    pins = {}
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        if not sep or not name.strip() or not version.strip():
            raise ValueError(f"{path}:{n}: expected 'package==version', got {line!r}")
        pins[name.strip().lower()] = version.strip()
    return pins


def _same_release(installed: str, pinned: str) -> bool:
    """``2.13.0+cpu`` is ``2.13.0`` (a local build label, as pip's ``==`` reads it)."""
    return installed.split("+", 1)[0] == pinned.split("+", 1)[0]


def version_mismatches(installed: dict[str, str | None], pins: dict[str, str]) -> list[str]:
    """``"mujoco 4.1.0 (the figures: 4.2.0)"`` for every pinned package whose installed version
    differs (``installed``: ``{package: version}``, a missing package as ``None``; ``pins``:
    :func:`pinned_versions`)."""
    out = []
    for name, want in pins.items():
        have = installed.get(name)
        if have is None or not _same_release(have, want):
            out.append(f"{name} {have or 'missing'} (the figures: {want})")
    return out


def dataclass_fields(module: str, cls: str) -> dict[str, tuple[object, str]]:
    """``{field: (default, docstring)}`` of a config dataclass, read from its source without
    importing the module (so ``pdlib --help`` stays instant while the CLI takes every default and
    help text from the dataclass: one source). Fields without a literal default are left out."""
    import ast
    import importlib.util

    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ImportError(f"no module {module}")
    tree = ast.parse(Path(spec.origin).read_text())
    node = next((n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls), None)
    if node is None:
        raise ValueError(f"{module} has no class {cls}")
    out: dict[str, tuple[object, str]] = {}
    body = node.body
    for i, stmt in enumerate(body):
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and stmt.value is not None):
            continue
        try:
            default = ast.literal_eval(stmt.value)
        except ValueError:
            continue
        nxt = body[i + 1] if i + 1 < len(body) else None
        doc = nxt.value.value if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant) \
            and isinstance(nxt.value.value, str) else ""  # fmt: skip
        out[stmt.target.id] = (default, " ".join(doc.split()))
    return out


def data_dir() -> Path:
    """Data shipped inside the package (policies, encoder weights)."""
    return Path(__file__).resolve().parent / "data"


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Write a file atomically: ``with atomic_path(p) as tmp: <write tmp>``.

    ``tmp`` is a hidden file in the same folder with the same suffix (so writers that pick a
    format from the name still work); on success it replaces ``path`` with ``os.replace``, on
    an exception it is removed and ``path`` is left as it was. A kill mid-write never leaves a
    half-written ``path``: what was already trained or rendered is not lost.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
