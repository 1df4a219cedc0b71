"""FMD: the Fréchet formula against closed forms, windows, the encoder's training and files."""

import numpy as np
import pytest
import torch

from pdlib.evaluation import fmd as F
from pdlib.evaluation import fmd_train as FT
from pdlib.evaluation import metrics as Mx

####################################################################################################
# The Fréchet distance
####################################################################################################


def test_frechet_equals_the_closed_form_for_diagonal_gaussians(rng):
    d = 6
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    s1, s2 = rng.uniform(0.1, 2.0, d), rng.uniform(0.1, 2.0, d)  # standard deviations
    # for commuting (diagonal) covariances tr(S1 + S2 - 2 sqrt(S1 S2)) = sum (s1 - s2)^2
    want = np.sum((mu1 - mu2) ** 2) + np.sum((s1 - s2) ** 2)
    got = F.frechet_distance(mu1, np.diag(s1**2), mu2, np.diag(s2**2))
    assert got == pytest.approx(want, rel=1e-9)


def test_frechet_of_a_gaussian_with_itself_is_zero_even_when_singular(rng):
    A = rng.normal(size=(8, 8))
    S = A @ A.T
    assert F.frechet_distance(np.zeros(8), S, np.zeros(8), S) == pytest.approx(0.0, abs=1e-8)
    B = rng.normal(size=(8, 3))
    S_low = B @ B.T  # rank 3: sqrtm of a singular product
    val = F.frechet_distance(np.zeros(8), S_low, np.ones(8), S_low)
    assert np.isfinite(val) and val == pytest.approx(8.0, abs=1e-3)
    with pytest.raises(ValueError, match=r"mu \(d,\)"):
        F.frechet_distance(np.zeros(3), S, np.zeros(8), S)


def test_fmd_of_two_samples_is_near_zero_and_grows_with_a_mean_shift(rng):
    d, n = 8, 20_000
    L = rng.normal(size=(d, d)) / np.sqrt(d)
    x = rng.normal(size=(n, d)) @ L.T
    stats = lambda z: (z.mean(0), np.cov(z, rowvar=False))  # noqa: E731
    shifts = [0.0, 0.1, 0.2, 0.5, 1.0, 2.0]
    vals = [F.frechet_distance(*stats(x), *stats(rng.normal(size=(n, d)) @ L.T + s)) for s in shifts]
    assert vals[0] < 5e-3  # two samples of one distribution
    assert np.all(np.diff(vals) > 0)  # monotone in the shift
    assert vals[-1] == pytest.approx(d * 2.0**2, rel=0.05)  # ||mu_g - mu_r||^2 dominates


####################################################################################################
# Windows
####################################################################################################


