import dataclasses
import numpy as np
import pytest

from pdlib.body import character as C
from pdlib.body.rotations import quat_to_mat
from pdlib.sim.env import OBS_DIM, EnvConfig, ImitationEnv, observe


@pytest.fixture(scope="module")
def walk_env():
    return ImitationEnv(EnvConfig(motion="walk", num_envs=8, nthread=1))


def test_observation_layout(walk_env):
    obs = walk_env.reset(seed=0)
    assert obs.shape == (8, 225) and obs.dtype == np.float32 and np.isfinite(obs).all()
    assert EnvConfig(reward="amp").obs_dim == OBS_DIM == 1 + 14 * 3 + 15 * 6 + 15 * 3 + 15 * 3
    ref = walk_env._ref("qpos", walk_env.start_idx)
    assert np.allclose(obs[:, 0], ref[:, 2], atol=1e-5)  # [0]: root height (flat ground)
    tn = obs[:, 43:133].reshape(8, 15, 6)  # tangent and normal are unit vectors
    assert np.allclose(np.linalg.norm(tn[..., :3], axis=-1), 1, atol=1e-5)
    assert np.allclose(np.linalg.norm(tn[..., 3:], axis=-1), 1, atol=1e-5)
    assert np.allclose(np.sin(2 * np.pi * walk_env._ref("phase", walk_env.start_idx)), obs[:, 223], atol=1e-6)


def test_observation_is_heading_invariant(rng):
    """Turning and moving the whole character about z leaves the observation unchanged."""
    pos = rng.normal(size=(1, 15, 3))
    quat = rng.normal(size=(1, 15, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    lin, ang = rng.normal(size=(1, 15, 3)), rng.normal(size=(1, 15, 3))
    a = 0.7
    qz = np.array([np.cos(a / 2), 0, 0, np.sin(a / 2)])
    Rz = quat_to_mat(qz)

    def qmul(p, q):
        w1, x1, y1, z1 = p
        w2, x2, y2, z2 = np.moveaxis(q, -1, 0)
        return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)  # fmt: skip

    shift = np.array([3.0, -2.0, 0.0])
    o1 = observe(pos, quat, lin, ang, np.zeros(1))
    o2 = observe(pos @ Rz.T + shift, qmul(qz, quat), lin @ Rz.T, ang @ Rz.T, np.zeros(1))
    assert np.allclose(o1, o2, atol=1e-9)


def test_same_seed_same_rollout():
    def run():
        env = ImitationEnv(EnvConfig(motion="walk", num_envs=4, nthread=2, seed=3))
        obs, out = env.reset(seed=3), []
        act_rng = np.random.default_rng(0)
        for _ in range(20):
            obs, rew, term, trunc, _ = env.step(env._ref("qpos", env.start_idx + env.t_idx + 1)[:, 7:]
                                                + 0.05 * act_rng.normal(size=(4, 28)))  # fmt: skip
            out.append(np.concatenate([obs.ravel(), rew, term, trunc]))
        return np.array(out)

    assert np.array_equal(run(), run())


@pytest.mark.parametrize("terrain", ["flat", "0.5,0.3,2"])
def test_an_environment_restored_from_its_state_dict_continues_bit_for_bit(terrain):
    """What a resumed training run stands on: a new environment given ``state_dict()`` steps on
    exactly as the first (falls and resets included), and its first observation is the one the
    first environment's last step returned."""
    cfg = EnvConfig(motion="walk", num_envs=5, nthread=2, seed=2, terrain=terrain, init_noise=0.05)
    a = ImitationEnv(cfg)
    obs = a.reset(seed=2)
    act_rng = np.random.default_rng(4)
    acts = [a.mean_pose() + 0.6 * act_rng.normal(size=(5, 28)) for _ in range(60)]  # noisy: some fall
    for act in acts[:25]:
        obs, *_ = a.step(act)
    b = ImitationEnv(dataclasses.replace(cfg, seed=99))
    b.reset(seed=99)
    assert np.array_equal(b.load_state_dict(a.state_dict()), obs)
    resets = 0
    for act in acts[25:]:
        oa, ra, ta, ua, _ = a.step(act)
        ob, rb, tb, ub, _ = b.step(act)
        resets += int((ta | ua).sum())
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb) and np.array_equal(ta, tb) and np.array_equal(ua, ub)
    assert resets > 0  # the reset generator's state was carried over too
    with pytest.raises(ValueError, match="same num_envs"):
        ImitationEnv(dataclasses.replace(cfg, num_envs=3)).load_state_dict(a.state_dict())


