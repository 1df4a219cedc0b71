"""Tokens, normalisation, Policy-set and condition encoders: exact round trips, clear errors."""

import math

import numpy as np
import pytest
import torch

from pdlib.diffusion.conditions import PCACondition, ScalarCondition, OneHotCondition, condition_from_state
from pdlib.policyset.dataset import PolicySet, load_npz, synthetic_policy_set
from pdlib.diffusion.tokens import LayerTokenizer, MinMaxNormalizer
from pdlib.rl.policy import actor_layout, layout_size

COMPACT_LAYOUT = actor_layout()  # the compact actor at the 225 inputs of the shipped tracking policies
BASELINE_LAYOUT = actor_layout(223, "big")

torch.set_num_threads(1)  # small matmuls; more threads only oversubscribe a shared CPU


def _compact_actor():
    """The paper's compact actor as torch modules named like COMPACT_LAYOUT (pi.0, pi.2, pi.4)."""
    torch.manual_seed(0)
    pi = torch.nn.Sequential(torch.nn.Linear(225, 128), torch.nn.ReLU(), torch.nn.Linear(128, 32),
                             torch.nn.ReLU(), torch.nn.Linear(32, 28))  # fmt: skip
    return {f"pi.{k}": v for k, v in pi.state_dict().items()}


def test_compact_layout_matches_the_actor():
    sd = _compact_actor()
    assert [(n, tuple(v.shape)) for n, v in sd.items()] == COMPACT_LAYOUT
    assert layout_size(COMPACT_LAYOUT) == 33_980 and layout_size(actor_layout(223)) == 33_724  # paper: 223 inputs
    tok = LayerTokenizer(COMPACT_LAYOUT)
    assert tok.num_tokens == 6 and tok.token_sizes == [28_800, 128, 4_096, 32, 896, 28]
    from pdlib.rl.policy import CompactActor

    assert [(n, s) for n, s in CompactActor(225).layout()] == COMPACT_LAYOUT  # derived from the real network


def test_tokens_are_the_layers_row_major():
    sd = _compact_actor()
    theta = torch.cat([v.reshape(-1) for v in sd.values()])[None]  # (1, D)
    tok = LayerTokenizer(COMPACT_LAYOUT)
    for piece, (name, v) in zip(tok.split(theta), sd.items()):
        assert torch.equal(piece[0], v.reshape(-1)), name
    for name, view in tok.layer_views(theta).items():
        assert torch.equal(view[0], sd[name])


@pytest.mark.parametrize("layout,chunk", [(COMPACT_LAYOUT, None), (COMPACT_LAYOUT, 1000), (BASELINE_LAYOUT, 4096)])
def test_split_join_round_trip_is_bitwise_exact(layout, chunk):
    tok = LayerTokenizer(layout, chunk)
    theta = torch.randn(3, layout_size(layout))
    parts = tok.split(theta)
    assert sum(p.shape[1] for p in parts) == tok.dim
    assert torch.equal(tok.join(parts), theta)
    if chunk is not None:
        assert max(tok.token_sizes) <= chunk
        n_chunks = sum(math.ceil(math.prod(s) / chunk) for _, s in layout)
        assert tok.num_tokens == n_chunks
        # chunks of one layer form one contiguous run; runs cover theta exactly once
        runs = tok.runs()
        assert sum(size * n for _, size, n in runs) == tok.dim
        assert [r[0] for r in runs] == sorted(r[0] for r in runs)


def test_tokenizer_rejects_bad_input():
    tok = LayerTokenizer(COMPACT_LAYOUT)
    with pytest.raises(ValueError, match="33980 numbers"):
        tok.split(torch.zeros(2, 33_000))
    bad = torch.zeros(1, 33_980)
    bad[0, 5] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        tok.split(bad)
    with pytest.raises(ValueError, match="chunk_size"):
        LayerTokenizer(COMPACT_LAYOUT, chunk_size=0)
    with pytest.raises(ValueError, match="unique"):
        LayerTokenizer([("a", (2,)), ("a", (3,))])


