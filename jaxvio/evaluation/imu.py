"""How well does the IMU factor explain real data?  EuRoC IMU against EuRoC ground truth.

:func:`evaluate_segment` cuts a real IMU stream (``jaxvio.datasets.euroc.read_imu``)
into segments between ground-truth states picked every ``1/rate_hz`` seconds
(``read_groundtruth``: p, q, v, b_a, b_g), preintegrates each segment with
:func:`jaxvio.imu.preintegrate` at the ground-truth biases of its first state, and
evaluates the IMU factor :func:`jaxvio.factors.imu.residual` between the two ground-truth
states.  If the ground truth were the truth and the noise model were right, the
whitened squared residual ``χ² = rᵀ Σ⁻¹ r`` would follow a chi-square distribution
with 15 degrees of freedom (mean 15, 95 % below 24.996).  How a segment's samples are
built from the IMU stream (``ends="interpolate"`` or ``"snap"``) is described in
:mod:`jaxvio.evaluation.imu_segments`.

Statistics
----------
Per segment: the residual ``r`` (15,) = ``[r_p, r_q, r_v, r_ba, r_bg]``, the
predicted standard deviations ``sqrt(diag Σ)``, and four chi-square values, all
with the covariance of the preintegration:

* ``chi2``: all 15 dims;
* ``chi2_9``: the 9 dims ``[r_p, r_q, r_v]`` with their marginal covariance
  ``Σ[:9, :9]``.  This is the honest test of the white-noise model over short
  segments: the bias rows compare two ground-truth biases whose difference depends
  only on how smooth the ground-truth estimator made them (in ASL's V1_02 estimate
  they change by at most 4e-6 m/s² and 1e-6 rad/s per 25 ms, far below the
  random-walk prediction, so they add almost nothing and ``chi2 ≈ chi2_9``);
* ``chi2_rot`` (3 dims, ``r_q``: mostly the gyroscope) and ``chi2_pv``
  (6 dims, ``[r_p, r_v]``: mostly the accelerometer) with their marginals.

:meth:`SegmentEvaluation.summary` gives median, mean, 95th percentile, the fraction
below the 95 % chi-square quantile, the expected mean (the dof) and the **noise
inflation factor** ``k``: every term of ``Σ`` is proportional to a noise variance
(the propagation starts from ``Σ = 0``), so multiplying all four densities by ``k``
multiplies ``Σ`` by ``k²`` and every ``χ²`` by ``1/k²``, exactly.  The factor that
makes the mean equal the dof is ``k = sqrt(mean χ² / dof)``; a robust variant uses
the median, ``k = sqrt(median χ² / median of χ²(dof))``.

What to expect on EuRoC
-----------------------
The ground truth is not the truth: ASL's ``state_groundtruth_estimate0`` is a
smoothed batch estimate over Vicon poses and this same IMU, and the
``sensor.yaml`` densities describe the ADIS16448's own white noise and bias drift
(values of the kind measured on a sensor at rest), not the rotor vibration of a
flying MAV.  The measured ``χ²`` is far
above the dof; the inflation factor quantifies by how much the densities would have
to grow for this factor to be consistent with that ground truth.  Measured with the
``sensor.yaml`` densities, 0.1 s segments (``scripts/bench_imu.py`` prints the full
tables):

=====================================  ===========  =========  ==============
data                                    median χ²₁₅  mean χ²₉   k (mean χ²₉=9)
=====================================  ===========  =========  ==============
V1_02 shipped slice, 10 s (89 seg.)          132.1      195.4            4.66
V1_02 segment, 40 s (389 seg.)               190.3      237.6            5.14
V1_01_easy, RPNG ground truth (1447)          98.6      101.4            3.36
=====================================  ===========  =========  ==============

Standing on the ground with the rotors running, the gyroscope part is nearly
consistent (mean χ²_rot 5.7 for 3 dims on V1_02) while the accelerometer part is
not (mean χ²_pv 152 for 6 dims): rotor vibration is real motion of the sensor that
the smoothed ground truth does not contain.  Raw medians on the shipped slice:
|r_p| 0.34 mm, |r_q| 0.19 mrad, |r_v| 5.1 mm/s per 0.1 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular

from .. import imu as _imu
from ..factors import imu as _imu_factor
from ..factors.state_layout import R_MOTION, R_P, R_Q, R_V, SB_BA, SB_BG
from .imu_segments import segment_samples, select_states

__all__ = [
    "CHI2_95",
    "SegmentEvaluation",
    "evaluate_segment",
    "chi2_summary",
    "default_noise",
    "load_shipped",
    "format_summary",
]

#: 95 % quantiles of the chi-square distribution for the dims used here.
CHI2_95 = {3: 7.814727903251179, 6: 12.591587243743977, 9: 16.918977604620448, 15: 24.995790139728616}
#: Medians of the chi-square distribution for the same dims.
CHI2_MEDIAN = {3: 2.3659738843753377, 6: 5.348120627447118, 9: 8.342832692252955, 15: 14.338859510956645}

_IDX_PV = np.r_[R_P, R_V]  # [r_p, r_v]
#: The per-segment statistics of :class:`SegmentEvaluation`, in the order :func:`_factor_stats` returns them.
_STATS = ("residual", "sigma", "chi2", "chi2_9", "chi2_rot", "chi2_pv")
#: Its per-segment arrays.
_ARRAYS = ("t_i", "t_j", "gt_index_i", "gt_index_j", "n_samples", "end_offset", "speed") + _STATS


def default_noise() -> "_imu.ImuNoise":
    """The ADIS16448 densities of the shipped ``sensors/imu0_sensor.yaml`` (continuous)."""
    from ..datasets import euroc

    return euroc.read_sensor_yaml(euroc.shipped("sensors", "imu0_sensor.yaml")).imu_noise()


def load_shipped(sequence: str = "V1_02_segment"):
    """``(imu, gt)`` of the EuRoC slice shipped with jaxvio, on the IMU's time base."""
    from ..datasets import euroc

    imu = euroc.read_imu(euroc.shipped(sequence, "imu0.csv"))
    gt = euroc.read_groundtruth(euroc.shipped(sequence, "gt0.csv"), t0_ns=imu.t0_ns)
    return imu, gt


