"""The frames of a semi-real run (:mod:`jaxvio.runs.semireal`, steps 1-2): camera stamps
inside the IMU and ground-truth spans, and the ground truth interpolated at them.

* :func:`frame_times`: the sequence's ``cam0`` stamps, else a grid at cam0's rate from
  the first ground-truth stamp inside the IMU span, in exact nanoseconds; frames outside
  either span or inside a ground-truth gap are dropped.
* :func:`ground_truth_at`: the ground truth at the frames, interpolated between the
  bracketing rows without extrapolation (:mod:`jaxvio.lie.interpolation`).
"""

from __future__ import annotations

import math

import numpy as np

from ..lie.interpolation import interpolate_poses, interpolate_rows
from ..datasets.sequence import Sequence

__all__ = ["frame_times", "ground_truth_at"]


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

