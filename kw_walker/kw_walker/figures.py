"""matplotlib for files: the Agg backend (no screen needed), figures written and closed.

Apart from the model's own figures (:mod:`.plots`) so that the packages plotting their own data
(the estimator's comparison, bringup's summary) load matplotlib without the compiled model.
"""
from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["pyplot", "save_figure"]


def pyplot() -> ModuleType:
    """matplotlib's pyplot on the Agg backend: figures for files, no screen needed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: "Figure", path: str | Path, dpi: float | None = None) -> Path:
    """Lay out, write (PNG by the suffix) and close a figure; the path written."""
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
