"""Stage 2, simulation: the batched MuJoCo imitation environment (:mod:`.env`, paper Sec. 4),
the one rollout loop every consumer uses (:mod:`.rollout`), its Gymnasium face (:mod:`.gym_env`)
and videos (:mod:`.render`). Depends on :mod:`pdlib.body`."""
