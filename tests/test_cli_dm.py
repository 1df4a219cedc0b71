"""Smoke tests of `pdlib dm train`, `pdlib dm sample` and `pdlib bench sample` with tiny budgets."""

import json

import numpy as np
import pytest
import torch

from pdlib import cli

torch.set_num_threads(1)  # small matmuls; more threads only oversubscribe a shared CPU


def _train(out, *extra):
    return cli.main(["dm", "train", "--profile", "quick", "--out", str(out), "--steps", "4", "--n", "5",
                     "--threads", "1", "--no-progress", *extra])  # fmt: skip


def test_train_resume_sample(tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(out) == 0
    printed = capsys.readouterr().out
    assert "SYNTHETIC" in printed
    summary = json.loads(printed.strip().splitlines()[-1])
    assert summary["step"] == 4 and summary["synthetic"] is True
    assert (out / "checkpoint.pt").is_file()
    assert not [p for p in out.iterdir() if ".tmp" in p.name]  # atomic write left nothing behind
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert rows and {"train_loss", "val_loss", "train_eval"} <= set(rows[-1])

    assert cli.main(["dm", "train", "--profile", "quick", "--out", str(out), "--resume", "--steps", "6",
                     "--no-progress"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["step"] == 6

    assert cli.main(["dm", "sample", "--out", str(out), "--n", "3", "--ddim-steps", "4"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["n"] == 3 and "ratio" in res["memorisation"]
    with np.load(out / "samples.npz") as z:
        assert z["theta"].shape == (3, 33_980) and np.isfinite(z["theta"]).all()


def test_corrupt_checkpoint_is_a_clear_error(tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(out, "--steps", "2") == 0
    ck = out / "checkpoint.pt"
    ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 3])  # truncated
    capsys.readouterr()
    assert cli.main(["dm", "sample", "--out", str(out), "--n", "2", "--ddim-steps", "2"]) == 2
    assert "corrupt or truncated" in capsys.readouterr().err
    from pdlib.diffusion.dm import PolicyDiffusion

    with pytest.raises(ValueError, match="corrupt or truncated"):
        PolicyDiffusion.load(ck)


def test_missing_inputs_are_clear_errors(tmp_path, capsys):
    assert cli.main(["dm", "sample", "--out", str(tmp_path / "none")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert cli.main(["dm", "train", "--profile", "quick", "--out", str(tmp_path / "r"), "--data",
                     str(tmp_path / "nope.npz"), "--no-progress"]) == 2  # fmt: skip
    assert "no policy-set file" in capsys.readouterr().err
    assert cli.main(["dm", "train", "--size", "huge"]) == 2  # argparse's error: one line, exit status 2
    assert "invalid choice: 'huge'" in capsys.readouterr().err


def test_bench_sample_prints_one_json_line(monkeypatch, capsys):
    import pdlib.diffusion.dit

    assert "sample" in cli.BENCH_TARGETS
    real = pdlib.diffusion.dit.build_dit
    small_layout = [("w", (8, 4)), ("b", (8,))]
    monkeypatch.setattr(pdlib.diffusion.dit, "build_dit", lambda size, cond_dim: real("tiny", small_layout, cond_dim))
    assert cli.main(["bench", "sample", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    res = json.loads(lines[-1])
    assert len(lines) == 1 and res["n"] == 64 and res["ddim_steps"] == 50 and res["seconds"] > 0
    assert res["seconds_1_thread"] > 0 and res["threads"] >= 1
    before = torch.get_num_threads()
    assert cli.main(["bench", "sample", "--json", "--threads", "1"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["threads"] == 1 and res["seconds_1_thread"] == res["seconds"] and torch.get_num_threads() == before
