"""Figure helpers shared by notebooks and ``pdlib reproduce``.

Every figure goes through :func:`save_figure`, which writes ``figures/<name>.png`` (the folder
from :func:`pdlib.config.figures_dir`), so names carry the paper's figure number
(``fig02_pipeline``, ``fig03_pca_clusters``) and nothing else decides where files land.
"""

from __future__ import annotations

from pathlib import Path

from pdlib.config import figures_dir


def save_figure(fig, name: str, dpi: int = 150) -> Path:
    """Save a matplotlib figure as ``figures/<name>.png`` and return the path.

    ``name`` is a bare file name such as ``"fig02_pipeline"`` (".png" is added if missing); a name
    with a folder in it is refused so every figure stays in one place.
    """
    if not name or Path(name).name != name:
        raise ValueError(f"figure name must be a bare file name like 'fig02_pipeline', got {name!r}")
    if not name.endswith(".png"):
        name += ".png"
    path = figures_dir() / name
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path
