"""Trajectory evaluation: association, alignment, ATE and RPE (evo-style semantics).

Evaluation runs on the host, in NumPy and float64; nothing here is traced by JAX.
Poses follow the jaxvio convention: an array ``(N, 7)`` of rows
``[p_x, p_y, p_z, q_w, q_x, q_y, q_z]`` holding ``T_wb`` (body in world), Hamilton
quaternions.  Inputs are copied to float64; quaternions are renormalized (silently
within 1e-4 of unit norm, with a warning up to 1e-3; a row farther from 1 is
rejected), timestamps must be finite and strictly increasing.

A typical evaluation of an estimate against ground truth::

    i_est, i_ref = associate(t_est, t_ref, max_dt=0.01)
    est, ref = est_poses[i_est], ref_poses[i_ref]
    res = ate(est, ref, align="4dof")           # VIO: x, y, z and yaw are free
    print(res.rmse, res.rot_rmse)               # metres, degrees
    rel = rpe(est, ref, delta=10.0, unit="meters")
    print(rel.trans.rmse, rel.drift.mean)       # metres, percent of distance

Alignment
---------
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

Errors
------
* ATE (:func:`ate`): per pose ``‖p_ref − p̂_est‖`` (m) and the angle of
  ``R_refᵀ R̂_est`` (deg), where ``^`` marks the aligned estimate.
* RPE (:func:`rpe`): for pose pairs ``(i, j)``,
  ``E = (T_ref,i⁻¹ T_ref,j)⁻¹ (T_est,i⁻¹ T_est,j)``; its translation norm (m) and
  rotation angle (deg).  Pairs are chosen as in evo (see :func:`rpe`), distances
  and times always measured on the reference.

Statistics are those evo prints: rmse, mean, median, std (population), min, max.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..lie import so3
from .. import validate as _validate

__all__ = [
    "Stats",
    "AteResult",
    "RpeResult",
    "associate",
    "align_se3",
    "align_sim3",
    "align_4dof",
    "apply_transform",
    "path_length",
    "ate",
    "rpe",
]

_ALIGN_MODES = ("se3", "sim3", "4dof", "none")
_RPE_UNITS = ("frames", "seconds", "meters")
# Relative size below which a singular value / horizontal spread counts as zero.
_DEGENERATE = 1e-12


# --------------------------------------------------------------------------- stats
@dataclass(frozen=True)
class Stats:
    """Summary statistics of a set of non-negative errors."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    n: int

    @classmethod
    def of(cls, e: np.ndarray) -> "Stats":
        e = np.asarray(e, dtype=np.float64)
        return cls(
            rmse=float(np.sqrt(np.mean(e * e))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            n=int(e.size),
        )

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("rmse", "mean", "median", "std", "min", "max", "n")}

    def format(self, unit: str = "") -> str:
        u = f" {unit}" if unit else ""
        return (
            f"rmse {self.rmse:.6g}{u}  mean {self.mean:.6g}  median {self.median:.6g}  "
            f"std {self.std:.6g}  min {self.min:.6g}  max {self.max:.6g}  (n={self.n})"
        )


class _Shortcuts:
    """Translation (m) and rotation (deg) statistics as attributes: ``.rmse``, ``.rot_max``, …"""

    rmse = property(lambda self: self.trans.rmse)
    mean = property(lambda self: self.trans.mean)
    median = property(lambda self: self.trans.median)
    max = property(lambda self: self.trans.max)
    rot_rmse = property(lambda self: self.rot.rmse)
    rot_mean = property(lambda self: self.rot.mean)
    rot_median = property(lambda self: self.rot.median)
    rot_max = property(lambda self: self.rot.max)


@dataclass(frozen=True)
class AteResult(_Shortcuts):
    """Absolute trajectory error after alignment.

    ``trans`` holds the translation-error statistics (m), ``rot`` the rotation-error
    statistics (deg); ``rmse``, ``mean``, ``median``, ``max`` are shortcuts for
    ``trans`` and ``rot_rmse`` ... ``rot_max`` for ``rot``.  The alignment that was
    applied to the estimate is ``p ↦ s R p + t``, ``R_wb ↦ R R_wb``.
    """

    trans: Stats
    rot: Stats
    trans_errors: np.ndarray = field(repr=False)
    rot_errors: np.ndarray = field(repr=False)
    R: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    s: float = 1.0
    align: str = "se3"
    aligned: np.ndarray = field(default=None, repr=False)  # estimate after alignment (N, 7)

    def summary(self) -> str:
        return (
            f"ATE (align={self.align}, s={self.s:.6g})\n"
            f"  trans [m]:   {self.trans.format()}\n"
            f"  rot   [deg]: {self.rot.format()}"
        )