def test_a_character_does_not_depend_on_its_batch():
    """The same start state and PD targets give the same trajectory whatever else is in the
    batch (here 2 of 6 characters, 1 or 2 threads): evaluations of different sizes differ only
    by their random start draws, never through the batched physics."""
    big = ImitationEnv(EnvConfig(motion="walk", num_envs=6, nthread=2, seed=5))
    small = ImitationEnv(EnvConfig(motion="walk", num_envs=2, nthread=1, seed=9))
    big.reset(seed=5)
    small.reset(seed=9)
    for k in ("_state", "_last_sens", "start_idx", "t_idx", "origin"):
        getattr(small, k)[:] = getattr(big, k)[2:4]
    act_rng = np.random.default_rng(1)
    for _ in range(15):
        act = big._ref("qpos", big.start_idx + big.t_idx + 1)[:, 7:] + 0.1 * act_rng.normal(size=(6, 28))
        ob, rb, *_ = big.step(act)
        os_, rs, *_ = small.step(act[2:4])
        assert np.array_equal(ob[2:4], os_) and np.array_equal(rb[2:4], rs)


@pytest.mark.parametrize("terrain", ["flat", "0.5,0.3,2"])
def test_observing_some_characters_gives_their_rows_of_observing_all(terrain):
    """After auto-resets ``step`` observes only the reset characters: bit for bit their rows."""
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=16, nthread=1, terrain=terrain))
    env.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(5):
        env.step(env.mean_pose() + 0.1 * rng.normal(size=(16, 28)))
    full = env._observe(env._last_sens)
    for ids in ([3], [0, 15], [1, 2, 5, 8, 9, 14], list(range(16))):
        assert np.array_equal(env._observe(env._last_sens, ids=np.array(ids)), full[ids])


def test_reference_actions_track_the_clip(walk_env):
    """PD targets = the reference pose: high reward at first (the physics and the clip agree)."""
    walk_env.reset(seed=1)
    rews = []
    for _ in range(5):
        _, rew, term, _, _ = walk_env.step(walk_env._ref("qpos", walk_env.start_idx + walk_env.t_idx + 1)[:, 7:])
        rews.append(rew)
    assert np.mean(rews) > 0.5 and not term.any()


def test_early_termination_and_reset(walk_env):
    walk_env.reset(seed=2)
    ended = False
    for _ in range(90):  # zero targets while walking: it falls
        obs, rew, term, trunc, info = walk_env.step(np.zeros((8, 28)))
        if term.any():
            ended = True
            ids = info["final_ids"]
            assert (walk_env.t_idx[ids] == 0).all()  # restarted at once
            assert np.isfinite(obs).all()
            break
    assert ended


def test_floor_motion_allows_contacts():
    env = ImitationEnv(EnvConfig(motion="crawl", num_envs=2, nthread=1))
    assert env.contact_bodies == []
    env2 = ImitationEnv(EnvConfig(motion="cartwheel", num_envs=2, nthread=1))
    assert "right_wrist" not in env2.contact_bodies and "chest" in env2.contact_bodies


def test_per_env_bodies_and_terrain():
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=3, morph=["A", "J", "I"], terrain="0.5,0.5", nthread=1))
    obs = env.reset(seed=0)
    assert np.isfinite(obs).all()
    assert obs[1, 0] > obs[0, 0] > obs[2, 0]  # J stands taller than A, A than I
    obs, *_ = env.step(np.stack([env._ref_of_env[i].qpos[env.start_idx[i] + 1, 7:] for i in range(3)]))
    assert np.isfinite(obs).all()


