from pathlib import Path

import pytest

from pdlib.config import atomic_path, get_profile


def test_atomic_path_replaces_on_success_and_keeps_old_on_failure(tmp_path):
    p = tmp_path / "sub" / "out.txt"
    with atomic_path(p) as tmp:
        assert tmp.parent == p.parent and tmp.suffix == ".txt" and tmp != p
        tmp.write_text("one")
    assert p.read_text() == "one"
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half-writ")
            raise RuntimeError("killed mid-write")
    assert p.read_text() == "one"  # nothing already written is lost
    assert sorted(x.name for x in p.parent.iterdir()) == ["out.txt"]  # no temp file left


def test_profile_errors():
    assert get_profile("quick") == "quick"
    with pytest.raises(ValueError, match="PDLIB_PROFILE"):
        get_profile("huge")


def test_quick_figures_never_go_to_the_committed_folder(monkeypatch, tmp_path):
    from pdlib import config

    monkeypatch.delenv("PDLIB_FIGURES", raising=False)
    monkeypatch.setenv("PDLIB_PROFILE", "full")
    root = config.repo_root() or Path.cwd()
    assert config.figures_dir() == root / "figures"
    with config.profile_scope("quick") as p:
        assert p == "quick" and config.get_profile() == "quick"
        assert config.figures_dir() == root / "runs" / "figures_quick"
    assert config.get_profile() == "full" and config.figures_dir() == root / "figures"  # restored
    monkeypatch.setenv("PDLIB_FIGURES", str(tmp_path / "f"))
    with config.profile_scope("quick"):
        assert config.figures_dir() == tmp_path / "f"  # the variable wins in every profile
    monkeypatch.delenv("PDLIB_PROFILE")
    with config.profile_scope("quick"):
        pass
    assert "PDLIB_PROFILE" not in __import__("os").environ
    with pytest.raises(ValueError, match="unknown profile"):
        with config.profile_scope("medium"):
            pass


