"""Trajectory evaluation: ATE and RPE (evo-style semantics).

Evaluation runs on the host, in NumPy and float64; nothing here is traced by JAX.
Poses follow the jaxvio convention: an array ``(N, 7)`` of rows
``[p_x, p_y, p_z, q_w, q_x, q_y, q_z]`` holding ``T_wb`` (body in world), Hamilton
quaternions.  Inputs are copied to float64; quaternions are renormalized (silently
within 1e-4 of unit norm, with a warning up to 1e-3; a row farther from 1 is
rejected), timestamps must be finite and strictly increasing.  The estimate is
aligned to the reference by :mod:`jaxvio.evaluation.alignment` (Umeyama SE(3) /
Sim(3), 4-DoF); timestamps are matched by :mod:`jaxvio.evaluation.association`.

A typical evaluation of an estimate against ground truth::

    i_est, i_ref = associate(t_est, t_ref, max_dt=0.01)   # jaxvio.evaluation.association
    est, ref = est_poses[i_est], ref_poses[i_ref]
    res = ate(est, ref, align="4dof")           # VIO: x, y, z and yaw are free
    print(res.rmse, res.rot_rmse)               # metres, degrees
    rel = rpe(est, ref, delta=10.0, unit="meters")
    print(rel.trans.rmse, rel.drift.mean)       # metres, percent of distance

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

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..lie import so3
from .. import validate as _validate
from .alignment import align as _align_points, apply_transform, same_length
from .association import as_times

__all__ = ["Stats", "AteResult", "RpeResult", "path_length", "ate", "rpe"]

_ALIGN_MODES = ("se3", "sim3", "4dof", "none")
_RPE_UNITS = ("frames", "seconds", "meters")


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
    """Translation (m) and rotation (deg) statistics as attributes (``.rmse``, ``.rot_max``, …) and summary lines."""

    rmse = property(lambda self: self.trans.rmse)
    mean = property(lambda self: self.trans.mean)
    median = property(lambda self: self.trans.median)
    max = property(lambda self: self.trans.max)
    rot_rmse = property(lambda self: self.rot.rmse)
    rot_mean = property(lambda self: self.rot.mean)
    rot_median = property(lambda self: self.rot.median)
    rot_max = property(lambda self: self.rot.max)

    def _summary(self, title: str) -> str:
        return f"{title}\n  trans [m]:   {self.trans.format()}\n  rot   [deg]: {self.rot.format()}"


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
        return self._summary(f"ATE (align={self.align}, s={self.s:.6g})")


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
        out = self._summary(f"RPE (delta={self.delta} {self.unit})")
        if self.drift is not None:
            out += f"\n  drift [%]:   {self.drift.format()}"
        return out


# ---------------------------------------------------------------- input checking
def _as_poses(est_poses, ref_poses) -> tuple[np.ndarray, np.ndarray]:
    """Float64 copies of the poses (N, 7) of estimate and reference, quaternions normalized.

    Trajectory files carry 6-9 digits (EuRoC ground truth is off unit norm by up to
    2e-5), so up to 1e-4 the quaternions are normalized silently, up to 1e-3 with a
    :class:`~jaxvio.validate.QuaternionNormWarning`; beyond that ``ValueError``.
    Both must have as many rows.
    """
    out = []
    for a, name in ((est_poses, "est_poses"), (ref_poses, "ref_poses")):
        a = np.asarray(a)
        if a.ndim != 2 or a.shape[1] != 7:
            raise ValueError(f"{name} must have shape (N, 7) = [p, q_wxyz] rows, got {a.shape}")
        a = _validate.as_float64_array(a, name)
        a[:, 3:] = _validate.unit_quaternions(a[:, 3:], name, atol_warn=1e-4, atol_error=1e-3, stacklevel=4)
        out.append(a)
    same_length(*out, "est_poses", "ref_poses")
    return out[0], out[1]


def path_length(p) -> float:
    """Length of the polyline through positions ``(N, 3)`` (or the positions of poses ``(N, 7)``)."""
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (3, 7):
        raise ValueError(f"p must have shape (N, 3) or (N, 7), got {a.shape}")
    _validate.as_float64_array(a, "p")
    if a.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(a[:, :3], axis=0), axis=1)))


def _alignment(est: np.ndarray, ref: np.ndarray, align: str, n_align: Optional[int]):
    if align not in _ALIGN_MODES:
        raise ValueError(f"align must be one of {_ALIGN_MODES}, got {align!r}")
    if align == "none":
        return np.eye(3), np.zeros(3), 1.0
    n = est.shape[0] if n_align is None else int(n_align)
    if n_align is not None and (n != n_align or not 3 <= n <= est.shape[0]):
        raise ValueError(f"n_align must be an integer in [3, {est.shape[0]}], got {n_align!r}")
    return _align_points(est[:n, :3], ref[:n, :3], align, ("est_poses", "ref_poses"))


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
    est, ref = _as_poses(est_poses, ref_poses)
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
def _first_reaching(key: np.ndarray, i: int, delta: float) -> int:
    """The first ``j`` with ``key[j] − key[i] ≥ delta`` (``key.size`` if none)."""
    j = int(np.searchsorted(key, key[i] + delta, side="left"))
    # guard against round-off: key[j] must really reach key[i] + delta
    while j < key.size and key[j] - key[i] < delta:
        j += 1
    return j


def _chain_pairs(key: np.ndarray, delta: float) -> list[tuple[int, int]]:
    """Non-overlapping pairs: start at 0, next index = first with key − key[last] ≥ delta."""
    pairs = []
    i = 0
    while (j := _first_reaching(key, i, delta)) < key.size:
        pairs.append((i, j))
        i = j
    return pairs


def _all_pairs(key: np.ndarray, delta: float) -> list[tuple[int, int]]:
    """Every start index i, paired with the first j with key[j] − key[i] ≥ delta."""
    pairs = []
    for i in range(key.size - 1):
        if (j := _first_reaching(key, i, delta)) >= key.size:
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
    est, ref = _as_poses(est_poses, ref_poses)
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
        key = as_times(t, "t", n)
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
