"""Stage 4, measuring a policy (paper Sec. 5): seeded rollouts and their summary stored in a
policy file (:mod:`.evaluate`), DTW and the other motion metrics (:mod:`.metrics`), the FMD and its
motion encoder (:mod:`.fmd`; the encoder's training in :mod:`.fmd_train`). Depends on the stages
below it."""
