"""Stage 5, the Policy-set (paper Sec. 3, Table 1): set specs and the resumable builder, local or
on Ray (:mod:`.builder`), and the bridge from a set's policy files to arrays a diffusion model
trains on (:mod:`.dataset`). Depends on the stages below it."""
