"""pdlib: a teaching and reproduction kit for Policy-Space Diffusion (Rocca et al., TOG 2025).

Modules, bottom to top (dependencies point one way):

* data and physics: :mod:`pdlib.character`, :mod:`pdlib.terrain`, :mod:`pdlib.motion`
* presentation: :mod:`pdlib.render`, :mod:`pdlib.plots`
* generation: :mod:`pdlib.tokens`, :mod:`pdlib.diffusion`, :mod:`pdlib.dit`
* command line: :mod:`pdlib.cli`

Submodules are imported on use, so ``import pdlib`` is cheap.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# MuJoCo picks its OpenGL backend when it is imported. On headless Linux (no DISPLAY) default to
# EGL, which also works through Mesa's software renderer; a user's own MUJOCO_GL always wins.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY") and "mujoco" not in _sys.modules:
    _os.environ.setdefault("MUJOCO_GL", "egl")
