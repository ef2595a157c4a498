"""Geometry (the core layer): unit quaternions and SO(3) (:mod:`.so3`), poses
[p, q] (:mod:`.pose`), the retractions of a problem's variables (:mod:`.manifold`),
3×3 algebra on scalars (:mod:`.mat3`) and interpolation between time-stamped rows
and poses (:mod:`.interpolation`).  NumPy in, NumPy out; JAX in, JAX out;
any leading batch axes.
"""

from . import so3, pose, manifold, mat3, interpolation  # noqa: E402,F401

__all__ = ["so3", "pose", "manifold", "mat3", "interpolation"]
