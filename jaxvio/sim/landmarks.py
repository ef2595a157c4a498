"""The scene: the 36 points of a house and a random cloud around it."""

from __future__ import annotations

import numpy as np


def house_landmarks() -> np.ndarray:
    """36 points of a gabled house on the footprint ``[0, 10]²`` (M, 3).

    Corners and edge midpoints of the walls (z = 0, 3.25, 6.5), the two gable
    apexes and the ridge midpoint (z = 10), points halfway up the gables, the four
    corners of a 2 m × 3 m door in the y = 0 wall and the corners and centre of a
    4 m × 2 m window in the x = 10 wall.
    """
    pts = []
    corners = [(0, 0), (10, 0), (10, 10), (0, 10)]
    mids = [(5, 0), (10, 5), (5, 10), (0, 5)]
    pts += [(x, y, 0.0) for x, y in corners]  # ground corners
    pts += [(x, y, 6.5) for x, y in corners]  # eave corners
    pts += [(x, y, 3.25) for x, y in corners]  # vertical edge midpoints
    pts += [(x, y, 0.0) for x, y in mids]  # ground edge midpoints
    pts += [(x, y, 6.5) for x, y in mids]  # eave edge midpoints
    pts += [(0, 5, 10.0), (10, 5, 10.0), (5, 5, 10.0)]  # ridge ends and middle
    pts += [(0, 2.5, 8.25), (0, 7.5, 8.25), (10, 2.5, 8.25), (10, 7.5, 8.25)]  # gable edges
    pts += [(4, 0, 0.0), (6, 0, 0.0), (6, 0, 3.0), (4, 0, 3.0)]  # door
    pts += [(10, 3, 3.5), (10, 7, 3.5), (10, 7, 5.5), (10, 3, 5.5), (10, 5, 4.5)]  # window
    out = np.asarray(pts, dtype=np.float64)
    assert out.shape == (36, 3)
    return out


def random_cloud(rng: np.random.Generator, n: int, centre=(5.0, 5.0), radius=10.0, z_range=(0.0, 10.0)):
    """``n`` points (n, 3) uniform in the vertical cylinder of ``radius`` about ``centre``."""
    r = radius * np.sqrt(rng.uniform(size=n))
    phi = rng.uniform(0.0, 2.0 * np.pi, size=n)
    z = rng.uniform(z_range[0], z_range[1], size=n)
    return np.stack([centre[0] + r * np.cos(phi), centre[1] + r * np.sin(phi), z], axis=1)
