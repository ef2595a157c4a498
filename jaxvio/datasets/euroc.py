"""Readers for the EuRoC MAV dataset's ASL format, and TUM trajectories.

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
* :func:`read_sensor_yaml` — ASL ``sensor.yaml`` (OpenCV-style YAML with a
  ``%YAML:1.0`` first line): ``T_BS`` (4×4, from its row-major ``data:`` list),
  ``rate_hz``, the IMU noise model and the camera intrinsics.  A small parser for the
  subset of YAML these files use is built in (PyYAML is not a dependency).
* :func:`read_tum` / :func:`write_tum` — TUM RGB-D trajectories,
  ``timestamp tx ty tz qx qy qz qw`` (seconds; quaternion scalar *last*).

Timestamps.  EuRoC stamps are integer nanoseconds (about 1.4e18).  They are kept as
``int64`` (``timestamps_ns``) and the float time ``t`` [s] is computed as
``(timestamps_ns − t0_ns) / 1e9`` with the subtraction done in integers: at this
magnitude float64 resolves only 256 ns steps, and float32 nothing useful at all.
``t0_ns`` defaults to the file's first stamp; pass the same ``t0_ns`` to several
readers to put IMU and ground truth on one time base.  TUM stamps (decimal seconds)
are parsed digit by digit into exact integer nanoseconds the same way.

Quaternions are returned as stored in jaxvio's order ``[w, x, y, z]`` (converted from
``xyzw`` for TUM) and are not renormalized: the files carry 6 decimals.
``poses`` gives ``[p, q]`` (N, 7) with unit quaternions.

Parsing is tolerant of ``#`` comment lines, blank lines, a header line without ``#``,
spaces around fields and CRLF line endings.  A malformed row raises ``ValueError``
naming the file and the 1-based line number.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DATA_DIR",
    "ImuData",
    "GroundTruth",
    "TumTrajectory",
    "SensorConfig",
    "read_imu",
    "read_groundtruth",
    "read_sensor_yaml",
    "parse_yaml",
    "read_tum",
    "write_tum",
    "shipped",
]

#: The EuRoC test slice shipped with jaxvio (``jaxvio/data/euroc``).
DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "euroc"

PathLike = str | os.PathLike


def shipped(*parts: str) -> Path:
    """Path of a file of the shipped slice, e.g. ``shipped("V1_02_segment", "imu0.csv")``."""
    p = DATA_DIR.joinpath(*parts)
    if not p.exists():
        raise FileNotFoundError(p)
    return p


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------


def _unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@dataclass(frozen=True)
class ImuData:
    """IMU samples: ``timestamps_ns`` (N,) int64, ``t`` (N,) float64 seconds since
    ``t0_ns``, ``gyro`` (N, 3) [rad/s], ``acc`` (N, 3) [m/s²]."""

    timestamps_ns: np.ndarray
    t: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    t0_ns: int
    path: str = ""

    def __len__(self) -> int:
        return int(self.timestamps_ns.shape[0])


@dataclass(frozen=True)
class GroundTruth:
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

    def __len__(self) -> int:
        return int(self.timestamps_ns.shape[0])

    @property
    def poses(self) -> np.ndarray:
        """``T_RS`` as poses (N, 7) ``[p, q]`` with normalized quaternions."""
        return np.concatenate([self.p, _unit(self.q)], axis=1)

    @property
    def speed_bias(self) -> np.ndarray | None:
        """(N, 9) ``[v, b_a, b_g]`` in jaxvio's speed-bias order (note: b_a first)."""
        if self.v is None:
            return None
        return np.concatenate([self.v, self.bias_acc, self.bias_gyro], axis=1)


@dataclass(frozen=True)
class TumTrajectory:
    """A TUM trajectory: ``timestamps_ns`` (N,) int64 (exact), ``t`` (N,) [s] since
    ``t0_ns``, ``p`` (N, 3), ``q`` (N, 4) ``[w, x, y, z]``."""

    timestamps_ns: np.ndarray
    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    t0_ns: int
    path: str = ""

    def __len__(self) -> int:
        return int(self.timestamps_ns.shape[0])

    @property
    def poses(self) -> np.ndarray:
        return np.concatenate([self.p, _unit(self.q)], axis=1)