@dataclass(frozen=True)
class RpeResult(_Shortcuts):
    """Relative pose error over pose pairs ``pairs`` (M, 2).

    ``trans`` (m) and ``rot`` (deg) are statistics of the per-pair errors;
    ``drift`` (percent of the reference distance travelled between ``i`` and ``j``)
    is given when ``unit == "meters"``, else ``None``.
    """

    trans: Stats
    rot: Stats
    drift: Optional[Stats]
    pairs: np.ndarray = field(repr=False)
    trans_errors: np.ndarray = field(repr=False)
    rot_errors: np.ndarray = field(repr=False)
    delta: float = 1
    unit: str = "frames"
    s: float = 1.0

    def summary(self) -> str:
        out = (
            f"RPE (delta={self.delta} {self.unit})\n"
            f"  trans [m]:   {self.trans.format()}\n"
            f"  rot   [deg]: {self.rot.format()}"
        )
        if self.drift is not None:
            out += f"\n  drift [%]:   {self.drift.format()}"
        return out


# ---------------------------------------------------------------- input checking
def _finite(a: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")


def _as_points(a, name: str) -> np.ndarray:
    return _validate.as_float64_array(a, name, (None, 3))


def _as_poses(a, name: str) -> np.ndarray:
    """A float64 copy of poses (N, 7) with the quaternions normalized.

    Trajectory files carry 6-9 digits (EuRoC ground truth is off unit norm by up to
    2e-5), so up to 1e-4 the quaternions are normalized silently, up to 1e-3 with a
    :class:`~jaxvio.validate.QuaternionNormWarning`; beyond that ``ValueError``.
    """
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] != 7:
        raise ValueError(f"{name} must have shape (N, 7) = [p, q_wxyz] rows, got {a.shape}")
    out = _validate.as_float64_array(a, name)
    out[:, 3:] = _validate.unit_quaternions(out[:, 3:], name, atol_warn=1e-4, atol_error=1e-3, stacklevel=4)
    return out


def _as_times(t, name: str, n: Optional[int] = None) -> np.ndarray:
    t = np.asarray(t)
    if t.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {t.shape}")
    if n is not None and t.shape[0] != n:
        raise ValueError(f"{name} has {t.shape[0]} entries, expected {n} (one per pose)")
    return _validate.monotonic(t, name)


def _same_length(a: np.ndarray, b: np.ndarray, name_a: str, name_b: str) -> None:
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{name_b} has {b.shape[0]} rows but {name_a} has {a.shape[0]}; "
            "associate the trajectories first (see associate)"
        )


def _enough(n: int, name: str) -> None:
    if n < 3:
        raise ValueError(f"{name}: alignment needs at least 3 poses/points, got {n}")


