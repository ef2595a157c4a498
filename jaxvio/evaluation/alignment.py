"""Alignment of an estimated trajectory to a reference: Umeyama SE(3)/Sim(3) and 4-DoF.

Host code, NumPy and float64, like :mod:`jaxvio.evaluation.trajectory`, whose
:func:`~jaxvio.evaluation.trajectory.ate` and :func:`~jaxvio.evaluation.trajectory.rpe`
align with these functions.

All aligners solve ``min Σ_i ‖y_i − (s R x_i + t)‖²`` for points ``x_i`` (the
estimate) and ``y_i`` (the reference) and return ``(R, t, s)``; the estimate is then
mapped into the reference frame by :func:`apply_transform`:

* :func:`align_sim3` — Umeyama (1991): with centred points ``x̃, ỹ`` and
  ``Σ = (1/N) Σ ỹ x̃ᵀ = U D Vᵀ``, ``R = U S Vᵀ`` where ``S = diag(1, 1, ±1)``
  carries ``det(U) det(V)`` so that ``R`` is a proper rotation even when the best
  orthogonal matrix would be a reflection; ``s = tr(D S) / σ_x²`` with
  ``σ_x² = (1/N) Σ ‖x̃‖²``; ``t = μ_y − s R μ_x``.
* :func:`align_se3` — the same with ``s = 1``.
* :func:`align_4dof` — only translation and yaw about world ``z``: in VIO the
  direction of gravity is observable, so roll and pitch errors are real errors and
  must not be absorbed by the alignment.  With ``R = R_z(ψ)`` the cost is, up to
  constants, ``−cos ψ Σ (x̃_x ỹ_x + x̃_y ỹ_y) − sin ψ Σ (x̃_x ỹ_y − x̃_y ỹ_x)``;
  it is minimized in closed form by
  ``ψ = atan2(Σ (x̃_x ỹ_y − x̃_y ỹ_x), Σ (x̃_x ỹ_x + x̃_y ỹ_y))`` and then
  ``t = μ_y − R_z(ψ) μ_x``.  The z coordinates only enter through ``t_z``.

Every aligner needs at least 3 points and a configuration that fixes the answer:
SE(3)/Sim(3) reject collinear or coincident points (the rotation about the line
would be arbitrary), 4-DoF rejects points without horizontal spread.
"""

from __future__ import annotations

import numpy as np

from ..lie import so3
from .. import validate as _validate

__all__ = ["align", "align_se3", "align_sim3", "align_4dof", "apply_transform", "same_length"]

# Relative size below which a singular value / horizontal spread counts as zero.
_DEGENERATE = 1e-12


# ---------------------------------------------------------------- input checking
def same_length(a: np.ndarray, b: np.ndarray, name_a: str, name_b: str) -> None:
    """``ValueError`` unless ``a`` and ``b`` have as many rows (estimate and reference)."""
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{name_b} has {b.shape[0]} rows but {name_a} has {a.shape[0]}; "
            "associate the trajectories first (see associate)"
        )


# ------------------------------------------------------------------- alignment
def align(X, Y, mode: str, names=("X", "Y")) -> tuple[np.ndarray, np.ndarray, float]:
    """``(R, t, s)`` of ``mode`` ``"se3"``, ``"sim3"`` or ``"4dof"`` (module docstring) taking
    the points ``X`` onto ``Y`` (both ``(N, 3)``); ``names`` name them in errors."""
    X = _validate.as_float64_array(X, names[0], (None, 3))
    Y = _validate.as_float64_array(Y, names[1], (None, 3))
    same_length(X, Y, names[0], names[1])
    if X.shape[0] < 3:
        raise ValueError(f"{names[0]}: alignment needs at least 3 poses/points, got {X.shape[0]}")
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    Xc, Yc = X - mx, Y - my
    if mode == "4dof":
        R, s = _yaw_rotation(Xc[:, :2], Yc[:, :2], names), 1.0
    else:
        R, s = _umeyama(Xc, Yc, mode == "sim3", names)
    return R, my - s * R @ mx, s