def test_ground_heights_are_one_lookup_per_terrain_and_equal_one_per_env():
    """The vectorised ground lookup gives the per-env loop's numbers bit for bit, for every env
    and for a subset, with two rough terrains in one batch."""
    ts = ["0.5,0.3,2", "0.5,0.3,7", "0.5,0.3,2"]
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=3, terrain=ts, nthread=1))
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
    per_env = np.array([env.terrains[e].height_at(x[e], y[e]) for e in range(3)])
    assert np.array_equal(env._ground(range(3), x, y), per_env) and np.ptp(per_env) > 0
    assert np.array_equal(env._ground(np.array([2, 1]), x[[2, 1]], y[[2, 1]]), per_env[[2, 1]])
    flat = ImitationEnv(EnvConfig(motion="walk", num_envs=2, nthread=1))
    assert np.array_equal(flat._ground(range(2), x[:2], y[:2]), np.zeros(2))


def test_bad_inputs(walk_env):
    with pytest.raises(ValueError, match="act must have shape"):
        walk_env.step(np.zeros((3, 28)))
    with pytest.raises(ValueError, match="reward"):
        ImitationEnv(EnvConfig(reward="gail"))
    with pytest.raises(ValueError, match="one model layout"):
        ImitationEnv(EnvConfig(num_envs=2, terrain=["flat", "0.5,0.5"], nthread=1))


def test_winding_reference_starts_near_the_mean_pose_and_rewards_wrap():
    """A hinge that winds a full turn per cycle (an Euler chain near its singularity; the shipped
    clips are re-fitted not to, see test_motion): its mean pose is a circular mean, start states
    lie within half a turn of it, and the pose reward does not change when a hinge is turned by
    2 pi (the same configuration)."""
    from pdlib.sim.env import mean_pose, wrap_angle

    assert np.allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi + 0.1, 0.2]), [-np.pi, -np.pi, -np.pi + 0.1, 0.2])
    walk = ImitationEnv(EnvConfig(motion="walk", num_envs=2, nthread=1))
    q = walk._refs[walk.morphs[0]].qpos[:, 7:]
    assert np.abs(walk.mean_pose() - q.mean(0)).max() < 0.02  # no winding: about the plain mean
    walk.close()
    env = ImitationEnv(EnvConfig(motion="dance_a", num_envs=64, nthread=1))
    q = env._refs[env.morphs[0]].qpos[:, 7:]
    assert np.allclose(mean_pose(q + 2 * np.pi), env.mean_pose() + 2 * np.pi)
    t = np.linspace(0, 1, 100)[:, None]
    turn = 2 * np.pi * np.clip((t - 0.45) / 0.1, 0, 1)  # a full turn between 45 % and 55 % of the cycle
    winding = np.hstack([0.3 + turn, 0.1 * np.sin(2 * np.pi * t)])
    assert np.allclose(mean_pose(winding), [0.3, 0.0], atol=0.02)  # the plain mean: 0.3 + pi
    env.reset(seed=0)
    start = env._state[:, 8:36]  # time, then qpos: root (7), then the 28 hinges
    assert np.abs(start - env.mean_pose()).max() <= np.pi + 1e-9
    sens, idx = env._last_sens, env.start_idx
    qvel = env._state[:, 36:]
    r0 = env.tracking_reward(sens, env._state[:, 1:36], qvel, idx, np.zeros(64))
    turned = env._state[:, 1:36].copy()
    turned[:, 7 + 6] += 2 * np.pi  # right_shoulder_x a full turn
    assert np.allclose(env.tracking_reward(sens, turned, qvel, idx, np.zeros(64)), r0)
    env.close()


