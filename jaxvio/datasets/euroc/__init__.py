"""Readers for the EuRoC MAV dataset's ASL format, and TUM trajectories.

* :mod:`~jaxvio.datasets.euroc.asl`: :func:`read_imu` (``imu0/data.csv``) and
  :func:`read_groundtruth` (``state_groundtruth_estimate0/data.csv``, 17 columns, or
  pose only);
* :mod:`~jaxvio.datasets.euroc.tum`: :func:`read_tum` / :func:`write_tum`, TUM RGB-D
  trajectories ``timestamp tx ty tz qx qy qz qw`` (seconds; quaternion scalar *last*);
* :mod:`~jaxvio.datasets.euroc.sensor_yaml`: :func:`read_sensor_yaml`, an ASL
  ``sensor.yaml`` (``T_BS``, ``rate_hz``, the IMU noise model, the camera intrinsics),
  with PyYAML (:func:`parse_yaml`);
* :mod:`~jaxvio.datasets.euroc.text`: the parsing rules all of them share (comments,
  headers, numbers, errors as ``<file>:<line>: ...``) and the time base: integer
  nanoseconds ``timestamps_ns`` (int64) and ``t = (timestamps_ns − t0_ns) / 1e9`` [s].

Quaternions are returned in jaxvio's order ``[w, x, y, z]``.  :data:`DATA_DIR` is the
EuRoC slice shipped with jaxvio, :func:`shipped` a file of it.
"""

from __future__ import annotations

from pathlib import Path

from .asl import GroundTruth, ImuData, read_groundtruth, read_imu
from .sensor_yaml import SensorConfig, parse_yaml, read_sensor_yaml
from .tum import TumTrajectory, read_tum, write_tum

__all__ = ["DATA_DIR", "ImuData", "GroundTruth", "TumTrajectory", "SensorConfig", "read_imu", "read_groundtruth",
           "read_sensor_yaml", "parse_yaml", "read_tum", "write_tum", "shipped"]

#: The EuRoC test slice shipped with jaxvio (``jaxvio/data/euroc``).
DATA_DIR = Path(__file__).resolve().parent.parent.parent / "data" / "euroc"


def shipped(*parts: str) -> Path:
    """Path of a file of the shipped slice, e.g. ``shipped("V1_02_segment", "imu0.csv")``."""
    p = DATA_DIR.joinpath(*parts)
    if not p.exists():
        raise FileNotFoundError(p)
    return p