def chi2_summary(chi2, dof: int) -> dict:
    """Median, mean, 95th percentile, fraction below the 95 % quantile, inflation factors."""
    c = np.asarray(chi2, dtype=np.float64)
    q95 = CHI2_95.get(dof)
    med_ref = CHI2_MEDIAN.get(dof)
    if q95 is None:
        from scipy.stats import chi2 as _chi2

        q95, med_ref = float(_chi2.ppf(0.95, dof)), float(_chi2.ppf(0.5, dof))
    stats = (np.median(c), np.mean(c), np.percentile(c, 95), np.mean(c < q95)) if c.size else (math.nan,) * 4
    median, mean, p95, frac = (float(x) for x in stats)
    return {
        "dof": int(dof),
        "n": int(c.size),
        "median": median,
        "mean": mean,
        "p95": p95,
        "frac_below_q95": frac,
        "q95": float(q95),
        "expected_mean": float(dof),
        "expected_median": float(med_ref),
        "inflation_mean": math.sqrt(mean / dof),  # nan without segments
        "inflation_median": math.sqrt(median / med_ref),
    }


@dataclass(frozen=True)
class SegmentEvaluation:
    """Per-factor results of :func:`evaluate_segment` (N segments; numpy arrays).

    ``t_i``, ``t_j`` (N,) segment times [s] on the IMU's time base
    (``imu.t0_ns``); ``gt_index_i``, ``gt_index_j`` (N,) ground-truth rows;
    ``n_samples`` (N,) samples per segment (K+1); ``end_offset`` (N,) largest
    distance [s] between a segment end and the ground-truth time (0 for
    ``ends="interpolate"``); ``speed`` (N,) ground-truth ``|v_i|`` [m/s];
    ``residual`` (N, 15); ``sigma`` (N, 15) ``sqrt(diag Σ)``; ``chi2`` (15 dims),
    ``chi2_9``, ``chi2_rot`` (3), ``chi2_pv`` (6), each (N,).
    """

    t_i: np.ndarray
    t_j: np.ndarray
    gt_index_i: np.ndarray
    gt_index_j: np.ndarray
    n_samples: np.ndarray
    end_offset: np.ndarray
    speed: np.ndarray
    residual: np.ndarray
    sigma: np.ndarray
    chi2: np.ndarray
    chi2_9: np.ndarray
    chi2_rot: np.ndarray
    chi2_pv: np.ndarray
    noise: "_imu.ImuNoise" = field(repr=False, default=None)
    rate_hz: float = 10.0
    ends: str = "interpolate"

    def __len__(self) -> int:
        return int(self.t_i.shape[0])

    @property
    def r_p_norm(self) -> np.ndarray:
        """``|r_p|`` [m] per segment."""
        return np.linalg.norm(self.residual[:, R_P], axis=1)

    @property
    def r_q_norm(self) -> np.ndarray:
        """``|r_q|`` [rad] per segment (``r_q = 2 vec(·)``, i.e. the rotation angle for small errors)."""
        return np.linalg.norm(self.residual[:, R_Q], axis=1)

    @property
    def r_v_norm(self) -> np.ndarray:
        """``|r_v|`` [m/s] per segment."""
        return np.linalg.norm(self.residual[:, R_V], axis=1)

    def select(self, mask) -> "SegmentEvaluation":
        """The segments where ``mask`` (N,) is true (e.g. ``ev.speed > 0.1``)."""
        m = np.asarray(mask, dtype=bool)
        return replace(self, **{f: getattr(self, f)[m] for f in _ARRAYS})

    def summary(self) -> dict:
        """Chi-square summaries (:func:`chi2_summary`) and median raw residual norms.

        Keys ``"chi2_15"``, ``"chi2_9"``, ``"chi2_rot"``, ``"chi2_pv"`` (dicts) and
        ``"median_r_p"`` [m], ``"median_r_q"`` [rad], ``"median_r_v"`` [m/s],
        ``"n"``, ``"duration"`` (median segment length [s]).
        """
        def median(x):
            return float(np.median(x)) if len(self) else math.nan

        return {
            "n": len(self),
            "duration": median(self.t_j - self.t_i),
            "chi2_15": chi2_summary(self.chi2, 15),
            "chi2_9": chi2_summary(self.chi2_9, 9),
            "chi2_rot": chi2_summary(self.chi2_rot, 3),
            "chi2_pv": chi2_summary(self.chi2_pv, 6),
            "median_r_p": median(self.r_p_norm),
            "median_r_q": median(self.r_q_norm),
            "median_r_v": median(self.r_v_norm),
        }

    def inflation_factor(self, dims: str = "9", statistic: str = "mean") -> float:
        """Factor ``k`` on all four noise densities that brings the chi-square ``statistic``
        (``"mean"`` or ``"median"``) of ``dims`` (``"15"``, ``"9"``, ``"rot"``, ``"pv"``)
        to its expected value (module docstring)."""
        key = {"15": "chi2_15", "9": "chi2_9", "rot": "chi2_rot", "pv": "chi2_pv"}[str(dims)]
        if statistic not in ("mean", "median"):
            raise ValueError(f"statistic must be 'mean' or 'median', got {statistic!r}")
        return self.summary()[key][f"inflation_{statistic}"]