# ----------------------------------------------------------------- association
def associate(t_est, t_ref, max_dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Match estimate and reference timestamps.

    Returns ``(i_est, i_ref)``, two integer arrays of equal length such that
    ``t_est[i_est[k]]`` and ``t_ref[i_ref[k]]`` are matched (``|Δt| ≤ max_dt``), so
    ``est_poses[i_est]`` and ``ref_poses[i_ref]`` are ready for :func:`ate`/:func:`rpe`.

    Both inputs must be strictly increasing.  Candidates are each stamp's nearest
    neighbour in the other sequence; they are accepted greedily by increasing
    ``|Δt|`` (ties: earlier estimate first) as long as every index is used at most
    once and the matching stays monotone (``i_est`` and ``i_ref`` both strictly
    increasing).  For sequences at different rates this pairs each stamp of the
    slower one with its closest stamp of the faster one.
    """
    te = _as_times(t_est, "t_est")
    tr = _as_times(t_ref, "t_ref")
    max_dt = float(max_dt)
    if not np.isfinite(max_dt) or max_dt < 0:
        raise ValueError(f"max_dt must be a finite non-negative number, got {max_dt}")
    if te.size == 0 or tr.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)

    def nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        # index into sorted b of the nearest neighbour of each a (ties → earlier b)
        if b.size == 1:
            return np.zeros(a.size, dtype=np.int64)
        k = np.clip(np.searchsorted(b, a), 1, b.size - 1)
        return np.where(np.abs(a - b[k - 1]) <= np.abs(b[k] - a), k - 1, k)

    j_of_i = nearest(te, tr)
    i_of_j = nearest(tr, te)
    cand = set(zip(range(te.size), j_of_i.tolist()))
    cand.update(zip(i_of_j.tolist(), range(tr.size)))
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


# ------------------------------------------------------------------- alignment
def _umeyama(X, Y, with_scale: bool, names=("X", "Y")) -> tuple[np.ndarray, np.ndarray, float]:
    X = _as_points(X, names[0])
    Y = _as_points(Y, names[1])
    _same_length(X, Y, names[0], names[1])
    _enough(X.shape[0], names[0])
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    Xc, Yc = X - mx, Y - my
    n = X.shape[0]
    sigma = Yc.T @ Xc / n
    U, D, Vt = np.linalg.svd(sigma)
    if D[0] <= 0 or D[1] <= _DEGENERATE * D[0]:
        raise ValueError(
            f"{names[0]}/{names[1]}: the points are collinear or coincident, so the "
            "rotation of the alignment is not determined"
        )
    S = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2] = -1.0  # best orthogonal matrix is a reflection: take the best rotation
    R = (U * S) @ Vt
    if with_scale:
        var_x = np.mean(np.sum(Xc * Xc, axis=1))
        s = float(np.sum(D * S) / var_x)
    else:
        s = 1.0
    t = my - s * R @ mx
    return R, t, s


def align_se3(X, Y) -> tuple[np.ndarray, np.ndarray, float]:
    """Rigid alignment ``(R, t, 1.0)`` minimizing ``Σ ‖y_i − (R x_i + t)‖²``.

    ``X`` (estimate) and ``Y`` (reference) are ``(N, 3)`` with ``N ≥ 3``.
    """
    return _umeyama(X, Y, with_scale=False)


def align_sim3(X, Y) -> tuple[np.ndarray, np.ndarray, float]:
    """Similarity alignment ``(R, t, s)`` minimizing ``Σ ‖y_i − (s R x_i + t)‖²`` (Umeyama)."""
    return _umeyama(X, Y, with_scale=True)


def _yaw_matrix(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def align_4dof(X, Y) -> tuple[np.ndarray, np.ndarray, float]:
    """Translation + yaw alignment ``(R_z(ψ), t, 1.0)`` minimizing ``Σ ‖y_i − (R_z(ψ) x_i + t)‖²``.

    Closed form (see the module docstring): with centred points,
    ``ψ = atan2(Σ x̃_x ỹ_y − x̃_y ỹ_x, Σ x̃_x ỹ_x + x̃_y ỹ_y)``, ``t = μ_y − R_z(ψ) μ_x``.
    Roll and pitch are never changed: ``R`` is a rotation about world ``z``.
    Only positions are used, as in rpg_trajectory_evaluation's ``posyaw`` mode.
    """
    return _align_4dof(X, Y, ("X", "Y"))


def _align_4dof(X, Y, names) -> tuple[np.ndarray, np.ndarray, float]:
    X = _as_points(X, names[0])
    Y = _as_points(Y, names[1])
    _same_length(X, Y, names[0], names[1])
    _enough(X.shape[0], names[0])
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    a, b = X[:, :2] - mx[:2], Y[:, :2] - my[:2]
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    scale = float(np.sqrt(np.sum(a * a) * np.sum(b * b)))
    if scale == 0.0 or np.hypot(cross, dot) <= _DEGENERATE * scale:
        raise ValueError(
            f"{names[0]}/{names[1]}: the points have no horizontal (x, y) spread, so the "
            "yaw of the alignment is not determined"
        )
    R = _yaw_matrix(np.arctan2(cross, dot))
    t = my - R @ mx
    return R, t, 1.0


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
    _finite(R, "R")
    _finite(t, "t")
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"s must be a finite positive scale, got {s}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise ValueError("R must be a rotation matrix (orthonormal, det +1)")
    if a.shape[-1:] not in ((3,), (7,)) or a.ndim not in (1, 2):
        raise ValueError(f"poses must have shape (N, 7), (7,), (N, 3) or (3,), got {a.shape}")
    _finite(a, "poses")
    out = a.copy()
    out[..., :3] = s * a[..., :3] @ R.T + t
    if a.shape[-1] == 7:
        out[..., 3:] = so3.mul(so3.from_matrix(R), a[..., 3:])
    return out


def path_length(p) -> float:
    """Length of the polyline through positions ``(N, 3)`` (or the positions of poses ``(N, 7)``)."""
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (3, 7):
        raise ValueError(f"p must have shape (N, 3) or (N, 7), got {a.shape}")
    _finite(a, "p")
    if a.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(a[:, :3], axis=0), axis=1)))


def _alignment(est: np.ndarray, ref: np.ndarray, align: str, n_align: Optional[int]):
    if align not in _ALIGN_MODES:
        raise ValueError(f"align must be one of {_ALIGN_MODES}, got {align!r}")
    if align == "none":
        return np.eye(3), np.zeros(3), 1.0
    if n_align is None:
        n = est.shape[0]
        _enough(n, "est_poses")
    else:
        n = int(n_align)
        if n != n_align or not 3 <= n <= est.shape[0]:
            raise ValueError(f"n_align must be an integer in [3, {est.shape[0]}], got {n_align!r}")
    X, Y = est[:n, :3], ref[:n, :3]
    names = ("est_poses", "ref_poses")
    if align == "4dof":
        return _align_4dof(X, Y, names)
    return _umeyama(X, Y, with_scale=(align == "sim3"), names=names)


# ------------------------------------------------------------------------- ATE
def ate(est_poses, ref_poses, align: str = "se3", n_align: Optional[int] = None) -> AteResult:
    """Absolute trajectory error of ``est_poses`` against ``ref_poses`` (both ``(N, 7)``, associated).

    ``align``: ``"se3"`` (rigid), ``"sim3"`` (rigid + scale, for monocular VO),
    ``"4dof"`` (translation + yaw, the gauge freedom of VIO) or ``"none"``.  The
    alignment is estimated from positions — from the first ``n_align`` poses when
    given (evo's ``--n_to_align``), else from all — and applied to every pose.

    Per pose: translation error ``‖p_ref − p̂_est‖`` (m) and rotation error
    ``∠(R_refᵀ R̂_est)`` (deg).
    """
    est = _as_poses(est_poses, "est_poses")
    ref = _as_poses(ref_poses, "ref_poses")
    _same_length(est, ref, "est_poses", "ref_poses")
    if est.shape[0] == 0:
        raise ValueError("est_poses is empty")
    R, t, s = _alignment(est, ref, align, n_align)
    aligned = apply_transform(est, R, t, s)
    e_t = np.linalg.norm(ref[:, :3] - aligned[:, :3], axis=1)
    e_r = np.degrees(so3.angle(so3.mul(so3.conj(ref[:, 3:]), aligned[:, 3:])))
    return AteResult(
        trans=Stats.of(e_t),
        rot=Stats.of(e_r),
        trans_errors=e_t,
        rot_errors=e_r,
        R=R,
        t=t,
        s=float(s),
        align=align,
        aligned=aligned,
    )


# ------------------------------------------------------------------------- RPE
def _chain_pairs(key: np.ndarray, delta: float) -> list[tuple[int, int]]:
    """Non-overlapping pairs: start at 0, next index = first with key − key[last] ≥ delta."""
    pairs = []
    i = 0
    n = key.size
    while True:
        j = int(np.searchsorted(key, key[i] + delta, side="left"))
        # guard against round-off: key[j] must really reach key[i] + delta
        while j < n and key[j] - key[i] < delta:
            j += 1
        if j >= n:
            return pairs
        pairs.append((i, j))
        i = j


def _all_pairs(key: np.ndarray, delta: float) -> list[tuple[int, int]]:
    """Every start index i, paired with the first j with key[j] − key[i] ≥ delta."""
    pairs = []
    n = key.size
    for i in range(n - 1):
        j = int(np.searchsorted(key, key[i] + delta, side="left"))
        while j < n and key[j] - key[i] < delta:
            j += 1
        if j >= n:
            break
        pairs.append((i, j))
    return pairs


def rpe(
    est_poses,
    ref_poses,
    delta: float = 1,
    unit: str = "frames",
    t=None,
    all_pairs: bool = False,
    align: str = "none",
) -> RpeResult:
    """Relative pose error over pose pairs ``(i, j)`` separated by ``delta`` (evo's RPE).

    For each pair, ``E = (T_ref,i⁻¹ T_ref,j)⁻¹ (T_est,i⁻¹ T_est,j)``; the translation
    error is ``‖trans(E)‖`` (m) and the rotation error ``∠E`` (deg).

    ``unit``:

    * ``"frames"`` — ``j = i + delta`` (``delta`` a positive integer);
    * ``"seconds"`` — ``j`` is the first pose with ``t[j] − t[i] ≥ delta``
      (``t`` (N,) is required);
    * ``"meters"`` — ``j`` is the first pose whose reference path length from ``i``
      reaches ``delta`` (evo's delta by path length).  Also reports ``drift``: the
      translation error as a percentage of the reference distance actually
      travelled from ``i`` to ``j``.

    With ``all_pairs=False`` (evo's default) the pairs are chained without overlap,
    ``(0, j₁), (j₁, j₂), ...``; with ``all_pairs=True`` every pose starts a pair.

    ``align`` (default ``"none"``) aligns the estimate first, as in :func:`ate`.
    Rigid world alignments (``"se3"``, ``"4dof"``) cancel out of ``E``; only the
    scale of ``"sim3"`` changes the result.
    """
    est = _as_poses(est_poses, "est_poses")
    ref = _as_poses(ref_poses, "ref_poses")
    _same_length(est, ref, "est_poses", "ref_poses")
    n = est.shape[0]
    if n < 2:
        raise ValueError(f"est_poses: RPE needs at least 2 poses, got {n}")
    if unit not in _RPE_UNITS:
        raise ValueError(f"unit must be one of {_RPE_UNITS}, got {unit!r}")
    try:
        delta_f = float(delta)
    except (TypeError, ValueError):
        raise ValueError(f"delta must be a positive number, got {delta!r}") from None
    if not np.isfinite(delta_f) or delta_f <= 0:
        raise ValueError(f"delta must be a positive number, got {delta!r}")

    if unit == "frames":
        if delta_f != int(delta_f):
            raise ValueError(f"delta must be a positive integer for unit='frames', got {delta!r}")
        key = np.arange(n, dtype=np.float64)
    elif unit == "seconds":
        if t is None:
            raise ValueError("t: timestamps (N,) are required for unit='seconds'")
        key = _as_times(t, "t", n)
    else:
        steps = np.linalg.norm(np.diff(ref[:, :3], axis=0), axis=1)
        key = np.concatenate([[0.0], np.cumsum(steps)])

    pairs = _all_pairs(key, delta_f) if all_pairs else _chain_pairs(key, delta_f)
    if not pairs:
        raise ValueError(f"delta: no pose pairs are {delta} {unit} apart in this trajectory")
    pairs = np.asarray(pairs, dtype=np.int64)

    R, tt, s = _alignment(est, ref, align, None)
    est = apply_transform(est, R, tt, s)

    i, j = pairs[:, 0], pairs[:, 1]

    def relative(T):
        qi_c = so3.conj(T[i, 3:])  # T_i⁻¹ T_j = [R_iᵀ (p_j − p_i), q_i* ⊗ q_j]
        return so3.rotate(qi_c, T[j, :3] - T[i, :3]), so3.mul(qi_c, T[j, 3:])

    p_r, q_r = relative(ref)
    p_e, q_e = relative(est)
    q_rc = so3.conj(q_r)
    p_err = so3.rotate(q_rc, p_e - p_r)
    q_err = so3.mul(q_rc, q_e)
    e_t = np.linalg.norm(p_err, axis=1)
    e_r = np.degrees(so3.angle(q_err))

    drift = None
    if unit == "meters":
        dist = key[j] - key[i]
        drift = Stats.of(100.0 * e_t / dist)
    return RpeResult(
        trans=Stats.of(e_t),
        rot=Stats.of(e_r),
        drift=drift,
        pairs=pairs,
        trans_errors=e_t,
        rot_errors=e_r,
        delta=delta,
        unit=unit,
        s=float(s),
    )