@pytest.mark.parametrize("field,flag", [("max_root_drift", "drifted"), ("max_pose_error", "strayed")])
def test_tracking_terminations(field, flag):
    """max_root_drift / max_pose_error end episodes that leave the reference; off by default."""

    def first_steps(limit, n=10):
        env = ImitationEnv(EnvConfig(motion="cartwheel", num_envs=4, nthread=1, **{field: limit}))
        env.reset(seed=0)
        terms, flags = [], []
        for _ in range(n):
            _, _, term, _, info = env.step(env._ref("qpos", env.start_idx + env.t_idx + 1)[:, 7:])
            terms.append(term.copy())
            flags.append(info.get(flag, np.zeros(4, bool)))
        return np.array(terms), np.array(flags)

    term, flags = first_steps(0.3)  # tracking the clip stays near it
    assert not term.any() and not flags.any()
    term, flags = first_steps(1e-5, n=1)  # a millimetre-scale leash: every character strays at once
    assert flags.all() and term.all()
    term, flags = first_steps(None)
    assert not term.any() and not flags.any()
    for bad in ({field: 0.0}, {field: -1.0}, dict(fall_height=0.0)):
        with pytest.raises(ValueError, match="must be > 0"):
            ImitationEnv(EnvConfig(motion="walk", num_envs=1, **bad))


def test_trunk_drop_ends_episodes_whose_trunk_sinks_below_the_reference():
    """max_trunk_drop flags exactly the characters whose root, chest or neck is more than the limit
    below the reference's (flat ground: heights are world z); loose limits and None never fire."""
    from pdlib.sim.env import TRUNK_BODIES

    def run(limit, n=10):
        env = ImitationEnv(EnvConfig(motion="cartwheel", num_envs=8, nthread=1, max_trunk_drop=limit))
        env.reset(seed=0)
        out = []
        for _ in range(n):
            _, _, term, _, info = env.step(env._ref("qpos", env.start_idx + env.t_idx + 1)[:, 7:])
            sp = env.step_poses
            drop = (sp["ref_pos"][:, TRUNK_BODIES, 2] - sp["pos"][:, TRUNK_BODIES, 2]).max(axis=1)
            out.append((term.copy(), info.get("sank", np.zeros(8, bool)), drop))
        env.close()
        return out

    flags = np.array([f for _, f, _ in run(0.3)] + [f for _, f, _ in run(None)])
    assert not flags.any()  # tracking the clip keeps the trunk within 0.3 m; None: off
    steps = run(0.01)
    fired = np.array([f for _, f, _ in steps])
    assert fired.any() and not fired.all()  # a centimetre: some characters sink that far, some not
    for term, flag, drop in steps:
        assert np.array_equal(flag, drop > 0.01) and term[flag].all()
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="max_trunk_drop must be > 0"):
            ImitationEnv(EnvConfig(motion="walk", num_envs=1, max_trunk_drop=bad))