# --------------------------------------------------------------------------------------
# the batched factor evaluation


def _factor_stats(t, acc, gyr, pose_i, sb_i, pose_j, sb_j, noise, gravity):
    pre = _imu.preintegrate(t, acc, gyr, sb_i[SB_BA], sb_i[SB_BG], noise, keep_samples=False, max_gap=math.inf)
    r = _imu_factor.residual(pose_i, sb_i, pose_j, sb_j, pre, gravity)
    S = 0.5 * (pre.covariance + pre.covariance.T)
    L = jnp.linalg.cholesky(S)
    z = solve_triangular(L, r, lower=True)
    # the leading block of chol(Σ) is chol of the leading block: z[R_MOTION] (the first 9)
    # whitens [r_p, r_q, r_v] with the marginal Σ[:9, :9]
    c15 = jnp.sum(z * z)
    c9 = jnp.sum(z[R_MOTION] ** 2)

    def marginal(idx):
        Ls = jnp.linalg.cholesky(S[jnp.ix_(idx, idx)])
        zs = solve_triangular(Ls, r[idx], lower=True)
        return jnp.sum(zs * zs)

    return r, jnp.sqrt(jnp.diag(S)), c15, c9, marginal(np.r_[R_Q]), marginal(_IDX_PV)


_batched_stats = jax.jit(jax.vmap(_factor_stats, in_axes=(0, 0, 0, 0, 0, 0, 0, None, None)))


