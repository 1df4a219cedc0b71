"""The set builder: specs, the manifest, resuming after a kill, the local and Ray runners."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pdlib.rl import policy as P
from pdlib.policyset import builder as sets
from pdlib.cli import main

TINY = """
name = "tiny"
motion = "tpose"
cnp = "base/tpose"
samples = {samples}
[train]
num_envs = 8
[eval]
rollouts = 4
seconds = 0.5
[[group]]
bodies = ["A", "B"]
seeds = [0]
[[group]]
split = "test"
bodies = ["A+3D"]
seeds = [1]
"""


def tiny_spec(tmp_path, samples=256, extra=""):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY.format(samples=samples) + extra)
    return p


def build(tmp_path, spec, *more):
    return main(["set", "build", str(spec), "--runs", str(tmp_path / "runs"), "--no-progress", *more])


def test_tiny_set_builds_once_with_checksummed_files_and_metrics(tmp_path, capsys):
    spec = tiny_spec(tmp_path)
    assert main(["set", "pca", str(spec)]) == 2  # nothing built yet: says so
    assert "no built job yet" in capsys.readouterr().err
    assert build(tmp_path, spec) == 0
    out = tmp_path / "tiny"
    man = json.loads((out / "manifest.json").read_text())
    assert sorted(man["jobs"]) == ["tpose-A+3D-s1", "tpose-A-s0", "tpose-B-s0"]
    for name, e in man["jobs"].items():
        f = out / e["file"]
        assert P.file_sha256(f) == e["sha256"]
        pol = P.load(f)
        assert pol.meta["set"] == dict(pol.meta["set"], name="tiny", job=name, split=e["split"])
        assert e["samples"] >= 256 and e["fall_rate"] is not None and e["tracking_error"] > 0
        assert "eval_4x0.5s_seed0" in pol.meta["metrics"] and pol.meta["recipe"]["morph"] == e["condition"]["body"]
        assert (out / f"{name}.log.csv").is_file()
        assert 0 < e["train_cpu_s"] == pol.meta["cpu_s"]
    assert man["jobs"]["tpose-A+3D-s1"]["split"] == "test"
    assert man["train_cpu_s_total"] == pytest.approx(sum(e["train_cpu_s"] for e in man["jobs"].values()), abs=0.2)
    assert man["build_wall_s"] > 0 and len(man["builds"]) == 1
    stamp = (out / "manifest.json").stat().st_mtime_ns
    assert build(tmp_path, spec) == 0  # nothing left to do
    assert (out / "manifest.json").stat().st_mtime_ns == stamp
    capsys.readouterr()
    assert main(["set", "status", str(spec), "--runs", str(tmp_path / "runs")]) == 0
    assert "3 done, 0 running, 0 started, 0 todo" in capsys.readouterr().out
    assert main(["set", "status", str(spec), "--markdown"]) == 0
    md = capsys.readouterr().out
    assert "| tpose-A+3D-s1 | test |" in md and "| local x1 | " in md and "3 of 3 jobs done" in md
    assert main(["set", "pca", str(spec), "--json"]) == 0  # one motion: no split, no silhouette
    r = json.loads(capsys.readouterr().out)
    assert r["built"] == r["jobs"] == r["policies"] == 3 and r["motions"] == {"tpose": 3}
    assert r["silhouette_2d"] is None and r["between_share"] is None and 0 < r["share_k"] <= 1


def test_a_killed_build_resumes_and_loses_no_finished_iteration(tmp_path):
    spec = tiny_spec(tmp_path, samples=8 * 32 * 400)
    cmd = [sys.executable, "-m", "pdlib", "set", "build", str(spec), "--runs", str(tmp_path / "runs"), "--only",
           "tpose-A-s0", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    log = tmp_path / "runs" / "tpose-A-s0" / "log.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 4):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = log.read_text().splitlines()
    assert len(before) >= 4
    assert not (tmp_path / "tiny" / "manifest.json").exists()  # nothing half-written
    # resume with a smaller budget: the run has its iterations already, one more finishes it
    done = int(before[-1].split(",")[1])
    spec.write_text(spec.read_text().replace(f"samples = {8 * 32 * 400}", f"samples = {done + 256}"))
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    after = log.read_text().splitlines()
    assert after[: len(before)] == before and len(after) == len(before) + 1
    man = json.loads((tmp_path / "tiny" / "manifest.json").read_text())
    assert list(man["jobs"]) == ["tpose-A-s0"] and man["jobs"]["tpose-A-s0"]["samples"] == done + 256


def test_two_builders_of_one_set_at_once_share_its_jobs_and_lose_no_entry(tmp_path):
    """Two `pdlib set build` processes on one set (two on a machine, one per cluster node): each job
    is trained once, none fails on the other's lock, and the manifest lists every job with the file
    it wrote (entries merged on disk, not one builder's copy written over the other's)."""
    spec = tiny_spec(tmp_path, samples=8 * 32 * 3)
    cmd = [sys.executable, "-m", "pdlib", "set", "build", str(spec), "--runs", str(tmp_path / "runs"), "--no-progress",
           "--threads", "1"]  # fmt: skip
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    out = tmp_path / "tiny"
    man = json.loads((out / "manifest.json").read_text())
    assert sorted(man["jobs"]) == ["tpose-A+3D-s1", "tpose-A-s0", "tpose-B-s0"]
    assert sets.check_manifest(man, out) is None  # every file has the SHA-256 its entry records
    assert sum(b["jobs_finished"] for b in man["builds"]) == 3 and len({b["id"] for b in man["builds"]}) == len(man["builds"])
    assert not any("failed" in o for o in outs), outs
    assert {b["threads_per_job"] for b in man["builds"]} == {1}


def test_a_job_held_or_finished_by_another_builder_is_skipped_not_failed(tmp_path):
    spec = sets.load_spec(tiny_spec(tmp_path))
    job = spec.jobs[0]
    info = sets._set_info(spec)
    run_dir = tmp_path / "runs" / job.name
    with sets._job_lock(run_dir):  # another live process holds it
        res = sets.run_job(job, info, tmp_path / "runs", 1, spec.eval)
    assert res == {"job": job.name, "skipped": "running in another process"}
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"set": "tiny", "jobs": {job.name: {}}}))
    res = sets.run_job(job, info, tmp_path / "runs", 1, spec.eval, manifest)
    assert res == {"job": job.name, "skipped": "finished by another builder"}
    assert not (run_dir / "log.csv").exists()  # nothing was trained


def test_a_finished_job_is_merged_into_the_manifest_another_builder_wrote_meanwhile(tmp_path, monkeypatch):
    """The builder reads the manifest again before it adds a job: entries another builder wrote
    after this one started stay, and a job already there keeps the file that was written first."""
    import hashlib

    spec = sets.load_spec(tiny_spec(tmp_path))
    out = tmp_path / "tiny"
    a, b, c = (j.name for j in spec.jobs)

    def fake_result(name, blob):
        e = dict(job=name, file=f"{name}.policy", sha256=hashlib.sha256(blob).hexdigest(), train_wall_s=1.0,
                 train_cpu_s=1.0, fall_rate=0.0)  # fmt: skip
        return {"job": name, "entry": e, "policy": blob, "log": "iteration\n"}

    other = dict(id="other", wall_s=5.0, jobs_finished=1)

    def fake_run_job(job, *args):
        if job.name == a:  # meanwhile another builder finished c, and also a (first)
            sets._merge_entry(spec, out, fake_result(c, b"c by the other"), other)
            sets._merge_entry(spec, out, fake_result(a, b"a by the other"), other)
        return fake_result(job.name, f"{job.name} by this one".encode())

    monkeypatch.setattr(sets, "run_job", fake_run_job)
    man = sets.build(spec, out=out, runs=tmp_path / "runs", only=[a, b], progress=False)
    assert sorted(man["jobs"]) == sorted([a, b, c]) and man == json.loads((out / "manifest.json").read_text())
    assert (out / f"{a}.policy").read_bytes() == b"a by the other" and (out / f"{b}.policy").read_bytes() == f"{b} by this one".encode()
    sets.check_manifest(man, out)
    assert [x["jobs_finished"] for x in man["builds"]] == [1, 1] and man["build_wall_s"] >= 5.0


def test_the_gait_backfill_writes_what_the_builder_records(tmp_path):
    """tools/set_gait.py on entries built without the gait (older builders) gives the numbers the
    builder now records itself (the same seeded evaluation rollouts); the files stay as they are."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import set_gait

    spec_path = tiny_spec(tmp_path)
    spec_path.write_text(spec_path.read_text().replace("seconds = 0.5", "seconds = 2.5").replace('motion = "tpose"', 'motion = "walk"')
                         .replace('cnp = "base/tpose"', 'cnp = "base/walk"'))  # 256 samples from base/walk: it walks
    assert build(tmp_path, spec_path, "--only", "walk-A-s0") == 0
    out = tmp_path / "tiny"
    man = json.loads((out / "manifest.json").read_text())
    built = dict(man["jobs"]["walk-A-s0"])
    assert set(set_gait.FIELDS) <= set(built) and built["ref_forward_speed"] > 0.5  # the walk clip moves ~1 m/s
    assert built["forward_speed"] is not None and built["step_frequency"] is not None
    for k in set_gait.FIELDS:  # as an older builder wrote it
        del man["jobs"]["walk-A-s0"][k]
    (out / "manifest.json").write_text(json.dumps(man, indent=1))
    sha = P.file_sha256(out / "walk-A-s0.policy")
    assert set_gait.main([str(spec_path), "--check"]) == 1
    assert set_gait.main([str(spec_path), "--runs", str(tmp_path / "runs"), "--no-progress"]) == 0
    again = json.loads((out / "manifest.json").read_text())["jobs"]["walk-A-s0"]
    assert {k: again[k] for k in set_gait.FIELDS} == {k: built[k] for k in set_gait.FIELDS}
    assert P.file_sha256(out / "walk-A-s0.policy") == sha and set_gait.main([str(spec_path), "--check"]) == 0


