"""Interpolation between time-stamped samples: rows of a vector signal (linear) and poses
(position linear, orientation by slerp), with no extrapolation.

One implementation for every caller: the simulator's IMU segment ends and camera-time
biases, the IMU-segment evaluation's interpolated ends, the EuRoC study's gyro-integral
shifts, and the semi-real runs' ground truth at the camera frames.  NumPy in, NumPy out.
"""

from __future__ import annotations

import jax
import numpy as np

from . import so3

__all__ = ["interpolate_rows", "interpolate_poses"]

_log = jax.jit(so3.log)
_exp = jax.jit(so3.exp)
SPAN_TOL = 1e-9  # [s] a query this far outside the source span still counts as inside


def _check(t_src, t, name: str):
    """``(t_src, t)`` as float64 arrays: ``t_src`` (N ≥ 2,) strictly increasing, every ``t``
    inside ``[t_src[0], t_src[-1]]`` (within :data:`SPAN_TOL`)."""
    t_src = np.asarray(t_src, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if t_src.ndim != 1 or t_src.size < 2 or np.any(np.diff(t_src) <= 0):
        raise ValueError(f"{name}: the source times must be (N >= 2,) and strictly increasing")
    if t.ndim != 1:
        raise ValueError(f"{name}: the query times must be (M,), got shape {t.shape}")
    if t.size and not (np.all(np.isfinite(t)) and t.min() >= t_src[0] - SPAN_TOL and t.max() <= t_src[-1] + SPAN_TOL):
        raise ValueError(f"{name}: query times {t.min():.6f} to {t.max():.6f} s leave the source span "
                         f"{t_src[0]:.6f} to {t_src[-1]:.6f} s (no extrapolation)")
    return t_src, t


def _rows(x, n: int, d: int | None, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != n or (d is not None and x.shape[1] != d):
        raise ValueError(f"{name}: the samples must be (N = {n}, {d or 'd'}), got {x.shape}")
    return x


def interpolate_rows(t_src, x, t) -> np.ndarray:
    """The rows of ``x`` (N, d), sampled at ``t_src`` (N,), linearly interpolated at the
    times ``t`` (M,) → (M, d): between the bracketing samples ``k, k+1``,
    ``x(t) = x_k + (t − t_k) (x_{k+1} − x_k) / (t_{k+1} − t_k)`` (``np.interp`` per column)."""
    t_src, t = _check(t_src, t, "interpolate_rows")
    x = _rows(x, t_src.size, None, "interpolate_rows")
    return np.stack([np.interp(t, t_src, x[:, c]) for c in range(x.shape[1])], axis=1)


def interpolate_poses(t_src, poses, t) -> np.ndarray:
    """Poses (N, 7) ``[p, q]`` at times ``t`` (M,): ``p`` linear, ``q`` by slerp.

    Between rows ``k`` and ``k+1``, with ``s = (t − t_k)/(t_{k+1} − t_k)``:
    ``q(t) = q_k ⊗ Exp(s · Log(q_k* ⊗ q_{k+1}))`` along the shorter arc (``Log``
    flips its argument to ``w ≥ 0``), which is exactly ``q_k`` at ``s = 0`` and
    ``±q_{k+1}`` at ``s = 1``.
    """
    t_src, t = _check(t_src, t, "interpolate_poses")
    P = _rows(poses, t_src.size, 7, "interpolate_poses")  # [p, q] rows
    k = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, t_src.size - 2)
    s = np.clip((t - t_src[k]) / (t_src[k + 1] - t_src[k]), 0.0, 1.0)
    q = P[:, 3:] / np.linalg.norm(P[:, 3:], axis=1, keepdims=True)
    q0, q1 = q[k], q[k + 1]
    phi = np.asarray(_log(so3.mul(so3.conj(q0), q1)))
    qt = so3.mul(q0, np.asarray(_exp(s[:, None] * phi)))
    p = (1.0 - s)[:, None] * P[k, :3] + s[:, None] * P[k + 1, :3]
    return np.concatenate([p, qt / np.linalg.norm(qt, axis=1, keepdims=True)], axis=1)