@dataclass(frozen=True)
class SensorConfig:
    """An ASL ``sensor.yaml``.

    ``T_BS`` (4, 4) maps sensor to body (``x_B = T_BS x_S``), ``None`` if absent.
    IMU noise model, continuous-time, as in the file: ``gyroscope_noise_density``
    [rad/s/√Hz], ``gyroscope_random_walk`` [rad/s²/√Hz],
    ``accelerometer_noise_density`` [m/s²/√Hz], ``accelerometer_random_walk``
    [m/s³/√Hz].  Camera: ``resolution`` ``(width, height)``, ``intrinsics``
    ``(fu, fv, cu, cv)``, models and ``distortion_coefficients``.  Missing keys are
    ``None``; ``raw`` holds every parsed key.
    """

    raw: dict = field(repr=False)
    path: str = ""
    sensor_type: str | None = None
    comment: str | None = None
    T_BS: np.ndarray | None = None
    rate_hz: float | None = None
    gyroscope_noise_density: float | None = None
    gyroscope_random_walk: float | None = None
    accelerometer_noise_density: float | None = None
    accelerometer_random_walk: float | None = None
    resolution: tuple | None = None
    intrinsics: np.ndarray | None = None
    camera_model: str | None = None
    distortion_model: str | None = None
    distortion_coefficients: np.ndarray | None = None

    @property
    def T_BS_pose(self) -> np.ndarray | None:
        """``T_BS`` as a jaxvio pose (7,) ``[p, q]`` (``q`` with ``w ≥ 0``)."""
        if self.T_BS is None:
            return None
        from .. import so3

        R = self.T_BS[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0:
            raise ValueError(f"{self.path}: T_BS's upper-left 3x3 block is not a rotation matrix "
                             "(orthonormal, det +1, to 1e-6); check the matrix data")
        return np.concatenate([self.T_BS[:3, 3], np.asarray(so3.from_matrix(R), dtype=np.float64)])

    def imu_noise(self):
        """The IMU noise model as a ``jaxvio.imu.ImuNoise`` (continuous densities)."""
        if self.gyroscope_noise_density is None:
            raise ValueError(f"{self.path}: not an IMU sensor file (no noise densities)")
        for key in ("gyroscope_random_walk", "accelerometer_noise_density", "accelerometer_random_walk"):
            if getattr(self, key) is None:
                raise ValueError(f"{self.path}: {key} is missing; an IMU sensor file needs all four noise values")
        from ..imu import ImuNoise

        return ImuNoise(
            acc_noise_density=self.accelerometer_noise_density,
            gyro_noise_density=self.gyroscope_noise_density,
            acc_random_walk=self.accelerometer_random_walk,
            gyro_random_walk=self.gyroscope_random_walk,
        )


# ---------------------------------------------------------------------------
# CSV parsing
# ---------------------------------------------------------------------------


def _read_lines(path: PathLike) -> list[str]:
    with open(path, "r", encoding="utf-8", newline=None) as f:  # universal newlines
        return f.read().splitlines()


def _parse_int(tok: str, path, lineno) -> int:
    tok = tok.strip()
    if not re.fullmatch(r"[+-]?\d+", tok):
        raise ValueError(f"{path}:{lineno}: timestamp {tok!r} is not an integer number of nanoseconds")
    return int(tok)


def _parse_float(tok: str, path, lineno, col) -> float:
    try:
        x = float(tok)
    except ValueError:
        raise ValueError(f"{path}:{lineno}: column {col + 1}: cannot parse {tok.strip()!r} as a number") from None
    if not math.isfinite(x):
        raise ValueError(f"{path}:{lineno}: column {col + 1}: non-finite value {tok.strip()!r}")
    return x


def _looks_like_header(line: str) -> bool:
    return re.search(r"[A-DF-Za-df-z_]", line) is not None  # letters other than an exponent 'e'


def _read_table(path: PathLike, ncols: tuple[int, ...], sep: str | None, int_first: bool):
    """Rows of a numeric table: ``(first_column, rest (N, ncols − 1), n_columns)``.

    Blank lines and ``#`` lines are skipped, and so is a first content line that
    looks like a header.  Every row must have the same number of columns, one of
    ``ncols``.
    """
    path = str(path)
    firsts, rows = [], []
    width = None
    seen_content = False
    for lineno, line in enumerate(_read_lines(path), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if not seen_content:
            seen_content = True
            if _looks_like_header(s):
                continue
        toks = s.split(sep)
        if sep is not None:
            toks = [t.strip() for t in toks]
            if toks and toks[-1] == "":  # tolerate a trailing separator
                toks = toks[:-1]
        n = len(toks)
        if width is None:
            if n not in ncols:
                want = " or ".join(str(c) for c in ncols)
                raise ValueError(f"{path}:{lineno}: expected {want} columns, got {n}")
            width = n
        elif n != width:
            raise ValueError(f"{path}:{lineno}: expected {width} columns like the rows above, got {n}")
        firsts.append(_parse_int(toks[0], path, lineno) if int_first else toks[0])
        rows.append([_parse_float(tok, path, lineno, c) for c, tok in enumerate(toks[1:], start=1)])
        rows[-1].append(lineno)
    if width is None:
        raise ValueError(f"{path}: no data rows")
    data = np.asarray(rows, dtype=np.float64)
    return firsts, data[:, :-1], data[:, -1].astype(np.int64), width


def _timestamps(values, path, linenos, t0_ns, check_monotonic):
    ts = np.asarray(values, dtype=np.int64)
    if check_monotonic and ts.shape[0] > 1:
        bad = np.nonzero(np.diff(ts) <= 0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(
                f"{path}:{linenos[i]}: timestamp {ts[i]} is not after the previous one ({ts[i - 1]})"
            )
    t0 = int(ts[0]) if t0_ns is None else int(t0_ns)
    t = (ts - np.int64(t0)).astype(np.float64) / 1e9
    return ts, t, t0


def _check_quaternions(q: np.ndarray, path, linenos, order: str) -> None:
    """``ValueError`` naming the line of the first quaternion whose norm is off 1 by more than 1e-3.

    Files carry 6-9 digits (EuRoC ground truth is off unit norm by up to 2e-5); a
    norm far from 1 means a wrong column layout or a broken row, not round-off.
    """
    norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{path}:{linenos[i]}: the quaternion {order} has norm {norms[i]:.6g}, not a rotation "
                         f"({bad.size} such row(s)); check the column order")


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


# ---------------------------------------------------------------------------
# TUM
# ---------------------------------------------------------------------------


def _seconds_to_ns(tok: str, path, lineno) -> int:
    m = re.fullmatch(r"([+-]?)(\d*)(?:\.(\d*))?", tok)
    if m is None or (m.group(2) == "" and not m.group(3)):
        # fall back for exponent notation (rare in TUM files); exact to float precision
        x = _parse_float(tok, path, lineno, 0)
        return int(round(x * 1e9))
    sign = -1 if m.group(1) == "-" else 1
    whole = int(m.group(2) or "0")
    frac = (m.group(3) or "")[:9].ljust(9, "0")
    rest = (m.group(3) or "")[9:]
    ns = whole * 1_000_000_000 + int(frac)
    if rest and rest[0] >= "5":
        ns += 1
    return sign * ns


def read_tum(path: PathLike, t0_ns: int | None = None, check_monotonic: bool = True) -> TumTrajectory:
    """Read a TUM trajectory ``timestamp tx ty tz qx qy qz qw`` (whitespace separated).

    Timestamps are decimal seconds, converted exactly to ``int64`` nanoseconds.  The
    quaternion is returned as ``[w, x, y, z]``.
    """
    firsts, x, linenos, _ = _read_table(path, (8,), None, False)
    ns = [_seconds_to_ns(tok, path, ln) for tok, ln in zip(firsts, linenos)]
    ts, t, t0 = _timestamps(ns, path, linenos, t0_ns, check_monotonic)
    q = np.ascontiguousarray(x[:, [6, 3, 4, 5]])
    _check_quaternions(q, path, linenos, "qx qy qz qw (columns 5-8)")
    return TumTrajectory(ts, t, np.ascontiguousarray(x[:, 0:3]), q, t0, str(path))


def write_tum(path: PathLike, timestamps, p, q, *, header: bool = True, digits: int = 9) -> None:
    """Write a TUM trajectory; ``q`` (N, 4) is ``[w, x, y, z]`` (written as ``qx qy qz qw``).

    ``timestamps``: an integer array is taken as nanoseconds and written exactly
    with 9 decimals; a float array as seconds, written with 9 decimals
    (``%.9f``).  ``digits`` sets the decimals of the pose values.
    """
    ts = np.asarray(timestamps)
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    if not (ts.ndim == 1 and ts.shape[0] == p.shape[0] == q.shape[0]):
        raise ValueError(f"write_tum: need timestamps (N,), p (N, 3), q (N, 4); got {ts.shape}, {p.shape}, {q.shape}")
    if np.issubdtype(ts.dtype, np.integer):
        stamps = [f"{'-' if s < 0 else ''}{abs(int(s)) // 1_000_000_000}.{abs(int(s)) % 1_000_000_000:09d}" for s in ts]
    else:
        stamps = [f"{float(s):.9f}" for s in ts]
    fmt = f"%.{int(digits)}f"
    with open(path, "w", encoding="utf-8") as f:
        if header:
            f.write("# timestamp tx ty tz qx qy qz qw\n")
        for s, pi, qi in zip(stamps, p, q):
            vals = [pi[0], pi[1], pi[2], qi[1], qi[2], qi[3], qi[0]]
            f.write(s + " " + " ".join(fmt % v for v in vals) + "\n")


# ---------------------------------------------------------------------------
# A minimal YAML subset (OpenCV / ASL sensor.yaml files)
# ---------------------------------------------------------------------------


def _strip_comment(line: str) -> str:
    # A '#' starts a comment at the line start or after whitespace, outside quotes.
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            return line[:i].rstrip()
    return line.rstrip()


def _scalar(tok: str) -> Any:
    s = tok.strip()
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
        return s[1:-1]
    low = s.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("null", "~", ""):
        return None
    if re.fullmatch(r"[+-]?\d+", s):
        return int(s)
    try:
        return float(s)
    except ValueError:
        return s


def _flow_list(text: str, path, lineno) -> list:
    inner = text.strip()
    if not (inner.startswith("[") and inner.endswith("]")):
        raise ValueError(f"{path}:{lineno}: malformed list {text.strip()!r}")
    inner = inner[1:-1].strip()
    if "[" in inner or "]" in inner:
        raise ValueError(f"{path}:{lineno}: nested lists are not supported")
    if not inner:
        return []
    return [_scalar(x) for x in inner.split(",")]


def parse_yaml(text: str, path: str = "<string>") -> dict:
    """Parse the YAML subset of ASL/OpenCV sensor files into a dict.

    Supported: ``%`` directives and ``---`` (skipped), ``#`` comments, block
    mappings nested by indentation, scalars (int, float, bool, null, plain or
    quoted strings) and flow lists ``[a, b, ...]`` that may span several lines.
    Anything else raises ``ValueError`` naming the line.
    """
    root: dict = {}
    stack: list[tuple[int, dict]] = [(-1, root)]  # (indent of keys, mapping)
    pending: tuple[int, dict, str] | None = None  # key waiting for its nested mapping
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        lineno = i + 1
        raw = lines[i].replace("\t", "    ")
        i += 1
        if raw.lstrip().startswith("%") or raw.strip() in ("---", "..."):
            continue
        line = _strip_comment(raw)
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        body = line.strip()
        if body.startswith("- "):
            raise ValueError(f"{path}:{lineno}: block sequences are not supported")
        m = re.fullmatch(r"([^:\s][^:]*?)\s*:(?:\s+(.*))?", body)
        if m is None:
            raise ValueError(f"{path}:{lineno}: expected 'key: value', got {body!r}")
        key, value = m.group(1).strip(), (m.group(2) or "").strip()
        if pending is not None:
            p_indent, p_map, p_key = pending
            pending = None
            if indent > p_indent:
                child: dict = {}
                p_map[p_key] = child
                stack.append((indent, child))
            else:
                p_map[p_key] = None
        while stack and indent < stack[-1][0]:
            stack.pop()
        if not stack or indent != stack[-1][0]:
            if stack and stack[-1][0] == -1 and len(stack) == 1:
                stack[-1] = (indent, root)  # first key fixes the top-level indent
            else:
                raise ValueError(f"{path}:{lineno}: inconsistent indentation")
        mapping = stack[-1][1]
        if key in mapping:
            raise ValueError(f"{path}:{lineno}: duplicate key {key!r}")
        if value == "":
            mapping[key] = None
            pending = (indent, mapping, key)
        elif value.startswith("["):
            start = lineno
            while value.count("[") > value.count("]"):
                if i >= len(lines):
                    raise ValueError(f"{path}:{start}: unterminated list for key {key!r}")
                value += " " + _strip_comment(lines[i]).strip()
                i += 1
            mapping[key] = _flow_list(value, path, start)
        elif value.startswith("{"):
            raise ValueError(f"{path}:{lineno}: flow mappings are not supported")
        else:
            mapping[key] = _scalar(value)
    return root


def _opt_float(d: dict, key: str, path) -> float | None:
    if key not in d or d[key] is None:
        return None
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{path}: {key} must be a number, got {v!r}")
    return float(v)


def _matrix(d: Any, key: str, path) -> np.ndarray:
    if not isinstance(d, dict) or "data" not in d:
        raise ValueError(f"{path}: {key} must be a mapping with rows, cols and data")
    data = d["data"]
    if not isinstance(data, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in data):
        raise ValueError(f"{path}: {key}.data must be a list of numbers")
    rows, cols = d.get("rows", 4), d.get("cols", 4)
    if (rows, cols) != (4, 4) or len(data) != 16:
        raise ValueError(f"{path}: {key} must be 4x4 with 16 values, got rows={rows}, cols={cols}, {len(data)} values")
    return np.asarray(data, dtype=np.float64).reshape(4, 4)


def read_sensor_yaml(path: PathLike) -> SensorConfig:
    """Read an ASL ``sensor.yaml`` (IMU, camera, ground truth or body file)."""
    path = str(path)
    with open(path, "r", encoding="utf-8") as f:
        d = parse_yaml(f.read(), path)
    T_BS = _matrix(d["T_BS"], "T_BS", path) if "T_BS" in d else None
    res = d.get("resolution")
    intr = d.get("intrinsics")
    dist = d.get("distortion_coefficients")
    return SensorConfig(
        raw=d,
        path=path,
        sensor_type=d.get("sensor_type"),
        comment=None if d.get("comment") is None else str(d.get("comment")),
        T_BS=T_BS,
        rate_hz=_opt_float(d, "rate_hz", path),
        gyroscope_noise_density=_opt_float(d, "gyroscope_noise_density", path),
        gyroscope_random_walk=_opt_float(d, "gyroscope_random_walk", path),
        accelerometer_noise_density=_opt_float(d, "accelerometer_noise_density", path),
        accelerometer_random_walk=_opt_float(d, "accelerometer_random_walk", path),
        resolution=None if res is None else tuple(int(x) for x in res),
        intrinsics=None if intr is None else np.asarray(intr, dtype=np.float64),
        camera_model=d.get("camera_model"),
        distortion_model=d.get("distortion_model"),
        distortion_coefficients=None if dist is None else np.asarray(dist, dtype=np.float64),
    )