def test_a_corrupt_manifest_or_a_missing_file_is_an_error_and_is_left_alone(tmp_path, capsys):
    spec = tiny_spec(tmp_path)
    assert build(tmp_path, spec, "--only", "tpose-A-s0") == 0
    out = tmp_path / "tiny"
    (out / "tpose-A-s0.policy").rename(tmp_path / "moved.policy")
    capsys.readouterr()
    assert build(tmp_path, spec) == 2
    err = capsys.readouterr().err
    assert "file is missing" in err and len(err.strip().splitlines()) == 1
    assert not (out / "tpose-B-s0.policy").exists()  # nothing else ran
    (tmp_path / "moved.policy").rename(out / "tpose-A-s0.policy")
    good = (out / "manifest.json").read_text()
    (out / "manifest.json").write_text(good[:-40])
    assert build(tmp_path, spec) == 2
    assert "corrupt" in capsys.readouterr().err
    assert (out / "manifest.json").read_text() == good[:-40]  # never overwritten


def test_several_specs_build_one_after_the_other_and_a_bad_one_stops_them_before_any_job(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default run folders, runs/sets/<name>, go under it
    a = tiny_spec(tmp_path)
    b = tmp_path / "tiny2.toml"
    b.write_text(a.read_text().replace('name = "tiny"', 'name = "tiny2"').replace('bodies = ["A", "B"]', 'bodies = ["C"]'))
    bad = tmp_path / "bad.toml"
    bad.write_text(a.read_text().replace('motion = "tpose"', 'motion = "moonwalk"'))
    assert main(["set", "build", str(a), str(bad), "--no-progress"]) == 2  # every spec is read first
    assert "'motion' must be one of" in capsys.readouterr().err and not (tmp_path / "tiny").exists()
    assert main(["set", "build", str(a), str(b), "--runs", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "--runs name one set's folders" in capsys.readouterr().err
    assert main(["set", "build", str(a), str(b), "--no-progress", "--workers", "2"]) == 0
    assert sorted(json.loads((tmp_path / "tiny2" / "manifest.json").read_text())["jobs"]) == ["tpose-A+3D-s1", "tpose-C-s0"]
    assert len(json.loads((tmp_path / "tiny" / "manifest.json").read_text())["jobs"]) == 3
    capsys.readouterr()
    assert main(["set", "status", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "set tiny (" in out and "set tiny2 (" in out and "CPU min" in out


@pytest.mark.parametrize("extra, key", [
    ('colour = "red"\n', "unknown key 'colour'"),
    ('[[group]]\nbodies = ["Z"]\nseeds = [0]\n', "unknown morphology 'Z'"),
    ('[[group]]\nbodies = ["height=2.5"]\nseeds = [0]\n', "height=2.5 is out of range"),
    ('[[group]]\nbodies = ["A"]\nseeds = []\n', "'seeds' must be a non-empty list"),
    ('[[group]]\nbodies = ["A"]\nseeds = [0]\nspeed = 2\n', "unknown key 'speed'"),
    ('[[group]]\nbodies = ["A"]\nseeds = [0]\ntag = "x"\n[group.train]\nwings = 2\n', "unknown train option 'wings'"),
    ('[[group]]\nbodies = ["A"]\nseeds = [0]\ntag = "x"\n[group.train]\nseed = 2\n', "unknown train option 'seed'"),
    ('[[group]]\nbodies = ["A"]\nseeds = [0]\nmotion = "moonwalk"\n', "'motion' must be one of"),
    ('[[group]]\nbodies = ["A"]\nseeds = [0]\n', "appear twice"),
    ('order = "random"\n', "'order' must be one of"),
    ('reuse = "tiny_other"\n', "'reuse' must be a list"),
    ('reuse = ["tiny"]\n', "'reuse' must be a list of other sets"),
])  # fmt: skip
def test_bad_specs_name_the_key(tmp_path, capsys, extra, key):
    spec = tiny_spec(tmp_path)
    text = spec.read_text()
    spec.write_text(extra + text if extra.startswith(("colour", "order", "reuse")) else text + extra)
    assert build(tmp_path, spec) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists() and not (tmp_path / "tiny").exists()


def test_a_set_takes_the_jobs_another_set_trained_the_same_way(tmp_path, capsys):
    src_spec = tiny_spec(tmp_path)
    assert build(tmp_path, src_spec) == 0
    src = tmp_path / "tiny"
    # the same three jobs under another tag in another set, and one trained otherwise (seed 5)
    two = tmp_path / "two.toml"
    body = TINY.format(samples=256).replace('name = "tiny"', f'name = "two"\nreuse = ["{src}"]')
    body = body.replace("[[group]]\n", '[[group]]\ntag = "re"\n') + '[[group]]\nbodies = ["A"]\nseeds = [5]\n'
    two.write_text(body)
    assert main(["set", "build", str(two), "--runs", str(tmp_path / "runs2"), "--no-progress"]) == 0
    out = tmp_path / "two"
    man = json.loads((out / "manifest.json").read_text())
    sets.check_manifest(man, out)  # every file as its entry says
    reused = {k: e["reused_from"]["job"] for k, e in man["jobs"].items() if "reused_from" in e}
    assert reused == {"re-tpose-A-s0": "tpose-A-s0", "re-tpose-B-s0": "tpose-B-s0", "re-tpose-A+3D-s1": "tpose-A+3D-s1"}
    assert sorted(p.name for p in (tmp_path / "runs2").iterdir()) == ["tpose-A-s5"]  # only that one trained
    assert man["builds"][0]["jobs_finished"] == 1 and man["builds"][0]["jobs_reused"] == 3
    src_man = json.loads((src / "manifest.json").read_text())
    for name, job in reused.items():
        a, b = P.load(out / f"{name}.policy"), P.load(src / f"{job}.policy")
        assert np.array_equal(a.theta, b.theta) and a.meta["metrics"] == b.meta["metrics"]
        assert a.meta["set"]["name"] == "two" and a.meta["set"]["job"] == name and a.meta["recipe"]["name"] == name
        assert a.meta["set"]["reused_from"] == dict(set="tiny", job=job, sha256=src_man["jobs"][job]["sha256"])
        assert man["jobs"][name]["fall_rate"] == src_man["jobs"][job]["fall_rate"]
        assert man["jobs"][name]["split"] == src_man["jobs"][job]["split"]
    capsys.readouterr()
    assert main(["set", "status", str(two), "--runs", str(tmp_path / "runs2")]) == 0
    text = capsys.readouterr().out
    assert "reused: 3 file(s) of jobs trained the same way in tiny (e.g. re-tpose-A-s0 = tiny/tpose-A-s0;" in text
    assert sum(line.rstrip().endswith(" reused") for line in text.splitlines()) == 3
    assert main(["set", "pca", str(two), "--like", str(src), "--json"]) == 0  # on tiny's (motion, seed) pairs only
    r = json.loads(capsys.readouterr().out)
    assert (r["built"], r["policies"], r["like"]) == (4, 3, str(src))  # tpose-A-s5: seed 5 is not built in tiny
    # what reuse rests on: the job trained anew under its own name gives the same policy
    three = tmp_path / "three.toml"
    three.write_text(body.replace('name = "two"', 'name = "three"').replace(f'reuse = ["{src}"]', ""))
    assert main(["set", "build", str(three), "--runs", str(tmp_path / "runs3"), "--no-progress",
                 "--only", "re-tpose-B-s0"]) == 0  # fmt: skip
    assert np.array_equal(P.load(tmp_path / "three" / "re-tpose-B-s0.policy").theta, P.load(src / "tpose-B-s0.policy").theta)
    # a source that is not built is an error before any job
    (tmp_path / "four.toml").write_text(body.replace('name = "two"', 'name = "four"').replace(str(src), str(tmp_path / "none")))
    assert main(["set", "build", str(tmp_path / "four.toml"), "--runs", str(tmp_path / "runs4"), "--no-progress"]) == 2
    assert "has no manifest.json" in capsys.readouterr().err and not (tmp_path / "runs4").exists()


def test_the_walk_morph_spec_has_40_train_and_18_test_jobs():
    spec = sets.load_spec("walk_morph")
    train = [j for j in spec.jobs if j.split == "train"]
    test = [j for j in spec.jobs if j.split == "test"]
    assert len(train) == 40 and len(test) == 18
    assert {j.body for j in test} == {f"A+{x}" for x in "BCDEFGHIJ"} | {f"A+3{x}" for x in "BCDEFGHIJ"}
    assert all(j.cnp == "base/walk" and j.cnp_lambda == 0.02 for j in spec.jobs)


def test_the_next_sets_specs_parse_into_the_jobs_their_issues_ask_for():
    terr = sets.load_spec("walk_terrain")
    assert len(terr.jobs) == 12 and {j.body for j in terr.jobs} == {"A"}
    assert len({j.terrain for j in terr.jobs}) == 12 and all(j.cnp == "base/walk" for j in terr.jobs)
    mot = sets.load_spec("motions")
    motions = {j.motion for j in mot.jobs}
    assert len(mot.jobs) == 40 and len(motions) == 8 and {"walk", "walk_slow", "walk_fast", "run"} <= motions
    assert all(j.cnp == "base/tpose" and j.cnp_lambda == 0.02 and dict(j.train).get("heading") == "swing_twist"
               and j.samples == mot.jobs[0].samples for j in mot.jobs)  # fmt: skip
    abl = sets.load_spec("motions_ablation")
    arms = {(j.cnp, j.cnp_lambda) for j in abl.jobs}
    assert len(abl.jobs) == 24 and arms == {("none", 0.0), ("base/tpose", 0.0)}
    assert {j.motion for j in abl.jobs} <= motions and abl.jobs[0].samples == mot.jobs[0].samples
    # seed order: every motion's first seed before any second one (a half-built set has every motion)
    assert [j.seed for j in mot.jobs] == sorted(j.seed for j in mot.jobs)
    assert [j.motion for j in mot.jobs[:8]] == ["walk", "walk_slow", "walk_fast", "run", "punch", "kick", "crawl", "jump"]
    assert [j.seed for j in abl.jobs] == sorted(j.seed for j in abl.jobs)
    pull = sets.load_spec("motions_pull")  # the fourth arm: a pull that reaches equilibrium within a job
    assert {(j.cnp, j.cnp_lambda) for j in pull.jobs} == {("base/tpose", 0.2)} and pull.jobs[0].samples == mot.jobs[0].samples
    assert sorted((j.motion, j.seed) for j in pull.jobs) == sorted((j.motion, j.seed) for j in abl.jobs if j.cnp == "none")
    adam = sets.load_spec("motions_adam")  # the fifth arm: the paper's lambda inside Adam's loss
    assert {(j.cnp, j.cnp_lambda, dict(j.train).get("cnp_in_adam")) for j in adam.jobs} == {("base/tpose", 0.02, True)}
    assert sorted((j.motion, j.seed) for j in adam.jobs) == sorted((j.motion, j.seed) for j in pull.jobs)
    assert adam.jobs[0].samples == mot.jobs[0].samples and "--cnp-in-adam" in adam.jobs[0].argv("run")
    weak = sets.load_spec("motions_adam_weak")  # arm (e)'s jobs at a tenth of the pull, else the same
    assert {(j.cnp, j.cnp_lambda) for j in weak.jobs} == {("base/tpose", 0.002)}
    same = {(j.motion, j.seed): j for j in adam.jobs}
    assert sorted((j.motion, j.seed) for j in weak.jobs) == sorted(same)
    assert all(dict(j.train) == dict(same[j.motion, j.seed].train) and j.samples == same[j.motion, j.seed].samples
               for j in weak.jobs)  # fmt: skip
    walkcnp = sets.load_spec("motions_walkcnp")  # arm (e)'s jobs from the motion set's walk as the CNP
    assert {(j.cnp, j.cnp_lambda) for j in walkcnp.jobs} == {("motions/walk-A-s0", 0.02)}
    assert all(dict(j.train) == dict(same[j.motion, j.seed].train) and j.samples == same[j.motion, j.seed].samples
               for j in walkcnp.jobs) and sorted((j.motion, j.seed) for j in walkcnp.jobs) == sorted(same)  # fmt: skip
    fromwalk = sets.load_spec("motions_fromwalk")  # the motion set's jobs from that CNP, inside Adam
    assert sorted((j.motion, j.seed) for j in fromwalk.jobs) == sorted((j.motion, j.seed) for j in mot.jobs)
    arm = {(j.cnp, j.cnp_lambda, dict(j.train).get("cnp_in_adam")) for j in fromwalk.jobs}
    assert arm == {("motions/walk-A-s0", 0.02, True)}
    assert all(j.samples == mot.jobs[0].samples and dict(j.train).get("heading") == "swing_twist" for j in fromwalk.jobs)
    ft = sets.load_spec("walk_fast_ft")  # Figs. 22-23: the fast walk with the walk as its CNP
    assert len(ft.jobs) == 4 and {(j.motion, j.body, j.cnp) for j in ft.jobs} == {("walk_fast", "A", "base/walk")}
    fs = sets.load_spec("walk_fast_from_set")  # the same, from the motion set's own walk (Figs. 16, 22)
    assert len(fs.jobs) == 4 and {(j.motion, j.body, j.cnp) for j in fs.jobs} == {("walk_fast", "A", "motions/walk-A-s0")}


def test_ray_runner_gives_the_local_runners_policy(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed: pip install -e '.[ray]'")
    spec = tiny_spec(tmp_path)
    args = ["set", "build", str(spec), "--only", "tpose-B-s0", "--no-progress"]
    assert main(args + ["--runs", str(tmp_path / "r1"), "--out", str(tmp_path / "local")]) == 0
    assert main(args + ["--runs", str(tmp_path / "r2"), "--out", str(tmp_path / "ray"), "--ray"]) == 0
    a = json.loads((tmp_path / "local" / "manifest.json").read_text())["jobs"]["tpose-B-s0"]
    b = json.loads((tmp_path / "ray" / "manifest.json").read_text())["jobs"]["tpose-B-s0"]
    assert json.loads((tmp_path / "ray" / "manifest.json").read_text())["builds"][-1]["runner"] == "ray(local)"
    pa, pb = P.load(tmp_path / "local" / a["file"]), P.load(tmp_path / "ray" / b["file"])
    assert np.array_equal(pa.theta, pb.theta)
    varying = {"sha256", "train_wall_s", "train_cpu_s", "job_wall_s", "finished_at", "host", "train_seconds_this_call"}
    assert {k: v for k, v in a.items() if k not in varying} == {k: v for k, v in b.items() if k not in varying}


def test_load_gives_the_files_weights_and_their_bodies(tmp_path):
    from pdlib.body import character as C
    from pdlib.policyset import dataset as policyset

    spec = tiny_spec(tmp_path)
    assert build(tmp_path, spec) == 0
    out = tmp_path / "tiny"
    man = json.loads((out / "manifest.json").read_text())
    ps = policyset.load(out / "manifest.json", split="train")
    assert ps.labels == ["tpose-A-s0", "tpose-B-s0"] and not ps.synthetic
    for i, job in enumerate(ps.labels):
        pol = P.load(out / man["jobs"][job]["file"])
        assert np.array_equal(ps.theta[i], pol.theta)
        assert np.array_equal(ps.cond[i], C.get_morphology(job.split("-")[1]).to_array().astype(np.float32))
        assert ps.layout == [(n, s) for n, s in pol.actor.layout()]
    assert ps.cond_names == list(C.Morphology.names()) and ps.cond_ranges == list(C.Morphology.ranges().values())
    assert policyset.load(out, split="test").labels == ["tpose-A+3D-s1"]
    assert len(policyset.load(out, split=None)) == 3
    # leave out the policies that fall more than a threshold (here: mark one as falling)
    man["jobs"]["tpose-B-s0"]["fall_rate"] = 0.5
    (out / "manifest.json").write_text(json.dumps(man))
    assert policyset.load(out, max_fall_rate=0.2).labels == ["tpose-A-s0"]
    # a set of two layouts is refused
    big = P.BigActor(225)
    meta = P.load(out / "tpose-A-s0.policy").meta
    P.save(out / "tpose-A-s0.policy", big, {k: v for k, v in meta.items() if k not in ("arch", "hidden", "layout")})
    man["jobs"]["tpose-A-s0"]["sha256"] = P.file_sha256(out / "tpose-A-s0.policy")
    (out / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(ValueError, match="one layout"):
        policyset.load(out, split=None)
    with pytest.raises(FileNotFoundError, match="no set"):
        policyset.load("no_such_set")


def test_time_left_is_the_median_job_times_the_jobs_left_over_the_workers():
    rows = [dict(state="done", job_wall_s=600.0, budget=100), dict(state="done", job_wall_s=1200.0, budget=100),
            # resumed: its last call trained 240 of its 840 s and evaluated for 60 s
            dict(state="done", job_wall_s=300.0, train_seconds_this_call=240.0, train_wall_s=840.0, budget=100),
            dict(state="running", samples=25, budget=100),
            dict(state="started", samples=50, budget=100), dict(state="todo", budget=100)]  # fmt: skip
    t = sets.time_left(rows, workers=2)
    assert t["median_job_minutes"] == 15.0 and t["jobs_left"] == pytest.approx(0.75 + 0.5 + 1.0)
    assert t["minutes"] == pytest.approx(2.25 * 15.0 / 2)
    assert sets.time_left([dict(state="todo", budget=1)]) is None  # nothing finished: no estimate


def test_cnp_pull_recovers_the_rate_of_an_ornstein_uhlenbeck_distance(tmp_path):
    """tools/cnp_pull.py on a log whose distance grows as the decoupled pull predicts,
    d(t)^2 = (1 - exp(-2kt)) / 2k per optimizer step: it measures k = 2 lambda lr back."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import cnp_pull

    ppo = dict(num_envs=128, horizon=32, epochs=5, minibatch=1024, cnp_lambda=0.02, lr_actor=1e-4, cnp_decoupled=True)
    k = 2 * 0.02 * 1e-4
    rows = ["samples,cnp_dist"]
    for i in range(1, 201):
        t = i * 40_000 * 20 / 4096  # optimizer steps after i * 40k samples
        rows.append(f"{i * 40_000},{0.07 * np.sqrt((1 - np.exp(-2 * k * t)) / (2 * k)):.6f}")
    log = tmp_path / "log.csv"
    log.write_text("\n".join(rows) + "\n")
    r = cnp_pull.job_pull(log, ppo)
    assert r["k"] == pytest.approx(k, rel=1e-3) and r["k_pred"] == pytest.approx(k)
    assert r["two_kT"] == pytest.approx(2 * k * 8e6 * 20 / 4096) and r["ratio"] < 2
    assert r["lambda_for_3"] == pytest.approx(3 / (4 * 1e-4 * 8e6 * 20 / 4096))
    # no pull: a random walk, d^2 proportional to t, has no measurable rate
    log.write_text("samples,cnp_dist\n" + "".join(f"{i * 40_000},{np.sqrt(i):.6f}\n" for i in range(1, 201)))
    assert np.isnan(cnp_pull.job_pull(log, dict(ppo, cnp_decoupled=False))["k"])
