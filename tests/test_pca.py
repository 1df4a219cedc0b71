"""PCA of theta, cluster statistics and the targets of Figs. 3 and 5 (pdlib.policyset.pca), against
scikit-learn and plain loops on a small synthetic cluster set; the permutation symmetry of hidden
units (pdlib.rl.symmetry) on the compact actor and a shipped policy."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pdlib.policyset import pca as PC
from pdlib.policyset.dataset import PolicySet
from pdlib.rl import policy as P
from pdlib.rl.symmetry import permute_hidden, random_permutations

torch.set_num_threads(1)

D = 60
LAYOUT = [("w", (D,))]


def cluster_set(sizes=(5, 5, 5, 4), spread=0.1, sep=1.0, seed=0, names=None, quality=None) -> PolicySet:
    """Clusters of synthetic 'policies' around random centres in D dimensions, labelled by motion.
    ``quality``: ``{motion: (fall_rate, defined, tracking_error)}`` written into each policy's meta."""
    rng = np.random.default_rng(seed)
    names = names or [f"m{i}" for i in range(len(sizes))]
    centres = sep * rng.standard_normal((len(sizes), D))
    theta = np.concatenate([c + spread * rng.standard_normal((n, D)) for c, n in zip(centres, sizes)])
    motions = [m for m, n in zip(names, sizes) for _ in range(n)]
    meta = []
    for i, m in enumerate(motions):
        fr, defined, te = (quality or {}).get(m, (0.0, True, 0.05))
        meta.append(dict(job=f"{m}-s{i}", condition={"motion": m}, fall_rate=fr, fall_rate_defined=defined,
                         tracking_error=te))  # fmt: skip
    return PolicySet(theta.astype(np.float32), None, None, [x["job"] for x in meta], LAYOUT, meta=meta)


####################################################################################################
# PCA against scikit-learn
####################################################################################################


def test_pca_matches_sklearn():
    from sklearn.decomposition import PCA

    ps = cluster_set()
    x = ps.theta.astype(np.float64)
    ours, ref = PC.fit_pca(ps), PCA(svd_solver="full").fit(x)
    n = len(ps)
    assert ours.k == min(n, D)
    assert np.allclose(ours.explained_variance, ref.explained_variance_, rtol=1e-8, atol=1e-12)
    assert np.allclose(ours.explained_variance_ratio, ref.explained_variance_ratio_, rtol=1e-8, atol=1e-12)
    assert np.allclose(ours.mean, ref.mean_)
    k = n - 1  # the last component of a centred set is noise: its sign means nothing
    sign = np.sign((ours.components[:k] * ref.components_[:k]).sum(1))
    assert np.all(np.abs(sign) == 1)
    assert np.allclose(ours.components[:k], sign[:, None] * ref.components_[:k], atol=1e-8)
    # projections of the fitting set and of others, equal up to each component's sign
    other = cluster_set(seed=1).theta
    assert np.allclose(ours.project(ps, k), sign * ref.transform(x)[:, :k], atol=1e-8)
    assert np.allclose(ours.project(other, k), sign * ref.transform(other.astype(np.float64))[:, :k], atol=1e-8)
    # the sign convention: the largest |entry| of every component is positive
    big = ours.components[np.arange(ours.k), np.abs(ours.components).argmax(1)]
    assert np.all(big > 0)
    # fewer components: the same first ones, ratios still of the total variance
    two = PC.fit_pca(ps, 2)
    assert np.allclose(two.components, ours.components[:2]) and np.allclose(two.explained_variance_ratio,
                                                                            ours.explained_variance_ratio[:2])  # fmt: skip