def test_code_version_is_dirty_only_for_code_changes(tmp_path):
    """A set build writes policies and its manifest into the checkout; that is output, not a code
    change, so the code version stays clean; an edit under pdlib/ makes it dirty."""
    import shutil
    import subprocess

    from pdlib.config import code_version

    if shutil.which("git") is None:
        pytest.skip("git is not installed")

    def git(*a):
        subprocess.run(["git", "-C", str(tmp_path), *a], check=True, capture_output=True)

    for f in ("pyproject.toml", "pdlib/core.py", "pdlib/data/policies/s/manifest.json", "docs/notes.md"):
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / f).write_text("0\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    clean = code_version(tmp_path)
    assert clean.startswith("pdlib ") and clean.endswith(")") and "dirty" not in clean
    (tmp_path / "pdlib/data/policies/s/manifest.json").write_text("1\n")
    (tmp_path / "docs/notes.md").write_text("1\n")
    (tmp_path / "pdlib/data/policies/s/new.policy").write_text("new\n")  # untracked output
    assert code_version(tmp_path) == clean
    (tmp_path / "pdlib/core.py").write_text("1\n")
    assert code_version(tmp_path) == clean[:-1] + "-dirty)"


def test_a_file_records_the_code_its_process_loaded_and_the_checkout_if_it_moved(monkeypatch):
    """A set build's worker process lives across commits: a policy file records the code version
    the process loaded (asked once, when the training code is imported) as ``code``, and the
    checkout's version when it is written as ``checkout`` only where the two differ."""
    from pdlib import config

    config.loaded_code_version.cache_clear()
    try:
        monkeypatch.setattr(config, "code_version", lambda: "pdlib 0.1.0 (aaaaaaa)")
        v = config.software_versions()
        assert v["code"] == "pdlib 0.1.0 (aaaaaaa)" and "checkout" not in v and {"python", "numpy", "torch", "mujoco"} <= set(v)
        monkeypatch.setattr(config, "code_version", lambda: "pdlib 0.1.0 (bbbbbbb)")  # the checkout moved on
        v = config.software_versions()
        assert v["code"] == "pdlib 0.1.0 (aaaaaaa)" and v["checkout"] == "pdlib 0.1.0 (bbbbbbb)"
        assert config.loaded_code_version() == "pdlib 0.1.0 (aaaaaaa)"
    finally:
        config.loaded_code_version.cache_clear()

def test_software_versions_asks_git_again_only_when_its_answer_is_older_than_asked(monkeypatch):
    """A policy file is rewritten every training iteration: its ``checkout`` may be the one asked
    up to ``max_age_s`` ago (two git calls, about 18 ms, each time otherwise); 0 asks afresh."""
    from pdlib import config

    calls = []
    monkeypatch.setattr(config, "code_version", lambda: calls.append(1) or f"pdlib 0.1.0 (c{len(calls)})")
    monkeypatch.setattr(config, "loaded_code_version", lambda: "pdlib 0.1.0 (loaded)")
    monkeypatch.setattr(config, "_CHECKOUT_ASKED", [])
    clock = [100.0]
    monkeypatch.setattr(config.time, "monotonic", lambda: clock[0])
    first = config.software_versions(max_age_s=60)
    assert len(calls) == 1
    clock[0] += 59
    assert config.software_versions(max_age_s=60) == first and len(calls) == 1  # within the minute: reused
    assert config.software_versions() != first and len(calls) == 2  # max_age_s 0: afresh
    clock[0] += 61
    config.software_versions(max_age_s=60)
    assert len(calls) == 3  # older than asked: afresh


def test_progress_bars_follow_the_caller_unless_pdlib_no_progress_is_set(monkeypatch):
    from pdlib.config import NO_PROGRESS_ENV, progress_bar

    monkeypatch.delenv(NO_PROGRESS_ENV, raising=False)
    assert not progress_bar(total=3).disable and progress_bar(total=3, disable=True).disable
    monkeypatch.setenv(NO_PROGRESS_ENV, "0")
    assert not progress_bar(total=3).disable
    monkeypatch.setenv(NO_PROGRESS_ENV, "1")
    assert progress_bar(total=3).disable  # whatever the caller asks


def test_constraints_pin_the_newest_versions_the_shipped_files_were_made_with():
    """constraints.txt (pip install -c) names the versions the figures were made with: every pin
    parses, and no shipped policy file records a newer MuJoCo, NumPy or PyTorch than its pin."""
    from packaging.version import Version

    from pdlib import config
    from pdlib.rl import policy as P

    pins = config.pinned_versions()
    assert {"mujoco", "numpy", "torch"} <= set(pins)
    seen = {"mujoco": set(), "numpy": set(), "torch": set()}
    for f in sorted((config.data_dir() / "policies").rglob("*.policy")):
        made = P.load(f).meta.get("made_with") or {}
        for lib in seen:
            if made.get(lib):
                seen[lib].add(Version(made[lib]).base_version)
    for lib, versions in seen.items():
        assert versions, f"no shipped file records its {lib} version"
        assert max(versions, key=Version) == Version(pins[lib]).base_version, (lib, sorted(versions), pins[lib])


def test_version_mismatches_and_bad_constraint_lines(tmp_path):
    from pdlib import config

    f = tmp_path / "c.txt"
    f.write_text("# comment\nmujoco==4.2.0  # the physics\n\ntorch==2.13.0\n")
    pins = config.pinned_versions(f)
    assert pins == {"mujoco": "4.2.0", "torch": "2.13.0"}
    assert config.version_mismatches({"mujoco": "4.2.0", "torch": "2.13.0+cpu"}, pins) == []  # a local label is the release
    assert config.version_mismatches({"mujoco": "4.1.0", "torch": None}, pins) == [
        "mujoco 4.1.0 (the figures: 4.2.0)", "torch missing (the figures: 2.13.0)"]
    f.write_text("mujoco>=4\n")
    with pytest.raises(ValueError, match=r"c.txt:1: expected 'package==version'"):
        config.pinned_versions(f)
