"""The package's one PNG writer: a matplotlib Figure on the Agg canvas, written atomically.

Plots are drawn on bare matplotlib Figures (no pyplot), so importing a plot module
never changes the caller's backend and no figure outlives its function.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .errors import InputError
from .io import atomic_path

__all__ = ["Figure", "save_png"]


def save_png(fig: Figure, path, *, dpi: int = 130) -> Path:
    """Write `fig` to `path` (must end in .png) through a temporary file; returns the path."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError("plot path", str(path), "must end in .png")
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    return path
