"""Policy-sets built from a spec: many resumable ``pdlib train`` runs, evaluated, in a manifest.

The paper's diffusion model learns from a *Policy-set*: policies trained by RL for many bodies,
terrains and motions (Table 1). Here a set is described by one small TOML file, its **spec**
(shipped ones live in ``pdlib/data/sets/``), which is the whole recipe of the set::

    name = "walk_morph"
    motion = "walk"                 # defaults for every group below ...
    cnp = "base/walk"
    cnp_lambda = 0.02
    samples = "3M"                  # per-job budget (environment steps); and/or
    max_minutes = 40                # a wall-time cap per job (then the result depends on the machine)
    [train]                         # more `pdlib train` options, by their flag names
    num_envs = 128
    [eval]                          # how each policy is evaluated (pdlib eval)
    rollouts = 256
    [[group]]                       # ... which a group may override
    split = "train"                 # "train" or "test" (held out: never in a model's training set)
    bodies = ["A", "B", "A+3D", "height=1.75,thigh=0.28"]   # the body syntax of character.get_morphology
    terrains = ["flat", "0.5,0.8"]  # terrain.Terrain.parse
    seeds = [0, 1, 2, 3]

Every (group, body, terrain, seed) is one **job**: a normal ``pdlib train`` run in its own run
folder (resumable from its checkpoint), then ``pdlib eval`` (256 seeded rollouts, stored in the
file's metadata), then an entry in the set's ``manifest.json`` (written atomically after every
job): file, SHA-256, condition, samples, wall time, fall rate, tracking error, DTW, FMD.

Runners: :func:`build` runs the jobs that are not finished yet, in this process (1 worker), in a
pool of processes (``workers`` > 1, the cores split between them), or as Ray tasks (``ray=True``:
a local Ray, or ``ray_address`` for an existing cluster; ``pip install -e ".[ray]"``). All call
the same :func:`run_job`. Killed at any moment, the same command resumes: finished jobs are
skipped, unfinished ones resume from their checkpoints, the manifest is never half-written; a
job whose run folder is locked by a live process is reported as running and left alone. Several
builders of one set may run at once (two on one machine, or one per node of a cluster that shares
the set's folder): each takes the jobs no other one holds, and each finished job is merged into the
manifest on disk under a lock (``.manifest.lock`` beside it), so no builder's entries are lost.

Reuse: ``reuse = ["other_set", ...]`` takes another set's finished policy for a job that trains
exactly as one of its jobs did (the same ``pdlib train`` recipe but the name, the same CNP file by
its SHA-256, a run stopped by its sample budget, the same evaluation) instead of training it
again: training depends on the recipe, not on the job's name or set (a test trains both ways and
compares). The copy's metadata names this set and job and keeps ``set.reused_from`` (the source
set, job and file SHA-256); its manifest entry has ``reused_from`` too.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import socket
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pdlib.config import atomic_path, data_dir

MANIFEST = "manifest.json"
SPLITS = ("train", "test")
MAX_LOG_ROWS = 200  # rows of the thinned training log kept beside each policy
TOP_KEYS = {"name", "description", "motion", "cnp", "cnp_lambda", "samples", "max_minutes", "train", "eval",
            "flag_fall_rate", "group", "order", "reuse"}  # fmt: skip
ORDERS = ("spec", "seed")
"""the order jobs are built in: ``spec`` (the groups as written) or ``seed`` (every group's first
seed, then every group's second, ...: a set interrupted half-way has every motion or body)"""
GROUP_KEYS = {"split", "tag", "bodies", "terrains", "seeds", "motion", "cnp", "cnp_lambda", "samples",
              "max_minutes", "train"}  # fmt: skip
EVAL_KEYS = {"rollouts": 256, "seconds": 10.0, "seed": 0}
# pdlib train options a job sets itself (not allowed in [train])
JOB_OPTIONS = {"motion", "morph", "terrain", "seed", "cnp", "cnp_lambda", "samples", "max_minutes", "out", "name",
               "restart", "no_progress", "threads", "snapshot_minutes"}  # fmt: skip


class SetError(ValueError):
    """A bad spec, a corrupt manifest, or a set whose files do not match its manifest."""


####################################################################################################
# Spec
####################################################################################################


@dataclass(frozen=True)
class Job:
    """One policy of a set: a ``pdlib train`` run and its evaluation."""

    name: str
    """the policy's name in the set (its file is ``<name>.policy``)"""
    split: str
    """``"train"`` or ``"test"``"""
    motion: str
    body: str
    """the body in the kit's body syntax (``"A"``, ``"A+3D"``, ``"height=1.75"``)"""
    terrain: str
    """``"flat"`` or ``"SCALE,DEPTH[,SEED]"``"""
    seed: int
    cnp: str
    """CNP policy (shipped name or file), or ``"none"``: random initialisation, no CNP term"""
    cnp_lambda: float
    samples: int
    """environment steps of training"""
    max_minutes: float | None
    """wall-time cap of training (None: none)"""
    train: tuple = ()
    """more ``pdlib train`` options: ``((name, value), ...)``"""

    def argv(self, run_dir: str | Path, threads: int | None = None) -> list[str]:
        """The ``pdlib train`` command line of this job."""
        a = ["train", "--motion", self.motion, "--morph", self.body, "--terrain", self.terrain, "--seed", str(self.seed),
             "--cnp", self.cnp, "--cnp-lambda", repr(self.cnp_lambda), "--samples", str(self.samples),
             "--out", str(run_dir), "--name", self.name, "--no-progress"]  # fmt: skip
        if self.max_minutes is not None:
            a += ["--max-minutes", repr(float(self.max_minutes))]
        if threads is not None:
            a += ["--threads", str(threads)]
        for k, v in self.train:
            flag = "--" + k.replace("_", "-")
            if isinstance(v, bool):
                a += [flag] if v else []
            else:
                a += [flag, str(v)]
        return a

    def condition(self) -> dict:
        """What the job's policy is conditioned on: motion, body parameters, terrain."""
        from pdlib.body import character as C
        from pdlib.body.terrain import Terrain

        return dict(motion=self.motion, body=self.body, morphology=dataclasses.asdict(C.get_morphology(self.body)),
                    terrain=Terrain.parse(self.terrain).to_dict())  # fmt: skip


@dataclass
class SetSpec:
    """A parsed set spec (see the module docstring)."""

    name: str
    path: Path
    description: str
    jobs: list[Job]
    eval: dict = field(default_factory=lambda: dict(EVAL_KEYS))
    flag_fall_rate: float = 0.2
    """policies that fall in more than this fraction of the evaluation rollouts are flagged"""
    sha256: str = ""
    """of the spec file's text"""
    reuse: tuple = ()
    """sets (shipped names or folders) whose finished jobs this set takes where a job trains the same"""

    def job(self, name: str) -> Job:
        for j in self.jobs:
            if j.name == name:
                return j
        raise SetError(f"set {self.name}: no job {name!r} (jobs: {', '.join(j.name for j in self.jobs)})")

    def default_out(self) -> Path:
        """Where the set's policies and manifest go: ``pdlib/data/policies/<name>`` for a shipped
        spec, else a folder ``<name>`` beside the spec file."""
        if self.path.parent.resolve() == (data_dir() / "sets").resolve():
            return data_dir() / "policies" / self.name
        return self.path.parent / self.name


def spec_path(name_or_path: str | Path) -> Path:
    """A spec file: a path, or the name of a shipped spec (``"walk_morph"``)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    cand = data_dir() / "sets" / f"{name_or_path}.toml"
    if cand.is_file():
        return cand
    shipped = sorted(q.stem for q in (data_dir() / "sets").glob("*.toml"))
    raise FileNotFoundError(f"no set spec {str(name_or_path)!r} (nor {cand}); shipped specs: {shipped}")


def _samples(v, where: str) -> int:
    from pdlib.rl.train_args import parse_samples

    try:
        return parse_samples(v)
    except ValueError:
        raise SetError(f"{where}: 'samples' must be a positive number of environment steps such as 3M, got {v!r}") from None


def _train_options(opts, where: str) -> tuple:
    from pdlib.rl.train_args import train_option_names

    if not isinstance(opts, dict):
        raise SetError(f"{where}: [train] must be a table of pdlib train options")
    known = train_option_names() - JOB_OPTIONS
    out = []
    for k, v in opts.items():
        key = k.replace("-", "_")
        if key not in known:
            raise SetError(f"{where}: unknown train option {k!r} (pdlib train options a spec may set: "
                           f"{', '.join(sorted(known))}; the set itself sets {', '.join(sorted(JOB_OPTIONS))})")  # fmt: skip
        out.append((key, v))
    return tuple(sorted(out))


def _slug(text: str) -> str:
    keep = "".join(c if c.isalnum() or c in "+.=" else "_" for c in text)
    return keep.strip("_") or "x"


def _checked_list(c: dict, key: str, default: list, parse, where: str) -> list:
    """``c[key]``: a non-empty list whose every entry ``parse`` accepts; SetError names the key."""
    items = c.get(key, default)
    if not isinstance(items, list) or not items:
        raise SetError(f"{where}: '{key}' must be a non-empty list, got {items!r}")
    for x in items:
        try:
            parse(x)
        except (ValueError, TypeError) as e:
            raise SetError(f"{where}: '{key}': {e}") from None
    return items


def load_spec(name_or_path: str | Path) -> SetSpec:
    """Parse and check a spec; :class:`SetError` names the key of the first problem."""
    from pdlib.body import character as C
    from pdlib.body import motion as M
    from pdlib.body.terrain import Terrain

    path = spec_path(name_or_path)
    text = path.read_text()
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SetError(f"{path}: not valid TOML ({e})") from None
    where = str(path)
    for k in raw:
        if k not in TOP_KEYS:
            raise SetError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(TOP_KEYS))})")
    name = raw.get("name")
    if not isinstance(name, str) or not name or _slug(name) != name:
        raise SetError(f"{where}: 'name' must be a non-empty name of letters, digits and _ (the set's folder), got {name!r}")
    ev = dict(EVAL_KEYS)
    for k, v in raw.get("eval", {}).items():
        if k not in EVAL_KEYS:
            raise SetError(f"{where}: unknown key {k!r} in [eval] (known: {', '.join(EVAL_KEYS)})")
        ok = (isinstance(v, int) and not isinstance(v, bool) and v >= (1 if k == "rollouts" else 0)) if k != "seconds" \
            else (isinstance(v, (int, float)) and math.isfinite(v) and v > 0)  # fmt: skip
        if not ok:
            raise SetError(f"{where}: [eval] {k} must be a positive number, got {v!r}")
        ev[k] = v
    flag = raw.get("flag_fall_rate", 0.2)
    if not (isinstance(flag, (int, float)) and 0 <= flag <= 1):
        raise SetError(f"{where}: 'flag_fall_rate' must be in [0, 1], got {flag!r}")
    groups = raw.get("group")
    if not isinstance(groups, list) or not groups:
        raise SetError(f"{where}: a spec needs at least one [[group]] of jobs")
    base = {k: raw[k] for k in ("motion", "cnp", "cnp_lambda", "samples", "max_minutes") if k in raw}
    base_train = raw.get("train", {})
    jobs: list[Job] = []
    known_motions = M.known_motions()
    for gi, g in enumerate(groups):
        gw = f"{where}: [[group]] {gi + 1}"
        if not isinstance(g, dict):
            raise SetError(f"{gw}: must be a table")
        for k in g:
            if k not in GROUP_KEYS:
                raise SetError(f"{gw}: unknown key {k!r} (known: {', '.join(sorted(GROUP_KEYS))})")
        c = dict(base, **{k: g[k] for k in base.keys() | GROUP_KEYS if k in g})
        split = c.get("split", "train")
        if split not in SPLITS:
            raise SetError(f"{gw}: 'split' must be one of {SPLITS}, got {split!r}")
        motion = c.get("motion")
        if motion not in known_motions:
            raise SetError(f"{gw}: 'motion' must be one of {known_motions}, got {motion!r}")
        cnp = c.get("cnp", "none")
        if not isinstance(cnp, str):
            raise SetError(f"{gw}: 'cnp' must be a policy name or 'none', got {cnp!r}")
        lam = c.get("cnp_lambda", 0.02 if cnp != "none" else 0.0)
        if not (isinstance(lam, (int, float)) and not isinstance(lam, bool) and math.isfinite(lam) and lam >= 0):
            raise SetError(f"{gw}: 'cnp_lambda' must be a finite number >= 0, got {lam!r}")
        if "samples" not in c:
            raise SetError(f"{gw}: 'samples' (the per-job budget) is missing")
        samples = _samples(c["samples"], gw)
        mm = c.get("max_minutes")
        if mm is not None and not (isinstance(mm, (int, float)) and math.isfinite(mm) and mm > 0):
            raise SetError(f"{gw}: 'max_minutes' must be a number > 0, got {mm!r}")
        train = _train_options({**base_train, **g.get("train", {})}, gw)
        seeds = c.get("seeds")
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                                  for s in seeds):  # fmt: skip
            raise SetError(f"{gw}: 'seeds' must be a non-empty list of integers >= 0, got {seeds!r}")
        bodies = _checked_list(c, "bodies", ["A"], C.get_morphology, gw)
        terrains = _checked_list(c, "terrains", ["flat"], Terrain.parse, gw)
        tag = c.get("tag")
        for b in bodies:
            for t in terrains:
                for s in seeds:
                    parts = [tag, motion, _slug(str(b)), None if Terrain.parse(t).is_flat else "t" + _slug(str(t)), f"s{s}"]
                    jobs.append(Job(name="-".join(p for p in parts if p), split=split, motion=motion, body=str(b),
                                    terrain=str(t), seed=s, cnp=cnp, cnp_lambda=float(lam), samples=samples,
                                    max_minutes=None if mm is None else float(mm), train=train))  # fmt: skip
    order = raw.get("order", "spec")
    if order not in ORDERS:
        raise SetError(f"{where}: 'order' must be one of {ORDERS}, got {order!r}")
    if order == "seed":
        jobs = sorted(jobs, key=lambda j: j.seed)  # stable: within one seed, the groups as written
    reuse = raw.get("reuse", [])
    if not isinstance(reuse, list) or not all(isinstance(r, str) and r for r in reuse) or name in reuse:
        raise SetError(f"{where}: 'reuse' must be a list of other sets' names or folders, got {reuse!r}")
    names = [j.name for j in jobs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SetError(f"{where}: jobs {dup} appear twice (give one of the groups a 'tag')")
    return SetSpec(name=name, path=path, description=str(raw.get("description", "")), jobs=jobs, eval=ev,
                   flag_fall_rate=float(flag), sha256=hashlib.sha256(text.encode()).hexdigest(),
                   reuse=tuple(reuse))  # fmt: skip


####################################################################################################
# Manifest
####################################################################################################


def read_manifest(out: str | Path, spec: SetSpec | None = None) -> dict:
    """The manifest in ``out`` (an empty one if there is none). A corrupt one, or one of another
    set, raises :class:`SetError` and is left as it is."""
    path = Path(out) / MANIFEST
    if not path.exists():
        return dict(set=spec.name if spec else Path(out).name, jobs={}, builds=[])
    try:
        man = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SetError(f"{path} is corrupt ({e}); it is left untouched: restore it (git checkout {path}) "
                       "or move it away to start the set's manifest again") from None  # fmt: skip
    if not isinstance(man, dict) or not isinstance(man.get("jobs"), dict):
        raise SetError(f"{path} is not a set manifest (no 'jobs' object); it is left untouched")
    if spec is not None and man.get("set") != spec.name:
        raise SetError(f"{path} belongs to set {man.get('set')!r}, not {spec.name!r}: use another --out")
    man.setdefault("builds", [])
    return man


def built_jobs(name_or_path: str | Path) -> tuple[int, int, dict[str, int]]:
    """``(jobs built, jobs in the spec, {motion: jobs built})`` of a set in its default folder
    (the shipped sets: ``pdlib/data/policies/<name>``); ``(0, total, {})`` before its first job."""
    from collections import Counter

    spec = load_spec(name_or_path)
    folder = spec.default_out()
    man = read_manifest(folder, spec) if (folder / "manifest.json").is_file() else {"jobs": {}}
    done = [j for j in spec.jobs if j.name in man["jobs"]]
    return len(done), len(spec.jobs), dict(Counter(j.motion for j in done))


def set_folder(name: str | Path, out: str | Path | None = None) -> Path:
    """The folder of a built set: ``name`` is a ``manifest.json``, a folder holding one, or a spec
    (a shipped set's name or a ``.toml``) whose folder is ``out`` or its default. FileNotFoundError,
    saying what to do, where there is no such set or it has no manifest yet."""
    p = Path(name)
    if p.name == MANIFEST and p.is_file():
        return p.parent
    if (p / MANIFEST).is_file():
        return p
    try:
        folder = Path(out) if out else load_spec(name).default_out()
    except FileNotFoundError:
        raise FileNotFoundError(f"no set {str(name)!r}: give a shipped set's name, a set folder or its "
                                f"{MANIFEST}") from None  # fmt: skip
    if not (folder / MANIFEST).is_file():
        raise FileNotFoundError(f"set {str(name)!r} has no {folder / MANIFEST} yet: build it with "
                                f"`pdlib set build {name}`")  # fmt: skip
    return folder


def check_manifest(man: dict, out: str | Path) -> None:
    """Every finished job's file is present and has the SHA-256 the manifest recorded."""
    from pdlib.rl.policy import file_sha256

    for name, e in man["jobs"].items():
        f = Path(out) / e["file"]
        if not f.is_file():
            raise SetError(f"job {name}: the manifest lists {f} but the file is missing; restore it (git checkout), "
                           f"or delete the job's entry from {Path(out) / MANIFEST} to train it again")  # fmt: skip
        if file_sha256(f) != e["sha256"]:
            raise SetError(f"job {name}: {f} does not have the SHA-256 the manifest recorded (changed or corrupt); "
                           f"restore it, or delete the job's entry from {Path(out) / MANIFEST} to train it again")  # fmt: skip


def _write_manifest(man: dict, out: Path) -> None:
    with atomic_path(out / MANIFEST) as tmp:
        Path(tmp).write_text(json.dumps(man, indent=1, allow_nan=False) + "\n")


MANIFEST_LOCK = ".manifest.lock"


@contextlib.contextmanager
def _flock(path: Path, wait: bool):
    """An exclusive lock on ``path`` (created with its folder), held in the ``with`` block and
    released when the process dies; ``wait=False`` raises ``BlockingIOError`` at once where
    another process holds it."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _manifest_lock(out: Path):
    """An exclusive lock on the set's manifest (waits for another builder's write to end)."""
    return _flock(out / MANIFEST_LOCK, wait=True)


def _merge_entry(spec: SetSpec, out: Path, res: dict, session: dict) -> dict | None:
    """Write one finished job's policy file and log and add its entry and this build's session to
    the manifest *on disk*, read again under the lock (another builder may have added jobs since
    this one started). A job another builder already wrote is left as it is: returns None."""
    entry = res["entry"]
    with _manifest_lock(out):
        man = read_manifest(out, spec)
        if entry["job"] in man["jobs"]:
            return None
        with atomic_path(out / entry["file"]) as tmp:
            Path(tmp).write_bytes(res["policy"])
        with atomic_path(out / f"{entry['job']}.log.csv") as tmp:
            Path(tmp).write_text(res["log"])
        man["jobs"][entry["job"]] = entry
        ids = [b.get("id") for b in man["builds"]]
        if session["id"] in ids:
            man["builds"][ids.index(session["id"])] = dict(session)
        else:
            man["builds"].append(dict(session))
        man["build_wall_s"] = round(sum(b["wall_s"] for b in man["builds"]), 1)
        man["train_wall_s_total"] = round(sum(x["train_wall_s"] for x in man["jobs"].values()), 1)
        cpu = [x.get("train_cpu_s") for x in man["jobs"].values()]
        man["train_cpu_s_total"] = round(sum(cpu), 1) if all(c is not None for c in cpu) else None
        man["spec"], man["spec_sha256"] = spec.path.name, spec.sha256
        _write_manifest(man, out)
    return man


####################################################################################################
# One job
####################################################################################################


class JobRunning(SetError):
    """The job's run folder is locked: another live process (another builder) is running it."""


@contextlib.contextmanager
def _job_lock(run_dir: Path):
    """An exclusive lock on a run folder, held while the job runs (released when its process dies)."""
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(_flock(run_dir / ".lock", wait=False))
        except BlockingIOError:
            raise JobRunning(f"{run_dir} is locked by another live process (is the set already being built?)") from None
        yield


def is_running(run_dir: Path) -> bool:
    """True while a live process holds the job's lock."""
    if not (run_dir / ".lock").exists():
        return False
    try:
        with _flock(run_dir / ".lock", wait=False):
            return False
    except BlockingIOError:
        return True


def thin_log(text: str, max_rows: int = MAX_LOG_ROWS) -> str:
    """A training log.csv cut to at most ``max_rows`` rows, evenly spaced, first and last kept."""
    rows = list(csv.reader(io.StringIO(text)))
    if len(rows) <= max_rows + 1:
        return text
    head, body = rows[0], rows[1:]
    keep = sorted({round(i * (len(body) - 1) / (max_rows - 1)) for i in range(max_rows)})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    w.writerows(body[i] for i in keep)
    return buf.getvalue()


def run_job(job: Job, set_info: dict, runs_dir: str | Path, threads: int | None, eval_cfg: dict,
            manifest: str | Path | None = None) -> dict:
    """Train (or resume) one job, evaluate it, and return its manifest entry together with the
    policy file's bytes and its thinned log (the caller writes them: a Ray task may run on a
    machine that does not share the set's folder). Errors come back as ``{"error": ...}``; a job
    that another live process is running, or that ``manifest`` (where readable) already lists
    because another builder finished it, as ``{"skipped": why}``."""
    import torch

    from pdlib.evaluation import evaluate
    from pdlib.rl import policy as P
    from pdlib.rl.train_args import parse_train_args, train_from_args

    run_dir = Path(runs_dir) / job.name
    t0 = time.time()
    try:
        with _job_lock(run_dir):
            if manifest is not None and job.name in _listed_jobs(Path(manifest)):
                return {"job": job.name, "skipped": "finished by another builder"}
            torch.set_num_threads(1)
            args = parse_train_args(job.argv(run_dir, threads)[1:])  # without the word 'train'
            path = train_from_args(args, meta={"set": dict(set_info, job=job.name, split=job.split)})
            t_train = time.time() - t0
            pol = P.load(path)
            over = {} if threads is None else {"nthread": threads}
            s = evaluate.summary(pol, n=eval_cfg["rollouts"], seconds=eval_cfg["seconds"], seed=eval_cfg["seed"],
                                 motion_metrics=True, **over)  # fmt: skip
            evaluate.store_summary(path, pol, s, seed=eval_cfg["seed"])
            blob = path.read_bytes()
            log = thin_log((run_dir / "log.csv").read_text())
    except JobRunning:
        return {"job": job.name, "skipped": "running in another process"}
    except Exception as e:  # noqa: BLE001 - reported per job; the other jobs go on
        return {"job": job.name, "error": f"{type(e).__name__}: {e}"}
    meta = P.loads(blob).meta
    entry = dict(
        job=job.name, split=job.split, file=f"{job.name}.policy", sha256=hashlib.sha256(blob).hexdigest(),
        condition=job.condition(), seed=job.seed, cnp=job.cnp, cnp_lambda=job.cnp_lambda,
        cnp_sha256=set_info.get("cnp_sha256", {}).get(job.cnp), samples=meta["samples"],
        train_wall_s=meta["wall_s"], train_cpu_s=meta.get("cpu_s"), resumes=meta.get("resumes"),
        job_wall_s=round(time.time() - t0, 1),
        stopped_by="samples" if meta["samples"] >= job.samples else "max_minutes",
        fall_rate=s["fall_rate"], fall_rate_defined=s["fall_rate_defined"], tracking_error=s["tracking_error"],
        dtw_median=s.get("dtw_median"), dtw_mean=s.get("dtw_mean"), dtw_median_no_fall=s.get("dtw_median_no_fall"),
        fmd=s.get("fmd"), **gait_fields(s),
        eval=dict(eval_cfg), flagged=bool(s["fall_rate"] > set_info["flag_fall_rate"]),
        host=socket.gethostname(), finished_at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        train_seconds_this_call=round(t_train, 1),
    )  # fmt: skip
    return {"job": job.name, "entry": _finite(entry), "policy": blob, "log": log}


GAIT_FIELDS = {"forward_speed": "forward_speed_median", "ref_forward_speed": "ref_forward_speed_median",
               "speed_ratio": "speed_ratio_median", "step_frequency": "step_frequency_median",
               "ref_step_frequency": "ref_step_frequency_median"}  # fmt: skip
"""manifest entry key -> the key of ``evaluate.gait_summary`` (``evaluate.summary``) it holds"""


def gait_fields(summary: dict) -> dict:
    """The manifest entry's gait numbers from an evaluation summary (None where it has none)."""
    return {k: summary.get(v) for k, v in GAIT_FIELDS.items()}


def _listed_jobs(manifest: Path) -> set[str]:
    """The jobs a manifest lists; none where it cannot be read (a Ray task on another machine)."""
    try:
        return set(json.loads(manifest.read_text())["jobs"])
    except (OSError, ValueError, KeyError, TypeError):
        return set()


def _finite(x):
    """Non-finite floats (an FMD over rollouts too short for its window) as null: strict JSON."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _worker_init():
    """Pool workers die with their parent (Linux), so a killed build leaves no orphan training."""
    with contextlib.suppress(Exception):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _run_job_star(a):
    return run_job(*a)


####################################################################################################
# Build and status
####################################################################################################


def _set_info(spec: SetSpec) -> dict:
    from pdlib.rl import policy as P

    cnps = sorted({j.cnp for j in spec.jobs if j.cnp != "none"})
    sha = {}
    for c in cnps:
        name = "base/tpose" if c == "tpose" else c
        try:
            sha[c] = P.file_sha256(P.resolve(name))
        except FileNotFoundError as e:
            raise SetError(f"set {spec.name}: CNP {c!r} not found ({e})") from None
    return dict(name=spec.name, spec_sha256=spec.sha256, cnp_sha256=sha, flag_fall_rate=spec.flag_fall_rate)


def _recipe_key(rec: dict) -> str:
    """A recipe without what does not change the policy (its name, the code version's label)."""
    return json.dumps({k: v for k, v in rec.items() if k not in ("name", "code_version")}, sort_keys=True)


def job_recipe_key(job: Job) -> str:
    """:func:`_recipe_key` of the recipe ``pdlib train`` would store for ``job``."""
    from pdlib.rl.train_args import parse_train_args, train_recipe

    return _recipe_key(train_recipe(parse_train_args(job.argv("run")[1:])))


def _reuse_index(spec: SetSpec, info: dict) -> dict[str, tuple[str, Path, dict]]:
    """recipe key -> (source set name, its folder, its manifest entry) over ``spec.reuse``: the
    finished jobs that stopped at their sample budget, were evaluated as ``spec`` evaluates and
    were trained from the CNP file this set's jobs would use (by SHA-256)."""
    from pdlib.rl.policy import file_sha256, read_meta

    index: dict = {}
    for src in spec.reuse:
        try:
            folder = set_folder(src)
        except FileNotFoundError as e:
            raise SetError(f"set {spec.name}: 'reuse' names {src!r}, which has no {MANIFEST} ({e}); build it first "
                           f"or take it out of the spec") from None  # fmt: skip
        man = json.loads((folder / MANIFEST).read_text())
        for e in man["jobs"].values():
            want = info["cnp_sha256"].get(e.get("cnp"))
            if e.get("stopped_by") != "samples" or e.get("eval") != spec.eval or (want and e.get("cnp_sha256") != want):
                continue
            f = folder / e["file"]
            if not f.is_file() or file_sha256(f) != e["sha256"]:
                continue  # a missing or changed file is not reused (its own set's builder reports it)
            rec = read_meta(f).get("recipe")
            if rec is not None:
                index.setdefault(_recipe_key(rec), (man.get("set", folder.name), folder, e))
    return index


def _reused(job: Job, info: dict, src: tuple[str, Path, dict]) -> dict:
    """``job``'s result made from a source set's finished policy: the file with its metadata
    naming this set and job, the source's log, and its manifest entry (as :func:`run_job` returns)."""
    from pdlib.rl import policy as P

    name, folder, e = src
    pol = P.load(folder / e["file"])
    meta = {k: v for k, v in pol.meta.items() if k != "format_version"}
    came = dict(set=name, job=e["job"], sha256=e["sha256"])
    meta.update(name=job.name, recipe=dict(meta["recipe"], name=job.name),
                set=dict(info, job=job.name, split=job.split, reused_from=came))
    with tempfile.TemporaryDirectory() as d:
        blob = P.save(Path(d) / e["file"], pol.actor, meta).read_bytes()
    log = folder / f"{e['job']}.log.csv"
    entry = dict(e, job=job.name, split=job.split, file=f"{job.name}.policy", sha256=hashlib.sha256(blob).hexdigest(),
                 condition=job.condition(), flagged=bool(e["fall_rate"] > info["flag_fall_rate"]),
                 host=socket.gethostname(), finished_at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 job_wall_s=0.0, train_seconds_this_call=0.0, reused_from=came)  # fmt: skip
    return {"job": job.name, "entry": entry, "policy": blob, "log": log.read_text() if log.is_file() else ""}


def status(spec: SetSpec, out: str | Path | None = None, runs: str | Path | None = None) -> list[dict]:
    """One row per job: ``state`` (done / running / started / todo) and, when done, its metrics."""
    out = Path(out) if out else spec.default_out()
    runs = Path(runs) if runs else Path("runs") / "sets" / spec.name
    man = read_manifest(out, spec)
    rows = []
    for j in spec.jobs:
        e = man["jobs"].get(j.name)
        run_dir = runs / j.name
        if e is not None:
            state = "done"
        elif is_running(run_dir):
            state = "running"
        elif (run_dir / "checkpoint.pt").exists():
            state = "started"
        else:
            state = "todo"
        row = dict(job=j.name, split=j.split, state=state, budget=j.samples)
        if e is not None:
            row.update({k: e.get(k) for k in ("fall_rate", "tracking_error", "dtw_median", "fmd", "samples",
                                              "train_wall_s", "train_cpu_s", "job_wall_s", "train_seconds_this_call",
                                              "flagged", "reused_from")})  # fmt: skip
        elif state in ("running", "started") and (run_dir / "log.csv").exists():
            with contextlib.suppress(Exception):
                last = (run_dir / "log.csv").read_text().strip().splitlines()[-1].split(",")
                row.update(samples=int(last[1]), train_wall_s=float(last[2]))
        rows.append(row)
    return rows


def time_left(rows: list[dict], workers: int = 2) -> dict | None:
    """An estimate of the build's remaining wall time from :func:`status` rows: the median job's
    wall time (all its training, over every resume, and its evaluation) of the finished jobs,
    times the jobs left (a started or running job counts by the share of its samples budget still
    to go), over ``workers``. None before any job has finished. ``{"minutes",
    "median_job_minutes", "jobs_left", "workers"}``."""
    import statistics

    def whole(r):  # a resumed job's job_wall_s is its last call's: add the training before it
        train, job, this = r.get("train_wall_s"), r.get("job_wall_s"), r.get("train_seconds_this_call")
        return train + max(0.0, job - this) if train and job and this is not None else job or train

    walls = [whole(r) for r in rows if r["state"] == "done"]
    walls = [w for w in walls if w]
    if not walls:
        return None
    left = 0.0
    for r in rows:
        if r["state"] == "todo":
            left += 1.0
        elif r["state"] in ("running", "started"):
            left += max(0.0, 1.0 - r.get("samples", 0) / r["budget"]) if r.get("budget") else 1.0
    med = statistics.median(walls) / 60.0
    return dict(minutes=left * med / max(1, workers), median_job_minutes=med, jobs_left=left, workers=workers)


def build(spec: SetSpec, workers: int = 1, ray: bool = False, ray_address: str | None = None,
          out: str | Path | None = None, runs: str | Path | None = None, only: list[str] | None = None,
          progress: bool = True, threads: int | None = None) -> dict:
    """Run every job of ``spec`` that is not finished (or just ``only`` these); returns the manifest.
    ``threads``: MuJoCo threads per job (default: the cores split between the ``workers``).

    Raises :class:`SetError` before anything runs if the manifest is corrupt, a finished job's
    file is missing or changed, or a finished job was trained from another CNP file than the
    one there now; and after the others finished if some job failed."""
    if workers < 1:
        raise SetError(f"--workers must be >= 1, got {workers}")
    out = Path(out) if out else spec.default_out()
    runs = (Path(runs) if runs else Path("runs") / "sets" / spec.name).resolve()
    man = read_manifest(out, spec)
    check_manifest(man, out)
    info = _set_info(spec)
    for name, e in man["jobs"].items():
        want = info["cnp_sha256"].get(e.get("cnp"))
        if e.get("cnp_sha256") and want and e["cnp_sha256"] != want:
            raise SetError(f"job {name} was trained from a CNP {e['cnp']} with SHA-256 {e['cnp_sha256'][:12]}, the file "
                           f"there now has {want[:12]}: the set would mix two CNPs; rebuild it into a new --out")  # fmt: skip
    todo = [j for j in spec.jobs if j.name not in man["jobs"] and (only is None or j.name in only)]
    if only:
        unknown = sorted(set(only) - {j.name for j in spec.jobs})
        if unknown:
            raise SetError(f"set {spec.name}: no jobs {unknown}")
    todo = [j for j in todo if not is_running(runs / j.name)]
    cores = os.cpu_count() or 1
    threads = threads or max(1, cores // workers)
    runner = f"ray({ray_address or 'local'})" if ray else f"local x{workers}"
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    session = dict(id=f"{socket.gethostname()}:{os.getpid()}:{started}", started=started, runner=runner,
                   workers=workers, threads_per_job=threads, host=socket.gethostname(), jobs_finished=0,
                   wall_s=0.0)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    if not todo:
        return man
    t0 = time.time()
    bar = None
    if progress:
        from pdlib.config import progress_bar as tqdm

        bar = tqdm(total=len(spec.jobs), initial=len(man["jobs"]), unit="job", desc=f"set {spec.name}")
    failed = []

    def note(text: str):  # under the progress bar, or on stderr (a build log) without one
        bar.write(text) if bar is not None else print(text, file=sys.stderr, flush=True)

    def finish(res: dict):
        if "error" in res:
            failed.append(f"{res['job']}: {res['error']}")
            note(f"job {res['job']} failed: {res['error']}")
            return
        if "skipped" in res:
            note(f"job {res['job']} skipped: {res['skipped']}")
            return
        e = res["entry"]
        count = "jobs_reused" if "reused_from" in e else "jobs_finished"
        session[count] = session.get(count, 0) + 1
        session["wall_s"] = round(time.time() - t0, 1)
        merged = _merge_entry(spec, out, res, session)
        if merged is None:
            session[count] -= 1
            note(f"job {e['job']} skipped: another builder wrote it first")
            return
        man.clear()
        man.update(merged)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(last=e["job"], fall=f"{e['fall_rate']:.3f}", refresh=False)

    if spec.reuse:  # jobs another set already trained the same way: taken, not trained
        index = _reuse_index(spec, info)
        for j in list(todo):
            src = index.get(job_recipe_key(j))
            if src is not None:
                finish(_reused(j, info, src))
                todo.remove(j)
    args = [(j, info, runs, threads, spec.eval, str(out / MANIFEST)) for j in todo]
    try:
        if ray:
            _run_ray(args, finish, ray_address, threads)
        elif workers == 1:
            for a in args:
                finish(run_job(*a))
        else:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(workers, initializer=_worker_init) as pool:
                for res in pool.imap_unordered(_run_job_star, args):
                    finish(res)
    finally:
        if bar is not None:
            bar.close()
    if failed:
        raise SetError(f"set {spec.name}: {len(failed)} job(s) failed (the others are in the manifest): " + "; ".join(failed))
    return man


def _run_ray(args: list, finish, address: str | None, threads: int) -> None:
    """The same :func:`run_job` as Ray tasks, each asking for ``threads`` CPUs."""
    try:
        import ray
    except ImportError:
        raise ImportError("--ray needs Ray: pip install -e \".[ray]\" (or pip install 'ray>=2.9')") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=threads)(run_job)
        pending = [task.remote(*a) for a in args]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            finish(ray.get(done[0]))
    finally:
        if started_here:
            ray.shutdown()


def report_markdown(spec: SetSpec, out: str | Path | None = None) -> str:
    """The set's build so far as markdown: one row per build session (runner, jobs finished,
    wall time, policies per hour) and one per finished job (its evaluation)."""
    out = Path(out) if out else spec.default_out()
    man = read_manifest(out, spec)
    lines = ["| build started (UTC) | runner | threads per job | jobs finished | wall time | policies per hour |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for b in man["builds"]:
        rate = 3600 * b["jobs_finished"] / b["wall_s"] if b["wall_s"] else float("nan")
        reused = f" (+{b['jobs_reused']} reused)" if b.get("jobs_reused") else ""
        lines.append(f"| {b['started']} | {b['runner']} | {b['threads_per_job']} | {b['jobs_finished']}{reused} | "
                     f"{b['wall_s'] / 60:.1f} min | {rate:.1f} |")  # fmt: skip
    done = [j for j in spec.jobs if j.name in man["jobs"]]
    gait = any("forward_speed" in man["jobs"][j.name] for j in done)  # a column once some job has it
    lines += ["", f"{len(done)} of {len(spec.jobs)} jobs done; build time so far {man.get('build_wall_s', 0) / 3600:.2f} h "
              f"(the manifest's `build_wall_s`), training time {man.get('train_wall_s_total', 0) / 3600:.2f} h"
              + (f" ({man['train_cpu_s_total'] / 3600:.2f} CPU hours)" if man.get("train_cpu_s_total") else "") + ".", "",
              "| job | split | falls | tracking error (m) | DTW median (m) | FMD | samples | training (min) |"
              + (" speed, m/s (its reference's) |" if gait else ""),
              "|---|---|---|---|---|---|---|---|" + ("---|" if gait else "")]  # fmt: skip
    fmt = lambda v, d: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    for j in done:
        e = man["jobs"][j.name]
        flag = " (flagged)" if e.get("flagged") else ""
        came = e.get("reused_from")
        name = f"{j.name} (= {came['set']}/{came['job']})" if came else j.name
        speed = f" {fmt(e.get('forward_speed'), 2)} ({fmt(e.get('ref_forward_speed'), 2)}) |" if gait else ""
        lines.append(f"| {name} | {j.split} | {100 * e['fall_rate']:.1f} %{flag} | {fmt(e['tracking_error'], 3)} | "
                     f"{fmt(e.get('dtw_median'), 2)} | {fmt(e.get('fmd'), 2)} | {e['samples'] / 1e6:.1f}M | "
                     f"{e['train_wall_s'] / 60:.1f} |{speed}")  # fmt: skip
    return "\n".join(lines) + "\n"
