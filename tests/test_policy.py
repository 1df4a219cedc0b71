import numpy as np
import pytest
import torch

from pdlib import policy as P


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
