"""Reading a sequence folder (:func:`load_sequence`), the layout of :mod:`jaxvio.datasets.sequence`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import euroc
from ..euroc.text import PathLike, _no_rows, _parse_int, _read_lines, _read_table, _read_text, _rows, _timestamps

SHIPPED_SENSORS = euroc.DATA_DIR / "sensors"
_GT_CSV_NAMES = ("gt0.csv", "data.csv")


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
    """A loaded sequence (the files: :mod:`jaxvio.datasets.sequence`).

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


def read_frame_times(path: PathLike) -> np.ndarray:
    """Frame stamps (F,) int64 of a ``cam0/data.csv`` (``#timestamp [ns], filename``;
    the filename column is optional and ignored).  Stamps must strictly increase."""
    path = str(path)
    stamps, linenos = [], []
    lines = _read_lines(path)
    for lineno, _, toks in _rows(lines, ","):
        if len(toks) > 2:
            raise ValueError(f"{path}:{lineno}: expected 'timestamp [ns], filename', got {len(toks)} columns")
        stamps.append(_parse_int(toks[0], path, lineno))
        linenos.append(lineno)
    if not stamps:
        raise _no_rows(path, lines, "frame")
    ts, _, _ = _timestamps(stamps, path, linenos, None, True)
    return ts


def read_features(path: PathLike, cam_timestamps_ns: np.ndarray) -> Features:
    """Read ``features/data.csv`` (``#timestamp [ns], landmark_id, u, v``).

    Every timestamp must be one of ``cam_timestamps_ns`` (the ``cam0`` frames),
    landmark ids non-negative integers, and a landmark at most once per frame;
    a row that breaks this raises ``ValueError`` naming the file and line.  The
    result is sorted by frame (stable: the file's order within a frame).
    """
    path = str(path)
    firsts, x, linenos, _ = _read_table(path, (4,), ",", True)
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
    return euroc.parse_yaml(_read_text(path), str(path))


def _gravity(meta: dict, path: Path) -> np.ndarray:
    from ...imu import G_W

    g = meta.get("gravity")
    if g is None:
        return np.asarray(G_W, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64) if isinstance(g, list) else None
    if g is None or g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"{path}: gravity must be a list of three numbers [gx, gy, gz] (g_w, z up)")
    return g


def load_sequence(path: PathLike, *, sensors: PathLike | None = None, groundtruth: PathLike | None = None) -> Sequence:
    """Load a sequence folder: the ASL layout (``path/mav0/...`` or ``path`` being the
    ``mav0`` folder) or a flat folder with ``imu0.csv`` (:mod:`jaxvio.datasets.sequence`).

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
