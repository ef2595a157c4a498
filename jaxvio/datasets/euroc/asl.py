"""The EuRoC ASL CSVs: ``imu0/data.csv`` and ``state_groundtruth_estimate0/data.csv``.

* :func:`read_imu` — ``imu0/data.csv``:
  ``#timestamp [ns], w_RS_S_x, w_RS_S_y, w_RS_S_z, a_RS_S_x, a_RS_S_y, a_RS_S_z``
  (angular rate [rad/s] and specific force [m/s²] in the sensor frame S).
* :func:`read_groundtruth` — ``state_groundtruth_estimate0/data.csv``: timestamp,
  ``p_RS_R`` xyz, ``q_RS`` **wxyz**, ``v_RS_R`` xyz, ``b_w_RS_S`` xyz (gyro bias) and
  ``b_a_RS_S`` xyz (accelerometer bias), in that order: the gyro bias comes *before*
  the accelerometer bias.  RPNG's recomputed ground truth (open_vins
  ``ov_data/euroc_mav/*.csv``, header ``#time(ns),px,py,pz,qw,...,baz``) has the same
  17 columns and is read the same way.  Pose-only files (8 columns: timestamp, p,
  q wxyz) are accepted too; their velocity and biases are ``None``.

Quaternions are returned as stored, ``[w, x, y, z]``, and are not renormalized: the
files carry 6 decimals.  ``poses`` gives ``[p, q]`` (N, 7) with unit quaternions.
Parsing and time base: :mod:`jaxvio.datasets.euroc.text`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .text import PathLike, _check_quaternions, _read_table, _timestamps


class _Samples:
    """``len()``: the number of samples (rows of the file)."""

    def __len__(self) -> int:
        return int(self.timestamps_ns.shape[0])


class _Trajectory(_Samples):
    @property
    def poses(self) -> np.ndarray:
        """The poses (N, 7) ``[p, q]`` (``T_RS`` for ground truth), quaternions normalized."""
        return np.concatenate([self.p, self.q / np.linalg.norm(self.q, axis=-1, keepdims=True)], axis=1)


@dataclass(frozen=True)
class ImuData(_Samples):
    """IMU samples: ``timestamps_ns`` (N,) int64, ``t`` (N,) float64 seconds since
    ``t0_ns``, ``gyro`` (N, 3) [rad/s], ``acc`` (N, 3) [m/s²]."""

    timestamps_ns: np.ndarray
    t: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    t0_ns: int
    path: str = ""


@dataclass(frozen=True)
class GroundTruth(_Trajectory):
    """Ground-truth states: ``timestamps_ns`` (N,) int64, ``t`` (N,) [s] since
    ``t0_ns``, ``p`` (N, 3) ``p_RS_R``, ``q`` (N, 4) ``q_RS`` ``[w, x, y, z]``,
    ``v`` (N, 3), ``bias_gyro`` (N, 3), ``bias_acc`` (N, 3) (the last three ``None``
    for a pose-only file)."""

    timestamps_ns: np.ndarray
    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray | None
    bias_gyro: np.ndarray | None
    bias_acc: np.ndarray | None
    t0_ns: int
    path: str = ""

    @property
    def speed_bias(self) -> np.ndarray | None:
        """(N, 9) ``[v, b_a, b_g]`` in jaxvio's speed-bias order (note: b_a first)."""
        if self.v is None:
            return None
        return np.concatenate([self.v, self.bias_acc, self.bias_gyro], axis=1)


def read_imu(path: PathLike, t0_ns: int | None = None, check_monotonic: bool = True) -> ImuData:
    """Read an ASL ``imu0/data.csv`` (7 columns: ns, gyro xyz, acc xyz).

    ``t0_ns``: the time origin for ``t`` (default: the first stamp).  With
    ``check_monotonic`` stamps must strictly increase.
    """
    firsts, x, linenos, _ = _read_table(path, (7,), ",", True)
    ts, t, t0 = _timestamps(firsts, path, linenos, t0_ns, check_monotonic)
    return ImuData(ts, t, np.ascontiguousarray(x[:, 0:3]), np.ascontiguousarray(x[:, 3:6]), t0, str(path))


def read_groundtruth(path: PathLike, t0_ns: int | None = None, check_monotonic: bool = True) -> GroundTruth:
    """Read ASL ``state_groundtruth_estimate0/data.csv`` (17 columns) or a pose-only file (8).

    Columns: ns, ``p_RS_R`` xyz, ``q_RS`` wxyz, ``v_RS_R`` xyz, ``b_w_RS_S`` xyz
    (gyro bias), ``b_a_RS_S`` xyz (accelerometer bias).
    """
    firsts, x, linenos, width = _read_table(path, (17, 8), ",", True)
    ts, t, t0 = _timestamps(firsts, path, linenos, t0_ns, check_monotonic)
    _check_quaternions(x[:, 3:7], path, linenos, "q_RS [w, x, y, z] (columns 5-8)")
    c = lambda a, b: np.ascontiguousarray(x[:, a:b])  # noqa: E731
    if width == 17:
        v, bg, ba = c(7, 10), c(10, 13), c(13, 16)
    else:
        v = bg = ba = None
    return GroundTruth(ts, t, c(0, 3), c(3, 7), v, bg, ba, t0, str(path))