def evaluate_segment(
    imu,
    gt,
    noise: Optional["_imu.ImuNoise"] = None,
    *,
    rate_hz: float = 10.0,
    ends: str = "interpolate",
    snap_tol: float = 1e-6,
    gravity=None,
    t_range: Optional[tuple] = None,
) -> SegmentEvaluation:
    """Evaluate the IMU factor between consecutive ground-truth states of a real sequence.

    Args:
      imu: :class:`jaxvio.datasets.euroc.ImuData` (``read_imu``).
      gt: :class:`jaxvio.datasets.euroc.GroundTruth` with velocity and biases
        (a 17-column ``read_groundtruth`` file).  IMU and ground truth are aligned
        on their integer-nanosecond stamps, whatever ``t0_ns`` each was read with.
      noise: :class:`jaxvio.imu.ImuNoise`; default :func:`default_noise` (the
        shipped EuRoC ``imu0_sensor.yaml`` densities).
      rate_hz: states are the ground-truth rows nearest to a grid of period
        ``1/rate_hz`` starting at the first ground-truth row inside the IMU's span
        (rows farther than half a ground-truth period from the grid are skipped,
        and so are segments longer than 1.5 periods, i.e. across gaps).
      ends: ``"interpolate"`` or ``"snap"`` (:mod:`jaxvio.evaluation.imu_segments`).
      snap_tol: [s] an IMU sample this close to a segment end is used as the end sample.
      gravity: ``g_w`` (3,), default ``jaxvio.imu.G_W`` = ``[0, 0, 9.81]``.
      t_range: optional ``(t_lo, t_hi)`` [s, IMU time base] restricting the states.

    Each segment is preintegrated at the ground-truth biases of its first state
    (``b_a``, ``b_g`` of state ``i``), so the residual needs no bias correction.

    Returns:
      :class:`SegmentEvaluation`.
    """
    if ends not in ("interpolate", "snap"):
        raise ValueError(f"ends must be 'interpolate' or 'snap', got {ends!r}")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be positive and finite, got {rate_hz!r}")
    if getattr(gt, "v", None) is None or getattr(gt, "bias_acc", None) is None:
        raise ValueError("gt needs velocity and biases (a 17-column ground-truth file)")
    noise = default_noise() if noise is None else noise
    g = np.asarray(_imu.G_W if gravity is None else gravity, dtype=np.float64).reshape(3)

    t0 = np.int64(imu.timestamps_ns[0])
    t_imu = (np.asarray(imu.timestamps_ns, dtype=np.int64) - t0).astype(np.float64) / 1e9
    t_gt = (np.asarray(gt.timestamps_ns, dtype=np.int64) - t0).astype(np.float64) / 1e9
    acc = np.asarray(imu.acc, dtype=np.float64)
    gyr = np.asarray(imu.gyro, dtype=np.float64)
    lo, hi = t_imu[0], t_imu[-1]
    if t_range is not None:
        lo, hi = max(lo, float(t_range[0])), min(hi, float(t_range[1]))
    rows = select_states(t_gt, lo, hi, float(rate_hz))
    pairs = [(a, b) for a, b in zip(rows[:-1], rows[1:]) if t_gt[b] - t_gt[a] <= 1.5 / rate_hz]

    poses = np.asarray(gt.poses, dtype=np.float64)
    sbs = np.asarray(gt.speed_bias, dtype=np.float64)
    segs = [(a, b) + segment_samples(t_imu, acc, gyr, t_gt[a], t_gt[b], ends, snap_tol) for a, b in pairs]

    n = len(segs)
    out = {key: np.zeros((n, 15) if key in ("residual", "sigma") else n) for key in _STATS}
    ia = np.array([s[0] for s in segs], dtype=np.int64)
    ib = np.array([s[1] for s in segs], dtype=np.int64)
    counts = np.array([s[2].shape[0] for s in segs], dtype=np.int64)
    for count in np.unique(counts):  # one compiled batch per segment length
        idx = np.nonzero(counts == count)[0]
        samples = (jnp.asarray(np.stack([segs[k][c] for k in idx])) for c in (2, 3, 4))
        states = (jnp.asarray(x[r[idx]]) for r in (ia, ib) for x in (poses, sbs))  # i, then j
        res = _batched_stats(*samples, *states, noise, jnp.asarray(g))
        for key, val in zip(_STATS, res):
            out[key][idx] = np.asarray(val)

    return SegmentEvaluation(
        t_i=t_gt[ia],
        t_j=t_gt[ib],
        gt_index_i=ia,
        gt_index_j=ib,
        n_samples=counts,
        end_offset=np.array([s[5] for s in segs], dtype=np.float64),
        speed=np.linalg.norm(np.asarray(gt.v)[ia], axis=1),
        noise=noise,
        rate_hz=float(rate_hz),
        ends=ends,
        **out,
    )


def format_summary(ev: SegmentEvaluation, title: str = "") -> str:
    """A Markdown table of :meth:`SegmentEvaluation.summary`."""
    s = ev.summary()
    lines = []
    if title:
        lines.append(f"**{title}** ({s['n']} segments of {s['duration']:.3g} s)\n")
    lines.append(
        "| dims | median χ² | mean χ² | 95th pct | frac < χ²₉₅ | expected mean "
        "| inflation (mean) | inflation (median) |"
    )
    lines.append("|---|---|---|---|---|---|---|---|")
    rows = (("chi2_15", "15 (all)"), ("chi2_9", "9 (r_p, r_q, r_v)"), ("chi2_rot", "3 (r_q)"), ("chi2_pv", "6 (r_p, r_v)"))
    for key, name in rows:
        c = s[key]
        lines.append(
            f"| {name} | {c['median']:.4g} | {c['mean']:.4g} | {c['p95']:.4g} | {c['frac_below_q95']:.3f} | "
            f"{c['expected_mean']:.0f} | {c['inflation_mean']:.3g} | {c['inflation_median']:.3g} |"
        )
    lines.append("")
    lines.append(
        f"median |r_p| = {1e3 * s['median_r_p']:.3g} mm, |r_q| = {1e3 * s['median_r_q']:.3g} mrad, "
        f"|r_v| = {1e3 * s['median_r_v']:.3g} mm/s"
    )
    return "\n".join(lines)
