"""Line plots for the command line and the benchmark scripts, drawn with matplotlib.

The figure is a ``matplotlib.figure.Figure`` printed through the Agg canvas: no
window opens and pyplot's global state (its backend, its figure list) is left as
the caller had it.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf"]


def line_plot(path, series: dict, *, title: str = "", xlabel: str = "", ylabel: str = "", logy: bool = False,
              equal: bool = False) -> Path:
    """Plot ``{label: (x, y)}`` as lines, one colour per series in order, with a legend.

    ``logy``: logarithmic y axis; ``equal``: one unit is as long on both axes (a top
    view).  Series of fewer than 60 points also mark each point.  Writes ``path``: an
    SVG if its suffix is ``.svg``, else a PNG (120 dpi, 7 × 4.5 in), creating its
    folder.  Returns ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for i, (label, (x, y)) in enumerate(series.items()):
        ax.plot(x, y, marker="." if len(x) < 60 else None, label=label, color=_COLORS[i % len(_COLORS)])
    if logy:
        ax.set_yscale("log")
    if equal:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="svg" if path.suffix.lower() == ".svg" else "png")
    return path
