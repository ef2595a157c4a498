"""Visual-inertial sequences on disk: the EuRoC ASL folder layout plus jaxvio's feature file.

:mod:`~jaxvio.datasets.sequence.reader` reads a folder (:func:`load_sequence`, with
:func:`read_frame_times` and :func:`read_features`), :mod:`~jaxvio.datasets.sequence.writer`
writes a simulated one (:func:`write_sequence`).

Layout (``write_sequence`` writes it, ``load_sequence`` reads it)::

    FOLDER/mav0/imu0/data.csv       #timestamp [ns], w_RS_S xyz [rad/s], a_RS_S xyz [m/s²]
    FOLDER/mav0/imu0/sensor.yaml    rate_hz, T_BS (identity: the IMU is the body frame),
                                    the four noise densities (continuous time)
    FOLDER/mav0/state_groundtruth_estimate0/data.csv
                                    #timestamp, p_RS_R xyz, q_RS wxyz, v_RS_R xyz,
                                    b_w_RS_S xyz (gyro bias), b_a_RS_S xyz (accel. bias)
    FOLDER/mav0/cam0/sensor.yaml    T_BS = T_bc (camera in body), rate_hz, resolution,
                                    intrinsics fu, fv, cu, cv
    FOLDER/mav0/cam0/data.csv       #timestamp [ns], filename   (the frame times)
    FOLDER/mav0/features/data.csv   jaxvio extension, optional:
                                    #timestamp [ns], landmark_id, u, v
    FOLDER/mav0/jaxvio.yaml         jaxvio extension, optional: ``gravity`` g_w and what
                                    generated the sequence

Everything but the two jaxvio files is EuRoC's own format, so a downloaded EuRoC
sequence (``V1_01_easy/mav0/...``) loads as it is; its images are not read, and
``write_sequence`` writes none (``cam0/data.csv`` names ``<timestamp>.png`` files
as EuRoC does, but ``cam0/data/`` is absent).

Features (``mav0/features/data.csv``): one row per observation, sorted by frame; the
timestamp is the frame's ``cam0`` stamp, ``landmark_id`` a non-negative integer
(one id per feature track; a new id starts a new track), ``u, v`` the observation
on the **normalized image plane** ``(x/z, y/z)`` of the camera frame, i.e. after
undistortion, not in pixels.

A flat folder works too, as in ``shared/data/euroc`` (``V1_02_segment/``,
``V1_01_easy/``): ``imu0.csv`` and a ground-truth file, found in this order:
``gt0.csv``, ``data.csv``, ``groundtruth*.csv`` (ASL columns, 17 or 8), then
``groundtruth*.txt`` / ``*.tum`` (TUM, pose only), or named by ``groundtruth=``.
Its sensors (``imu0_sensor.yaml``, ``cam0_sensor.yaml``) come from ``sensors=``,
default the EuRoC calibration shipped in ``jaxvio/data/euroc/sensors``.  A flat
folder has no frame times and no features (``Sequence.cam_timestamps_ns`` and
``Sequence.features`` are ``None``).

Time base: every ``t`` is seconds since the first IMU stamp (``Sequence.t0_ns``),
computed from the integer nanoseconds (``jaxvio.datasets.euroc``).

Errors: a missing folder or file raises ``FileNotFoundError`` naming the path and
what was expected there; a malformed CSV the reader's ``ValueError`` with file and
line.
"""

from .reader import Features, Sequence, load_sequence, read_features, read_frame_times
from .writer import write_sequence

__all__ = ["Features", "Sequence", "load_sequence", "write_sequence", "read_features", "read_frame_times"]
