"""Stage 6, diffusion in policy space (paper Sec. 3.3): layer tokens (:mod:`.tokens`), the
Diffusion Transformer (:mod:`.dit`), the noise schedule and DDIM sampling (:mod:`.ddpm`), training
and sampling on a set (:mod:`.dm`), conditions (:mod:`.conditions`), generated policies as files
(:mod:`.generate`) beside the non-diffusion baselines (:mod:`.baselines`), and the memorisation
check (:mod:`.memorisation`). Depends on the stages below it."""
