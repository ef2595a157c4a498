"""Association of two timestamp sequences: which estimate pose goes with which reference pose.

Host code, NumPy and float64.  :func:`associate` returns the index pairs that
:func:`jaxvio.evaluation.trajectory.ate` and :func:`~jaxvio.evaluation.trajectory.rpe`
expect (rows of the estimate and of the reference at the same time).
"""

from __future__ import annotations

import bisect
from typing import Optional

import numpy as np

from .. import validate as _validate

__all__ = ["as_times", "associate", "nearest"]


def as_times(t, name: str, n: Optional[int] = None) -> np.ndarray:
    """``t`` as strictly increasing 1-D times (``n`` of them when given); ``ValueError`` names ``name``."""
    t = np.asarray(t)
    if t.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {t.shape}")
    if n is not None and t.shape[0] != n:
        raise ValueError(f"{name} has {t.shape[0]} entries, expected {n} (one per pose)")
    return _validate.monotonic(t, name)


def nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Index into sorted ``b`` of the nearest neighbour of each ``a`` (ties → earlier ``b``)."""
    if b.size == 1:
        return np.zeros(a.size, dtype=np.int64)
    k = np.clip(np.searchsorted(b, a), 1, b.size - 1)
    return np.where(np.abs(a - b[k - 1]) <= np.abs(b[k] - a), k - 1, k)


def associate(t_est, t_ref, max_dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Match estimate and reference timestamps.

    Returns ``(i_est, i_ref)``, two integer arrays of equal length such that
    ``t_est[i_est[k]]`` and ``t_ref[i_ref[k]]`` are matched (``|Δt| ≤ max_dt``), so
    ``est_poses[i_est]`` and ``ref_poses[i_ref]`` are ready for
    :func:`~jaxvio.evaluation.trajectory.ate` / :func:`~jaxvio.evaluation.trajectory.rpe`.

    Both inputs must be strictly increasing.  Candidates are each stamp's nearest
    neighbour in the other sequence; they are accepted greedily by increasing
    ``|Δt|`` (ties: earlier estimate first) as long as every index is used at most
    once and the matching stays monotone (``i_est`` and ``i_ref`` both strictly
    increasing).  For sequences at different rates this pairs each stamp of the
    slower one with its closest stamp of the faster one.
    """
    te = as_times(t_est, "t_est")
    tr = as_times(t_ref, "t_ref")
    max_dt = float(max_dt)
    if not np.isfinite(max_dt) or max_dt < 0:
        raise ValueError(f"max_dt must be a finite non-negative number, got {max_dt}")
    if te.size == 0 or tr.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)

    cand = set(zip(range(te.size), nearest(te, tr).tolist()))
    cand.update(zip(nearest(tr, te).tolist(), range(tr.size)))
    cand = [(abs(te[i] - tr[j]), i, j) for i, j in cand if abs(te[i] - tr[j]) <= max_dt]
    cand.sort()

    # accepted pairs kept sorted by i; monotone ⇔ j is increasing along that order
    acc_i: list[int] = []
    acc_j: list[int] = []
    used_j: set[int] = set()
    for _, i, j in cand:
        pos = bisect.bisect_left(acc_i, i)
        if pos < len(acc_i) and acc_i[pos] == i:
            continue  # estimate already matched
        if j in used_j:
            continue
        if pos > 0 and acc_j[pos - 1] >= j:
            continue
        if pos < len(acc_j) and acc_j[pos] <= j:
            continue
        acc_i.insert(pos, i)
        acc_j.insert(pos, j)
        used_j.add(j)
    return np.asarray(acc_i, dtype=np.int64), np.asarray(acc_j, dtype=np.int64)