@pytest.mark.parametrize("granularity", ["global", "token", "param"])
def test_minmax_maps_training_set_to_unit_range_and_back_exactly(granularity):
    tok = LayerTokenizer(COMPACT_LAYOUT)
    theta = synthetic_policy_set(6, seed=1).theta  # float32
    norm = MinMaxNormalizer(granularity).fit(theta, tok)
    x = norm.normalize(torch.from_numpy(theta).double())
    if granularity == "global":
        assert x.min().item() == -1.0 and x.max().item() == 1.0
    elif granularity == "param":  # every number spans [-1, 1] over the set
        varies = theta.max(0) > theta.min(0)
        np.testing.assert_allclose(x.min(0).values.numpy()[varies], -1.0, atol=1e-12)
        np.testing.assert_allclose(x.max(0).values.numpy()[varies], 1.0, atol=1e-12)
    else:
        for piece in tok.split(x):
            assert piece.min().item() == pytest.approx(-1.0, abs=1e-15)
            assert piece.max().item() == pytest.approx(1.0, abs=1e-15)
    # float32 -> float64 normalised -> back -> float32: the very same bits
    back = norm.denormalize(x).float().numpy()
    assert np.array_equal(back, theta)
    # the float32 path the model uses is exact to float32 rounding
    back32 = norm.denormalize(norm.normalize(torch.from_numpy(theta))).numpy()
    assert np.max(np.abs(back32 - theta)) <= 4 * np.finfo(np.float32).eps * np.abs(theta).max()
    # stored and reloaded statistics give the same map
    again = MinMaxNormalizer.from_state(norm.state())
    assert torch.equal(again.normalize(torch.from_numpy(theta)), norm.normalize(torch.from_numpy(theta)))


def test_normalizer_must_be_fitted():
    with pytest.raises(ValueError, match="not fitted"):
        MinMaxNormalizer().normalize(torch.zeros(1, 4))


def test_synthetic_set_is_labelled_deterministic_and_varies_nonlinearly():
    a, b = synthetic_policy_set(30, seed=3), synthetic_policy_set(30, seed=3)
    assert a.synthetic and np.array_equal(a.theta, b.theta) and a.theta.dtype == np.float32
    assert a.theta.shape == (30, 33_980) and a.cond.shape == (30, 10)
    c = synthetic_policy_set(30, seed=4)
    assert not np.array_equal(a.theta, c.theta)
    # a linear model of theta in the condition leaves a residual far above the per-policy noise
    X = np.c_[np.ones(30), a.cond]
    coef, *_ = np.linalg.lstsq(X, a.theta.astype(np.float64), rcond=None)
    resid = a.theta - X @ coef
    centred = a.theta - a.theta.mean(0)
    assert np.linalg.norm(resid) / np.linalg.norm(centred) > 0.2
    mo = synthetic_policy_set(24, cond_kind="motion", seed=0)
    assert mo.cond.shape == (24, 12) and set(mo.labels) == set(mo.cond_names)


def test_policyset_from_arrays_and_npz(tmp_path):
    ps = synthetic_policy_set(5, seed=0)
    real = PolicySet.from_arrays(ps.theta, ps.cond, ps.cond_names, ps.labels)
    assert not real.synthetic
    path = ps.save_npz(tmp_path / "set.npz")
    back = load_npz(path)
    assert back.synthetic and np.array_equal(back.theta, ps.theta) and back.layout == ps.layout
    with pytest.raises(ValueError, match="layout holds"):
        PolicySet.from_arrays(ps.theta[:, :100], ps.cond)
    with pytest.raises(ValueError, match="one row per policy"):
        PolicySet.from_arrays(ps.theta, ps.cond[:3])


def test_scalar_and_onehot_conditions():
    ps = synthetic_policy_set(12, cond_kind="morph_terrain", seed=0)
    enc = ScalarCondition().fit(ps)
    c = enc.encode(ps)
    # on the parameters' own ranges (Morphology, Terrain): a closed form, inside [-1, 1]
    lo, hi = np.array(ps.cond_ranges).T
    assert np.allclose(c, 2 * (ps.cond - lo) / (hi - lo) - 1, atol=1e-6) and np.abs(c).max() <= 1
    assert ps.cond_names[0] == "height" and ps.cond_ranges[1] == (0.10, 0.30) and ps.cond_names[-2:] == ["spatial_scale", "depth"]
    assert np.allclose(enc.decode(c), ps.cond, atol=1e-5)
    ps.cond_ranges = None  # without ranges: the training set's min and max
    c = ScalarCondition().fit(ps).encode(ps)
    assert c.shape == (12, 12) and np.allclose(c.min(0), -1) and np.allclose(c.max(0), 1)
    with pytest.raises(ValueError, match="12 columns"):
        enc.encode_raw(np.zeros((2, 10)))
    mo = synthetic_policy_set(24, cond_kind="motion", seed=0)
    oh = OneHotCondition().fit(mo)
    assert np.array_equal(oh.encode(mo).sum(1), np.ones(24))
    with pytest.raises(ValueError, match="unknown labels"):
        oh.encode_labels(["moonwalk"])


