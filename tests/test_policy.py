import numpy as np
import pytest
import torch

from pdlib.rl import policy as P


def test_sizes_match_the_paper():
    small, big = P.CompactActor(223), P.BigActor(223)
    assert small.num_params() == 33_724  # about 33.7k (paper Sec. 3.2)
    assert 760_000 < big.num_params() < 780_000  # about 770k
    assert P.reduction(small, big) > 0.95  # "reduced the number of parameters by 95 % or more"
    assert [n for n, _ in small.layout()] == ["pi.0.weight", "pi.0.bias", "pi.2.weight", "pi.2.bias",
                                              "pi.4.weight", "pi.4.bias"]  # fmt: skip


def test_theta_round_trip():
    a = P.CompactActor(225)
    theta = a.get_theta()
    assert theta.dtype == np.float32 and theta.shape == (a.num_params(),)
    b = P.CompactActor(225).set_theta(theta)
    assert np.array_equal(b.get_theta(), theta)
    x = torch.randn(5, 225)
    assert torch.equal(a(x), b(x))
    # the layout is row-major per weight, in layer order
    w0 = a.pi[0].weight.detach().numpy()
    assert np.array_equal(theta[: w0.size], w0.reshape(-1))
    with pytest.raises(ValueError, match="numbers"):
        a.set_theta(theta[:-1])


def test_file_round_trip_is_exact(tmp_path):
    a = P.BigActor(223)
    a.norm.update(torch.randn(100, 223) * 3 + 1)
    path = P.save(tmp_path / "walk.policy", a, {"motion": "walk", "seed": 4})
    pol = P.load(path, expect={"motion": "walk"})
    assert np.array_equal(pol.theta, a.get_theta())
    assert torch.equal(pol.actor.norm.mean, a.norm.mean) and pol.meta["seed"] == 4
    x = torch.randn(3, 223)
    assert torch.equal(pol.actor(x), a(x))
    assert not list(tmp_path.glob(".*tmp*"))  # the atomic write left no temp file


def test_bad_files_raise(tmp_path):
    a = P.CompactActor(223)
    path = P.save(tmp_path / "p.policy", a, {"motion": "walk"})
    raw = path.read_bytes()
    (tmp_path / "trunc.policy").write_bytes(raw[:-100])
    with pytest.raises(P.PolicyFileError, match="truncated"):
        P.load(tmp_path / "trunc.policy")
    flipped = bytearray(raw)
    flipped[-5] ^= 0xFF
    (tmp_path / "flip.policy").write_bytes(bytes(flipped))
    with pytest.raises(P.PolicyFileError, match="checksum"):
        P.load(tmp_path / "flip.policy")
    (tmp_path / "junk.policy").write_bytes(b"hello world" * 10)
    with pytest.raises(P.PolicyFileError, match="magic"):
        P.load(tmp_path / "junk.policy")
    with pytest.raises(P.PolicyFileError, match="motion"):
        P.load(path, expect={"motion": "run"})
    with pytest.raises(FileNotFoundError):
        P.load(tmp_path / "missing.policy")


# ---- format version 2: one checksum over header, metadata and weights; a schema --------------


def _with_meta(raw: bytes, edit) -> bytes:
    """A version-2 file whose metadata was changed by ``edit(meta)`` and re-checksummed: a
    malformed file written by someone else's tool, not a corrupt one."""
    import hashlib
    import json
    import struct

    n = struct.unpack("<IQ", raw[8:20])[1]
    meta = json.loads(raw[20 : 20 + n])
    meta = edit(meta) or meta
    js = json.dumps(meta).encode()
    body = raw[:8] + struct.pack("<IQ", 2, len(js)) + js + raw[20 + n : -32]
    return body + hashlib.sha256(body).digest()


def test_every_metadata_bit_flip_of_a_shipped_policy_is_caught():
    import struct

    raw = P.resolve("base/walk").read_bytes()
    n = struct.unpack("<IQ", raw[8:20])[1]
    assert P.loads(raw).meta["motion"] == "walk"
    loaded = 0
    for byte in range(8, 20 + n):  # version, length and every metadata byte
        for bit in range(8):
            b = bytearray(raw)
            b[byte] ^= 1 << bit
            try:
                P.loads(bytes(b))
                loaded += 1
            except P.PolicyFileError:
                pass
    assert loaded == 0


