import os

os.environ.setdefault("PDLIB_PROFILE", "quick")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import pdlib  # noqa: E402,F401  (sets MUJOCO_GL before mujoco is imported)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def figdir(tmp_path, monkeypatch):
    """Send figures to a temporary folder so tests never overwrite committed ones."""
    d = tmp_path / "figures"
    monkeypatch.setenv("PDLIB_FIGURES", str(d))
    return d