def test_windows_are_images_in_the_first_pose_frame():
    pc = F.clip_cloud("walk", "A")  # one cycle plus a window, 30 Hz
    w = F.motion_windows(pc, 34, stride=2)
    assert w.shape == ((len(pc) - 34) // 2 + 1, 3, 34, 120) and w.dtype == np.float32
    assert np.allclose(w[:, :2, 0, :8].mean(-1), 0.0, atol=1e-6)  # root cube at the origin in frame 0
    # turning the whole motion about z and moving it horizontally changes nothing ...
    c, s = np.cos(1.1), np.sin(1.1)
    moved = pc @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + np.array([4.0, -7.0, 0.0])
    assert np.abs(F.motion_windows(moved, 34, 2) - w).max() < 1e-5
    # ... but lifting it does: heights are absolute
    assert np.abs(F.motion_windows(pc + [0, 0, 0.3], 34, 2) - w).max() == pytest.approx(0.3, abs=1e-5)
    with pytest.raises(ValueError, match="at least 34"):
        F.motion_windows(pc[:20])


####################################################################################################
# The encoder: a tiny one trained here, and the shipped one
####################################################################################################


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("fmd") / "encoder.pt"
    enc = FT.train_encoder(path, "quick", log=None)
    return enc, path


def test_encoder_shapes_and_file_round_trip(tiny):
    enc, path = tiny
    pc = F.clip_cloud("run", "A")
    w = F.motion_windows(pc, 34, 1)
    z = enc.encode(pc)
    assert z.shape == (len(w), enc.cfg.latent) and np.isfinite(z).all()
    assert enc.reconstruct(w).shape == w.shape
    assert np.array_equal(enc.encode(w), z)  # a cloud and its windows are the same input
    again = F.load_encoder(path)
    assert np.array_equal(again.encode(pc), z)  # saved weights are float16: what you train is what you load
    r = again.report
    assert r["train"]["rms_m"] == pytest.approx(np.sqrt(r["train"]["mse_m2"]))
    assert r["val"]["mse_m2"] > 0 and r["seed"] == 0 and r["wall_s"] > 0
    assert path.with_suffix(".json").is_file()


def test_training_is_deterministic_for_a_seed(tiny):
    enc, _ = tiny
    twin = FT.train_encoder(None, "quick", log=None)
    other = FT.train_encoder(None, cfg=F.FMDConfig.for_profile("quick", seed=1), log=None)
    a, b, c = (e.net.state_dict() for e in (enc, twin, other))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    assert twin.report["val"] == enc.report["val"]


def test_missing_or_corrupt_encoder_file_says_how_to_regenerate(tiny, tmp_path):
    with pytest.raises(FileNotFoundError, match="python -m pdlib.evaluation.fmd_train --train"):
        F.load_encoder(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="corrupt.*python -m pdlib.evaluation.fmd_train --train"):
        F.load_encoder(bad)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(tiny[1].read_bytes()[:2000])  # truncated
    with pytest.raises(ValueError, match="corrupt"):
        F.load_encoder(cut)


@pytest.fixture(scope="module")
def shipped():
    return F.load_encoder()


def test_shipped_encoder_is_small_and_documented(shipped):
    assert F.default_path().stat().st_size < 2 * 1024**2
    assert shipped.cfg.window == 34 and shipped.cfg.fps == 30.0 and len(shipped.cfg.morphs) == 10
    r = shipped.report
    assert r["train"]["mse_m2"] < 0.05 * r["baseline_mse_m2"]  # far better than predicting the mean
    assert r["val"]["rms_m"] < 0.05  # under 5 cm on characters never trained on


def test_shipped_fmd_separates_motions(shipped):
    times = np.arange(300) / 30.0
    walk = Mx.reference_point_cloud("walk", "A", times)
    walk_later = Mx.reference_point_cloud("walk", "A+B", times + 0.37)  # another phase, another body
    run = Mx.reference_point_cloud("run", "A", times)
    same, other = F.fmd(walk_later, walk, shipped), F.fmd(run, walk, shipped)
    assert same < 0.2 * other
    # a character floating higher and higher above the ground drifts further and further away
    lifts = [F.fmd(walk + [0, 0, h], walk, shipped) for h in (0.0, 0.1, 0.2, 0.4)]
    assert lifts[0] < 1e-6 and np.all(np.diff(lifts) > 0)


def test_fmd_per_rollout_gives_nan_below_two_windows(shipped):
    walk = Mx.reference_point_cloud("walk", "A", np.arange(120) / 30.0)
    K = shipped.cfg.window
    # exactly one window (a rollout that fell just after K frames) has no covariance: NaN, not an error
    for stride in (1, 3):
        got = F.fmd_per_rollout([walk[: K - 1], walk[:K], walk[: K + stride - 1], walk[: K + stride], walk], walk,
                                shipped, stride=stride)  # fmt: skip
        assert np.isnan(got[:3]).all() and np.isfinite(got[3:]).all()


def test_frechet_agrees_with_sqrtm_on_full_rank_and_is_exact_on_singular_covariances(rng):
    from scipy import linalg

    d = 7
    A, B = rng.normal(size=(d, d)), rng.normal(size=(d, d))
    S1, S2 = A @ A.T + 0.1 * np.eye(d), B @ B.T + 0.1 * np.eye(d)
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    want = np.sum((mu1 - mu2) ** 2) + np.trace(S1 + S2 - 2.0 * linalg.sqrtm(S1 @ S2).real)
    assert F.frechet_distance(mu1, S1, mu2, S2) == pytest.approx(want, rel=1e-9)
    # rank-deficient diagonals (a rollout with fewer windows than latent dimensions): the closed
    # form sum (s1 - s2)^2 holds exactly, zeros included, and no "Matrix is singular" warning
    s1, s2 = np.array([0.0, 1.0, 2.0, 0.0]), np.array([0.0, 0.5, 0.0, 3.0])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = F.frechet_distance(np.zeros(4), np.diag(s1**2), np.zeros(4), np.diag(s2**2))
    assert got == pytest.approx(np.sum((s1 - s2) ** 2), abs=1e-12)
