"""Headless matplotlib figures (the Agg canvas, no pyplot state) saved atomically as PNG."""

from __future__ import annotations

from pathlib import Path

from .files import AtomicFile


def new_figure(width: float, height: float, dpi: int = 100):
    """A matplotlib Figure of ``width`` x ``height`` inches on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path, **savefig_kw) -> Path:
    """Write ``fig`` to ``path`` as PNG through a temporary file renamed into place."""
    path = Path(path)
    with AtomicFile(path) as tmp:
        fig.savefig(tmp, format="png", **savefig_kw)
    return path
