"""Visual-inertial sequences on disk: the EuRoC ASL folder layout plus jaxvio's feature file.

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

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import euroc

__all__ = ["Features", "Sequence", "load_sequence", "write_sequence", "read_features", "read_frame_times"]

PathLike = str | os.PathLike
SHIPPED_SENSORS = euroc.DATA_DIR / "sensors"
_GT_CSV_NAMES = ("gt0.csv", "data.csv")


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Features:
    """Feature observations, sorted by frame: ``timestamps_ns`` (N,) int64 (the frame's
    stamp), ``frame`` (N,) index into the sequence's camera frames, ``landmark`` (N,)
    int64 track ids, ``uv`` (N, 2) on the normalized image plane."""

    timestamps_ns: np.ndarray
    frame: np.ndarray
    landmark: np.ndarray
    uv: np.ndarray
    path: str = ""

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def frame_observations(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """``(landmark_ids, uv)`` of camera frame ``j``."""
        lo, hi = np.searchsorted(self.frame, [j, j + 1])
        return self.landmark[lo:hi], self.uv[lo:hi]


@dataclass(frozen=True)
class Sequence:
    """A loaded sequence (see the module docstring for the files).

    ``imu`` (:class:`~jaxvio.datasets.euroc.ImuData`) and ``groundtruth``
    (:class:`~jaxvio.datasets.euroc.GroundTruth`; ``v`` and the biases are ``None``
    for a pose-only file) share the time base ``t0_ns`` (first IMU stamp).
    ``cam_timestamps_ns`` (F,) int64 frame stamps or ``None``; ``features`` or
    ``None``; ``T_bc`` (7,) camera in body; ``noise`` the
    :class:`jaxvio.imu.ImuNoise` of ``imu0/sensor.yaml``; ``gravity`` (3,) ``g_w``;
    ``camera`` the cam0 :class:`~jaxvio.datasets.euroc.SensorConfig` (intrinsics,
    resolution, rate); ``layout`` ``"asl"`` or ``"flat"``; ``meta`` the contents of
    ``jaxvio.yaml`` (empty if absent).
    """

    imu: euroc.ImuData
    groundtruth: euroc.GroundTruth
    cam_timestamps_ns: np.ndarray | None
    features: Features | None
    T_bc: np.ndarray
    noise: object
    gravity: np.ndarray
    camera: euroc.SensorConfig = field(repr=False)
    path: str = ""
    layout: str = "asl"
    meta: dict = field(default_factory=dict)

    @property
    def t0_ns(self) -> int:
        return self.imu.t0_ns

    @property
    def t_cam(self) -> np.ndarray | None:
        """Frame times [s] since ``t0_ns``, or ``None``."""
        if self.cam_timestamps_ns is None:
            return None
        return (self.cam_timestamps_ns - np.int64(self.t0_ns)).astype(np.float64) / 1e9

    @property
    def camera_rate(self) -> float:
        """cam0's ``rate_hz`` (EuRoC: 20 Hz)."""
        return float(self.camera.rate_hz) if self.camera.rate_hz else 20.0

    @property
    def name(self) -> str:
        return Path(self.path).name


# ---------------------------------------------------------------------------
# readers of the two files euroc.py has no reader for
# ---------------------------------------------------------------------------


def read_frame_times(path: PathLike) -> np.ndarray:
    """Frame stamps (F,) int64 of a ``cam0/data.csv`` (``#timestamp [ns], filename``;
    the filename column is optional and ignored).  Stamps must strictly increase."""
    path = str(path)
    stamps, linenos = [], []
    seen_content = False
    lines = euroc._read_lines(path)
    for lineno, line in enumerate(lines, start=1):
        s = line.strip(" \t")
        if not s or s.startswith("#"):
            continue
        toks = euroc._split_fields(s, ",")
        if not seen_content:
            seen_content = True
            if euroc._looks_like_header(toks[0]):
                continue
        if len(toks) > 2:
            raise ValueError(f"{path}:{lineno}: expected 'timestamp [ns], filename', got {len(toks)} columns")
        stamps.append(euroc._parse_int(toks[0], path, lineno))
        linenos.append(lineno)
    if not stamps:
        raise ValueError(f"{path}:{max(len(lines), 1)}: no frame rows (the file ends at line {len(lines)} with only "
                         "comments, blank lines or a header)")
    ts, _, _ = euroc._timestamps(stamps, path, linenos, None, True)
    return ts


