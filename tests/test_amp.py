import numpy as np
import torch

from pdlib.rl import ppo
from pdlib.rl.amp import AMP, AMPConfig
from pdlib.sim.env import EnvConfig, ImitationEnv


def test_discriminator_learns_reference_from_noise():
    env = ImitationEnv(EnvConfig(motion="walk", num_envs=2, reward="amp", nthread=1))
    ref = list(env._refs.values())
    torch.manual_seed(0)
    amp = AMP(ref, AMPConfig(steps_per_iter=50, minibatch=128), seed=0)
    rng = np.random.default_rng(0)
    s = ref[0].obs[:-1] + rng.normal(scale=0.3, size=ref[0].obs[:-1].shape)
    n = ref[0].obs[1:] + rng.normal(scale=0.3, size=ref[0].obs[1:].shape)
    s, n = s.astype(np.float32), n.astype(np.float32)
    before = amp.reward(ref[0].obs[:-1].astype(np.float32), ref[0].obs[1:].astype(np.float32)).mean()
    for _ in range(4):
        stats = amp.update(s, n)
    r_ref = amp.reward(ref[0].obs[:-1].astype(np.float32), ref[0].obs[1:].astype(np.float32))
    r_fake = amp.reward(s, n)
    assert stats["d_ref"] > stats["d_pi"]
    assert r_ref.mean() > r_fake.mean() + 0.2 and r_ref.mean() > before - 0.1
    assert ((0 <= r_fake) & (r_fake <= 1)).all()  # r = max(0, 1 - (D - 1)^2 / 4) is in [0, 1]


def test_amp_training_smoke(tmp_path):
    cfg = ppo.PPOConfig(samples=2 * 8 * 16, num_envs=8, horizon=16, epochs=2, minibatch=64)
    path = ppo.train(EnvConfig(motion="walk", reward="amp"), cfg, tmp_path / "amp", progress=False)
    log = ppo.load_log(tmp_path / "amp" / "log.csv")
    assert len(log) == 2 and all(np.isfinite(r["loss_d"]) for r in log)
    assert path.exists()
