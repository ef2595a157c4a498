"""Small plotting helpers: matplotlib PNG when it is installed; otherwise a PNG drawn
here (lines, frame and legend swatches, no text) plus an SVG with the labels.

matplotlib is an optional dependency (``pip install "jaxvio[plot]"``); the command
line still writes a readable figure without it.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np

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
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path
    _svg(path.with_suffix(".svg"), series, title, xlabel, ylabel, logy)
    return _png(path.with_suffix(".png"), series, logy, equal)


def _rgb(hex_color):
    return tuple(int(hex_color[i: i + 2], 16) for i in (1, 3, 5))


def _write_png(path: Path, img: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` uint8 image as a PNG (zlib, no filter)."""
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def _png(path: Path, series, logy, equal) -> Path:
    """Rasterize the series as 2-px polylines in a framed box; legend as colour swatches
    in series order (the labels are in the SVG written beside it)."""
    W, H, m = 700, 450, 40
    img = np.full((H, W, 3), 255, np.uint8)
    tf = (lambda v: np.log10(np.where(v > 0, v, np.nan))) if logy else (lambda v: v)
    pts = {k: (np.asarray(x, float), tf(np.asarray(y, float))) for k, (x, y) in series.items()}
    xs = np.concatenate([x[np.isfinite(y)] for x, y in pts.values()])
    ys = np.concatenate([y[np.isfinite(y)] for _, y in pts.values()])
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    x1, y1 = (x1 if x1 > x0 else x0 + 1), (y1 if y1 > y0 else y0 + 1)
    sx, sy = (W - 2 * m) / (x1 - x0), (H - 2 * m) / (y1 - y0)
    if equal:
        sx = sy = min(sx, sy)
    img[m, m: W - m] = img[H - m, m: W - m] = 0
    img[m: H - m, m] = img[m: H - m, W - m] = 0
    for i, (x, y) in enumerate(pts.values()):
        c = _rgb(_COLORS[i % len(_COLORS)])
        u, v = m + (x - x0) * sx, H - m - (y - y0) * sy
        for a in range(len(u) - 1):
            if not (np.isfinite(v[a]) and np.isfinite(v[a + 1])):
                continue
            n = int(max(abs(u[a + 1] - u[a]), abs(v[a + 1] - v[a]))) + 2
            uu = np.linspace(u[a], u[a + 1], n).astype(int)
            vv = np.linspace(v[a], v[a + 1], n).astype(int)
            for du in (0, 1):
                for dv in (0, 1):
                    ok = (uu + du >= 0) & (uu + du < W) & (vv + dv >= 0) & (vv + dv < H)
                    img[vv[ok] + dv, uu[ok] + du] = c
        img[m + 8 + 14 * i: m + 18 + 14 * i, W - m - 30: W - m - 10] = c
    _write_png(path, img)
    return path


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
