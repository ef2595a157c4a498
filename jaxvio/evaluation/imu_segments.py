"""IMU segments between ground-truth states: which samples a segment ``[t_i, t_j]`` holds.

:func:`jaxvio.evaluation.imu.evaluate_segment` picks ground-truth states on a grid
(:func:`select_states`) and preintegrates the IMU samples between each two of them,
built by :func:`segment_samples` (also used by :mod:`jaxvio.runs.semireal` for the
IMU between two frames).  Host code, NumPy and float64.

Segment ends
------------
The ground-truth states sit at fixed times, the IMU samples at their own.  Two ways
to build the ``(K+1,)`` sample arrays of a segment ``[t_i, t_j]`` (``ends=``):

* ``"interpolate"`` (default): the interior samples are the IMU samples strictly
  inside ``(t_i, t_j)`` (farther than ``snap_tol`` from both ends); the two end
  samples are linearly interpolated to exactly ``t_i`` and ``t_j`` (when an IMU
  sample lies within ``snap_tol`` of an end, that sample is used, at the
  ground-truth time).  The segment therefore spans exactly the time between the
  two states.
* ``"snap"``: each end moves to the nearest IMU sample and the segment is
  integrated between those sample times, while the states stay at the
  ground-truth times.  The mismatch (up to half an IMU period, reported as
  ``end_offset``) is a modelling error of about ``|v| · offset`` in position, so
  this mode is only sensible when the stamps coincide.

On the EuRoC files shipped with jaxvio (``V1_02_segment``) every ground-truth stamp
*is* an IMU stamp (both are on the same 5 ms grid, truncated to 10 µs), so both
modes give identical segments; on ``V1_01_easy`` with RPNG's 20 Hz ground truth the
stamps differ by 0 or 256 ns (a float64 round trip in that file's history), below
the default ``snap_tol`` of 1 µs.
"""

from __future__ import annotations

import math

import numpy as np

from ..lie.interpolation import interpolate_rows
from .association import nearest

__all__ = ["segment_samples", "select_states"]


def select_states(t_gt: np.ndarray, t_lo: float, t_hi: float, rate_hz: float) -> np.ndarray:
    """Ground-truth rows nearest to a grid of period ``1/rate_hz`` inside ``[t_lo, t_hi]``."""
    inside = np.nonzero((t_gt >= t_lo) & (t_gt <= t_hi))[0]
    if inside.size < 2:
        return inside
    tg = t_gt[inside]
    period = 1.0 / rate_hz
    gt_dt = float(np.median(np.diff(tg)))
    if gt_dt > period * (1 + 1e-6):
        raise ValueError(f"rate_hz={rate_hz} is above the ground-truth rate (~{1.0 / gt_dt:.4g} Hz)")
    grid = tg[0] + period * np.arange(int(math.floor((tg[-1] - tg[0]) / period + 1e-9)) + 1)
    k = nearest(grid, tg)
    ok = np.abs(tg[k] - grid) <= 0.5 * gt_dt + 1e-9
    return np.unique(inside[k[ok]])


def segment_samples(t_imu, acc, gyr, ta, tb, ends, snap_tol):
    """``(t, acc, gyr, end_offset)``: the IMU samples of ``[ta, tb]``.

    ``ends="snap"``: the samples nearest to ``ta`` and ``tb`` and those between
    (``end_offset`` = the larger time gap); ``"interpolate"``: the samples strictly
    inside, plus linearly interpolated samples at ``ta`` and ``tb`` (samples within
    ``snap_tol`` of an end are taken as the end).  See the module docstring.
    """
    ka, kb = (int(np.argmin(np.abs(t_imu - te))) for te in (ta, tb))
    if ends == "snap":
        if kb <= ka:
            raise ValueError(f"segment [{ta}, {tb}] s snaps to fewer than two IMU samples")
        off = max(abs(t_imu[ka] - ta), abs(t_imu[kb] - tb))
        return t_imu[ka : kb + 1], acc[ka : kb + 1], gyr[ka : kb + 1], off
    inner = np.nonzero((t_imu > ta + snap_tol) & (t_imu < tb - snap_tol))[0]

    def end(k, te):  # the sample at a segment end: the IMU's own within snap_tol, else interpolated
        if abs(t_imu[k] - te) <= snap_tol:
            return acc[k], gyr[k]
        near = slice(max(k - 1, 0), k + 2)  # te lies between the nearest sample's neighbours
        return interpolate_rows(t_imu[near], acc[near], [te])[0], interpolate_rows(t_imu[near], gyr[near], [te])[0]

    (a0, g0), (a1, g1) = end(ka, ta), end(kb, tb)
    t = np.concatenate([[ta], t_imu[inner], [tb]])
    return t, np.concatenate([a0[None], acc[inner], a1[None]]), np.concatenate([g0[None], gyr[inner], g1[None]]), 0.0
