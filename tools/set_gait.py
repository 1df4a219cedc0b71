"""Add the gait numbers (forward speed and step frequency, the policy's and its reference's) to
the manifest entries of a set built before the set builder recorded them (session 18).

    python tools/set_gait.py motions              # every finished job without them
    python tools/set_gait.py motions --check      # exit 1 if some finished job lacks them

For each such job it reruns the job's own evaluation rollouts (the spec's ``[eval]``: 256 seeded
rollouts of 10 s, seed 0; the same seeded rollouts ``pdlib eval`` and the builder ran, so the same
trajectories) with the trajectories recorded, and writes what the builder now writes
(``evaluate.gait_summary``: ``forward_speed``, ``ref_forward_speed``, ``speed_ratio``,
``step_frequency``, ``ref_step_frequency``) into the entry, under the manifest's lock. The policy
files are not touched (their SHA-256 stays). It refuses to run while a job of the set is
running: a builder started before this change keeps its own copy of the manifest and would
write it over these numbers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm.auto import tqdm

from pdlib.evaluation import evaluate as E
from pdlib.policyset import builder as B
from pdlib.rl import policy as P

FIELDS = B.GAIT_FIELDS
"""manifest entry key -> the key of ``evaluate.gait_summary`` it holds (as ``builder.run_job``)"""


def missing(spec: B.SetSpec, out: Path) -> list[str]:
    man = B.read_manifest(out, spec)
    return [j.name for j in spec.jobs if j.name in man["jobs"] and "forward_speed" not in man["jobs"][j.name]]


def add_gait(spec: B.SetSpec, out: Path, runs: Path, progress: bool = True) -> list[str]:
    """Measure and write the gait of every finished job that lacks it; returns those jobs."""
    busy = [j.name for j in spec.jobs if B.is_running(runs / j.name)]
    if busy:
        raise SystemExit(f"set {spec.name}: {', '.join(busy)} running; run this when its build has stopped")
    todo = missing(spec, out)
    ev = spec.eval
    for name in tqdm(todo, desc=f"gait of {spec.name}", unit="policy", disable=not progress):
        with B._manifest_lock(out):
            e = B.read_manifest(out, spec)["jobs"][name]
        pol = P.load(out / e["file"])
        res = E.rollouts(pol, n=ev["rollouts"], seconds=ev["seconds"], seed=ev["seed"], record=True)
        g = E.gait_summary(res)
        with B._manifest_lock(out):
            man = B.read_manifest(out, spec)
            man["jobs"][name].update(B.gait_fields(g))
            B._write_manifest(man, out)
    return todo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("set", help="a set spec's name or path")
    ap.add_argument("--out", default=None, help="the set's folder (default: the spec's)")
    ap.add_argument("--runs", default=None, help="its run folders (default runs/sets/<name>)")
    ap.add_argument("--check", action="store_true", help="only say how many finished jobs lack the gait")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    spec = B.load_spec(a.set)
    out = Path(a.out) if a.out else spec.default_out()
    if a.check:
        todo = missing(spec, out)
        print(f"set {spec.name}: {len(todo)} finished job(s) without the gait" + (f": {', '.join(todo)}" if todo else ""))
        return int(bool(todo))
    runs = Path(a.runs) if a.runs else Path("runs") / "sets" / spec.name
    done = add_gait(spec, out, runs.resolve(), progress=not a.no_progress)
    print(f"set {spec.name}: gait added to {len(done)} job(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