def test_cumulative_curve_and_components_for():
    ps = cluster_set()
    pca = PC.fit_pca(ps)
    cum = pca.cumulative()
    assert np.all(np.diff(cum) >= -1e-12) and np.isclose(cum[-1], 1.0)
    for thr in (0.3, 0.5, 0.8, 0.95, 1.0):
        c = pca.components_for(thr)
        assert cum[c - 1] >= thr - 1e-12 and (c == 1 or cum[c - 2] < thr)
    # 4 clusters far apart: 3 directions between their centres hold nearly all the variance
    assert pca.components_for(0.8) <= 3
    assert PC.fit_pca(ps, 1).components_for(0.999) is None
    with pytest.raises(ValueError, match="fraction"):
        pca.components_for(80)


def test_reconstruct_inverts_project_on_the_span():
    ps = cluster_set()
    pca = PC.fit_pca(ps)
    assert np.allclose(pca.reconstruct(pca.project(ps)), ps.theta, atol=1e-5)


def test_pca_error_paths():
    ps = cluster_set()
    with pytest.raises(ValueError, match="at least 2 policies"):
        PC.fit_pca(ps.subset([0]))
    with pytest.raises(ValueError, match="lower k"):
        PC.fit_pca(ps, len(ps) + 1)
    pca = PC.fit_pca(ps)
    other = PolicySet(np.zeros((3, D), np.float32), None, None, None, [("v", (D,))])
    with pytest.raises(ValueError, match="layout"):
        pca.project(other)
    with pytest.raises(ValueError, match="numbers per policy"):
        pca.project(np.zeros((2, D + 1)))
    with pytest.raises(ValueError, match="NaN"):
        pca.project(np.full((1, D), np.nan))
    with pytest.raises(ValueError, match="k must be"):
        pca.project(ps, pca.k + 1)


####################################################################################################
# Cluster statistics
####################################################################################################


@pytest.mark.parametrize("sizes,spread", [((5, 5, 5, 4), 0.1), ((3, 1, 4), 2.0), ((2, 2), 0.5)])
def test_silhouette_matches_sklearn(sizes, spread):
    from sklearn.metrics import silhouette_samples, silhouette_score

    ps = cluster_set(sizes, spread=spread)
    lab = PC.motion_labels(ps)
    for k in (2, 5):
        x = PC.fit_pca(ps, min(k, len(ps))).project(ps)
        assert np.isclose(PC.silhouette_score(x, lab), silhouette_score(x, lab), atol=1e-10)
        assert np.allclose(PC.silhouette_samples(x, lab), silhouette_samples(x, lab), atol=1e-10)


def test_silhouette_tells_tight_from_mixed_clusters():
    tight = cluster_set(spread=0.05)
    mixed = cluster_set(spread=3.0)
    s = lambda ps: PC.silhouette_score(PC.fit_pca(ps, 2).project(ps), PC.motion_labels(ps))  # noqa: E731
    assert s(tight) > 0.7 > 0.2 > s(mixed)
    with pytest.raises(ValueError, match="number of labels"):
        PC.silhouette_score(np.zeros((4, 2)), ["a"] * 4)
    with pytest.raises(ValueError, match="one label per row"):
        PC.silhouette_score(np.zeros((4, 2)), ["a", "b"])


def test_cluster_stats_against_a_loop():
    ps = cluster_set((5, 3, 4))
    x = PC.fit_pca(ps, 3).project(ps)
    lab = PC.motion_labels(ps)
    st = PC.cluster_stats(x, lab)
    assert st.names == ["m0", "m1", "m2"] and list(st.counts) == [5, 3, 4]
    for j, name in enumerate(st.names):
        pts = np.array([p for p, l in zip(x, lab) if l == name])
        mu = pts.mean(0)
        assert np.allclose(st.means[j], mu)
        assert np.isclose(st.spread[j], np.sqrt(np.mean([np.sum((p - mu) ** 2) for p in pts])))
        for i in range(3):
            assert np.isclose(st.mean_distances[j, i], np.linalg.norm(mu - st.means[i]))
    assert np.isclose(st.silhouette, PC.silhouette_score(x, lab))
    assert st.separation().shape == (3,) and "silhouette" in st.table()
    assert PC.cluster_stats(x, ["a"] * len(x)).silhouette is None