def read_features(path: PathLike, cam_timestamps_ns: np.ndarray) -> Features:
    """Read ``features/data.csv`` (``#timestamp [ns], landmark_id, u, v``).

    Every timestamp must be one of ``cam_timestamps_ns`` (the ``cam0`` frames),
    landmark ids non-negative integers, and a landmark at most once per frame;
    a row that breaks this raises ``ValueError`` naming the file and line.  The
    result is sorted by frame (stable: the file's order within a frame).
    """
    path = str(path)
    firsts, x, linenos, _ = euroc._read_table(path, (4,), ",", True)
    ts = np.asarray(firsts, dtype=np.int64)
    cams = np.asarray(cam_timestamps_ns, dtype=np.int64)
    frame = np.searchsorted(cams, ts)
    ok = (frame < cams.size) & (cams[np.minimum(frame, cams.size - 1)] == ts)
    if not ok.all():
        i = int(np.argmin(ok))
        raise ValueError(f"{path}:{linenos[i]}: timestamp {ts[i]} is not a frame time of cam0/data.csv")
    ids = x[:, 0]
    bad = (ids != np.round(ids)) | (ids < 0) | (ids > 2.0**53)  # beyond 2**53 floats skip integers
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{path}:{linenos[i]}: landmark_id {float(ids[i]):g} is not a non-negative integer")
    ids = ids.astype(np.int64)
    order = np.argsort(frame, kind="stable")
    frame, ids, uv, ts, linenos = frame[order], ids[order], x[order, 1:3], ts[order], linenos[order]
    key = np.stack([frame, ids], axis=1)
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = key[first[np.argmax(counts > 1)]]
        rows = linenos[(frame == dup[0]) & (ids == dup[1])]
        raise ValueError(f"{path}:{max(rows)}: landmark {dup[1]} appears twice at timestamp {cams[dup[0]]} "
                         f"(also on line {min(rows)}); give one observation per landmark and frame")
    return Features(ts, frame.astype(np.int64), ids, np.ascontiguousarray(uv), path)


# ---------------------------------------------------------------------------
# load
# ---------------------------------------------------------------------------


def _need(path: Path, what: str) -> Path:
    if not path.exists():
        raise FileNotFoundError(f"{path}: not found; expected {what}")
    return path


def _imu_sensor(path: Path):
    cfg = euroc.read_sensor_yaml(path)
    if cfg.T_BS is not None and not np.allclose(cfg.T_BS, np.eye(4), atol=1e-9):
        raise ValueError(f"{path}: T_BS must be the identity (jaxvio takes the IMU as the body frame)")
    return cfg.imu_noise()


def _camera_sensor(path: Path):
    cfg = euroc.read_sensor_yaml(path)
    if cfg.T_BS is None:
        raise ValueError(f"{path}: no T_BS (the camera-in-body extrinsic T_bc)")
    R = cfg.T_BS[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise ValueError(f"{path}: T_BS's rotation block is not a rotation matrix")
    if cfg.intrinsics is None or cfg.intrinsics.shape != (4,) or cfg.resolution is None or len(cfg.resolution) != 2:
        raise ValueError(f"{path}: need intrinsics [fu, fv, cu, cv] and resolution [width, height]")
    return cfg


def _read_gt(path: Path, t0_ns: int) -> euroc.GroundTruth:
    """ASL CSV (17 or 8 columns) or a TUM file (``.txt`` / ``.tum``), as a GroundTruth."""
    if path.suffix.lower() in (".txt", ".tum"):
        tum = euroc.read_tum(path, t0_ns=t0_ns)
        return euroc.GroundTruth(tum.timestamps_ns, tum.t, tum.p, tum.q, None, None, None, tum.t0_ns, str(path))
    return euroc.read_groundtruth(path, t0_ns=t0_ns)


def _find_flat_groundtruth(folder: Path) -> Path:
    for name in _GT_CSV_NAMES:
        if (folder / name).is_file():
            return folder / name
    for pattern in ("groundtruth*.csv", "groundtruth*.txt", "*.tum"):
        hits = sorted(folder.glob(pattern))
        if hits:
            return hits[0]
    raise FileNotFoundError(f"{folder}: no ground truth found; expected gt0.csv, data.csv, groundtruth*.csv "
                            "(ASL columns) or groundtruth*.txt (TUM) next to imu0.csv")


def _read_meta(path: Path) -> dict:
    if not path.is_file():
        return {}
    return euroc.parse_yaml(euroc._read_text(path), str(path))


def _gravity(meta: dict, path: Path) -> np.ndarray:
    from ..imu import G_W

    g = meta.get("gravity")
    if g is None:
        return np.asarray(G_W, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64) if isinstance(g, list) else None
    if g is None or g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"{path}: gravity must be a list of three numbers [gx, gy, gz] (g_w, z up)")
    return g


