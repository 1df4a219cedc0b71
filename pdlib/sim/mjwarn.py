"""MuJoCo's warnings, counted instead of flooding the terminal.

A policy that makes the simulation blow up (a bad sample, a body far from the training set)
triggers MuJoCo's "Nan, Inf or huge value in QACC" warning at every step of every diverging
character: thousands of lines on stdout and a ``MUJOCO_LOG.TXT`` in the current folder. pdlib
already detects and counts these rollouts (``diverged`` among a rollout's fall causes, and the
``diverged`` column of a training log), so :func:`install` replaces MuJoCo's handler with one that
counts every warning and prints each kind once to stderr, with that note. Set
``PDLIB_MUJOCO_WARNINGS=all`` to print every warning as MuJoCo would (without the log file).
"""

from __future__ import annotations

import os
import re
import sys
import threading
from collections import Counter

_counts: Counter = Counter()
_lock = threading.Lock()
_installed = False


def kind(message: str) -> str:
    """The warning without its numbers (``"Nan, Inf or huge value in QACC at DOF #..."``)."""
    return re.sub(r"[-+]?\d+(\.\d+)?", "#", message.strip())


def _handler(message: str) -> None:
    k = kind(message)
    with _lock:
        _counts[k] += 1
        first = _counts[k] == 1
    if first or os.environ.get("PDLIB_MUJOCO_WARNINGS") == "all":
        tail = "" if not first or os.environ.get("PDLIB_MUJOCO_WARNINGS") == "all" else (
            " (shown once: pdlib counts such rollouts as 'diverged'; PDLIB_MUJOCO_WARNINGS=all prints every one)")
        print(f"MuJoCo warning: {message.strip()}{tail}", file=sys.stderr, flush=True)


def install() -> None:
    """Install the counting handler (once per process; later calls do nothing)."""
    global _installed
    if _installed:
        return
    import mujoco

    mujoco.set_mju_user_warning(_handler)
    _installed = True


def counts() -> dict[str, int]:
    """``{warning kind: times seen}`` in this process."""
    with _lock:
        return dict(_counts)