def test_rotation_pose_reward_ignores_how_a_ball_joint_splits_over_its_hinges():
    """At gimbal lock (xzy with z = -pi/2) x and y turn about the same axis: (x + d, z, y - d)
    is the same shoulder rotation. The 'rotation' pose term sees no error; the hinge term does."""
    from pdlib.sim.env import _joint_layout, joint_rotation_errors

    layout = _joint_layout()
    assert len(layout) == 12 and sum(len(ids) for ids, _ in layout) == 28
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 28))
    q2 = q.copy()
    q2[:, 13] += 0.3  # left elbow (a plain hinge): its error is the angle
    q2[:, 0] += 2 * np.pi  # chest_y a full turn: the same rotation
    err = joint_rotation_errors(q, q2)
    assert np.allclose(err[:, 5], 0.3) and np.allclose(np.delete(err, 5, axis=1), 0, atol=1e-7)
    i = C.JOINT_NAMES.index("right_shoulder_x")
    assert list(C.JOINT_NAMES[i : i + 3]) == ["right_shoulder_x", "right_shoulder_z", "right_shoulder_y"]
    q[:, i + 1] = -np.pi / 2
    q3 = q.copy()
    q3[:, i] += 0.8
    q3[:, i + 2] -= 0.8
    assert np.allclose(joint_rotation_errors(q, q3), 0, atol=1e-6)
    env = ImitationEnv(EnvConfig(motion="dance_a", num_envs=5, nthread=1, pose_reward="rotation"))
    env.reset(seed=0)
    idx, sens, qvel = env.start_idx, env._last_sens, env._state[:, 36:]
    ref = env._ref("qpos", idx)
    a, b = ref.copy(), ref.copy()
    a[:, 7 + i + 1] = b[:, 7 + i + 1] = -np.pi / 2
    b[:, 7 + i] += 0.8
    b[:, 7 + i + 2] -= 0.8
    r = env.tracking_reward(sens, a, qvel, idx, np.zeros(5)), env.tracking_reward(sens, b, qvel, idx, np.zeros(5))
    assert np.allclose(*r)
    env.cfg.pose_reward = "hinge"
    assert (env.tracking_reward(sens, b, qvel, idx, np.zeros(5)) < env.tracking_reward(sens, a, qvel, idx, np.zeros(5))).all()
    with pytest.raises(ValueError, match="pose_reward"):
        ImitationEnv(EnvConfig(motion="walk", num_envs=1, pose_reward="quat"))


def test_observation_describes_the_state_at_the_end_of_the_step():
    """MuJoCo computes sensors before it integrates; the env must not hand out that stale data."""
    import mujoco

    env = ImitationEnv(EnvConfig(motion="walk", num_envs=8, seed=3))
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(12):
        act = env.mean_pose()[None].repeat(8, 0) + 0.1 * rng.standard_normal((8, 28))
        obs, *_ = env.step(act)
    m = env.models[0]
    d = mujoco.MjData(m)
    qpos, qvel = env.sim_state()
    fresh = []
    for i in range(8):
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(m, d)
        fresh.append(d.sensordata[: 15 * 13].copy())
    fresh = np.array(fresh)
    pos, quat = env.body_poses()
    assert np.array_equal(pos, fresh.reshape(8, 15, 13)[..., :3])
    want = env._observe(np.concatenate([fresh, np.zeros((8, m.nsensordata - 195))], axis=1))
    np.testing.assert_array_equal(obs[:, :223], want[:, :223])


def test_reference_observations_go_through_the_simulator_observation():
    """AMP's 'real' data: the reference state observed exactly as the sensors observe a character."""
    import mujoco

    from pdlib.body import character as C
    from pdlib.sim.env import _sensor_xml, build_reference, load_reference_clip, observe

    morph = C.get_morphology("D")
    ref = build_reference(load_reference_clip("run", morph), morph, 30)
    xml = C.build_mjcf(morph, None, 1 / 150).replace("</mujoco>", _sensor_xml([]) + "</mujoco>")
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for j in (0, 7, 19):
        d.qpos[:], d.qvel[:] = ref.qpos[j], ref.qvel[j]
        mujoco.mj_forward(m, d)
        b = d.sensordata.reshape(15, 13)[None]
        o = observe(b[..., 0:3], b[..., 3:7], b[..., 7:10], b[..., 10:13], np.zeros(1))[0]
        np.testing.assert_allclose(ref.obs[j], o, atol=1e-9)