def load_sequence(path: PathLike, *, sensors: PathLike | None = None, groundtruth: PathLike | None = None) -> Sequence:
    """Load a sequence folder: the ASL layout (``path/mav0/...`` or ``path`` being the
    ``mav0`` folder) or a flat folder with ``imu0.csv`` (module docstring).

    ``sensors``: a folder with ``imu0_sensor.yaml`` and ``cam0_sensor.yaml`` that
    replaces the sequence's own sensor files (for a flat folder the default is
    jaxvio's shipped EuRoC calibration).  ``groundtruth``: the ground-truth file to
    use instead of the default one (a path, or a name inside the folder).
    """
    root = Path(path)
    if not root.is_dir():
        what = "a sequence folder (EuRoC ASL layout with mav0/imu0/data.csv, or a folder with imu0.csv)"
        raise FileNotFoundError(f"{root}: {'not a folder' if root.exists() else 'not found'}; expected {what}")
    mav0 = root / "mav0" if (root / "mav0").is_dir() else root
    sensors_dir = None if sensors is None else Path(sensors)
    if sensors_dir is not None and not sensors_dir.is_dir():
        raise FileNotFoundError(f"{sensors_dir}: sensors folder not found; expected a folder with "
                                "imu0_sensor.yaml and cam0_sensor.yaml")
    if (mav0 / "imu0").is_dir():
        layout = "asl"
        imu_csv = _need(mav0 / "imu0" / "data.csv", "the IMU samples (#timestamp [ns], w xyz, a xyz)")
        gt_default = mav0 / "state_groundtruth_estimate0" / "data.csv"
        imu_yaml = mav0 / "imu0" / "sensor.yaml"
        cam_yaml = mav0 / "cam0" / "sensor.yaml"
    elif (root / "imu0.csv").is_file():
        layout, mav0 = "flat", root
        imu_csv = root / "imu0.csv"
        gt_default = None
        base = SHIPPED_SENSORS if sensors_dir is None else sensors_dir
        imu_yaml, cam_yaml = base / "imu0_sensor.yaml", base / "cam0_sensor.yaml"
    else:
        raise FileNotFoundError(f"{root}: no IMU data; expected mav0/imu0/data.csv (EuRoC ASL layout) "
                                "or imu0.csv (flat layout) in this folder")
    if sensors_dir is not None:
        imu_yaml, cam_yaml = sensors_dir / "imu0_sensor.yaml", sensors_dir / "cam0_sensor.yaml"
    noise = _imu_sensor(_need(imu_yaml, "the IMU's sensor.yaml (noise densities)"))
    camera = _camera_sensor(_need(cam_yaml, "the camera's sensor.yaml (T_BS, intrinsics, resolution)"))

    imu = euroc.read_imu(imu_csv)
    if len(imu) < 2:
        raise ValueError(f"{imu_csv}: need at least two IMU samples")
    if groundtruth is not None:
        gt_path = Path(groundtruth)
        if not gt_path.is_absolute() and (root / gt_path).exists():  # a name inside the folder first
            gt_path = root / gt_path
        _need(gt_path, "a ground-truth file (ASL CSV or TUM)")
    elif gt_default is not None:
        gt_path = _need(gt_default, "the ground truth (ASL state_groundtruth_estimate0 columns)")
    else:
        gt_path = _find_flat_groundtruth(root)
    gt = _read_gt(gt_path, imu.t0_ns)
    lo, hi = max(imu.t[0], gt.t[0]), min(imu.t[-1], gt.t[-1])
    if not hi > lo:
        raise ValueError(f"{gt_path}: the ground truth ({gt.t[0]:.3f} to {gt.t[-1]:.3f} s) does not overlap the IMU "
                         f"({imu.t[0]:.3f} to {imu.t[-1]:.3f} s, same time base)")

    cam_ts = feats = None
    if layout == "asl" and (mav0 / "cam0" / "data.csv").is_file():
        cam_ts = read_frame_times(mav0 / "cam0" / "data.csv")
    feat_csv = mav0 / "features" / "data.csv"
    if layout == "asl" and feat_csv.is_file():
        if cam_ts is None:
            raise FileNotFoundError(f"{mav0 / 'cam0' / 'data.csv'}: not found; expected the frame times that "
                                    f"{feat_csv} refers to")
        feats = read_features(feat_csv, cam_ts)
    meta_path = mav0 / "jaxvio.yaml"
    meta = _read_meta(meta_path)
    T_bc = np.asarray(camera.T_BS_pose, dtype=np.float64)
    T_bc[3:] /= np.linalg.norm(T_bc[3:])  # ASL's 4x4 rotations are orthonormal to ~1e-9 only
    return Sequence(imu=imu, groundtruth=gt, cam_timestamps_ns=cam_ts, features=feats, T_bc=T_bc, noise=noise,
                    gravity=_gravity(meta, meta_path), camera=camera, path=str(root), layout=layout, meta=meta)


