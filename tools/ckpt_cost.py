"""The per-iteration cost of a training run's checkpoint and of its policy file's ``made_with``,
as the log grows (issue 16): what ``ppo.train`` writes after every iteration, timed on a real
checkpoint with its log cut to ``--rows`` rows. Run it in each checkout to compare, alternately::

    for r in 1 2; do
      (cd OLD_CHECKOUT && python /path/to/tools/ckpt_cost.py runs/sets/S/JOB/checkpoint.pt --rows 1000)
      (cd . && python tools/ckpt_cost.py runs/sets/S/JOB/checkpoint.pt --rows 1000)
    done

It imports the ``pdlib`` of the current directory (put it first on ``sys.path``); prints the
median of ``--repeat`` writes in milliseconds.
"""

from __future__ import annotations

import argparse
import inspect
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.getcwd())

import torch  # noqa: E402

from pdlib import config  # noqa: E402
from pdlib.rl import ppo  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a training run's checkpoint.pt")
    ap.add_argument("--rows", type=int, default=None, help="log rows to keep (default: all)")
    ap.add_argument("--repeat", type=int, default=20)
    a = ap.parse_args(argv)
    ck = torch.load(a.checkpoint, weights_only=False)
    load = getattr(ppo, "_load_state", lambda d: ppo.TrainState(**d))
    st = load(ck["state"])
    st.log = st.log[: a.rows] if a.rows is not None else st.log
    # this checkout's policy-file call: at most once a minute where it can (the last write asks afresh)
    ask = "max_age_s" in inspect.signature(config.software_versions).parameters
    ts = []
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "checkpoint.pt"
        for _ in range(a.repeat):
            t = time.perf_counter()
            ppo._atomic_torch_save(dict(ck, state=ppo._state_dict(st)), out)
            config.software_versions(max_age_s=60.0) if ask else config.software_versions()
            ts.append(time.perf_counter() - t)
    print(f"{config.code_version()}: {1000 * statistics.median(ts):.1f} ms per iteration with {len(st.log)} log rows "
          f"(median of {a.repeat})")  # fmt: skip


if __name__ == "__main__":
    main()
