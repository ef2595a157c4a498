"""Checks of what a user hands the estimator at its Python boundary.  Each returns clean
float64 / int64 copies or raises ``ValueError`` naming the argument; none changes the
estimator."""

from __future__ import annotations

import numpy as np

from ... import imu as _imu
from ... import validate as _validate
from ...factors.state_layout import POSE_Q, POSE_SIZE, SPEED_BIAS_DIM


def frame_input(t, imu_samples, landmark_ids, uv, t_prev: float):
    """``(t, (t_imu, acc, gyr), ids, uv)`` of one :meth:`SlidingWindowEstimator.add_frame`
    call, checked: a frame time after ``t_prev``; IMU samples with increasing times that
    span ``[t_prev, t]`` within one sample interval, finite ``(n, 3)`` readings; unique
    non-negative integer ids, one finite ``uv`` row each."""
    _validate.require_x64("add_frame")
    t = float(_validate.as_float64_array(t, "add_frame: t", ()))
    if not (isinstance(imu_samples, (tuple, list)) and len(imu_samples) == 3):
        raise ValueError("add_frame: imu_samples must be a tuple (t, acc, gyr) of the IMU samples since the "
                         "previous frame")
    t_imu = _validate.monotonic(imu_samples[0], "add_frame: imu_samples t")
    acc = _validate.as_float64_array(imu_samples[1], "add_frame: imu_samples acc", (t_imu.shape[0], 3))
    gyr = _validate.as_float64_array(imu_samples[2], "add_frame: imu_samples gyr", (t_imu.shape[0], 3))
    if t_imu.shape[0] < 2:
        raise ValueError("add_frame: imu_samples t: at least two IMU samples are needed between two frames")
    ids_in = np.asarray(landmark_ids)
    if ids_in.ndim != 1 or (ids_in.size and not np.issubdtype(ids_in.dtype, np.integer)):
        raise ValueError(f"add_frame: landmark_ids must be a 1-D integer array, got dtype {ids_in.dtype}, "
                         f"shape {ids_in.shape}")
    ids = ids_in.astype(np.int64)
    if np.any(ids < 0):
        raise ValueError("add_frame: landmark ids must be >= 0 (a new id starts a new track)")
    if np.unique(ids).size != ids.size:
        raise ValueError("add_frame: a landmark id appears twice in one frame; pass one observation per landmark")
    uv = _validate.as_float64_array(uv, "add_frame: uv", finite=False)
    if uv.shape != (ids.shape[0], 2):
        raise ValueError(f"add_frame: uv must be (n, 2) for n landmark ids, got {uv.shape} for {ids.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError("add_frame: uv contains non-finite observations")
    if not t > t_prev:
        raise ValueError(f"add_frame: frame time {t} is not after the previous frame {t_prev}")
    # the segment must span [previous frame, t]; allow one sample interval (un-interpolated ends)
    slack = float(np.median(np.diff(t_imu)))
    if abs(t_imu[0] - t_prev) > slack or abs(t_imu[-1] - t) > slack:
        raise ValueError(f"add_frame: imu_samples t spans [{float(t_imu[0])!r}, {float(t_imu[-1])!r}] s but must "
                         f"run from the previous frame ({float(t_prev)!r} s) to this one ({t!r} s), within one "
                         "sample interval (same clock and units as the frame times)")
    return t, (t_imu, acc, gyr), ids, uv


def initial_state(t0, pose0, speed_bias0):
    """``(t0, pose0, speed_bias0)`` of :meth:`SlidingWindowEstimator.initialize`, checked;
    the quaternion normalized (:func:`jaxvio.validate.unit_quaternions`)."""
    _validate.require_x64("initialize")
    t0 = float(_validate.as_float64_array(t0, "initialize: t0", ()))
    pose0 = _validate.as_float64_array(pose0, "initialize: pose0", (POSE_SIZE,))
    sb0 = _validate.as_float64_array(speed_bias0, "initialize: speed_bias0", (SPEED_BIAS_DIM,))
    pose0[POSE_Q] = _validate.unit_quaternions(pose0[POSE_Q], "initialize: pose0 quaternion", stacklevel=3)
    return t0, pose0, sb0


def sensors(noise, T_bc, gravity):
    """``(noise, T_bc, gravity)`` of an estimator, checked: an :class:`jaxvio.imu.ImuNoise`,
    the camera-in-body pose (7,) with its quaternion normalized, gravity (3,) (``None``:
    :data:`jaxvio.imu.G_W`)."""
    if not isinstance(noise, _imu.ImuNoise):
        raise ValueError(f"noise must be a jaxvio.imu.ImuNoise (continuous-time densities), got "
                         f"{type(noise).__name__}")
    T_bc = _validate.as_float64_array(T_bc, "T_bc", (POSE_SIZE,))
    T_bc[POSE_Q] = _validate.unit_quaternions(T_bc[POSE_Q], "T_bc quaternion")
    gravity = _validate.as_float64_array(_imu.G_W if gravity is None else gravity, "gravity", (3,))
    return noise, T_bc, gravity
