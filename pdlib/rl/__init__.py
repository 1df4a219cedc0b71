"""Stage 3, reinforcement learning (paper Secs. 3.1-3.2): the policy file and the compact actor
(:mod:`.policy`), PPO with the CNP term (:mod:`.ppo`), AMP (:mod:`.amp`), the training options
shared by ``pdlib train`` and set specs (:mod:`.train_args`), ONNX export (:mod:`.export`).
Depends on :mod:`pdlib.body` and :mod:`pdlib.sim`."""