def test_pca_condition_is_fitted_on_theta_and_stored():
    ps = synthetic_policy_set(24, cond_kind="motion", seed=0)
    enc = PCACondition(12).fit(ps)
    c = enc.encode(ps)
    assert c.shape == (24, 12) and np.allclose(c.min(0), -1, atol=1e-6) and np.allclose(c.max(0), 1, atol=1e-6)
    evr = enc.explained_variance_ratio
    assert np.all(np.diff(evr) <= 1e-12) and 0 < evr.sum() <= 1
    # against a plain SVD of the centred data: same subspace (scores equal up to sign)
    x = ps.theta.astype(np.float64) - ps.theta.mean(0)
    u, s, _ = np.linalg.svd(x, full_matrices=False)
    assert np.allclose(np.abs(enc.scores(ps.theta)), np.abs(u[:, :12] * s[:12]), rtol=1e-6, atol=1e-8)
    again = condition_from_state(enc.state())
    assert np.array_equal(again.encode(ps), c)
    with pytest.raises(ValueError, match="lower k"):
        PCACondition(30).fit(ps)


def test_pca_condition_by_motion_gives_every_policy_its_motions_mean_scores():
    from pdlib.policyset.pca import motion_labels

    ps = synthetic_policy_set(24, cond_kind="motion", seed=0)
    labels = motion_labels(ps)
    by_policy, by_motion = PCACondition(6).fit(ps), PCACondition(6, by="motion").fit(ps)
    raw = by_policy.scores(ps.theta)  # the same PCA either way
    assert np.array_equal(raw, by_motion.scores(ps.theta))
    c = by_motion.encode(ps)
    for m in set(labels):
        rows = [i for i, x in enumerate(labels) if x == m]
        assert np.allclose(by_motion.centroids[m], raw[rows].mean(0))  # the cluster's centre
        assert np.allclose(c[rows], by_motion.encode_raw(raw[rows].mean(0)[None]), atol=1e-6)
    assert len(np.unique(c, axis=0)) == len(set(labels))  # one condition per motion
    assert np.allclose(c.min(0), -1, atol=1e-6) and np.allclose(c.max(0), 1, atol=1e-6)  # over the centroids
    again = condition_from_state(by_motion.state())
    assert again.by == "motion" and np.array_equal(again.encode(ps), c)
    old = by_policy.state()  # a checkpoint from before "by": by policy
    del old["by"], old["centroids"]
    assert condition_from_state(old).by == "policy"
    with pytest.raises(ValueError, match="'policy' or 'motion'"):
        PCACondition(6, by="seed")


def test_pca_condition_common_scale_keeps_the_proportions_of_distances():
    ps = synthetic_policy_set(24, cond_kind="motion", seed=0)
    common = PCACondition(6, scale="common").fit(ps)
    raw, c = common.scores(ps.theta), common.encode(ps)
    assert np.allclose(c, raw / np.abs(raw).max(), atol=1e-6) and np.isclose(np.abs(c).max(), 1.0)
    d_raw, d_c = (np.linalg.norm(x[:, None] - x[None], axis=-1) for x in (raw, c))
    assert np.allclose(d_c * np.abs(raw).max(), d_raw, rtol=1e-5, atol=1e-6)
    per = PCACondition(6).fit(ps).encode(ps)  # per component: the last component spans [-1, 1] too
    assert np.isclose(per[:, -1].max() - per[:, -1].min(), 2.0) and c[:, -1].max() - c[:, -1].min() < 2.0
    assert condition_from_state(common.state()).scale == "common"
    with pytest.raises(ValueError, match="'component' or 'common'"):
        PCACondition(6, scale="unit")
