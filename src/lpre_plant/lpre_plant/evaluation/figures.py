"""Figures without pyplot: a new matplotlib Figure and its PNG file.

The report, the comparison, the throttle study and the campaign draw on
`matplotlib.figure.Figure` objects, so no plotting backend or pyplot state is
involved and nothing has to be closed; each figure is laid out tightly and
saved at one resolution.
"""

from __future__ import annotations

import pathlib
from typing import Any

from matplotlib.figure import Figure

__all__ = ["DPI", "new_figure", "save_figure"]

#: Resolution of every PNG figure of the bench [dots per inch].
DPI = 110


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float],
               sharex: bool = False, sharey: bool = False) -> tuple[Figure, Any]:
    """A Figure of figsize [in] and its axes (one Axes, or an array of nrows x ncols)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey)


def save_figure(fig: Figure, path: pathlib.Path) -> pathlib.Path:
    """Lay fig out tightly and write it to path (PNG at `DPI`); returns path."""
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path
