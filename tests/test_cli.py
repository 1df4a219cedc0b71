import subprocess
import sys

import pytest

from pdlib import cli


def test_info(capsys):
    assert cli.main(["info"]) == 0
    out = capsys.readouterr().out
    assert "mujoco" in out and "OpenGL backend" in out and "motion clips (15)" in out
    assert "versions the figures were made with (constraints.txt): " in out


def test_info_says_where_the_versions_differ_from_the_figures(capsys, monkeypatch):
    from pdlib import config

    monkeypatch.setattr(config, "pinned_versions", lambda: {"mujoco": "0.0.1", "numpy": __import__("numpy").__version__})
    assert cli.main(["info"]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith("versions the figures")][0]
    assert "differ: mujoco " in line and "(the figures: 0.0.1)" in line and "numpy" not in line
    assert line.endswith("pip install -e . -c constraints.txt")


def test_python_dash_m():
    r = subprocess.run([sys.executable, "-m", "pdlib", "--version"], capture_output=True, text=True, check=True)
    assert r.stdout.startswith("pdlib ")


def test_reproduce_quick_writes_figures(figdir):
    assert cli.main(["reproduce", "--profile", "quick", "--only", "fig09"]) == 0
    assert (figdir / "fig09_morphologies.png").stat().st_size > 10_000


def test_reproduce_no_progress_silences_every_bar_it_makes(figdir, monkeypatch, capsys):
    from pdlib.config import NO_PROGRESS_ENV
    from pdlib.rl import policy as P
    from pdlib.sim import rollout

    monkeypatch.setenv(NO_PROGRESS_ENV, "0")  # restored after the test: --no-progress sets it for the process
    assert cli.main(["reproduce", "--profile", "quick", "--only", "fig09", "--no-progress"]) == 0
    capsys.readouterr()
    rollout.run(P.load(P.resolve("base/tpose")), n=2, seconds=0.2, progress=True)  # a bar asked for: none drawn
    assert "rollout" not in capsys.readouterr().err


def test_reproduce_unknown_figure(capsys):
    assert cli.main(["reproduce", "--only", "fig99"]) == 2
    assert "unknown figure" in capsys.readouterr().err


def test_curve_cli_evaluates_snapshots_into_a_curves_file(tmp_path, capsys):
    import json

    from pdlib.rl import ppo
    from pdlib.sim.env import EnvConfig

    cfg = ppo.PPOConfig(samples=3 * 8 * 16, num_envs=8, horizon=16, epochs=1, minibatch=64, snapshot_every_s=1e-9)
    ppo.train(EnvConfig(motion="tpose", episode_seconds=1.0), cfg, tmp_path / "run", progress=False)
    into = tmp_path / "curves.json"
    into.write_text(json.dumps({"earlier run": []}))
    args = ["curve", str(tmp_path / "run"), "--rollouts", "2", "--seconds", "0.5", "--into", str(into), "--label", "tiny"]
    assert cli.main(args) == 0
    data = json.loads(into.read_text())
    assert set(data) == {"earlier run", "tiny"}  # added, nothing else lost
    rows = data["tiny"]
    assert len(rows) >= 2 and rows[-1]["file"] == "tpose.policy"  # snapshots (named by second), then the final
    assert rows[-1]["samples"] == max(r["samples"] for r in rows) == 3 * 8 * 16
    assert [r["wall_s"] for r in rows] == sorted(r["wall_s"] for r in rows)
    assert all(0.0 <= r["fall_rate"] <= 1.0 and r["tracking_error"] >= 0.0 for r in rows)
    assert cli.main(["curve", str(tmp_path / "missing")]) == 2


def test_train_flags_choose_how_the_cnp_term_is_applied():
    p = cli.build_parser()
    a = p.parse_args(["train", "--out", "x"])
    assert a.cnp_recentre == "auto" and a.cnp_in_adam is False  # decoupled step by default
    a = p.parse_args(["train", "--out", "x", "--cnp-in-adam", "--cnp-recentre", "never"])
    assert a.cnp_in_adam and a.cnp_recentre == "never"
    assert a.fall_height == 0.5 and a.max_root_drift is None and a.max_pose_error is None and a.max_trunk_drop is None  # the evaluation's terminations
    a = p.parse_args(["train", "--out", "x", "--fall-height", "0.25", "--max-root-drift", "0.75", "--max-pose-error", "0.4",
                      "--max-trunk-drop", "0.4"])
    assert a.fall_height == 0.25 and a.max_root_drift == 0.75 and a.max_pose_error == 0.4 and a.max_trunk_drop == 0.4


