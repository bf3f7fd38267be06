"""Plumbing of the package's PNG pictures: matplotlib imported on first use (with how to install it), a figure
on its own Agg canvas (no pyplot state, no window), and an atomic save."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sb3_mc.common.atomic import atomic_path

__all__ = ["INSTALL_HINT", "PathLike", "figure", "mpl", "save", "text_color"]

PathLike = str | os.PathLike

INSTALL_HINT = "sb3_mc.plots needs matplotlib: pip install 'sb3-mc[plots]'"


def mpl() -> Any:
    """The matplotlib module, with a clear hint when it is missing."""
    try:
        import matplotlib
        import matplotlib.backends.backend_agg  # noqa: F401
        import matplotlib.figure  # noqa: F401
    except ImportError as error:
        raise ImportError(INSTALL_HINT) from error
    return matplotlib


def figure(width: float, height: float) -> Any:
    """A Figure on its own Agg canvas (no pyplot, no global backend switch)."""
    matplotlib = mpl()
    fig = matplotlib.figure.Figure(figsize=(width, height), layout="constrained")
    matplotlib.backends.backend_agg.FigureCanvasAgg(fig)
    return fig


def save(fig: Any, path: PathLike | None, dpi: int = 120) -> Path:
    """Write `fig` as a PNG at `path`, atomically (a failed save leaves the previous picture whole)."""
    if path is None:
        raise TypeError("a path for the PNG is required")
    out = Path(os.fspath(path))
    with atomic_path(out) as temporary:  # a failed or interrupted save leaves the previous picture whole
        fig.savefig(temporary, format="png", dpi=dpi)
    return out


def text_color(rgba: tuple[float, ...]) -> str:
    """Black or white, whichever reads better on a background colour."""
    r, g, b = rgba[:3]
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
