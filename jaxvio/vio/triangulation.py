"""Camera frames from body poses (numpy or JAX) and linear triangulation of one landmark (numpy).

The estimator's bookkeeping (triangulation, re-hosting) and the window constructor run
these per landmark, where dispatching small JAX ops one by one would dominate.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..lie import mat3

__all__ = ["camera_from_body", "triangulate"]


def camera_from_body(T_wb, T_bc):
    """``(R_wc, p_wc)`` of ``T_wc = T_wb · T_bc`` (poses ``[p, q_wxyz]``):
    ``R_wc = R_wb R_bc``, ``p_wc = R_wb p_bc + p_wb``.  ``T_wb`` may hold a batch of
    poses, ``(..., 7)``; then ``R_wc`` is ``(..., 3, 3)`` and ``p_wc`` ``(..., 3)``.
    numpy arrays for numpy input; JAX arrays (traceable, for the compiled estimator step)
    when either input is one."""
    xp = jnp if any(isinstance(a, jax.Array) for a in (T_wb, T_bc)) else np
    T_wb, T_bc = xp.asarray(T_wb), xp.asarray(T_bc)
    R_wb = _rotation_matrices(T_wb[..., 3:], xp)
    R_bc = _rotation_matrices(T_bc[3:], xp)
    return R_wb @ R_bc, R_wb @ T_bc[:3] + T_wb[..., :3]


def _rotation_matrices(q, xp=np):
    """``(..., 3, 3)`` from ``(..., 4)`` unit quaternions (:func:`jaxvio.lie.mat3.from_quaternion`
    applied to the components, so one pass serves the whole batch)."""
    R = xp.array(mat3.from_quaternion(xp.moveaxis(q, -1, 0)))  # (3, 3, ...)
    return xp.moveaxis(R, (0, 1), (-2, -1))


def triangulate(cameras, uvs):
    """Linear (DLT) triangulation of one point from normalized observations.

    Each view ``(R_wc, p_wc)`` with ``uv = [u, v]`` adds the rows ``u P₃ − P₁``,
    ``v P₃ − P₂`` of its projection matrix ``P = [R_wcᵀ | −R_wcᵀ p_wc]``; the point
    is the null vector of the stacked rows.  Returns the world point (3,).
    """
    rows = []
    for (R, p), uv in zip(cameras, uvs):
        P = np.concatenate([R.T, (-R.T @ p)[:, None]], axis=1)
        rows.append(uv[0] * P[2] - P[0])
        rows.append(uv[1] * P[2] - P[1])
    _, _, Vt = np.linalg.svd(np.asarray(rows))
    X = Vt[-1]
    return X[:3] / X[3]
