"""Outlier gates applied after each window solve (VINS-Mono's outlier rejection, and an
optional per-observation chi-square test)."""

from __future__ import annotations

import numpy as np

from .config import WindowConfig
from .landmarks import Landmarks


def apply_gates(lms: Landmarks, errors, active, entries, cfg: WindowConfig) -> tuple[int, int]:
    """Remove what the solved window shows to be wrong; returns ``(landmarks freed,
    observations rejected)``.

    ``errors, active (K,)``: the unwhitened reprojection error norms of the solve's
    observation entries and their active flags (:func:`jaxvio.vio.estimator.solve.visual_errors`),
    ``entries = (slot, frame)`` of those entries.  A landmark is freed when its depth left
    ``[min_depth, max_depth]``, or when its mean error is above ``max_reprojection``.  With
    ``outlier_chi2`` set the test is on the *median* error instead (a wrong depth or host
    observation), and in the landmarks kept each observation whose whitened error
    ``s = (|r| · vis_sqrt_info)²`` exceeds ``outlier_chi2`` leaves its track.
    """
    lam, M, F = lms.inv_depth, lms.track.size, lms.seen.shape[1]
    bad = lms.active & ((lam < 1.0 / cfg.max_depth) | (lam > 1.0 / cfg.min_depth))
    m, f = entries
    r, act = np.zeros((M, F)), np.zeros((M, F), bool)
    r[m, f], act[m, f] = errors[: m.size], active[: m.size]
    n_obs = act.sum(axis=1)
    rejected = 0
    if cfg.outlier_chi2 is None:
        mean_err = np.where(n_obs > 0, (r * act).sum(axis=1) / np.maximum(n_obs, 1), 0.0)
        bad |= lms.active & (mean_err > cfg.max_reprojection)
    else:
        srt = np.sort(np.where(act, r, np.inf), axis=1)
        med = srt[np.arange(M), np.maximum(n_obs - 1, 0) // 2]  # lower median of the active ones
        bad |= lms.active & (n_obs > 0) & (med > cfg.max_reprojection)
        out = act & ~bad[:, None] & ((r * cfg.vis_sqrt_info) ** 2 > cfg.outlier_chi2)
        lms.seen[out] = False
        rejected = int(out.sum())
    for s in np.flatnonzero(bad):
        lms.free(s)
    return int(bad.sum()), rejected
