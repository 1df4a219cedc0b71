"""A built set job trained on past its budget: does more training change what the set measured?

Copies the job's run folder (``runs/sets/SET/JOB``, checkpoint included) to
``runs/longer/SET/JOB``, resumes that copy to each sample count of ``--stops`` with the job's own
``pdlib train`` command (only ``--samples`` changed: a resumed run is the same run as one without
stops), and evaluates each stop as the set builder does (the spec's rollouts, seconds and seed, with
DTW, FMD and the gait), with the policy's distance from its anchor (the log's ``cnp_dist``). The set itself is not touched.
One core; it may run beside a build. Read in docs/training-notes.md (session 30: arm (e)'s walk at
twice its budget).

    python tools/longer_probe.py motions_adam adam-walk-A-s0 --stops 12M 16M

Prints one markdown row per stop (the job's own 8M row first) and keeps ``report.jsonl`` in the copy.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

from pdlib.evaluation import evaluate
from pdlib.policyset import builder
from pdlib.rl import policy as P
from pdlib.rl.train_args import parse_samples, parse_train_args, train_from_args


def last_distance(log: Path) -> float:
    """The training log's last ``cnp_dist``: the distance from the anchor (the CNP, its output bias
    re-centred on the clip's mean pose), as tools/cnp_pull.py reads it."""
    return float(list(csv.DictReader(log.open()))[-1]["cnp_dist"])


def row(pol: P.Policy, summary: dict, log: Path) -> dict:
    d = last_distance(log)
    return dict(samples=int(pol.meta["samples"]), fall_rate=summary["fall_rate"],
                tracking_error=summary["tracking_error"], dtw_median=summary.get("dtw_median"),
                speed_ratio=summary.get("speed_ratio_median"), distance_from_cnp=d)  # fmt: skip


def line(r: dict, note: str = "") -> str:
    sr = "-" if r["speed_ratio"] is None else f"{r['speed_ratio']:.2f}"
    return (f"| {r['samples'] / 1e6:.1f}M{note} | {100 * r['fall_rate']:.1f} % | {r['tracking_error']:.3f} | "
            f"{r['dtw_median']:.2f} | {sr} | {r['distance_from_cnp']:.2f} |")  # fmt: skip


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("set")
    ap.add_argument("job")
    ap.add_argument("--stops", nargs="+", required=True, help="sample counts past the job's budget, e.g. 12M 16M")
    ap.add_argument("--out", default="runs/longer")
    a = ap.parse_args(argv)
    spec = builder.load_spec(a.set)
    job = spec.job(a.job)
    src = Path("runs/sets") / spec.name / job.name
    if not (src / "checkpoint.pt").is_file():
        raise SystemExit(f"longer_probe: no checkpoint in {src}: build the job first (pdlib set build {spec.name})")
    stops = sorted(parse_samples(s) for s in a.stops)
    if stops[0] <= job.samples:
        raise SystemExit(f"longer_probe: stops must be past the job's budget ({job.samples})")
    run = Path(a.out) / spec.name / job.name
    if not run.exists():
        shutil.copytree(src, run)
    man = builder.read_manifest(spec.default_out(), spec)["jobs"][job.name]
    ev = dict(spec.eval)
    print("| samples | falls | tracking error (m) | DTW median (m) | speed / clip's | distance from the anchor |")
    print("|---|---|---|---|---|---|")
    first = dict(samples=man["samples"], fall_rate=man["fall_rate"], tracking_error=man["tracking_error"],
                 dtw_median=man["dtw_median"], speed_ratio=man.get("speed_ratio"),
                 distance_from_cnp=last_distance(spec.default_out() / f"{job.name}.log.csv"))  # fmt: skip
    print(line(first, " (the set's file)"), flush=True)
    for s in stops:
        argv_ = job.argv(run, threads=1)[1:]
        argv_[argv_.index("--samples") + 1] = str(s)
        path = train_from_args(parse_train_args(argv_))
        pol = P.load(path)
        summ = evaluate.summary(pol, n=ev["rollouts"], seconds=ev["seconds"], seed=ev["seed"], motion_metrics=True,
                                nthread=1)  # fmt: skip
        r = row(pol, summ, run / "log.csv")
        with (run / "report.jsonl").open("a") as f:
            f.write(json.dumps(r) + "\n")
        print(line(r), flush=True)


if __name__ == "__main__":
    main()
