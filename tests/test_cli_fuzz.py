"""Bad command lines: one line on stderr, exit status 2, no traceback, nothing left behind."""

import pytest

from pdlib.cli import main

BAD = [
    "eval base/walk --seconds -1", "eval base/walk --seconds 0", "eval base/walk --seconds nan",
    "eval base/walk --rollouts 0", "eval base/walk --rollouts 2.5", "eval base/walk --morph Z",
    "eval base/walk --motion moonwalk", "eval nosuch/policy", "eval bad.policy", "eval base/walk --terrain 9,9",
    "eval base/walk --morph D --save", "eval base/walk --terrain 0.5,0.1 --save",
    "train --cnp-lambda -1 --out r", "train --max-minutes -1 --out r", "train --max-minutes 0 --out r",
    "train --morph Z --out r", "train --motion moonwalk --out r", "train --samples 0 --out r",
    "train --samples lots --out r", "train --num-envs 0 --out r", "train --terrain 9,9 --out r",
    "train --fall-height 0 --out r", "train --lr-actor inf --out r", "train --seed -3 --out r",
    "train --cnp nosuch --out r --samples 1k", "train --out r --arch huge", "train --morph height=2.5 --out r",
    "train --morph thigh=0.36,shin=0.36,torso=0.4 --out r", "train --snapshot-minutes -5 --out r",
    "dm sample --out nodir", "dm train --data nosuchset --out d", "dm sample --eta 2 --out d",
    "dm train --steps 0 --out d", "set build nosuchspec", "set build walk_morph --workers 0",
    "set status nosuchspec", "policy check bad.policy", "policy upgrade nosuch.policy", "curve nodir",
    "reproduce --only fig99", "bench nosuch", "frobnicate",
]  # fmt: skip


@pytest.mark.parametrize("line", BAD)
def test_bad_input_is_one_line_and_exit_2(line, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.policy").write_bytes(b"garbage")
    rc = main(line.split())
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and "error" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.policy"]  # nothing created
