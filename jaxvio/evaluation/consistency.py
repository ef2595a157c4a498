"""Is an estimator honest about its uncertainty?  NEES against ground truth.

The estimator reports each frame as ``x̂`` with a covariance ``Σ`` in the tangent of
:func:`jaxvio.vio.problem.frame_plus`: the truth is ``x = x̂ ⊞ δ``, ``δ ~ N(0, Σ)``, so the
error is ``δ = x ⊟ x̂`` (``δp = p − p̂``, ``δθ = Log(q̂* ⊗ q)``, :func:`jaxvio.lie.pose.minus`).
The normalized estimation error squared (Bar-Shalom, Li & Kirubarajan, ch. 5.4),

    ε = δᵀ Σ⁻¹ δ,

is χ²(d)-distributed for a consistent estimator (``d`` = 3 for position or orientation
alone, 6 for the pose).  Averaged over ``N`` independent runs at one time, ``N ε̄`` is
χ²(N d): :func:`average_nees_interval` gives the two-sided band it falls in with
probability ``level``.  Above the band the estimator is over-confident (its ``Σ`` too
small), below it too cautious.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np

from ..factors.state_layout import DX_P, DX_POSE, DX_THETA
from ..lie import pose as _pose


def nees(estimates, truth, covariances) -> dict:
    """Per-frame NEES of ``estimates (N, 7)`` ``[p, q]`` against ``truth (N, 7)`` with the
    estimator's ``covariances (N, 15, 15)`` (or ``(N, 6, 6)``, pose only):
    ``{"position", "orientation", "pose"}``, each ``(N,)`` (module docstring).  A frame
    whose covariance block is not finite gives NaN there."""
    P, T, C = (np.asarray(a, np.float64) for a in (estimates, truth, covariances))
    if P.shape != T.shape or P.ndim != 2 or P.shape[1] != 7:
        raise ValueError(f"nees: estimates and truth must both be (N, 7), got {P.shape} and {T.shape}")
    if C.ndim != 3 or C.shape[0] != P.shape[0] or C.shape[1] != C.shape[2] or C.shape[1] not in (6, 15):
        raise ValueError(f"nees: covariances must be (N, 15, 15) or (N, 6, 6) for N = {P.shape[0]}, got {C.shape}")
    d = np.asarray(_pose.minus(T, P))  # x ⊟ x̂, (N, 6)

    def eps(block):
        e, S = d[:, block], C[:, block, block]
        out = np.full(P.shape[0], np.nan)
        ok = np.all(np.isfinite(S), axis=(1, 2))
        out[ok] = np.einsum("ni,ni->n", e[ok], np.linalg.solve(S[ok], e[ok][..., None])[..., 0])
        return out

    return {"position": eps(DX_P), "orientation": eps(DX_THETA), "pose": eps(DX_POSE)}


def chi2_quantile(p: float, dof: float) -> float:
    """The ``p`` quantile of χ²(``dof``) by the Wilson-Hilferty cube-root normal
    approximation, ``dof (1 − 2/(9 dof) + z_p √(2/(9 dof)))³``: relative error below 1e-3
    from ``dof`` = 30 on (checked against scipy in the tests); fewer degrees of freedom
    raise (``scipy.stats.chi2.ppf`` is exact there)."""
    if not 0.0 < p < 1.0 or not dof >= 30:
        raise ValueError(f"chi2_quantile: need 0 < p < 1 and dof >= 30 (the approximation's range; below it use "
                         f"scipy.stats.chi2.ppf), got p={p}, dof={dof}")
    z = NormalDist().inv_cdf(p)
    c = 2.0 / (9.0 * dof)
    return dof * max(1.0 - c + z * np.sqrt(c), 0.0) ** 3


def average_nees_interval(dof: int, runs: int, level: float = 0.95) -> tuple[float, float]:
    """``(lo, hi)``: where the average NEES of ``runs`` independent runs, each χ²(``dof``),
    falls with probability ``level`` (two-sided): the χ²(runs·dof) quantiles over ``runs``
    (``runs · dof`` ≥ 30, :func:`chi2_quantile`)."""
    k = dof * runs
    a = 0.5 * (1.0 - level)
    return chi2_quantile(a, k) / runs, chi2_quantile(1.0 - a, k) / runs
