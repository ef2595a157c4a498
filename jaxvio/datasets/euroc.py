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
  ``rate_hz``, the IMU noise model and the camera intrinsics.  Read with PyYAML's
  safe loader, numbers as decimals (:func:`parse_yaml`); text that is not YAML
  raises ``ValueError`` with the line PyYAML points at, and a value of the wrong
  type, shape or range one with the line of its key.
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

Parsing is tolerant of ``#`` comment lines, blank lines, a header line without ``#``
(a first line whose first field has letters and no digit), spaces and tabs around
fields and CRLF line endings.  Numbers are ASCII decimals (sign, point, exponent) with
a finite float64 value: ``1e300`` is read, ``1e400``, nan, inf, ``1_0`` and non-ASCII
digits are refused; timestamps must fit int64 nanoseconds.  A malformed row, a byte
that is not UTF-8 or a file without data rows raises ``ValueError`` naming the file
and the 1-based line number (``<file>:<line>: ...``).
"""

from __future__ import annotations

import decimal
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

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
        from ..lie import so3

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


_LINE_BREAK = re.compile(r"\r\n|\r|\n")  # universal newlines, as ``open(newline=None)``
#: A number in a data field: ASCII decimal digits with an optional sign, point and
#: exponent (``1e300`` is valid; ``1e400`` overflows to inf and is refused), or the
#: words nan / inf / infinity (recognized so that they are refused as non-finite).
#: Not accepted, although Python's ``float`` takes them: ``1_000``, non-ASCII digits,
#: surrounding control characters.
_NUMBER = re.compile(r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)", re.IGNORECASE)
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_NUMERIC_ROW = re.compile(r"[0-9eE+\-.,\t ]*")  # a row of only these needs no per-field syntax check


def _split_lines(text: str) -> list[str]:
    lines = _LINE_BREAK.split(text)
    if lines and lines[-1] == "":
        lines.pop()  # the final newline ends the last line; it does not start another
    return lines


def _read_text(path: PathLike) -> str:
    """The file as text (UTF-8); undecodable bytes raise ``ValueError`` naming the line."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        lineno = len(_LINE_BREAK.split(data[: e.start].decode("utf-8")))
        raise ValueError(f"{path}:{lineno}: byte 0x{data[e.start]:02x} is not UTF-8 text; "
                         "the file is damaged or not a text file") from None


def _read_lines(path: PathLike) -> list[str]:
    """The lines of a text file (``\n``, ``\r\n`` or ``\r`` end a line; nothing else does)."""
    return _split_lines(_read_text(path))


def _parse_int(tok: str, path, lineno) -> int:
    tok = tok.strip(" \t")
    if not re.fullmatch(r"[+-]?[0-9]+", tok):
        raise ValueError(f"{path}:{lineno}: timestamp {tok!r} is not an integer number of nanoseconds")
    v = int(tok)
    if not _INT64_MIN <= v <= _INT64_MAX:
        raise ValueError(f"{path}:{lineno}: timestamp {tok} is out of the int64 range of nanoseconds")
    return v


def _parse_float(tok: str, path, lineno, col, strict: bool = True) -> float:
    """``strict=False`` skips the syntax check, for a row of only number characters
    (:data:`_NUMERIC_ROW`), where ``float`` accepts exactly :data:`_NUMBER`."""
    tok = tok.strip(" \t")
    try:
        if strict and not _NUMBER.fullmatch(tok):
            raise ValueError
        x = float(tok)
    except ValueError:
        raise ValueError(f"{path}:{lineno}: column {col + 1}: cannot parse {tok!r} as a number") from None
    if not math.isfinite(x):
        raise ValueError(f"{path}:{lineno}: column {col + 1}: non-finite value {tok!r} "
                         "(nan, inf, or beyond the float64 range)")
    return x


def _looks_like_header(first_field: str) -> bool:
    """A header's first field has a letter and no digit (``#timestamp [ns]``, ``time(ns)``);
    a damaged number such as ``14037x5523`` keeps its digits and is a data row."""
    return re.search(r"[A-Za-z_]", first_field) is not None and re.search(r"[0-9]", first_field) is None


def _split_fields(s: str, sep: str | None) -> list[str]:
    if sep is None:
        return re.split(r"[ \t]+", s)
    toks = [t.strip(" \t") for t in s.split(sep)]
    if toks and toks[-1] == "":  # tolerate a trailing separator
        toks = toks[:-1]
    return toks


