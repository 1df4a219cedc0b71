"""Loaded by pytest for tests/ and notebooks/ alike (it sits at the root): a plain `pytest`,
the README's command, must never overwrite the committed figures, and the notebooks that nbmake
runs inherit this environment."""

import os
import tempfile

os.environ.setdefault("PDLIB_PROFILE", "quick")
os.environ.setdefault("PDLIB_FIGURES", tempfile.mkdtemp(prefix="pdlib-test-figures-"))
