"""jaxvio.evaluation.plotting.line_plot: a PNG (or SVG) at the given path, drawn without touching pyplot's state."""

import matplotlib
import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np

from jaxvio.evaluation import plotting
from jaxvio.runs import vio_run as runs


def _pixels_of(img, hex_color):
    rgb = np.array([int(hex_color[i: i + 2], 16) for i in (1, 3, 5)])
    return int(np.all(np.round(img[..., :3] * 255) == rgb, axis=-1).sum())


def test_png_at_the_path_with_every_series_drawn(tmp_path):
    x = np.linspace(0.0, 10.0, 200)
    path = plotting.line_plot(tmp_path / "sub" / "p.png", {"up": (x, x), "down": (x, 10.0 - x)}, title="t",
                              xlabel="x", ylabel="y")
    assert path == tmp_path / "sub" / "p.png" and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (540, 840)  # 7 x 4.5 in at 120 dpi
    # each diagonal spans the axes (hundreds of pixels of its colour); a legend swatch alone has < 150
    assert _pixels_of(img, "#1f77b4") > 400 and _pixels_of(img, "#d62728") > 400


def test_svg_when_the_path_says_so(tmp_path):
    path = plotting.line_plot(tmp_path / "p.svg", {"mu": (np.arange(1, 9), 10.0 ** -np.arange(8))}, logy=True)
    text = path.read_text()
    assert path.suffix == ".svg" and "<svg" in text and "<!-- mu -->" in text  # the legend's label
    assert not (tmp_path / "p.png").exists()


def test_pyplot_backend_and_figures_are_left_alone(tmp_path):
    before = matplotlib.get_backend()
    plt.switch_backend("svg")  # a user's non-Agg backend
    try:
        figs = plt.get_fignums()
        plotting.line_plot(tmp_path / "p.png", {"a": ([0.0, 1.0], [0.0, 1.0])}, equal=True)
        assert matplotlib.get_backend() == "svg" and plt.get_fignums() == figs
    finally:
        plt.switch_backend(before)


def test_demo_trajectory_plot(tmp_path):
    t = np.linspace(0.0, 2 * np.pi, 100)
    R = np.column_stack([np.cos(t), np.sin(t), 0 * t])
    result = {"reference": R, "estimate": R + 0.01, "dead_reckoning": R * (1 + t[:, None] ** 3)}
    path = runs.plot(result, tmp_path / "trajectory.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
