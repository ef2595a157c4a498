"""Static initialization (jaxvio.vio.initialization.static): the first state from the IMU at rest.

Oracles: synthetic rest samples drawn from the measurement model with a known attitude
and known biases (the truth they were made from), and real EuRoC data, V1_01_easy's
first seconds at rest with RPNG's ground-truth attitude and biases (vicon2gt, a batch
estimate from the Vicon and the IMU, independent of this code)."""

import numpy as np
import pytest

import jaxvio  # noqa: F401
from jaxvio import sim
from jaxvio.lie import so3
from jaxvio.datasets import euroc
from jaxvio.imu import G_W, ImuNoise
from jaxvio.vio.initialization import rest_statistics, static_initialize

RATE = 200.0


def _up_in_body(q):
    """The world's up axis in the body frame of ``q_wb``."""
    return np.asarray(so3.to_matrix(q)).T @ np.array([0.0, 0.0, 1.0])


def _angle(a, b):
    return float(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0)))


def _at_rest(q_wb, b_a, b_g, seconds=2.0, noise=ImuNoise.euroc(), seed=0, vibration=0.0):
    """Samples of a body at rest (``ã = R_wbᵀ g + b_a + n_a``, ``ω̃ = b_g + n_g``) with the
    noise's per-sample densities, plus white ``vibration`` [m/s²] on the accelerometer."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE) + 1
    t = np.arange(n) / RATE
    R = np.asarray(so3.to_matrix(np.asarray(q_wb)))
    sa, sg = noise.acc_noise_density * np.sqrt(RATE), noise.gyro_noise_density * np.sqrt(RATE)
    acc = R.T @ G_W + b_a + rng.normal(0.0, np.hypot(sa, vibration), (n, 3))
    gyr = b_g + rng.normal(0.0, sg, (n, 3))
    return t, acc, gyr


def test_at_rest_the_attitude_gyro_bias_and_vertical_accelerometer_bias_are_recovered():
    """A tilted, turned body (roll 20°, pitch −35°, yaw 70°) with biases along gravity only
    (observable at rest): tilt within 4σ of the standard error, ``b_g`` within 4σ, the
    accelerometer bias within 4 σ of the mean, ``p = v = 0``, the given yaw kept."""
    q = np.asarray(so3.mul(so3.mul(so3.exp(np.array([0.0, 0.0, np.radians(70.0)])),
                                   so3.exp(np.array([0.0, np.radians(-35.0), 0.0]))),
                           so3.exp(np.array([np.radians(20.0), 0.0, 0.0]))))
    up = _up_in_body(q)
    b_a, b_g = 0.12 * up, np.array([0.004, -0.011, 0.021])
    t, acc, gyr = _at_rest(q, b_a, b_g, seconds=2.0, vibration=0.2)
    s = static_initialize(t, acc, gyr, noise=ImuNoise.euroc(), duration=2.0, yaw=np.radians(70.0))
    assert s.samples == t.size and s.t == t[-1]
    assert _angle(_up_in_body(s.pose[3:]), up) < 4 * s.tilt_sigma
    np.testing.assert_allclose(s.speed_bias[6:], b_g, atol=4 * s.gyro_bias_sigma)
    np.testing.assert_allclose(s.speed_bias[3:6], b_a, atol=4 * 0.2 / np.sqrt(t.size))
    np.testing.assert_array_equal(s.pose[:3], 0.0)
    np.testing.assert_array_equal(s.speed_bias[:3], 0.0)
    # the yaw: the attitude is the truth's, to the tilt's error, heading included
    assert _angle(np.asarray(so3.to_matrix(s.pose[3:])) @ [1.0, 0.0, 0.0],
                  np.asarray(so3.to_matrix(q)) @ [1.0, 0.0, 0.0]) < np.radians(0.5)
    # another yaw turns the estimate about the world's z axis, nothing else
    s2 = static_initialize(t, acc, gyr, noise=ImuNoise.euroc(), duration=2.0, yaw=np.radians(70.0 - 90.0))
    turn = np.asarray(so3.mul(s.pose[3:], so3.conj(s2.pose[3:])))
    np.testing.assert_allclose(np.asarray(so3.log(turn)), [0.0, 0.0, np.radians(90.0)], atol=1e-12)
    np.testing.assert_allclose(s2.speed_bias, s.speed_bias, atol=1e-15)


def test_a_horizontal_accelerometer_bias_becomes_a_tilt_of_its_size_over_g():
    """At rest a horizontal bias cannot be told from a tilt: it tilts the estimate by
    ``|b_h| / g`` (the documented limit), and is not estimated."""
    q = np.asarray(so3.exp(np.array([0.3, -0.2, 1.0])))
    R = np.asarray(so3.to_matrix(q))
    b_h = R.T @ np.array([0.07, 0.0, 0.0])  # 0.07 m/s² along the world's x, in the body
    t, acc, gyr = _at_rest(q, b_h, np.zeros(3), seconds=4.0, noise=ImuNoise(0.0, 0.0, 0.0, 0.0))
    s = static_initialize(t, acc, gyr, duration=4.0)
    assert abs(_angle(_up_in_body(s.pose[3:]), _up_in_body(q)) - np.arctan(0.07 / 9.81)) < 1e-9
    assert np.linalg.norm(s.speed_bias[3:6]) < 1e-3  # |ā| = √(g² + b_h²): 2.5e-4 along gravity


def test_euroc_v1_01_at_rest_matches_rpng_ground_truth_and_takeoff_is_refused():
    """Real data: the first 4 s of V1_01_easy (at rest, rotors running: ~1 m/s² of
    vibration) give the attitude of RPNG's ground truth within 1° (its horizontal
    accelerometer bias, 0.07 m/s², alone accounts for 0.4°) and its gyro bias within
    2e-3 rad/s; every 1 s window from the take-off (5.3 s) on is refused as moving."""
    imu = euroc.read_imu(euroc.shipped("V1_01_rest", "imu0.csv"))
    gt = euroc.read_groundtruth(euroc.shipped("V1_01_rest", "groundtruth_20hz.csv"), t0_ns=imu.t0_ns)
    s = static_initialize(imu.t, imu.acc, imu.gyro, noise=ImuNoise.euroc(), duration=4.0)
    tilt = _angle(_up_in_body(s.pose[3:]), _up_in_body(gt.q[0]))
    assert tilt < np.radians(1.0), np.degrees(tilt)
    np.testing.assert_allclose(s.speed_bias[6:], gt.bias_gyro[0], atol=2e-3)
    assert abs(s.acc_norm - 9.81) < 0.1
    for start in np.arange(5.3, 6.0, 0.1):
        k = imu.t >= start
        with pytest.raises(ValueError, match="not at rest"):
            static_initialize(imu.t[k], imu.acc[k], imu.gyro[k], noise=ImuNoise.euroc(), duration=1.0)


def test_a_moving_body_is_refused_with_the_statistic_that_failed():
    seq = sim.simulate(duration=2.0, seed=0)
    t, acc, gyr = seq.imu_segment(0.0, 2.0)
    with pytest.raises(ValueError, match=r"not at rest over \[0.000, 1.000\] s: its 0.2 s means spread by .* m/s²"):
        static_initialize(t, acc, gyr, noise=seq.imu_noise_model())
    st = rest_statistics(t, acc, gyr)
    assert st["gyro_spread"].max() > 0.03 or st["acc_spread"].max() > 0.25


def _with_nan(a):
    a = a.copy()
    a[3, 1] = np.nan
    return a


@pytest.mark.parametrize("change, match", [
    (lambda t, a, g: (t, _with_nan(a), g), "must be finite"),
    (lambda t, a, g: (t[::-1], a, g), "must increase strictly"),
    (lambda t, a, g: (t, a[:, :2], g), r"expected t \(N,\), acc \(N, 3\)"),
    (lambda t, a, g: (t[:5], a[:5], g[:5]), "at least 10 are needed"),
])
def test_bad_samples_are_refused_with_what_to_fix(change, match):
    t, acc, gyr = _at_rest(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=match):
        static_initialize(*change(t, acc, gyr))


def test_turning_in_place_is_seen_by_the_gyro_alone():
    """A body that turns back and forth about the vertical through its IMU: the
    accelerometer reads the same ``R_wbᵀ g`` throughout, only the gyro moves (its 0.2 s
    means by ~0.3 rad/s).  (A *constant* rate would pass for a gyro bias: only zero
    parallax in the images tells it from rest.)"""
    q0 = np.asarray(so3.exp(np.array([0.4, -0.3, 0.2])))
    t, acc, gyr = _at_rest(q0, np.zeros(3), np.zeros(3))
    rate = 0.2 * np.sin(2 * np.pi * t)  # θ̇ about the world's z
    gyr = gyr + rate[:, None] * _up_in_body(q0)[None, :]
    st = rest_statistics(t, acc, gyr)
    assert st["acc_spread"].max() < 0.05 and st["gyro_spread"].max() > 0.2
    with pytest.raises(ValueError, match=r"not at rest.* rad/s \(at most 0.03\)"):
        static_initialize(t, acc, gyr, noise=ImuNoise.euroc())
    # the block length is the test's time scale: 1 s blocks average the 1 Hz turn away
    assert static_initialize(t, acc, gyr, noise=ImuNoise.euroc(), duration=2.0, block=1.0).gyro_spread.max() < 0.01


@pytest.mark.parametrize("kw, match", [
    (dict(gravity=np.zeros(3)), r"gravity must be \(0, 0, g\) with g > 0"),
    (dict(gravity=np.array([0.0, 9.81, 0.0])), r"gravity must be \(0, 0, g\)"),
    (dict(duration=-1.0), "duration must be > 0"),
    (dict(yaw=np.inf), "yaw finite"),
    (dict(block=0.9), r"block must be in \(0, duration / 2\]"),
    (dict(noise="euroc"), "noise must be a jaxvio.imu.ImuNoise"),
])
def test_bad_options_are_refused(kw, match):
    t, acc, gyr = _at_rest(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=match):
        static_initialize(t, acc, gyr, **kw)


def test_inputs_are_not_mutated():
    t, acc, gyr = _at_rest(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    copies = [a.copy() for a in (t, acc, gyr)]
    static_initialize(t, acc, gyr)
    for a, c in zip((t, acc, gyr), copies):
        np.testing.assert_array_equal(a, c)