def _read_table(path: PathLike, ncols: tuple[int, ...], sep: str | None, int_first: bool):
    """Rows of a numeric table: ``(first_column, rest (N, ncols − 1), n_columns)``.

    Blank lines and ``#`` lines are skipped, and so is a first content line that
    looks like a header (:func:`_looks_like_header`).  Every row must have the same
    number of columns, one of ``ncols``.
    """
    path = str(path)
    firsts, rows = [], []
    width = None
    seen_content = False
    lines = _read_lines(path)
    for lineno, line in enumerate(lines, start=1):
        s = line.strip(" \t")
        if not s or s.startswith("#"):
            continue
        toks = _split_fields(s, sep)
        if not seen_content:
            seen_content = True
            if _looks_like_header(toks[0]):
                continue
        n = len(toks)
        if width is None:
            if n not in ncols:
                want = " or ".join(str(c) for c in ncols)
                raise ValueError(f"{path}:{lineno}: expected {want} columns, got {n}")
            width = n
        elif n != width:
            raise ValueError(f"{path}:{lineno}: expected {width} columns like the rows above, got {n}")
        firsts.append(_parse_int(toks[0], path, lineno) if int_first else toks[0])
        strict = _NUMERIC_ROW.fullmatch(s) is None
        rows.append([_parse_float(tok, path, lineno, c, strict) for c, tok in enumerate(toks[1:], start=1)])
        rows[-1].append(lineno)
    if width is None:
        raise ValueError(f"{path}:{max(len(lines), 1)}: no data rows (the file ends at line {len(lines)} with only "
                         "comments, blank lines or a header)")
    data = np.asarray(rows, dtype=np.float64)
    return firsts, data[:, :-1], data[:, -1].astype(np.int64), width


def _timestamps(values, path, linenos, t0_ns, check_monotonic):
    ts = np.asarray(values, dtype=np.int64)
    if check_monotonic and ts.shape[0] > 1:
        bad = np.nonzero(ts[1:] <= ts[:-1])[0]  # not np.diff: it wraps around for stamps far apart
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(
                f"{path}:{linenos[i]}: timestamp {ts[i]} is not after the previous one ({ts[i - 1]})"
            )
    t0 = int(ts[0]) if t0_ns is None else int(t0_ns)
    if _INT64_MIN <= int(ts.min()) - t0 and int(ts.max()) - t0 <= _INT64_MAX:
        t = (ts - np.int64(t0)).astype(np.float64) / 1e9
    else:  # the differences overflow int64: exact integers in Python, then float
        t = np.array([float(int(s) - t0) for s in ts], dtype=np.float64) / 1e9
    return ts, t, t0


def _check_quaternions(q: np.ndarray, path, linenos, order: str) -> None:
    """``ValueError`` naming the line of the first quaternion whose norm is off 1 by more than 1e-3.

    Files carry 6-9 digits (EuRoC ground truth is off unit norm by up to 2e-5); a
    norm far from 1 means a wrong column layout or a broken row, not round-off.
    """
    with np.errstate(over="ignore"):  # a huge component: the norm is inf, and refused below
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
    m = re.fullmatch(r"([+-]?)([0-9]*)(?:\.([0-9]*))?", tok)
    if m is None or (m.group(2) == "" and not m.group(3)):
        # exponent notation (rare in TUM files): checked as a number, then converted exactly
        _parse_float(tok, path, lineno, 0)
        ns = int((decimal.Decimal(tok) * 1_000_000_000).to_integral_value(rounding=decimal.ROUND_HALF_UP))
    else:
        sign = -1 if m.group(1) == "-" else 1
        whole = int(m.group(2) or "0")
        frac = (m.group(3) or "")[:9].ljust(9, "0")
        rest = (m.group(3) or "")[9:]
        ns = whole * 1_000_000_000 + int(frac)
        if rest and rest[0] >= "5":
            ns += 1
        ns *= sign
    if not _INT64_MIN <= ns <= _INT64_MAX:
        raise ValueError(f"{path}:{lineno}: timestamp {tok} s is out of the int64 range of nanoseconds")
    return ns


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
# sensor.yaml: PyYAML with jaxvio's scalar rules
# ---------------------------------------------------------------------------

_TAG = "tag:yaml.org,2002:"
#: Numbers in sensor files are decimals.  PyYAML's YAML 1.1 rules would read
#: ``1e-05`` (how Python writes a float, so how write_sequence writes one) and
#: ``-.5`` as strings, ``010`` as octal 8 and ``1_0`` or ``1:30`` as integers.
_YAML_INT = re.compile(r"[-+]?[0-9]+\Z")
_YAML_FLOAT = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")
#: OpenCV's first line.  It is not YAML (``%YAML 1.0`` would need a ``---`` after it).
_OPENCV_HEADER = re.compile(r"%YAML[: ]1\.[0-9]+ *")