def test_variance_split_closed_form_and_its_bound_holds():
    # two labels at -a e1 and +a e1, each with points at +-b e2: the between share is a^2 / (a^2 + b^2)
    a, b = 3.0, 1.0
    x = np.array([[-a, -b, 0], [-a, b, 0], [a, -b, 0], [a, b, 0]])
    vs = PC.variance_split(x, ["l", "l", "r", "r"], k=1)
    assert np.isclose(vs.between, a**2 / (a**2 + b**2)) and np.isclose(vs.within_top, b**2 / (a**2 + b**2))
    assert np.isclose(vs.bound, 1.0)  # here the bound is attained with k = 2, not 1
    # on random labelled sets the first k components never hold more than the bound
    rng = np.random.default_rng(0)
    for trial in range(20):
        m, n, d, k = rng.integers(2, 6), rng.integers(12, 30), 40, rng.integers(1, 8)
        lab = [f"m{i % m}" for i in range(n)]
        x = rng.normal(size=(m, d))[[i % m for i in range(n)]] * rng.uniform(0.1, 3) + rng.normal(size=(n, d))
        held = PC.fit_pca(x).cumulative()[k - 1]
        vs = PC.variance_split(x, lab, k)
        assert held <= vs.bound + 1e-9 and 0 < vs.between < 1, (trial, held, vs)
        curve = vs.bound_curve()
        assert np.all(np.diff(curve) >= -1e-12) and np.isclose(curve[-1], 1) and curve[k - 1] == vs.bound
        cum = PC.fit_pca(x).cumulative()
        assert np.all(cum <= curve[: len(cum)] + 1e-9)  # at every k
        assert held >= vs.between - 1e-9 or k < m - 1  # k >= M - 1: the means' own span already holds B
    with pytest.raises(ValueError, match="no variance"):
        PC.variance_split(np.ones((4, 3)), ["a", "a", "b", "b"])


def test_set_report_is_the_pca_and_split_of_the_set():
    ps = cluster_set(sizes=(5, 5, 4), spread=0.3)
    r = PC.set_report(ps, k=3)
    pca = PC.fit_pca(ps)
    assert r["policies"] == 14 and r["motions"] == {"m0": 5, "m1": 5, "m2": 4} and r["max_components"] == 13
    assert r["share_k"] == pytest.approx(pca.cumulative()[2], abs=5e-4)
    assert r["components_for"] == pca.components_for(0.8)
    split = PC.variance_split(ps, PC.motion_labels(ps), k=3)
    assert r["between_share"] == pytest.approx(split.between, abs=5e-4) and r["bound_k"] >= r["share_k"] - 1e-3
    assert r["silhouette_2d"] == pytest.approx(PC.silhouette_score(PC.fit_pca(ps, 2).project(ps), PC.motion_labels(ps)),
                                               abs=5e-4)  # fmt: skip
    # k beyond the set's rank: all of the variance; one policy per motion: no split, no silhouette
    assert PC.set_report(ps, k=40)["share_k"] == pytest.approx(1.0)
    one_each = PC.set_report(cluster_set(sizes=(1, 1, 1)))
    assert one_each["between_share"] is None and one_each["silhouette_2d"] is None
    with pytest.raises(ValueError, match="at least 2"):
        PC.set_report(cluster_set(sizes=(1,)))


def test_distance_to_cnp_and_pairwise():
    ps = cluster_set()
    cnp = ps.theta[0]
    d = PC.distance_to_cnp(ps, cnp)
    assert d[0] == 0 and np.allclose(d, [np.linalg.norm(t.astype(np.float64) - cnp) for t in ps.theta])
    pw = PC.pairwise_distances(ps)
    assert np.allclose(pw[0], d, atol=1e-4) and np.allclose(pw, pw.T) and np.allclose(np.diag(pw), 0, atol=1e-4)
    with pytest.raises(ValueError, match="numbers"):
        PC.distance_to_cnp(ps, np.zeros(D + 1))
    with pytest.raises(ValueError, match="layout"):  # a shipped CNP (the compact actor) vs a D = 60 set
        PC.distance_to_cnp(ps, "base/tpose")


