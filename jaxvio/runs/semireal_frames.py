"""The frames of a semi-real run (:mod:`jaxvio.runs.semireal`, steps 1-2): camera stamps
inside the IMU and ground-truth spans, and the ground truth interpolated at them.

* :func:`frame_times`: the sequence's ``cam0`` stamps, else a grid at cam0's rate from
  the first ground-truth stamp inside the IMU span, in exact nanoseconds; frames outside
  either span or inside a ground-truth gap are dropped.
* :func:`interpolate_rows` (linear) and :func:`interpolate_poses` (position linear,
  orientation by slerp) between the bracketing ground-truth rows, without extrapolation.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from ..lie import so3
from ..datasets.sequence import Sequence

__all__ = ["interpolate_rows", "interpolate_poses", "frame_times", "ground_truth_at"]

_log = jax.jit(jax.vmap(so3.log))
_exp = jax.jit(jax.vmap(so3.exp))


# ---------------------------------------------------------------------------
# interpolation
# ---------------------------------------------------------------------------


def _bracket(t_src: np.ndarray, t: np.ndarray, name: str):
    """Left index ``k`` and weight ``s`` with ``t = (1 − s) t_src[k] + s t_src[k+1]``."""
    t_src = np.asarray(t_src, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if t_src.ndim != 1 or t_src.size < 2 or np.any(np.diff(t_src) <= 0):
        raise ValueError(f"{name}: the source times must be (N >= 2,) and strictly increasing")
    tol = 1e-9
    if t.size and (t.min() < t_src[0] - tol or t.max() > t_src[-1] + tol):
        raise ValueError(f"{name}: query times {t.min():.6f} to {t.max():.6f} s leave the source span "
                         f"{t_src[0]:.6f} to {t_src[-1]:.6f} s (no extrapolation)")
    k = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, t_src.size - 2)
    s = np.clip((t - t_src[k]) / (t_src[k + 1] - t_src[k]), 0.0, 1.0)
    return k, s


def interpolate_rows(t_src, x, t) -> np.ndarray:
    """Linear interpolation of the rows of ``x`` (N, d) at times ``t`` (M,) → (M, d)."""
    x = np.asarray(x, dtype=np.float64)
    k, s = _bracket(t_src, t, "interpolate_rows")
    return (1.0 - s)[:, None] * x[k] + s[:, None] * x[k + 1]


def interpolate_poses(t_src, poses, t) -> np.ndarray:
    """Poses (N, 7) ``[p, q]`` at times ``t`` (M,): ``p`` linear, ``q`` by slerp.

    Between rows ``k`` and ``k+1``, with ``s = (t − t_k)/(t_{k+1} − t_k)``:
    ``q(t) = q_k ⊗ Exp(s · Log(q_k* ⊗ q_{k+1}))`` along the shorter arc (``Log``
    flips its argument to ``w ≥ 0``), which is exactly ``q_k`` at ``s = 0`` and
    ``±q_{k+1}`` at ``s = 1``.
    """
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 7:
        raise ValueError(f"poses must be (N, 7) [p, q], got {P.shape}")
    k, s = _bracket(t_src, t, "interpolate_poses")
    q = P[:, 3:] / np.linalg.norm(P[:, 3:], axis=1, keepdims=True)
    q0, q1 = q[k], q[k + 1]
    phi = np.asarray(_log(so3.mul(so3.conj(q0), q1)))
    qt = so3.mul(q0, np.asarray(_exp(s[:, None] * phi)))
    p = (1.0 - s)[:, None] * P[k, :3] + s[:, None] * P[k + 1, :3]
    return np.concatenate([p, qt / np.linalg.norm(qt, axis=1, keepdims=True)], axis=1)



# ---------------------------------------------------------------------------
# frame times and ground truth at the frames
# ---------------------------------------------------------------------------


def frame_times(seq: Sequence, *, rate_hz: float | None = None,
                max_gt_gap: float | None = None) -> tuple[np.ndarray, dict]:
    """Camera frame stamps (F,) int64 [ns] for a semi-real run, and what was left out.

    ``seq.cam_timestamps_ns`` when present, else a grid of period ``1/rate_hz``
    (default cam0's rate) from the first ground-truth stamp inside the IMU span.
    Frames outside the IMU or ground-truth span, or between two ground-truth rows
    more than ``max_gt_gap`` [s] apart (default 2.5 × the median ground-truth
    interval), are dropped.  Returns ``(stamps, info)`` with ``info`` counting the dropped frames
    (``"outside"``, ``"in_gt_gaps"``) and ``"n_gt_gaps"``, ``"gt_rate_hz"``.
    """
    imu_ts = np.asarray(seq.imu.timestamps_ns, dtype=np.int64)
    gt_ts = np.asarray(seq.groundtruth.timestamps_ns, dtype=np.int64)
    lo, hi = max(imu_ts[0], gt_ts[0]), min(imu_ts[-1], gt_ts[-1])
    gt_dt = np.diff(gt_ts).astype(np.float64) / 1e9
    med = float(np.median(gt_dt)) if gt_dt.size else math.inf
    gap = 2.5 * med if max_gt_gap is None else float(max_gt_gap)
    if not gap > 0:
        raise ValueError(f"max_gt_gap must be positive, got {max_gt_gap!r}")
    if seq.cam_timestamps_ns is not None:
        cand = np.asarray(seq.cam_timestamps_ns, dtype=np.int64)
    else:
        rate = seq.camera_rate if rate_hz is None else float(rate_hz)
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate_hz must be positive and finite, got {rate_hz!r}")
        first = gt_ts[np.searchsorted(gt_ts, lo)]
        step = int(round(1e9 / rate))
        cand = first + step * np.arange((hi - first) // step + 1, dtype=np.int64)
    inside = (cand >= lo) & (cand <= hi)
    k = np.clip(np.searchsorted(gt_ts, cand, side="right") - 1, 0, gt_ts.size - 2)
    on_row = gt_ts[k] == cand
    in_gap = ~on_row & (gt_dt[k] > gap) if gt_dt.size else np.zeros(cand.shape, bool)
    keep = inside & ~in_gap
    stamps = cand[keep]
    if stamps.size < 2:
        raise ValueError(f"{seq.path}: fewer than two camera frames lie inside both the IMU and the ground-truth spans")
    info = dict(candidates=int(cand.size), outside=int((~inside).sum()), in_gt_gaps=int((inside & in_gap).sum()),
                n_gt_gaps=int((gt_dt > gap).sum()), gt_rate_hz=1.0 / med if med > 0 else math.nan,
                max_gt_gap=gap)
    return stamps, info


def ground_truth_at(seq: Sequence, t: np.ndarray):
    """Ground truth at the times ``t`` (M,): ``(poses, v, b_a, b_g, velocity source, bias
    source)``, the velocity by central finite differences and the biases zero where the
    ground-truth file has none (:func:`jaxvio.runs.semireal.prepare`, step 2)."""
    gt = seq.groundtruth
    poses = interpolate_poses(gt.t, gt.poses, t)
    if gt.v is not None:
        v, v_src = interpolate_rows(gt.t, gt.v, t), "ground truth"
    else:
        v, v_src = interpolate_rows(gt.t, np.gradient(gt.p, gt.t, axis=0), t), \
            "central finite differences of the ground-truth positions"
    if gt.bias_acc is not None:
        ba, bg = interpolate_rows(gt.t, gt.bias_acc, t), interpolate_rows(gt.t, gt.bias_gyro, t)
        b_src = "ground truth"
    else:
        ba = bg = np.zeros((t.size, 3))
        b_src = "zero (the ground-truth file has none)"
    return poses, v, ba, bg, v_src, b_src