class _SensorLoader(yaml.SafeLoader):
    """PyYAML's safe loader, restricted.  Untagged plain scalars: null (``~``, ``null``,
    empty) and booleans as in YAML 1.1, decimal integers and floats (:data:`_YAML_INT`,
    :data:`_YAML_FLOAT`), anything else (and anything quoted) a string.  Timestamps,
    merge keys, sets, binary and other types are refused; so is a key given twice.
    OpenCV's ``!!opencv-matrix`` (rows, cols, dt, data) reads as a plain mapping."""

    yaml_implicit_resolvers = {first: [(tag, rx) for tag, rx in resolvers if tag in (_TAG + "bool", _TAG + "null")]
                               for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
    yaml_constructors = {}

    def construct_typed_scalar(self, node):
        """A null, bool, int or float.  With an explicit tag (``!!int 5``) the text
        must be one that gets that type untagged (or an integer, for ``!!float``)."""
        text = self.construct_scalar(node)
        untagged = self.resolve(yaml.ScalarNode, text, (True, False))
        if untagged != node.tag and (untagged, node.tag) != (_TAG + "int", _TAG + "float"):
            raise yaml.constructor.ConstructorError(None, None, f"{text!r} is not a valid {node.tag[len(_TAG):]}",
                                                    node.start_mark)
        kind = node.tag[len(_TAG):]
        if kind == "int":
            return int(text)
        if kind == "float":
            return float(text)  # may overflow to inf; read_sensor_yaml refuses that
        return None if kind == "null" else self.bool_values[text.lower()]

    def construct_mapping(self, node, deep=False):
        mapping = super().construct_mapping(node, deep=deep)
        if len(mapping) < len(node.value):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    raise yaml.constructor.ConstructorError("while constructing a mapping", node.start_mark,
                                                            f"found duplicate key {key!r}", key_node.start_mark)
                seen.add(key)
        return mapping


_SensorLoader.add_implicit_resolver(_TAG + "int", _YAML_INT, list("-+0123456789"))
_SensorLoader.add_implicit_resolver(_TAG + "float", _YAML_FLOAT, list("-+.0123456789"))
for _kind in ("null", "bool", "int", "float"):
    _SensorLoader.add_constructor(_TAG + _kind, _SensorLoader.construct_typed_scalar)
_SensorLoader.add_constructor(_TAG + "str", yaml.SafeLoader.construct_yaml_str)
_SensorLoader.add_constructor(_TAG + "seq", yaml.SafeLoader.construct_yaml_seq)
for _kind in ("map", "opencv-matrix"):
    _SensorLoader.add_constructor(_TAG + _kind, yaml.SafeLoader.construct_yaml_map)
_SensorLoader.add_constructor(None, yaml.SafeLoader.construct_undefined)


def _line_at(text: str, index: int) -> int:
    """The 1-based line (``\\n``, ``\\r\\n`` or ``\\r`` end one) of character ``index``,
    at most the last line."""
    return min(len(_LINE_BREAK.split(text[:index])), max(len(_split_lines(text)), 1))


def _yaml_error(e: yaml.YAMLError, text: str, path: str) -> ValueError:
    """PyYAML's error as ``<file>:<line>: <problem> (<context>, which starts on line <n>)``."""
    if isinstance(e, yaml.reader.ReaderError):  # a character YAML does not allow
        return ValueError(f"{path}:{_line_at(text, e.position)}: character U+{e.character:04X} is not allowed "
                          "in YAML (control characters but tab and line breaks)")
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    if mark is None:
        return ValueError(f"{path}: not valid YAML: {e}")
    msg = f"{path}:{_line_at(text, mark.index)}: {e.problem or e.context}"
    if e.problem and e.context and e.context_mark is not None:
        msg += f" ({e.context}, which starts on line {_line_at(text, e.context_mark.index)})"
    return ValueError(msg)


def _load_yaml(text: str, path: str) -> tuple[dict, dict]:
    """``(mapping, lines)`` of a YAML document (:class:`_SensorLoader`'s rules; an
    OpenCV ``%YAML:1.0`` first line is skipped).  ``lines`` maps the path of each key
    of the top level and of the mappings right under it (a tuple) to its 1-based line."""
    first = _LINE_BREAK.split(text, 1)[0]
    if _OPENCV_HEADER.fullmatch(first):
        text = " " * len(first) + text[len(first):]  # blanked: PyYAML's marks keep their offsets
    loader = None
    try:
        loader = _SensorLoader(text)
        node = loader.get_single_node()
        if node is None:
            return {}, {}
        if not isinstance(node, yaml.MappingNode):
            got = "a list" if isinstance(node, yaml.SequenceNode) else f"the value {node.value!r}"
            raise ValueError(f"{path}:{_line_at(text, node.start_mark.index)}: expected 'key: value' entries, "
                             f"got {got}")
        where = {}
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode):
                where[(key.value,)] = _line_at(text, key.start_mark.index)
                for sub, _ in value.value if isinstance(value, yaml.MappingNode) else ():
                    if isinstance(sub, yaml.ScalarNode):
                        where[(key.value, sub.value)] = _line_at(text, sub.start_mark.index)
        return loader.construct_document(node), where
    except yaml.YAMLError as e:
        raise _yaml_error(e, text, path) from None
    finally:
        if loader is not None:
            loader.dispose()


