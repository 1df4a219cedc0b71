import mujoco
import numpy as np
import pytest

from pdlib.body import character as C
from pdlib.body.terrain import Terrain, max_deviation


def test_max_deviation_is_linear_in_scale():
    assert max_deviation(0.25) == pytest.approx(0.25)
    assert max_deviation(1.50) == pytest.approx(0.80)
    assert max_deviation(0.875) == pytest.approx((0.25 + 0.80) / 2)


def test_seeded_and_bounded():
    t1, t2, t3 = Terrain(0.5, 0.7, seed=3), Terrain(0.5, 0.7, seed=3), Terrain(0.5, 0.7, seed=4)
    assert np.array_equal(t1.heights, t2.heights)
    assert not np.array_equal(t1.heights, t3.heights)
    h = t1.heights
    assert abs(t1.height_at(0.0, 0.0)) < 1e-9  # shifted: the start is at z = 0
    # nodes drawn in [0, max], blended convexly: the span never exceeds max_height
    assert 0.8 * t1.max_height < h.max() - h.min() <= t1.max_height
    assert t1.max_height == pytest.approx(0.7 * max_deviation(0.5))


def test_depth_zero_is_flat():
    t = Terrain(1.2, 0.0)
    assert t.is_flat and np.all(t.heights == 0)
    m = C.load_model("A", t)
    assert m.ngeom > 0 and m.nhfield == 0


def test_mujoco_sees_the_same_heights():
    t = Terrain(1.0, 1.0, seed=1)
    m = C.load_model("A", t)
    d = mujoco.MjData(m)
    d.qpos[0] = 100.0  # move the character out of the rays' way
    mujoco.mj_forward(m, d)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    rng = np.random.default_rng(0)
    geomid = np.zeros(1, dtype=np.int32)
    errs = []
    for x, y in rng.uniform(-6, 6, size=(40, 2)):
        dist = mujoco.mj_ray(m, d, np.array([x, y, 5.0]), np.array([0, 0, -1.0]), None, 1, -1, geomid)
        assert geomid[0] == floor
        errs.append(abs((5.0 - dist) - t.height_at(x, y)))
    assert max(errs) < 0.01  # MuJoCo triangulates, height_at is bilinear: within 1 cm


@pytest.mark.parametrize("kw, name", [(dict(spatial_scale=0.1), "spatial_scale"), (dict(spatial_scale=2.0), "spatial_scale"),
                                      (dict(spatial_scale=1.0, depth=1.5), "depth")])  # fmt: skip
def test_out_of_range_raises(kw, name):
    with pytest.raises(ValueError, match=name):
        Terrain(**kw)


def test_parse():
    assert Terrain.parse("flat").is_flat
    t = Terrain.parse("0.5,0.8,2")
    assert (t.spatial_scale, t.depth, t.seed) == (0.5, 0.8, 2)
    with pytest.raises(ValueError, match="SCALE,DEPTH"):
        Terrain.parse("rocky")
