"""Stage 1, the body and the motion (paper Sec. 4): the parametric humanoid and its 10 body
parameters (:mod:`.character`), the DeepMimic clips retargeted to any body (:mod:`.motion`), and
the height-field terrains (:mod:`.terrain`), and rotations (:mod:`.rotations`). Imports no other part of pdlib."""
