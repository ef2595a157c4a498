"""ASL ``sensor.yaml``: OpenCV-style YAML with a ``%YAML:1.0`` first line.

:func:`read_sensor_yaml` gives ``T_BS`` (4×4, from its row-major ``data:`` list),
``rate_hz``, the IMU noise model and the camera intrinsics.  Read with PyYAML's
safe loader, numbers as decimals (:func:`parse_yaml`); text that is not YAML
raises ``ValueError`` with the line PyYAML points at, and a value of the wrong
type, shape or range one with the line of its key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from .text import _LINE_BREAK, PathLike, _read_text, _split_lines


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
        from ...lie import so3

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
        from ...imu import ImuNoise

        return ImuNoise(
            acc_noise_density=self.accelerometer_noise_density,
            gyro_noise_density=self.gyroscope_noise_density,
            acc_random_walk=self.accelerometer_random_walk,
            gyro_random_walk=self.gyroscope_random_walk,
        )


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