def test_bench_train_breakdown_sums_to_the_total(capsys):
    import json

    assert cli.main(["bench", "train", "--profile", "quick", "--iterations", "2", "--envs", "64", "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["samples"] == 2 * 64 * 32 and r["num_envs"] == 64 and r["samples_per_s"] > 0 and 0 < r["ratio"] < 1.5
    assert set(r["breakdown_s"]) == {"physics", "sensing", "obs_reward", "policy_forward", "gae", "actor_update",
                                     "critic_update", "log_checkpoint", "other"}  # fmt: skip
    assert abs(sum(r["breakdown_s"].values()) - r["wall_s"]) <= 0.05 * r["wall_s"]
    assert r["breakdown_s"]["physics"] > 0 and all(v >= -1e-3 for v in r["breakdown_s"].values())
    # the CPU the run used: at most every core all the time, and the packed ratio that work allows
    assert 0 < r["cpu_s"] and 0 < r["cpu_utilisation"] <= 1.05 and r["cores"] >= 1
    assert r["ratio_if_packed"] == pytest.approx(r["ratio"] / r["cpu_utilisation"], rel=0.01)


def test_bench_sim_replays_the_environments_states_as_raw_physics(capsys):
    """``pdlib bench sim`` on --envs characters: steps/s of the environment and of the raw physics
    of the same states, and the median of the repeats' ratios within their range."""
    import json

    assert cli.main(["bench", "sim", "--envs", "16", "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["num_envs"] == 16 and r["substeps"] == 5 and r["env_steps_per_s"] > 0 and r["raw_physics_steps_per_s"] > 0
    assert r["repeats"] == 5 and r["ratio_min"] <= r["ratio"] <= r["ratio_max"] and 0 < r["ratio"] < 1.5
    # one control step split: MuJoCo's calls, the actor and the rest, which without would lift the ratio
    parts = r["breakdown_ms_per_step"]
    assert set(parts) == {"physics", "sensing", "actor", "other"} and min(parts.values()) > 0
    assert r["ratio_without_numpy"] >= r["ratio"]  # every repeat: its loop time over a part of it


def test_train_defaults_are_the_config_dataclasses_defaults():
    """One source for every default: the CLI reads them from EnvConfig and PPOConfig."""
    from pdlib.sim.env import EnvConfig
    from pdlib.rl.ppo import PPOConfig

    a = cli.build_parser().parse_args(["train", "--out", "x"])
    e, p = EnvConfig(), PPOConfig()
    for k in ("motion", "morph", "terrain", "reward", "pose_reward", "fall_height", "max_root_drift", "max_pose_error",
              "max_trunk_drop"):  # fmt: skip
        assert getattr(a, k) == getattr(e, k), k
    for k in ("samples", "seed", "arch", "num_envs", "cnp_lambda", "cnp_recentre"):
        assert getattr(a, k) == getattr(p, k), k


def test_reproduce_quick_makes_every_registered_figure_and_the_gallery(figdir):
    from pdlib.figures import reproduce

    made = reproduce.run("quick")
    names = {p.name for p in made}
    for key, f in reproduce.FIGURES.items():
        why = f.missing("quick")  # a figure whose set is not built yet is skipped, and says which set
        if why:
            assert "pdlib set build" in why and not any(reproduce._belongs(key, n) for n in names)
            continue
        assert any(reproduce._belongs(key, n) for n in names), f"{key} made no file"
    gallery = (figdir / "README.md").read_text()
    assert all(f"--only {key}`" in gallery for key in reproduce.FIGURES)
    assert all(p.stat().st_size > 1000 for p in made)


def test_the_gallery_shows_the_numbers_of_the_run_that_made_the_figure(monkeypatch, figdir):
    from pdlib.figures import reproduce

    data = {"falls": "3.1 %"}

    def make(profile):
        figdir.mkdir(parents=True, exist_ok=True)
        (figdir / "figx_a.png").write_bytes(b"png")
        return [figdir / "figx_a.png"]

    fig = reproduce.Figure(make, "Fig. X", "claim", measured=lambda: f"falls {data['falls']}")
    monkeypatch.setitem(reproduce.FIGURES, "figx", fig)
    monkeypatch.setitem(reproduce._PREFIX, "figx", "figx_")
    reproduce.run("quick", ["figx"])
    data["falls"] = "40 %"  # the data change (a set built further) after the picture was drawn
    gallery = reproduce.write_gallery().read_text()
    assert "**Measured:** falls 3.1 %" in gallery and "40 %" not in gallery
    reproduce.make("figx", "quick")  # a notebook remaking it records the new numbers
    assert "**Measured:** falls 40 %" in reproduce.write_gallery().read_text()
    (figdir / reproduce.MEASURED_FILE).write_text("{not json")
    with pytest.raises(ValueError, match="git checkout"):
        reproduce.write_gallery()


def test_eval_on_rough_ground(capsys):
    import json

    assert cli.main(["eval", "base/tpose", "--terrain", "0.5,0.2,3", "--rollouts", "2", "--seconds", "0.5",
                     "--no-motion-metrics", "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["rollouts"] == 2 and 0.0 <= out["fall_rate"] <= 1.0


def test_a_figure_waits_for_its_set_and_says_how_to_build_it(monkeypatch, capsys, figdir):
    from pdlib.figures import pca_figures, reproduce
    from pdlib.policyset import builder

    built = {"n": (3, 40, {"walk": 2, "walk_fast": 1})}
    monkeypatch.setattr(builder, "built_jobs", lambda name: built["n"])
    check = reproduce.waits_for_set("motions", {"walk": 2, "walk_fast": 2})
    assert "3 of 40" in check("quick") and "pdlib set build motions" in check("full")
    built["n"] = (4, 40, {"walk": 2, "walk_fast": 2})
    assert check("quick") is None and check("full") is not None  # the full profile needs the whole set
    assert not pca_figures.set_built("motions")  # notebook 01 keeps its preview until the set is complete
    built["n"] = (40, 40, {})
    assert check("full") is None and reproduce.waits_for_set("x", 41)("quick") is not None
    assert pca_figures.set_built("motions") == pca_figures.set_started("motions")
    fig = reproduce.Figure(lambda p: pytest.fail("made although its set is missing"), "Fig. X", "claim",
                           waits_for=lambda p: "the set x has 0 of 2 policies built (pdlib set build x)")  # fmt: skip
    monkeypatch.setitem(reproduce.FIGURES, "figx", fig)
    assert reproduce.run("quick", ["figx"]) == []
    assert "figx: skipped: the set x has 0 of 2" in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="figx cannot be made yet: .*pdlib set build x"):
        reproduce.make("figx", "quick")