@pytest.mark.parametrize("heading", ["swing_twist", "x_axis"])
def test_both_heading_frames_are_invariant_to_turning_about_z(rng, heading):
    pos, quat = rng.normal(size=(3, 15, 3)), rng.normal(size=(3, 15, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    lin, ang = rng.normal(size=(3, 15, 3)), rng.normal(size=(3, 15, 3))
    from pdlib.body.rotations import quat_mul

    qz = np.array([np.cos(0.35), 0, 0, np.sin(0.35)])
    Rz = quat_to_mat(qz)
    o1 = observe(pos, quat, lin, ang, np.zeros(3), heading)
    o2 = observe(pos @ Rz.T, quat_mul(qz, quat), lin @ Rz.T, ang @ Rz.T, np.zeros(3), heading)
    assert np.allclose(o1, o2, atol=1e-9)


def test_the_swing_twist_frame_holds_still_where_the_x_axis_frame_spins():
    """A body pitched 88 deg forward (its x axis nearly straight down, as in a crawl) tilting
    sideways by +-2 deg: the swing-twist heading moves by about as much as the tilt (3.9 deg), the
    x axis's yaw by 90 deg, and the observation with it."""
    from pdlib.body.rotations import heading, quat_mul, x_axis_yaw

    def about(axis, angle):
        return np.r_[np.cos(angle / 2), np.sin(angle / 2) * np.asarray(axis, float)]

    yaw = 0.3
    qs = np.stack([quat_mul(quat_mul(about([0, 0, 1], yaw), about([1, 0, 0], np.radians(t))),
                            about([0, 1, 0], np.radians(88))) for t in (-2.0, 2.0)])  # fmt: skip
    wrap = lambda a: abs((a + np.pi) % (2 * np.pi) - np.pi)  # noqa: E731
    assert wrap(heading(qs[0]) - heading(qs[1])) < np.radians(5)
    assert wrap(x_axis_yaw(qs[0]) - x_axis_yaw(qs[1])) > np.radians(80)


def test_policy_files_record_the_heading_frame_and_old_files_read_as_x_axis():
    meta = EnvConfig(motion="walk").to_meta()
    assert meta["heading"] == "swing_twist"  # the default of a new policy without a CNP
    assert EnvConfig.from_meta(meta).heading == "swing_twist"
    del meta["heading"]  # a file written before the frame was recorded
    assert EnvConfig.from_meta(meta).heading == "x_axis"
    with pytest.raises(ValueError, match="heading must be one of"):
        ImitationEnv(EnvConfig(num_envs=1, heading="y_axis", nthread=1))


def test_training_from_a_cnp_keeps_its_frame_and_from_scratch_uses_swing_twist(tmp_path):
    from pdlib.rl import policy as P
    from pdlib.rl import ppo

    cfg = ppo.PPOConfig(samples=64, num_envs=8, horizon=8, minibatch=32, epochs=1)
    env_cfg = EnvConfig(motion="walk", nthread=1)
    assert "heading" not in P.load(P.resolve("base/walk")).meta  # shipped before the frame was recorded
    fine = ppo.train(env_cfg, cfg, tmp_path / "fine", cnp="base/walk", progress=False)
    assert P.load(fine).meta["heading"] == "x_axis"
    scratch = ppo.train(env_cfg, cfg, tmp_path / "scratch", progress=False)
    assert P.load(scratch).meta["heading"] == "swing_twist"
    told = ppo.train(EnvConfig(motion="walk", nthread=1, heading="swing_twist"), cfg, tmp_path / "told",
                     cnp="base/walk", progress=False)  # fmt: skip
    assert P.load(told).meta["heading"] == "swing_twist"


def test_mujoco_warnings_are_counted_and_shown_once(capfd):
    from pdlib.evaluation import evaluate as E
    from pdlib.rl import policy as P
    from pdlib.sim import mjwarn

    pol = P.load(P.resolve("base/walk"))
    pol.actor.set_theta(pol.theta + 0.5 * np.random.default_rng(0).standard_normal(pol.theta.shape).astype(np.float32))
    before = sum(mjwarn.counts().values())
    r = E.rollouts(pol, n=16, seconds=2.0, nthread=2)
    assert r["fall_causes"].get("diverged", 0) > 0
    after = mjwarn.counts()
    assert sum(after.values()) > before  # every warning counted, from MuJoCo's own threads too
    err = capfd.readouterr()
    assert "WARNING: Nan" not in err.out  # MuJoCo's own one-line-per-step print is gone
    assert err.err.count("MuJoCo warning:") <= len(after)  # each kind at most once
    assert mjwarn.kind("Nan at DOF 3. Time = 0.1933.") == "Nan at DOF #. Time = #."


def test_reset_at_given_start_frames(walk_env):
    """``reset(starts=...)`` puts each character at its own frame of the reference (the same
    state a random draw of that frame gives) and refuses frames outside the start range."""
    n = walk_env.reference_of(0).num_starts
    starts = np.array([0, 3, 7, n - 1, 5, 5, 1, 2])
    walk_env.reset(starts=starts)
    assert (walk_env.start_idx == starts).all() and (walk_env.t_idx == 0).all()
    qpos, _ = walk_env.sim_state()
    ref = walk_env._ref("qpos", starts)
    assert np.allclose(qpos[:, :7], ref[:, :7])  # root: exactly the reference (the joints are wound near the mean pose)
    obs_given = walk_env._observe(walk_env._last_sens)
    walk_env.reset(seed=4)
    drawn = walk_env.start_idx.copy()
    obs_drawn = walk_env.reset(starts=drawn)
    walk_env.reset(seed=4)
    assert np.array_equal(walk_env._observe(walk_env._last_sens), obs_drawn)
    assert obs_given.shape == obs_drawn.shape
    for bad in (np.full(8, n), np.full(8, -1), np.zeros(7, int), np.zeros(8)):
        with pytest.raises(ValueError, match="starts must be 8 integer frames"):
            walk_env.reset(starts=bad)


def test_failure_weighted_starts_draw_the_frames_that_fall():
    """``start_sampling="failures"``: half the draws uniform, half in proportion to each start
    frame's running mean of falls; the means follow the episodes that end, and a checkpoint of
    the environment carries them (the same draws after a round trip)."""
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=4, nthread=1, start_sampling="failures", seed=1))
    n = env.reference_of(0).num_starts
    assert np.allclose(env._start_probs(0), 1.0 / n)  # nothing has fallen yet: uniform
    env.reset(seed=3, starts=np.array([5, 5, 9, 2]))
    env._record_starts(np.array([0, 1, 2]), np.array([True, True, False, False]))
    fails = env._start_fails[0, :n]
    assert fails[5] == pytest.approx(env._FAIL_RATE * (2 - env._FAIL_RATE)) and fails[9] == 0.0 and fails.sum() == fails[5]
    p = env._start_probs(0)
    assert p.sum() == pytest.approx(1.0) and p[5] == pytest.approx(0.5 / n + 0.5) and p[9] == pytest.approx(0.5 / n)
    saved = env.state_dict()
    draws = []
    for _ in range(200):
        env._reset_envs(np.arange(4))
        draws += env.start_idx.tolist()
    assert 0.4 < np.mean(np.array(draws) == 5) < 0.65  # about 0.5 + 0.5 / n of the draws
    again = ImitationEnv(EnvConfig(motion="walk", num_envs=4, nthread=1, start_sampling="failures"))
    again.load_state_dict(saved)
    assert np.array_equal(again._start_fails, env._start_fails)
    again._reset_envs(np.arange(4))
    env.load_state_dict(saved)
    env._reset_envs(np.arange(4))
    assert np.array_equal(again.start_idx, env.start_idx)
    uniform = ImitationEnv(EnvConfig(motion="walk", num_envs=4, nthread=1))
    uniform.load_state_dict({k: v for k, v in saved.items() if k != "_start_fails"})  # an older checkpoint
    assert not uniform._start_fails.any()
    with pytest.raises(ValueError, match="start_sampling must be"):
        ImitationEnv(EnvConfig(motion="walk", num_envs=1, nthread=1, start_sampling="hard"))


def test_failure_weighted_starts_learn_from_falling_episodes():
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=16, nthread=1, start_sampling="failures"))
    env.reset(seed=0)
    for _ in range(60):  # zero targets while walking: every character falls, again and again
        env.step(np.zeros((16, 28)))
    n = env.reference_of(0).num_starts
    assert env._start_fails[0, :n].sum() > 0 and env._start_fails[0, n:].sum() == 0