def parse_yaml(text: str, path: str = "<string>") -> dict:
    """Parse a YAML mapping such as an ASL/OpenCV sensor file into a dict, with PyYAML.

    Scalars: null, booleans, decimal integers and floats (``1e-05`` too), strings;
    an OpenCV ``%YAML:1.0`` first line is skipped; a duplicate key, a tag other than
    the standard ones and ``!!opencv-matrix``, or text that is not YAML raises
    ``ValueError`` ``<path>:<line>: ...`` (the line PyYAML points at).  Empty text
    gives ``{}``.
    """
    return _load_yaml(text, path)[0]


def _is_number(v) -> bool:
    """An int or float (not a bool) with a finite float64 value (a 400-digit int has none)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _opt_float(d: dict, key: str, path, where: dict, minimum: float = -math.inf,
               strict: bool = False) -> float | None:
    if key not in d or d[key] is None:
        return None
    v = d[key]
    if not _is_number(v) or v < minimum or (strict and v == minimum):
        bound = f" {'>' if strict else '>='} {minimum:g}" if minimum > -math.inf else ""
        raise ValueError(f"{path}:{where.get((key,), 0)}: {key} must be a finite number{bound}, got {v!r}")
    return float(v)


def _number_list(d: dict, key: str, path, where: dict, length: int | None = None,
                 integer: bool = False) -> list | None:
    if key not in d or d[key] is None:
        return None
    v = d[key]
    ok = isinstance(v, list) and all(_is_number(x) and (not integer or (isinstance(x, int) and x >= 1)) for x in v)
    if not ok or (length is not None and len(v) != length):
        what = "positive integers" if integer else "finite numbers"
        n = f"{length} " if length is not None else ""
        raise ValueError(f"{path}:{where.get((key,), 0)}: {key} must be a list of {n}{what}, got {v!r}")
    return v


def _matrix(d: Any, key: str, path, where: dict) -> np.ndarray:
    line = where.get((key,), 0)
    if not isinstance(d, dict) or "data" not in d:
        raise ValueError(f"{path}:{line}: {key} must be a mapping with rows, cols and data")
    data = d["data"]
    if not isinstance(data, list) or not all(_is_number(x) for x in data):
        raise ValueError(f"{path}:{where.get((key, 'data'), line)}: {key}.data must be a list of finite numbers")
    rows, cols = d.get("rows", 4), d.get("cols", 4)
    if not (type(rows) is int and type(cols) is int and (rows, cols) == (4, 4) and len(data) == 16):
        raise ValueError(f"{path}:{line}: {key} must be 4x4 with 16 values, got rows={rows}, cols={cols}, "
                         f"{len(data)} values")
    return np.asarray(data, dtype=np.float64).reshape(4, 4)


def read_sensor_yaml(path: PathLike) -> SensorConfig:
    """Read an ASL ``sensor.yaml`` (IMU, camera, ground truth or body file).

    Checked, with the file and line of the key on error: ``T_BS`` 4×4 finite
    numbers; ``rate_hz`` finite and > 0; the four noise values finite and >= 0;
    ``resolution`` two positive integers; ``intrinsics`` four finite numbers;
    ``distortion_coefficients`` finite numbers.  Other keys are kept in ``raw`` as
    parsed.
    """
    path = str(path)
    text = _read_text(path)
    d, where = _load_yaml(text, path)
    if not d:
        raise ValueError(f"{path}:{max(len(_split_lines(text)), 1)}: no 'key: value' entries up to the end of the "
                         "file; a sensor.yaml needs at least sensor_type or T_BS")
    T_BS = _matrix(d["T_BS"], "T_BS", path, where) if "T_BS" in d else None
    res = _number_list(d, "resolution", path, where, 2, integer=True)
    intr = _number_list(d, "intrinsics", path, where, 4)
    dist = _number_list(d, "distortion_coefficients", path, where)
    noise = {k: _opt_float(d, k, path, where, 0.0) for k in (
        "gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
        "accelerometer_random_walk")}
    return SensorConfig(
        raw=d,
        path=path,
        sensor_type=d.get("sensor_type"),
        comment=None if d.get("comment") is None else str(d.get("comment")),
        T_BS=T_BS,
        rate_hz=_opt_float(d, "rate_hz", path, where, 0.0, strict=True),
        **noise,
        resolution=None if res is None else tuple(int(x) for x in res),
        intrinsics=None if intr is None else np.asarray(intr, dtype=np.float64),
        camera_model=d.get("camera_model"),
        distortion_model=d.get("distortion_model"),
        distortion_coefficients=None if dist is None else np.asarray(dist, dtype=np.float64),
    )
