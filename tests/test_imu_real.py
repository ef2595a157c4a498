"""The IMU factor on real data: the shipped EuRoC V1_02 slice (10 s of ADIS16448 at 200 Hz,
ASL ground truth at 40 Hz), evaluated with ``jaxvio.evaluation.imu``.

Everything here uses only files shipped inside the package, so a fresh clone runs it.
The numbers in the bounds were measured on that slice (89 segments of 0.1 s, the
first ~3.5 s of them with the MAV standing on the ground, rotors running) and given
a margin; the comments say what was measured.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (float64)
from jaxvio import imu
from jaxvio.evaluation import imu as imu_eval
from jaxvio.evaluation import imu_segments
from jaxvio.lie import so3
from jaxvio.factors import imu as imu_factor


@pytest.fixture(scope="module")
def data():
    return imu_eval.load_shipped()


@pytest.fixture(scope="module")
def ev(data):
    imu_data, gt = data
    return imu_eval.evaluate_segment(imu_data, gt, rate_hz=10.0)


# --------------------------------------------------------------------------------------
# readers and alignment


def test_shipped_streams_are_aligned(data):
    imu_data, gt = data
    assert imu_data.t0_ns == gt.t0_ns  # load_shipped puts both on the IMU's time base
    assert len(imu_data) == 2000 and len(gt) == 360
    # ground truth starts 1.01 s after the first IMU sample and ends inside the IMU span
    assert gt.t[0] == pytest.approx(1.01, abs=1e-9)
    assert gt.timestamps_ns[-1] <= imu_data.timestamps_ns[-1]
    # every ground-truth stamp is an IMU stamp (same 5 ms grid)
    assert np.isin(gt.timestamps_ns, imu_data.timestamps_ns).all()
    assert set(np.diff(imu_data.timestamps_ns)) == {5_000_000}
    assert set(np.diff(gt.timestamps_ns)) == {25_000_000}


def test_frames_agree_at_rest(data):
    """At rest, R_wb (ã − b_a) is gravity's reaction, +9.81 ẑ in the z-up world.

    Measured over the first 0.5 s of ground truth: (0.016, 0.060, 9.833) m/s²; the
    horizontal part is rotor vibration averaged over 100 samples.  A wrong quaternion
    order, frame or bias column would be off by metres per second squared.
    """
    imu_data, gt = data
    k0 = int(np.searchsorted(imu_data.timestamps_ns, gt.timestamps_ns[0]))
    R = np.asarray(so3.to_matrix(jnp.asarray(gt.poses[0, 3:])))
    a_w = R @ (imu_data.acc[k0 : k0 + 100].mean(axis=0) - gt.bias_acc[0])
    assert np.hypot(a_w[0], a_w[1]) < 0.15
    assert abs(a_w[2] - 9.81) < 0.1
    # the gyro, corrected by the ground-truth bias, reads ~0 at rest (measured < 4e-3 rad/s)
    w = imu_data.gyro[k0 : k0 + 100].mean(axis=0) - gt.bias_gyro[0]
    assert np.abs(w).max() < 0.01


# --------------------------------------------------------------------------------------
# segments


def test_segments_cover_the_slice(ev):
    assert len(ev) == 89
    np.testing.assert_allclose(ev.t_j - ev.t_i, 0.1, atol=1e-9)
    assert (ev.n_samples == 21).all()  # 20 intervals of 5 ms, ends on IMU samples
    assert (ev.end_offset == 0).all()
    assert (np.diff(ev.gt_index_i) == 4).all()  # every 4th 40 Hz row


def test_snap_equals_interpolate_when_stamps_coincide(data, ev):
    imu_data, gt = data
    ev_s = imu_eval.evaluate_segment(imu_data, gt, ends="snap")
    np.testing.assert_array_equal(ev_s.residual, ev.residual)
    assert (ev_s.end_offset == 0).all()


def test_interpolated_end_samples():
    t = np.arange(5) * 0.005
    acc = np.arange(15, dtype=float).reshape(5, 3)
    gyr = -acc
    ts, a, g, off = imu_segments.segment_samples(t, acc, gyr, 0.0025, 0.015, "interpolate", 1e-6)
    np.testing.assert_allclose(ts, [0.0025, 0.005, 0.010, 0.015])
    np.testing.assert_allclose(a[0], 0.5 * (acc[0] + acc[1]))
    np.testing.assert_allclose(a[1:], acc[1:4])
    np.testing.assert_allclose(g[0], -a[0])
    assert off == 0.0


# --------------------------------------------------------------------------------------
# raw prediction errors


def test_deltas_predict_the_next_state(ev):
    """Preintegrated deltas predict ground-truth state j from state i to a fraction of a mm.

    Measured medians (max) over the 89 segments of 0.1 s: |r_p| 0.336 mm (0.93 mm),
    |r_q| 0.188 mrad (1.2 mrad), |r_v| 5.06 mm/s (13.5 mm/s).  For scale, gravity alone
    moves a body ½ g Δt² = 49 mm in 0.1 s and changes its speed by 0.98 m/s, so a sign
    or frame error would show up as tens of mm.
    """
    assert np.median(ev.r_p_norm) < 0.6e-3
    assert np.median(ev.r_q_norm) < 0.4e-3
    assert np.median(ev.r_v_norm) < 8e-3
    assert ev.r_p_norm.max() < 2e-3
    assert ev.r_q_norm.max() < 3e-3
    assert ev.r_v_norm.max() < 25e-3
    # the bias rows compare two ground-truth biases, smooth in ASL's estimate
    assert np.abs(ev.residual[:, 9:15]).max() < 1e-4


# --------------------------------------------------------------------------------------
# chi-square statistics


def test_chi2_statistics_finite_and_consistent(ev):
    for c in (ev.chi2, ev.chi2_9, ev.chi2_rot, ev.chi2_pv):
        assert np.isfinite(c).all() and (c >= 0).all()
    # adding dims can only add to a quadratic form (marginal + conditional part)
    assert (ev.chi2 >= ev.chi2_9 - 1e-9).all()
    assert (ev.chi2_9 >= ev.chi2_rot - 1e-9).all() and (ev.chi2_9 >= ev.chi2_pv - 1e-9).all()
    assert np.isfinite(ev.sigma).all() and (ev.sigma > 0).all()
    s = ev.summary()
    for key in ("chi2_15", "chi2_9", "chi2_rot", "chi2_pv"):
        for stat in ("median", "mean", "p95", "frac_below_q95", "inflation_mean", "inflation_median"):
            assert math.isfinite(s[key][stat]), (key, stat)
    assert s["chi2_15"]["q95"] == pytest.approx(24.996, abs=1e-3)
    assert s["chi2_15"]["expected_mean"] == 15 and s["chi2_9"]["expected_mean"] == 9


def test_chi2_matches_the_factor_whitening(data, ev):
    """The 15-dim χ² equals ‖L r‖² with the factor's own ``sqrt_information``."""
    imu_data, gt = data
    noise = imu_eval.default_noise()
    poses, sbs = gt.poses, gt.speed_bias
    t_imu = imu_data.t
    for k in (0, 40, 88):
        a, b = ev.gt_index_i[k], ev.gt_index_j[k]
        ka, kb = np.searchsorted(t_imu, [gt.t[a] - 1e-9, gt.t[b] - 1e-9])
        pre = imu.preintegrate(t_imu[ka : kb + 1], imu_data.acc[ka : kb + 1], imu_data.gyro[ka : kb + 1],
                               sbs[a, 3:6], sbs[a, 6:9], noise)
        r = imu_factor.residual(poses[a], sbs[a], poses[b], sbs[b], pre)
        np.testing.assert_allclose(np.asarray(r), ev.residual[k], rtol=1e-9, atol=1e-15)
        wr = imu_factor.whitened_residual(poses[a], sbs[a], poses[b], sbs[b], pre)
        assert float(wr @ wr) == pytest.approx(ev.chi2[k], rel=1e-6)


