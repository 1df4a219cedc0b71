"""pdlib: a teaching and reproduction kit for Policy-Space Diffusion (Rocca et al., TOG 2025).

The package follows the paper's pipeline, one subpackage per stage; imports point only downwards
(``python tools/import_graph.py`` checks it):

=====================  ==========================================================  ==============
stage                  what it holds                                               paper
=====================  ==========================================================  ==============
:mod:`pdlib.body`      the parametric humanoid, mocap clips, terrains              Sec. 4
:mod:`pdlib.sim`       the batched MuJoCo imitation env, the rollout loop, videos  Sec. 4
:mod:`pdlib.rl`        policy files, PPO with the CNP term, AMP, ONNX export       Secs. 3.1-3.2
:mod:`pdlib.evaluation` seeded evaluation, DTW, FMD                                Sec. 5
:mod:`pdlib.policyset` set specs, the resumable builder, set -> arrays             Sec. 3, Tab. 1
:mod:`pdlib.diffusion` layer tokens, the DiT, DDIM, generated policies, baselines  Sec. 3.3
:mod:`pdlib.figures`   the figure registry (``pdlib reproduce``), plots, widgets   all figures
=====================  ==========================================================  ==============

Beside them: :mod:`pdlib.config` (profiles, paths, atomic writes; imported by every stage),
:mod:`pdlib.cli` (the ``pdlib`` command) and :mod:`pdlib.bench` (``pdlib bench``).

Submodules are imported on use, so ``import pdlib`` is cheap.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# MuJoCo picks its OpenGL backend when it is imported. On headless Linux (no DISPLAY) default to
# EGL, which also works through Mesa's software renderer; a user's own MUJOCO_GL always wins.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY") and "mujoco" not in _sys.modules:
    _os.environ.setdefault("MUJOCO_GL", "egl")