def _umeyama(Xc: np.ndarray, Yc: np.ndarray, with_scale: bool, names) -> tuple[np.ndarray, float]:
    """Rotation and scale of Umeyama's solution for centred points."""
    U, D, Vt = np.linalg.svd(Yc.T @ Xc / Xc.shape[0])
    if D[0] <= 0 or D[1] <= _DEGENERATE * D[0]:
        raise ValueError(
            f"{names[0]}/{names[1]}: the points are collinear or coincident, so the "
            "rotation of the alignment is not determined"
        )
    S = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2] = -1.0  # best orthogonal matrix is a reflection: take the best rotation
    R = (U * S) @ Vt
    s = float(np.sum(D * S) / np.mean(np.sum(Xc * Xc, axis=1))) if with_scale else 1.0
    return R, s


def _yaw_rotation(a: np.ndarray, b: np.ndarray, names) -> np.ndarray:
    """``R_z(ψ)`` of the 4-DoF alignment of centred horizontal coordinates ``a`` onto ``b``."""
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    scale = float(np.sqrt(np.sum(a * a) * np.sum(b * b)))
    if scale == 0.0 or np.hypot(cross, dot) <= _DEGENERATE * scale:
        raise ValueError(
            f"{names[0]}/{names[1]}: the points have no horizontal (x, y) spread, so the "
            "yaw of the alignment is not determined"
        )
    psi = np.arctan2(cross, dot)
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def align_se3(X, Y) -> tuple[np.ndarray, np.ndarray, float]:
    """Rigid alignment ``(R, t, 1.0)`` minimizing ``Σ ‖y_i − (R x_i + t)‖²``.

    ``X`` (estimate) and ``Y`` (reference) are ``(N, 3)`` with ``N ≥ 3``.
    """
    return align(X, Y, "se3")


def align_sim3(X, Y) -> tuple[np.ndarray, np.ndarray, float]:
    """Similarity alignment ``(R, t, s)`` minimizing ``Σ ‖y_i − (s R x_i + t)‖²`` (Umeyama)."""
    return align(X, Y, "sim3")


def align_4dof(X, Y) -> tuple[np.ndarray, np.ndarray, float]:
    """Translation + yaw alignment ``(R_z(ψ), t, 1.0)`` minimizing ``Σ ‖y_i − (R_z(ψ) x_i + t)‖²``.

    Closed form (see the module docstring): with centred points,
    ``ψ = atan2(Σ x̃_x ỹ_y − x̃_y ỹ_x, Σ x̃_x ỹ_x + x̃_y ỹ_y)``, ``t = μ_y − R_z(ψ) μ_x``.
    Roll and pitch are never changed: ``R`` is a rotation about world ``z``.
    Only positions are used, as in rpg_trajectory_evaluation's ``posyaw`` mode.
    """
    return align(X, Y, "4dof")


def apply_transform(poses, R, t, s: float = 1.0) -> np.ndarray:
    """Apply ``x ↦ s R x + t`` to poses ``(N, 7)`` / ``(7,)`` or points ``(N, 3)`` / ``(3,)``.

    For poses the orientation becomes ``q(R) ⊗ q`` (the body frame is carried along;
    scale does not affect orientations).  Returns a new float64 array.
    """
    a = np.asarray(poses, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R must have shape (3, 3), got {R.shape}")
    if t.shape != (3,):
        raise ValueError(f"t must have shape (3,), got {t.shape}")
    _validate.as_float64_array(R, "R")
    _validate.as_float64_array(t, "t")
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"s must be a finite positive scale, got {s}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise ValueError("R must be a rotation matrix (orthonormal, det +1)")
    if a.shape[-1:] not in ((3,), (7,)) or a.ndim not in (1, 2):
        raise ValueError(f"poses must have shape (N, 7), (7,), (N, 3) or (3,), got {a.shape}")
    _validate.as_float64_array(a, "poses")
    out = a.copy()
    out[..., :3] = s * a[..., :3] @ R.T + t
    if a.shape[-1] == 7:
        out[..., 3:] = so3.mul(so3.from_matrix(R), a[..., 3:])
    return out
