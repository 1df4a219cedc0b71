import dataclasses

import mujoco
import numpy as np
import pytest

from pdlib.body import character as C


def random_morphology(rng) -> C.Morphology:
    kw = {}
    for name, (lo, hi) in C.Morphology.ranges().items():
        kw[name] = rng.uniform(lo, hi)
    # draw fractions inside their ranges that sum to 1 (rejection keeps them in range)
    while True:
        f = {k: rng.uniform(*C.Morphology.ranges()[k]) for k in C.FRACTIONS}
        s = sum(f.values())
        f = {k: v / s for k, v in f.items()}
        if all(C.Morphology.ranges()[k][0] <= v <= C.Morphology.ranges()[k][1] for k, v in f.items()):
            break
    kw.update(f)
    return C.Morphology(**kw)


def crouch_pose(morph, knee=0.4) -> np.ndarray:
    """A standing pose with bent knees, the hips right above the ankles, the feet flat.

    Bent knees carry the body's weight, so a too-weak PD controller sags; the hip angle
    ``a`` solves ``thigh * sin(a) = shin * sin(knee - a)`` (small-angle form) to keep the
    centre of mass over the feet.
    """
    a = knee * morph.shin / (morph.thigh + morph.shin)
    q = np.zeros(C.NUM_DOF)
    J = {n: i for i, n in enumerate(C.JOINT_NAMES)}
    for side in ("right", "left"):
        q[J[f"{side}_hip_y"]] = -a  # hip flexion (thigh forward)
        q[J[f"{side}_knee"]] = -knee  # knee flexion
        q[J[f"{side}_ankle_y"]] = -(knee - a)  # hip + knee + ankle pitch sum to 0: foot flat
    return q


def hold_pose(morph, seconds=2.0):
    m = C.load_model(morph)
    d = mujoco.MjData(m)
    q = crouch_pose(C.get_morphology(morph))
    d.qpos[7:] = q
    mujoco.mj_forward(m, d)
    # put the lowest foot point on the ground
    fid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in C.FOOT_BODIES]
    low = min(d.geom_xpos[g][2] - np.abs(d.geom_xmat[g].reshape(3, 3)[2]) @ m.geom_size[g] for g in fid)
    d.qpos[2] -= low - 0.001
    d.ctrl[:] = q
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return m, d


def uprightness(d) -> float:
    w, x, y, z = d.qpos[3:7]
    return 1 - 2 * (x * x + y * y)  # z component of the root's up axis


def test_names_and_sizes():
    assert len(C.BODY_NAMES) == 15 and len(C.JOINT_NAMES) == 28
    m = C.load_model("A")
    assert m.nbody - 1 == 15 and m.njnt == 1 + 28 and m.nq == 7 + 28 and m.nu == 28
    assert [m.joint(i).name for i in range(1, m.njnt)] == list(C.JOINT_NAMES)
    assert all(m.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in range(1, m.njnt))


def test_reference_character_matches_deepmimic():
    a = C.PRESETS["A"]
    assert a == C.Morphology()
    assert abs(a.height - 1.62) < 0.01
    assert abs(C.total_mass(a) - 45.0) < 1e-6


@pytest.mark.parametrize("key", sorted(C.PRESETS))
def test_presets_hold_their_pose(key):
    m, d = hold_pose(C.PRESETS[key])
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert uprightness(d) > 0.95, f"{key} tipped over"
    # the knees held their bend: the root stays at the crouch height, within 3 cm
    _, d0 = hold_pose(C.PRESETS[key], seconds=0.0)
    assert abs(d.qpos[2] - d0.qpos[2]) < 0.03, f"{key} sagged or collapsed"


def test_random_morphologies_compile_and_stand(rng):
    for _ in range(50):
        morph = random_morphology(rng)
        m, d = hold_pose(morph)
        assert np.isfinite(d.qpos).all(), morph
        assert uprightness(d) > 0.9, morph


def test_standing_height_equals_height_parameter():
    for morph in list(C.PRESETS.values()) + [C.Morphology(height=1.4), C.Morphology(height=2.0)]:
        m = C.load_model(morph)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        head = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "neck")
        foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "right_ankle")
        crown = d.geom_xpos[head][2] + m.geom_size[head][0]
        sole = d.geom_xpos[foot][2] - m.geom_size[foot][2]
        assert abs((crown - sole) - morph.height) < 1e-4
        assert abs(sole) < 0.005  # standing on the floor


def test_mass_follows_volume():
    a = C.Morphology()
    # uniform scaling by s scales every length and radius: mass scales by s^3
    for s in (0.9, 1.1, 1.2):
        kw = {k: getattr(a, k) * (s if k in ("height", "shoulder_width", "upper_arm", "lower_arm", "hip_width") else 1)
              for k in C.Morphology.names()}
        morph = C.Morphology(**kw)
        assert C.total_mass(morph) == pytest.approx(45.0 * s**3, rel=1e-3)
        assert C.load_model(morph).body_mass.sum() == pytest.approx(C.total_mass(morph), rel=1e-5)
    # a bigger head is a heavier head
    big = C.Morphology.normalized(head=0.25)
    assert C.body_masses(big)["neck"] > 2.0 * C.body_masses(a)["neck"]


def test_gains_scale_with_body():
    ga, gj = C.pd_gains(C.PRESETS["A"]), C.pd_gains(C.PRESETS["J"])
    assert ga["chest_y"] == pytest.approx((1000.0, 100.0, 200.0))
    for j in C.JOINT_NAMES:
        assert gj[j][0] > ga[j][0] and gj[j][2] > ga[j][2]


@pytest.mark.parametrize(
    "kw, name",
    [(dict(height=2.5), "height"), (dict(height=1.2), "height"), (dict(hip_width=0.5), "hip_width"),
     (dict(upper_arm=-1.0), "upper_arm"), (dict(shoulder_width=float("nan")), "shoulder_width")],
)  # fmt: skip
def test_out_of_range_raises_with_name(kw, name):
    with pytest.raises(ValueError, match=name):
        C.Morphology(**kw)


def test_fractions_must_sum_to_one():
    with pytest.raises(ValueError, match="sum to 1"):
        C.Morphology(head=0.25)
    m = C.Morphology.normalized(head=0.25)
    assert sum(getattr(m, k) for k in C.FRACTIONS) == pytest.approx(1.0)


def test_midpoint_and_lookup():
    a, j = C.PRESETS["A"], C.PRESETS["J"]
    mid = C.midpoint(a, j)
    assert mid.height == pytest.approx((a.height + j.height) / 2)
    assert C.get_morphology("A+J") == mid
    assert np.allclose(C.Morphology.from_array(mid.to_array()).to_array(), mid.to_array())
    with pytest.raises(ValueError, match="unknown morphology"):
        C.get_morphology("Z")
    with pytest.raises(ValueError, match="10 numbers"):
        C.Morphology.from_array([1.6] * 3)
    assert dataclasses.is_dataclass(mid)


def test_scene_holds_all_presets():
    m = mujoco.MjModel.from_xml_string(C.build_scene(C.PRESETS))
    assert m.nbody - 1 == 15 * len(C.PRESETS) and m.nq == 35 * len(C.PRESETS)
