"""Bad inputs to the IMU module raise clear errors (checked outside jit)."""

import math
import warnings

import numpy as np
import pytest

import jaxvio  # noqa: F401
from jaxvio import imu

T = np.linspace(0.0, 0.1, 21)
ACC = np.tile([0.1, 0.2, 9.8], (21, 1))
GYR = np.tile([0.01, -0.02, 0.3], (21, 1))
Z = np.zeros(3)
NOISE = imu.ImuNoise.euroc()


def _pre(t=T, acc=ACC, gyr=GYR, b_a=Z, b_g=Z, noise=NOISE, **kw):
    return imu.preintegrate(t, acc, gyr, b_a, b_g, noise, **kw)


@pytest.mark.parametrize("field", ["acc_noise_density", "gyro_noise_density", "acc_random_walk", "gyro_random_walk"])
@pytest.mark.parametrize("value, words", [(-1e-3, "non-negative"), (float("nan"), "finite"), (math.inf, "finite")])
@pytest.mark.parametrize("ctor", ["continuous", "vins"])
def test_noise_rejects_bad_values(field, value, words, ctor):
    vals = dict(acc_noise_density=2e-3, gyro_noise_density=2e-4, acc_random_walk=3e-3, gyro_random_walk=2e-5)
    vals[field] = value
    with pytest.raises(ValueError, match=f"{field}.*{words}"):
        if ctor == "continuous":
            imu.ImuNoise(**vals)
        else:
            imu.ImuNoise.vins(*vals.values())


def test_noise_rejects_bad_mode_and_shape():
    with pytest.raises(ValueError, match="mode"):
        imu.ImuNoise(1e-3, 1e-4, 1e-3, 1e-5, mode="kalibr")
    with pytest.raises(ValueError, match="acc_noise_density.*scalar"):
        imu.ImuNoise(np.ones(3), 1e-4, 1e-3, 1e-5)
    assert imu.ImuNoise(0.0, 0.0, 0.0, 0.0).acc_noise_density == 0.0  # zero is allowed


def _with(arr, idx, value):
    out = np.array(arr, dtype=float)
    out[idx] = value
    return out


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        (dict(t=T[:1], acc=ACC[:1], gyr=GYR[:1]), r"t: at least two IMU samples"),
        (dict(t=T[:0], acc=ACC[:0], gyr=GYR[:0]), r"t: at least two IMU samples"),
        (dict(t=T.reshape(3, 7)), r"t must be a 1-D array"),
        (dict(t=_with(T, 5, T[4])), r"t has duplicate timestamps: t\[4\] == t\[5\]"),
        (dict(t=_with(T, 5, T[3])), r"t must be strictly increasing: t\[5\]"),
        (dict(t=_with(T, 7, np.nan)), r"t has non-finite timestamps \(first at index 7\)"),
        (dict(acc=ACC[:, :2]), r"acc must have shape \(len\(t\), 3\) = \(21, 3\), got \(21, 2\)"),
        (dict(gyr=GYR[:-1]), r"gyr must have shape \(len\(t\), 3\) = \(21, 3\), got \(20, 3\)"),
        (dict(acc=ACC.ravel()), r"acc must have shape"),
        (dict(acc=_with(ACC, (9, 1), np.nan)), r"acc has non-finite samples \(first at row 9\)"),
        (dict(gyr=_with(GYR, (3, 2), np.inf)), r"gyr has non-finite samples \(first at row 3\)"),
        (dict(b_a=np.zeros(4)), r"b_a must have shape \(3,\)"),
        (dict(b_g=np.array([0.0, np.nan, 0.0])), r"b_g must be finite"),
        (dict(jacobian="numeric"), r"jacobian must be one of"),
        (dict(propagation="both"), r"propagation must be one of"),
        (dict(on_gap="ignore"), r"on_gap must be"),
        (dict(max_gap=-1.0), r"max_gap must be positive"),
        (dict(sample_period=0.0), r"sample_period must be a positive"),
    ],
)
def test_preintegrate_rejects_bad_input(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        _pre(**kwargs)


def test_preintegrate_rejects_non_noise():
    with pytest.raises(TypeError, match="ImuNoise"):
        _pre(noise=(1e-3, 1e-4, 1e-3, 1e-5))


def test_gaps_are_reported():
    t = T.copy()
    t[10:] += 0.05  # a 55 ms hole in a 200 Hz stream
    with pytest.warns(imu.ImuGapWarning, match=r"longer than max_gap.*t\[9\]"):
        pre = _pre(t=t)
    assert float(pre.max_gap) == pytest.approx(0.055)
    with pytest.raises(ValueError, match="max_gap"):
        _pre(t=t, on_gap="raise")
    with pytest.raises(ValueError, match="max_gap = 0.01"):
        _pre(t=t, max_gap=0.01, on_gap="raise")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _pre(t=t, max_gap=math.inf)  # disabled
        _pre()  # no gap, no warning


def test_repropagate_and_update_bias_need_samples():
    lean = _pre(keep_samples=False)
    with pytest.raises(ValueError, match="raw samples"):
        imu.repropagate(lean, Z, Z)
    with pytest.raises(ValueError, match="keep_samples"):
        imu.update_bias(lean, Z, Z)
    pre = _pre()
    with pytest.raises(ValueError, match=r"b_a must have shape"):
        imu.repropagate(pre, np.zeros(2), Z)
    with pytest.raises(ValueError, match=r"duplicate"):
        imu.repropagate(lean, Z, Z, t=_with(T, 5, T[4]), acc=ACC, gyr=GYR)
