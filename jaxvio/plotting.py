"""Small plotting helpers: matplotlib PNG when it is installed, a plain SVG otherwise.

matplotlib is an optional dependency (``pip install "jaxvio[plot]"``); the command
line still writes a readable figure without it.
"""

from __future__ import annotations

import math
from pathlib import Path

_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf"]


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def line_plot(path, series: dict, *, title: str = "", xlabel: str = "", ylabel: str = "", logy: bool = False,
              equal: bool = False) -> Path:
    """Plot ``{label: (x, y)}`` as lines.  Writes ``path`` (PNG with matplotlib) or
    the same name with ``.svg`` (without).  Returns the path written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if have_matplotlib():
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4.5))
        for label, (x, y) in series.items():
            ax.plot(x, y, marker="." if len(x) < 60 else None, label=label)
        if logy:
            ax.set_yscale("log")
        if equal:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path
    return _svg(path.with_suffix(".svg"), series, title, xlabel, ylabel, logy)


def _svg(path: Path, series, title, xlabel, ylabel, logy) -> Path:
    W, H, m = 700, 450, 60
    tf = (lambda v: math.log10(v) if v > 0 else float("nan")) if logy else float
    pts = {k: [(float(a), tf(b)) for a, b in zip(x, y)] for k, (x, y) in series.items()}
    xs = [p[0] for v in pts.values() for p in v if math.isfinite(p[1])]
    ys = [p[1] for v in pts.values() for p in v if math.isfinite(p[1])]
    x0, x1 = min(xs), max(xs)
    y0, y1 = min(ys), max(ys)
    x1, y1 = (x1 if x1 > x0 else x0 + 1), (y1 if y1 > y0 else y0 + 1)
    sx = lambda v: m + (v - x0) / (x1 - x0) * (W - 2 * m)  # noqa: E731
    sy = lambda v: H - m - (v - y0) / (y1 - y0) * (H - 2 * m)  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<rect x="{m}" y="{m}" width="{W - 2 * m}" height="{H - 2 * m}" fill="none" stroke="black"/>',
           f'<text x="{W / 2}" y="30" text-anchor="middle" font-size="14">{title}</text>',
           f'<text x="{W / 2}" y="{H - 15}" text-anchor="middle">{xlabel}</text>',
           f'<text x="15" y="{H / 2}" transform="rotate(-90 15 {H / 2})" text-anchor="middle">'
           f'{("log10 " if logy else "") + ylabel}</text>',
           f'<text x="{m}" y="{H - m + 15}">{x0:.3g}</text><text x="{W - m}" y="{H - m + 15}" text-anchor="end">{x1:.3g}</text>',
           f'<text x="{m - 5}" y="{H - m}" text-anchor="end">{y0:.3g}</text><text x="{m - 5}" y="{m + 10}" text-anchor="end">{y1:.3g}</text>']
    for i, (label, v) in enumerate(pts.items()):
        c = _COLORS[i % len(_COLORS)]
        d = " ".join(f"{sx(a):.1f},{sy(b):.1f}" for a, b in v if math.isfinite(b))
        out.append(f'<polyline fill="none" stroke="{c}" stroke-width="1.5" points="{d}"/>')
        out.append(f'<text x="{W - m - 5}" y="{m + 18 + 16 * i}" text-anchor="end" fill="{c}">{label}</text>')
    out.append("</svg>")
    path.write_text("\n".join(out))
    return path