# ---------------------------------------------------------------------------
# write
# ---------------------------------------------------------------------------


def _fmt(x) -> str:
    return repr(float(x))  # shortest decimal string that reads back to the same float64


def _csv(path: Path, header: str, stamps: np.ndarray, cols: np.ndarray) -> None:
    """``header``, then one row ``stamp,col,col,...`` per stamp (values exact, :func:`_fmt`)."""
    with open(_mkparent(path), "w", encoding="utf-8", newline="\n") as f:
        f.write(header + "\n")
        for s, row in zip(stamps, cols):
            f.write(f"{int(s)}," + ",".join(_fmt(v) for v in row) + "\n")


def _yaml_list(values, per_line: int = 4, indent: int = 9) -> str:
    vals = [_fmt(v) for v in values]
    lines = [", ".join(vals[i: i + per_line]) for i in range(0, len(vals), per_line)]
    return "[" + (",\n" + " " * indent).join(lines) + "]"


def _matrix_yaml(T: np.ndarray) -> str:
    return f"T_BS:\n  cols: 4\n  rows: 4\n  data: {_yaml_list(T.reshape(-1))}\n"


def _pose_matrix(T: np.ndarray) -> np.ndarray:
    from ..lie import so3

    M = np.eye(4)
    M[:3, :3] = np.asarray(so3.to_matrix(np.asarray(T[3:], dtype=np.float64)))
    M[:3, 3] = T[:3]
    return M


def _mkparent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _write_text(path: Path, text: str) -> None:
    with open(_mkparent(path), "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


def write_sequence(folder: PathLike, sim_seq, *, t0_ns: int = 0) -> Path:
    """Write a :class:`jaxvio.sim.SimSequence` as an ASL folder (module docstring).

    Stamps are ``t0_ns + round(t · 10⁹)`` ns; values are written with the shortest
    decimal that reads back to the same float64.  The ground truth is the simulator's
    at IMU rate (true biases included); ``features/data.csv`` holds the noisy
    observations; ``jaxvio.yaml`` gravity and the simulation settings.  Existing files
    of the layout are overwritten.  Returns the ``mav0`` folder.
    """
    from ..sim import SimSequence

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
    with open(_mkparent(mav0 / "cam0" / "data.csv"), "w", encoding="utf-8", newline="\n") as f:
        f.write("#timestamp [ns],filename\n")
        for st in ts_cam:
            f.write(f"{int(st)},{int(st)}.png\n")
    feat = np.column_stack([s.obs_landmark.astype(np.float64), s.obs_uv])
    with open(_mkparent(mav0 / "features" / "data.csv"), "w", encoding="utf-8", newline="\n") as f:
        f.write("#timestamp [ns], landmark_id, u, v\n")
        for fr, row in zip(s.obs_frame, feat):
            f.write(f"{int(ts_cam[fr])},{int(row[0])},{_fmt(row[1])},{_fmt(row[2])}\n")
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