def test_median_chi2_regression(ev):
    """Regression bound on the median χ² with the sensor.yaml densities.

    Measured on this slice: median χ²₁₅ = 132.1 (mean 195.6, 95th pct 547; 1.1 % of
    the segments below the χ²(15) 95 % quantile 24.996).  The densities are those of
    a still sensor and the ground truth is a smoothed batch estimate, so χ² is ~10x
    its expected value (mean 15): this is a property of the data, not a bug.  The
    band [100, 180] catches a covariance that changes by about ±30 %; for example
    propagating the midpoint samples' noise as independent per step
    (``propagation="independent"``, which under-counts the white noise) measured a
    median of 252.6 here.
    """
    s = ev.summary()
    assert 100.0 < s["chi2_15"]["median"] < 180.0
    assert 100.0 < s["chi2_9"]["median"] < 180.0
    # far from consistent: the honest finding on EuRoC with the datasheet densities
    assert s["chi2_9"]["mean"] > 5 * 9
    assert s["chi2_15"]["frac_below_q95"] < 0.1


def test_inflation_factor_is_exact(data, ev):
    """Scaling all four densities by k scales Σ by k², so the mean χ²₉ becomes exactly 9."""
    imu_data, gt = data
    k = ev.inflation_factor("9")
    assert 3.0 < k < 7.0  # measured 4.66
    n = imu_eval.default_noise()
    nk = imu.ImuNoise(k * n.acc_noise_density, k * n.gyro_noise_density, k * n.acc_random_walk, k * n.gyro_random_walk)
    ev_k = imu_eval.evaluate_segment(imu_data, gt, nk)
    assert ev_k.chi2_9.mean() == pytest.approx(9.0, rel=1e-9)
    np.testing.assert_allclose(ev_k.chi2, ev.chi2 / k**2, rtol=1e-9)
    np.testing.assert_array_equal(ev_k.residual, ev.residual)  # the noise changes only Σ


def test_select_and_format(ev):
    moving = ev.select(ev.speed > 0.05)
    still = ev.select(ev.speed <= 0.05)
    assert len(moving) + len(still) == len(ev) and len(moving) > 20 and len(still) > 20
    # at rest the gyro part is close to its model (measured mean χ²_rot 5.7 for 3 dims)
    assert still.summary()["chi2_rot"]["mean"] < 15
    text = imu_eval.format_summary(ev, "V1_02 slice")
    assert "| 15 (all) |" in text and "median |r_p|" in text


def test_input_checks(data):
    imu_data, gt = data
    with pytest.raises(ValueError, match="ends"):
        imu_eval.evaluate_segment(imu_data, gt, ends="nearest")
    with pytest.raises(ValueError, match="rate_hz"):
        imu_eval.evaluate_segment(imu_data, gt, rate_hz=0.0)
    with pytest.raises(ValueError, match="ground-truth rate"):
        imu_eval.evaluate_segment(imu_data, gt, rate_hz=100.0)