@pytest.mark.parametrize("edit, field", [
    (lambda m: ["not", "a", "dict"], "JSON object"),
    (lambda m: m.pop("layout") and None, "'layout' is missing"),
    (lambda m: m.pop("obs_dim") and None, "'obs_dim' is missing"),
    (lambda m: m.update(obs_dim=-225), "'obs_dim'"),
    (lambda m: m.update(obs_dim="225"), "'obs_dim'"),
    (lambda m: m.update(hidden=["128", "32"]), "'hidden'"),
    (lambda m: m.update(action_std=float("nan")), "'action_std'"),
    (lambda m: m.update(motion="wlak"), "'motion'"),
    (lambda m: m.update(substeps=4.0), "'substeps'"),
    (lambda m: m["morphology"].update(tail=0.3), "unknown key 'tail'"),
    (lambda m: m["morphology"].update(height=3.0), "'morphology'"),
    (lambda m: m.update(terrain=[1.0, 0.0]), "'terrain'"),
    (lambda m: m.update(reward="amp"), "'obs_dim'"),
    (lambda m: m.update(colour="red"), "unknown metadata key 'colour'"),
    (lambda m: m.update(num_params=1), "'num_params'"),
    (lambda m: m.update(arrays=[["theta", 5]]), "'arrays'"),
    (lambda m: m.update(cnp_lambda=-0.02), "'cnp_lambda'"),
    (lambda m: m.update(made_with={"torch": 2.13}), "'made_with'"),
])  # fmt: skip
def test_malformed_metadata_raises_a_policy_file_error_naming_the_field(edit, field):
    raw = P.resolve("base/walk").read_bytes()
    with pytest.raises(P.PolicyFileError, match=field.replace("(", r"\(")):
        P.loads(_with_meta(raw, edit))


def test_version_1_files_load_with_a_warning_and_upgrade(tmp_path):
    import hashlib
    import json
    import struct

    a = P.CompactActor(225)
    v2 = P.save(tmp_path / "p.policy", a, {"motion": "walk"}).read_bytes()
    n = struct.unpack("<IQ", v2[8:20])[1]
    meta = json.loads(v2[20 : 20 + n])
    meta["format_version"] = 1
    js = json.dumps(meta).encode()
    v1 = v2[:8] + struct.pack("<IQ", 1, len(js)) + js + v2[20 + n : -32]  # no trailer
    path = tmp_path / "old.policy"
    path.write_bytes(v1)
    with pytest.warns(P.UncheckedMetadataWarning, match="pdlib policy upgrade"):
        old = P.load(path)
    assert np.array_equal(old.theta, a.get_theta())
    bad = bytearray(v1)
    bad[-3] ^= 1  # the weights of a version-1 file are still checked
    (tmp_path / "bad.policy").write_bytes(bytes(bad))
    with pytest.warns(P.UncheckedMetadataWarning), pytest.raises(P.PolicyFileError, match="checksum"):
        P.load(tmp_path / "bad.policy")
    assert P.upgrade(path) is True and P.upgrade(path) is False
    new = P.load(path)  # no warning now
    assert new.meta["format_version"] == 2 and np.array_equal(new.theta, a.get_theta())
    assert hashlib.sha256(path.read_bytes()[:-32]).digest() == path.read_bytes()[-32:]


def test_save_refuses_metadata_it_could_not_load(tmp_path):
    with pytest.raises(P.PolicyFileError, match="unknown metadata key 'speed'"):
        P.save(tmp_path / "p.policy", P.CompactActor(225), {"speed": 3})
    assert not (tmp_path / "p.policy").exists()


def test_policy_cli_check_and_upgrade(tmp_path, capsys):
    from pdlib.cli import main

    path = P.save(tmp_path / "p.policy", P.CompactActor(225), {"motion": "walk"})
    assert main(["policy", "check", str(path)]) == 0
    assert "ok, format 2" in capsys.readouterr().out
    assert main(["policy", "upgrade", str(path)]) == 0
    assert "already format version 2" in capsys.readouterr().out
    raw = bytearray(path.read_bytes())
    raw[30] ^= 4
    path.write_bytes(bytes(raw))
    assert main(["policy", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "checksum mismatch" in err and len(err.strip().splitlines()) == 1


def test_a_missing_policy_name_suggests_shipped_ones_in_one_line():
    with pytest.raises(FileNotFoundError) as e:
        P.resolve("base/walk_slow")  # the slow walks are in the motion set
    msg = str(e.value)
    assert "\n" not in msg and "did you mean motions/walk_slow-A-s0" in msg and "base/, motions/" in msg
    with pytest.raises(FileNotFoundError, match=r"shipped policies in base/") as e:
        P.resolve("no_such_thing_at_all")
    assert "did you mean" not in str(e.value)