def test_distance_to_cnp_of_shipped_policies():
    walk, tpose = P.load(P.resolve("base/walk")), P.load(P.resolve("base/tpose"))
    lay = [(n, tuple(s)) for n, s in walk.actor.layout()]
    ps = PolicySet(np.stack([walk.theta, tpose.theta]), None, None, ["walk", "tpose"], lay)
    d = PC.distance_to_cnp(ps, "base/tpose")
    assert d[1] == 0 and np.isclose(d[0], np.linalg.norm(walk.theta.astype(np.float64) - tpose.theta))


####################################################################################################
# The targets, on synthetic sets that pass and that fail
####################################################################################################

EIGHT = ["walk", "walk_slow", "walk_fast", "run", "punch", "kick", "crawl", "jump"]


def _arms(spread_c=0.1, spread_a=3.0, quality=None):
    c = cluster_set((5,) * 8, spread=spread_c, names=EIGHT, quality=quality)
    four = ["walk", "walk_fast", "punch", "kick"]
    a = cluster_set((3,) * 4, spread=spread_a, seed=2, names=four)
    b = cluster_set((3,) * 4, spread=0.5, seed=3, names=four)
    return c, a, b


def test_targets_pass_on_tight_clusters():
    rep = PC.check_targets(*_arms())
    assert rep.passed, rep.table()
    assert rep["silhouette, motion set, 2-D PCA"].value > 0.5
    assert rep["silhouette gain over arm (a), same motions"].value > 0.3
    assert rep["variance in the first 12 components"].value >= 0.8
    assert rep["motions learnt"].value == 8
    assert rep["silhouette, arm (b) (reported)"].passed is None
    with pytest.raises(KeyError):
        rep["silhouette, arm (d) (reported)"]
    d = cluster_set((3,) * 4, spread=0.05, seed=4, names=["walk", "walk_fast", "punch", "kick"])
    rep = PC.check_targets(*_arms(), others={"d": d})
    assert rep["silhouette, arm (d) (reported)"].value > rep["silhouette, arm (b) (reported)"].value
    assert rep["components reaching 80%, arm (d)"].passed is None and rep.passed
    e = cluster_set((3,) * 4, spread=0.02, seed=5, names=["walk", "walk_fast", "punch", "kick"])
    rep_e = PC.check_targets(*_arms(), others={"e": e, "f": None})  # (e) without (d): reported alone, targets unchanged
    assert rep_e["silhouette, arm (e) (reported)"].value > rep["silhouette, arm (b) (reported)"].value
    assert "between-motion variance share, arm (e)" in rep_e.table() and "arm (d)" not in rep_e.table()
    assert [t.passed for t in rep_e.targets if t.passed is not None] == [
        t.passed for t in PC.check_targets(*_arms()).targets if t.passed is not None]
    with pytest.raises(ValueError, match="own"):  # (a) is the gain's reference, not a reported arm
        PC.check_targets(*_arms(), others={"a": e})
    split = rep["between-motion variance share, motion set"]
    assert split.passed is None and split.value > 0.9 and "at most" in split.detail  # tight clusters
    # and on the arms' terms: the motion set's policies of the arms' 4 motions (no seeds recorded here)
    c, a, _ = _arms()
    same = PC.subset_like(c, a)
    assert sorted(set(PC.motion_labels(same))) == sorted(set(PC.motion_labels(a))) and len(same) < len(c)
    assert np.isclose(rep["between-motion variance share, (c), the arms' motions and seeds"].value,
                      PC.variance_split(same, PC.motion_labels(same)).between)
    for ps, seeds in ((c, [0, 1, 2, 3, 4]), (a, [0, 1, 2])):  # with seeds: only the arms' seeds count
        for i, m in enumerate(ps.meta):
            m["seed"] = seeds[i % len(seeds)]
    assert {m["seed"] for m in PC.subset_like(c, a).meta} == {0, 1, 2}
    # a partly built arm: only its own (motion, seed) pairs, not every seed of every motion it has
    part = a.subset([i for i, m in enumerate(a.meta) if m["seed"] == 0 or PC.motion_labels(a)[i] == "walk"])
    want = set(zip(PC.motion_labels(part), (m["seed"] for m in part.meta)))
    got = PC.subset_like(c, part)
    assert set(zip(PC.motion_labels(got), (m["seed"] for m in got.meta))) == want and len(got) == len(want) == 6


