"""Writing a simulated sequence as a folder (:func:`write_sequence`), the layout of
:mod:`jaxvio.datasets.sequence`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..euroc.text import PathLike


def _fmt(x) -> str:
    return repr(float(x))  # shortest decimal string that reads back to the same float64


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


def _csv(path: Path, header: str, stamps: np.ndarray, cols: np.ndarray) -> None:
    """``header``, then one row ``stamp,col,col,...`` per stamp (values exact, :func:`_fmt`)."""
    _write_text(path, header + "\n" + "".join(f"{int(s)}," + ",".join(_fmt(v) for v in row) + "\n"
                                              for s, row in zip(stamps, cols)))


def _yaml_list(values, per_line: int = 4, indent: int = 9) -> str:
    vals = [_fmt(v) for v in values]
    lines = [", ".join(vals[i: i + per_line]) for i in range(0, len(vals), per_line)]
    return "[" + (",\n" + " " * indent).join(lines) + "]"


def _matrix_yaml(T: np.ndarray) -> str:
    return f"T_BS:\n  cols: 4\n  rows: 4\n  data: {_yaml_list(T.reshape(-1))}\n"


def _pose_matrix(T: np.ndarray) -> np.ndarray:
    from ...lie import so3

    M = np.eye(4)
    M[:3, :3] = np.asarray(so3.to_matrix(np.asarray(T[3:], dtype=np.float64)))
    M[:3, 3] = T[:3]
    return M


def write_sequence(folder: PathLike, sim_seq, *, t0_ns: int = 0) -> Path:
    """Write a :class:`jaxvio.sim.SimSequence` as an ASL folder (:mod:`jaxvio.datasets.sequence`).

    Stamps are ``t0_ns + round(t · 10⁹)`` ns; values are written with the shortest
    decimal that reads back to the same float64.  The ground truth is the simulator's
    at IMU rate (true biases included); ``features/data.csv`` holds the noisy
    observations; ``jaxvio.yaml`` gravity and the simulation settings.  Existing files
    of the layout are overwritten.  Returns the ``mav0`` folder.
    """
    from ...sim import SimSequence

    if not isinstance(sim_seq, SimSequence):
        raise ValueError(f"sim_seq must be a jaxvio.sim.SimSequence, got {type(sim_seq).__name__}")
    if isinstance(t0_ns, bool) or int(t0_ns) != t0_ns or t0_ns < 0:
        raise ValueError(f"t0_ns must be a non-negative integer number of nanoseconds, got {t0_ns!r}")
    root = Path(folder)
    if root.exists() and not root.is_dir():
        raise ValueError(f"folder {root} exists and is not a folder")
    mav0 = root / "mav0"
    s = sim_seq

    def stamps(t):
        return np.int64(t0_ns) + np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)

    ts_imu, ts_cam = stamps(s.t_imu), stamps(s.t_cam)
    _csv(mav0 / "imu0" / "data.csv",
         "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
         "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]", ts_imu, np.concatenate([s.gyro, s.acc], axis=1))
    _write_text(mav0 / "imu0" / "sensor.yaml",
                "%YAML:1.0\n# written by jaxvio.datasets.sequence.write_sequence (jaxvio.sim)\nsensor_type: imu\n"
                "comment: simulated IMU (jaxvio.sim)\n\n# Sensor extrinsics wrt. the body-frame.\n"
                + _matrix_yaml(np.eye(4)) + f"rate_hz: {_fmt(s.imu_rate)}\n\n"
                "# inertial sensor noise model parameters (continuous time)\n"
                f"gyroscope_noise_density: {_fmt(s.gyro_noise_density)}     # [ rad / s / sqrt(Hz) ]\n"
                f"gyroscope_random_walk: {_fmt(s.gyro_random_walk)}       # [ rad / s^2 / sqrt(Hz) ]\n"
                f"accelerometer_noise_density: {_fmt(s.acc_noise_density)}  # [ m / s^2 / sqrt(Hz) ]\n"
                f"accelerometer_random_walk: {_fmt(s.acc_random_walk)}    # [ m / s^3 / sqrt(Hz) ]\n")
    gt_cols = np.concatenate([s.p, s.q, s.v, s.bias_gyro, s.bias_acc], axis=1)
    _csv(mav0 / "state_groundtruth_estimate0" / "data.csv",
         "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
         "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
         "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]", ts_imu, gt_cols)
    _write_text(mav0 / "cam0" / "sensor.yaml",
                "%YAML:1.0\n# written by jaxvio.datasets.sequence.write_sequence (jaxvio.sim)\nsensor_type: camera\n"
                "comment: simulated pinhole camera (jaxvio.sim)\n\n# Sensor extrinsics wrt. the body-frame.\n"
                + _matrix_yaml(_pose_matrix(np.asarray(s.T_bc))) + f"\nrate_hz: {_fmt(s.camera_rate)}\n"
                f"resolution: [{s.width}, {s.height}]\ncamera_model: pinhole\n"
                f"intrinsics: {_yaml_list([s.focal, s.focal, s.cx, s.cy])} #fu, fv, cu, cv\n"
                "distortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n")
    _write_text(mav0 / "cam0" / "data.csv",
                "#timestamp [ns],filename\n" + "".join(f"{int(st)},{int(st)}.png\n" for st in ts_cam))
    feat = np.column_stack([s.obs_landmark.astype(np.float64), s.obs_uv])
    _write_text(mav0 / "features" / "data.csv", "#timestamp [ns], landmark_id, u, v\n" + "".join(
        f"{int(ts_cam[fr])},{int(row[0])},{_fmt(row[1])},{_fmt(row[2])}\n" for fr, row in zip(s.obs_frame, feat)))
    g = ", ".join(_fmt(v) for v in np.asarray(s.gravity))
    seed = "null" if s.seed is None else str(int(s.seed))
    _write_text(mav0 / "jaxvio.yaml",
                "%YAML:1.0\n# jaxvio extension of the EuRoC layout\n"
                f"gravity: [{g}]  # g_w [m/s^2], world z up\n"
                "generator: jaxvio.sim.simulate\n"
                f"scenario: {s.scenario}\nduration: {_fmt(s.duration)}\nseed: {seed}\n"
                f"imu_noise: {'true' if s.imu_noise else 'false'}\n"
                f"pixel_noise_px: {_fmt(s.pixel_noise_px)}  # features/data.csv: noise on u, v is pixel_noise_px / fu\n"
                f"n_landmarks: {int(s.landmarks.shape[0])}\n")
    return mav0