def test_an_arm_that_groups_by_its_seeds_shows_it():
    # arm (a): 4 motions x 3 seeds whose policies sit by seed (a random start shared by a seed's motions)
    motions = ["walk", "walk_fast", "punch", "kick"]
    by_seed = cluster_set((4, 4, 4), spread=0.05, seed=5, names=["s0", "s1", "s2"])
    meta = [dict(m, condition={"motion": motions[i % 4]}, seed=i // 4) for i, m in enumerate(by_seed.meta)]
    a = dataclasses.replace(by_seed, meta=meta)
    rep = PC.check_targets(_arms()[0], a)
    assert rep["silhouette by seed, arm (a) (reported)"].value > 0.8
    assert rep["silhouette gain over arm (a), same motions"].detail.split("vs (a) ")[1].startswith("-")  # by motion: mixed
    no_seeds = dataclasses.replace(a, meta=[{k: v for k, v in m.items() if k != "seed"} for m in meta])
    assert PC.check_targets(_arms()[0], no_seeds)["silhouette by seed, arm (a) (reported)"].value is None


def test_targets_fail_on_mixed_clusters_and_falls():
    rep = PC.check_targets(*_arms(spread_c=3.0, spread_a=3.0))
    assert not rep.passed
    assert rep["silhouette, motion set, 2-D PCA"].passed is False
    assert rep["silhouette gain over arm (a), same motions"].passed is False
    # 3 motions fall too often: 5 learnt < 6; a floor motion with a small error counts as learnt
    bad = {m: (0.5, True, 0.05) for m in ("walk", "run", "punch")}
    rep = PC.check_targets(*_arms(quality=bad))
    assert rep["motions learnt"].value == 5 and rep["motions learnt"].passed is False and not rep.passed
    bad["run"] = (0.0, False, 0.05)  # floor motion: the fall rate is not defined, the error decides
    rep = PC.check_targets(*_arms(quality=bad))
    assert rep["motions learnt"].value == 6 and rep["motions learnt"].passed
    bad["run"] = (0.0, False, 0.3)
    assert PC.check_targets(*_arms(quality=bad))["motions learnt"].value == 5


def test_targets_without_the_ablation_and_with_too_few_policies():
    c, _, _ = _arms()
    rep = PC.check_targets(c)
    assert rep["silhouette gain over arm (a), same motions"].passed is None and rep.passed
    small = cluster_set((3, 3), names=["walk", "run"])
    rep = PC.check_targets(small, min_learnt=2)
    assert rep["variance in the first 12 components"].passed is None  # 6 policies: no 12th component
    with pytest.raises(ValueError, match="no motion"):
        PC.check_targets(PolicySet(c.theta, None, None, None, LAYOUT))
    no_metrics = [{"condition": m["condition"]} for m in c.meta]
    with pytest.raises(ValueError, match="fall_rate"):
        PC.check_targets(PolicySet(c.theta, None, None, None, LAYOUT, meta=no_metrics))


####################################################################################################
# Permutation symmetry of hidden units
####################################################################################################


def test_permuted_actor_acts_the_same_with_another_theta():
    torch.manual_seed(0)
    actor = P.CompactActor(225)
    obs = np.random.default_rng(0).standard_normal((256, 225)).astype(np.float32)
    perm = permute_hidden(actor, seed=1)
    assert np.allclose(perm.act(obs), actor.act(obs), atol=1e-6)
    dist = np.linalg.norm(perm.get_theta() - actor.get_theta())
    assert dist > 0.5 * np.linalg.norm(actor.get_theta())  # far: comparable to the policy's own norm
    # one layer only, or the identity
    same = permute_hidden(actor, [np.arange(128), np.arange(32)])
    assert np.array_equal(same.get_theta(), actor.get_theta())
    one = permute_hidden(actor, [np.arange(128), np.random.default_rng(0).permutation(32)])
    assert np.allclose(one.act(obs), actor.act(obs), atol=1e-6) and not np.array_equal(one.get_theta(), actor.get_theta())
    # a consistent error: the next layer's columns not permuted changes the actions
    broken = permute_hidden(actor, seed=1)
    with torch.no_grad():
        broken.pi[2].weight.copy_(actor.pi[2].weight)
    assert not np.allclose(broken.act(obs), actor.act(obs), atol=1e-3)


def test_permute_a_shipped_policy_and_bad_permutations():
    pol = P.load(P.resolve("base/walk"))
    perm = permute_hidden(pol, seed=0)
    assert isinstance(perm, P.Policy) and perm.meta == pol.meta and perm.meta is not pol.meta
    obs = np.random.default_rng(1).standard_normal((64, pol.actor.obs_dim)).astype(np.float32)
    assert np.allclose(perm.actor.act(obs), pol.actor.act(obs), atol=1e-6)
    assert np.linalg.norm(perm.theta - pol.theta) > 1.0
    assert [len(p) for p in random_permutations(pol.actor)] == [128, 32]
    with pytest.raises(ValueError, match="one permutation per hidden layer"):
        permute_hidden(pol.actor, [np.arange(128)])
    with pytest.raises(ValueError, match="each of 0..31 once"):
        permute_hidden(pol.actor, [np.arange(128), np.zeros(32, int)])
    with pytest.raises(TypeError):
        permute_hidden(torch.nn.Linear(2, 2))


####################################################################################################
# The figures of notebook 01 (the preview of shipped policies until the motion set is built)
####################################################################################################


def test_preview_figures_say_what_they_show(figdir):
    from pdlib.figures import pca_figures as F, reproduce

    data = F.pca_data("quick")
    assert data.preview and "not built" in data.source and set(data.arms) == {"preview", "walk_morph"}
    pre = data.arms["preview"]
    assert pre.labels[: len(F.PREVIEW_BASE)] == list(F.PREVIEW_BASE) and len(pre.paths) == len(pre.ps)
    assert all(lab.startswith("walk on ") for lab in data.arms["walk_morph"].labels)
    for name in ("fig03", "fig05"):
        (path,) = reproduce.make(name, "quick")
        assert path.parent == figdir and path.stat().st_size > 10_000
    assert {p.name for p in figdir.iterdir()} == {"fig03_pca_clusters.png", "fig05_explained_variance.png",
                                                  reproduce.MEASURED_FILE}  # fmt: skip
    import json

    assert set(json.loads((figdir / reproduce.MEASURED_FILE).read_text())) == {"fig03"}  # fig05 has no line
    curves = F.cnp_distance_curves(data.arms["walk_morph"])
    assert len(curves) == len(data.arms["walk_morph"].ps) and all(np.all(np.isfinite(d)) for _, d in curves.values())
    with pytest.raises(ValueError, match="source"):
        F.pca_data("quick", "paper")


def test_a_built_set_becomes_an_arm_and_an_unbuilt_one_says_so():
    from pdlib.figures import pca_figures as F
    from pdlib.policyset import dataset

    wm = dataset.load("walk_morph", split=None)
    arm = F._set_arm("c", "walk_morph as an arm", wm, "base/walk")
    assert arm.labels == ["walk"] * len(wm) and all(p.is_file() for p in arm.paths)
    assert set(arm.cnps) == {"base/walk"} and np.allclose(PC.distance_to_cnp(wm, arm.cnps[0])[:1],
                                                          PC.distance_to_cnp(wm.theta[:1], "base/walk"))  # fmt: skip
    assert F._cnp_name("tpose") == "base/tpose" and F._cnp_name("none") is None
    if not F.set_started("motions"):
        with pytest.raises(FileNotFoundError, match="pdlib set build motions"):
            F.pca_data("quick", "motions")


def test_the_motion_set_with_its_ablation_and_pull_arms(monkeypatch, figdir):
    """pca_data("motions") puts each built arm beside the motion set: (a) and (b) from
    motions_ablation, (d) from motions_pull; here both stand in as parts of the motion set."""
    from pdlib.figures import pca_figures as F, reproduce
    from pdlib.policyset import dataset

    if not F.set_started("motions"):
        pytest.skip("the motion set has no policy yet")
    real_load = dataset.load

    def load(name, **kw):  # the ablation and the pull arm, played by the motion set's own files
        ps = real_load("motions", **kw)
        if name == "motions":
            return ps
        meta = [dict(m, cnp="none" if i % 2 else m["cnp"], cnp_lambda=0.0 if name == "motions_ablation" else 0.2)
                for i, m in enumerate(ps.meta)]  # fmt: skip
        return dataclasses.replace(ps, meta=meta)

    monkeypatch.setattr(dataset, "load", load)
    monkeypatch.setattr(F, "set_built", lambda name: name == "motions_pull")  # motions_adam half built: not drawn
    monkeypatch.setattr(F, "ablation_arms_built", lambda: {"a"})  # arm (a) complete, (b) not: (a) alone
    data = F.pca_data("quick", "motions")
    assert list(data.arms) == ["c", "a", "d"] and "the motion set, its ablation's arm (a) and motions_pull" in data.source
    assert "motions_adam" not in data.source
    monkeypatch.setattr(F, "ablation_arms_built", lambda: {"a", "b"})
    data = F.pca_data("quick", "motions")
    assert list(data.arms) == ["c", "a", "b", "d"] and "its ablation's arms (a, b) and motions_pull" in data.source
    assert all(m["cnp"] == "none" for m in data.arms["a"].ps.meta) and data.arms["d"].title.startswith("(d)")
    (path,) = reproduce.make("fig03", "quick")
    assert path.stat().st_size > 10_000
    monkeypatch.setattr(F, "set_built", lambda name: name in ("motions_pull", "motions_adam"))
    data = F.pca_data("quick", "motions")
    assert list(data.arms) == ["c", "a", "b", "d", "e"] and "arms (a, b), motions_pull (lambda 0.2) and motions_adam (" in data.source
    assert "inside Adam" in data.arms["e"].title and data.arms["e"].cnp == "base/tpose"
    (path,) = F.fig03_pca_clusters("quick", data)  # five panels: two rows of three
    import matplotlib.image as mpimg

    h, w = mpimg.imread(path).shape[:2]
    assert 0.5 < h / w < 0.75, (h, w)
    from pdlib.figures import plots

    legends, save = [], plots.save_figure
    monkeypatch.setattr(plots, "save_figure", lambda fig, name: (legends.append(
        [t.get_text() for t in fig.axes[0].get_legend().get_texts()]), save(fig, name))[1])  # fmt: skip
    F.fig05_explained_variance("quick", data)  # one legend line per arm, its Ky Fan bound in it, one for the dashes
    assert len(legends[0]) == len(data.arms) + 1 and all("motion means" in t for t in legends[0][:-1])
    assert legends[0][-1].startswith("dashed")
    monkeypatch.setattr(F, "set_built", lambda name: name in ("motions_pull", "motions_walkcnp"))
    assert F.pca_data("quick", "motions").arms["g"].cnp == "motions/walk-A-s0"  # its spec's CNP, not the T-pose


def test_an_ablation_arm_is_built_when_every_job_of_it_is(monkeypatch):
    from pdlib.figures import pca_figures as F
    from pdlib.policyset import builder

    spec = builder.load_spec("motions_ablation")
    scratch = [j.name for j in spec.jobs if j.cnp == "none"]
    tpose0 = [j.name for j in spec.jobs if j.cnp != "none" and j.cnp_lambda == 0]
    assert len(scratch) == len(tpose0) == 12 and len(spec.jobs) == 24
    for jobs, want in ((scratch[:-1], set()), (scratch, {"a"}), (scratch + tpose0[:5], {"a"}), (scratch + tpose0, {"a", "b"})):
        monkeypatch.setattr(builder, "read_manifest", lambda folder, spec, jobs=jobs: {"jobs": dict.fromkeys(jobs, {})})
        assert F.ablation_arms_built() == want, (len(jobs), want)


####################################################################################################
# tools/arm_compare.py: the spread of each tensor and the share of a scaled set
####################################################################################################
def _arm_compare():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import arm_compare

    return arm_compare


def test_arm_compare_scales_tensor_by_tensor_as_it_scales_in_two_parts():
    ac = _arm_compare()
    layout = [("w", (40,)), ("b", (20,))]  # two "tensors" of the D = 60 numbers: the last 20 play the biases
    ps = dataclasses.replace(cluster_set(spread=0.3), layout=layout)
    d = ps.theta.astype(float) - ps.theta.astype(float).mean(0)
    plain = float(PC.fit_pca(d).cumulative()[11])
    assert ac.held_scaled(d, layout, {}) == pytest.approx(plain)
    assert ac.held_scaled(d, layout, {"w": 0.3, "b": 0.3}) == pytest.approx(plain)  # shares ignore a common scale
    # one tensor scaled: the two-part form of the same what-if (biases beta, the rest alpha)
    for beta, alpha in ((1.0, 0.5), (2.0, 1.0), (0.7, 0.2)):
        assert ac.held_scaled(d, layout, {"b": beta, "w": alpha}) == pytest.approx(ac.held(d, 20, beta, alpha))
    # the bisection: the largest alpha at which 12 components hold the share asked for
    share = (plain + 1.0) / 2
    a = ac.alpha_for(d, 20, 1.0, share)
    assert 0 < a < 1 and ac.held(d, 20, 1.0, a) >= share - 1e-6 > ac.held(d, 20, 1.0, a * 1.05)


def test_arm_compare_layer_scales_is_each_tensors_root_mean_square_ratio():
    ac = _arm_compare()
    layout = [("w", (40,)), ("b", (20,))]
    ps = dataclasses.replace(cluster_set(spread=0.3), layout=layout)
    assert ac.layer_scales(ps, ps) == pytest.approx({"w": 1.0, "b": 1.0})
    theta = ps.theta.copy()
    theta[:, 40:] = 3 * theta[:, 40:] + 1  # the biases' deviations three times as large, the mean moved
    half = SimpleNamespace(layout=layout, theta=theta[::2])  # fewer policies: per policy, not in all
    got = ac.layer_scales(SimpleNamespace(layout=layout, theta=theta), ps)
    assert got == pytest.approx({"w": 1.0, "b": 3.0})
    ref = np.sqrt(((half.theta[:, :40] - half.theta[:, :40].mean(0)) ** 2).sum() / len(half.theta)
                  / (((ps.theta[:, :40] - ps.theta[:, :40].mean(0)) ** 2).sum() / len(ps.theta)))  # fmt: skip
    assert ac.layer_scales(half, ps)["w"] == pytest.approx(ref)
