"""Fuzzed readers: random corruptions of valid files give a clear error or a correct result.

Each test takes a small valid file built from jaxvio's shipped data (``jaxvio/data``),
corrupts it with a random list of one to three edits (hypothesis, derandomized, so CI
sees the same cases every run) and reads it with the package's reader.  The oracle,
for every case:

* the reader raises ``ValueError`` whose message starts with ``<file>:<line>:`` (BAL:
  ``<name>: line <line>:``, that module's convention), and the reference parser
  written here finds that line offending: it names the set of lines that break the
  format, and the line in the message must be one of them; or
* the reader returns, the reference parser finds the corrupted text valid, and every
  array of the result equals the reference's exactly.

Anything else fails the test: another exception (a crash), a ``ValueError`` that does
not name the file and line, a reader refusing text the reference accepts, a reader
returning on text the reference refuses or returning other values, or a case running
for more than 10 s (a hang, via ``SIGALRM``).  For YAML any line of the file is
accepted in the message where the reference refuses, since a YAML error has no single
offending line (an unclosed list is noticed where the file ends, and opened earlier).

The ``@example`` cases are the bugs this fuzzing found in the readers, each with what
the reader did before its fix; they run first, on every run.

The references share no code with the package: lines come from Python's universal
newlines (``io.TextIOWrapper``), CSV fields from the ``csv`` module (no quoting),
numbers from numpy's ``np.float64`` on tokens of the characters ``0-9 + - . e E``,
TUM seconds from ``decimal``, YAML structure from PyYAML's ``BaseLoader`` (the
reader uses PyYAML too: there the oracle checks the typing of scalars, duplicate keys,
tags and the checks of the values, all written here from ``parse_yaml``'s docstring).

What is valid, per field (the readers' docstrings say the same):

* a number is an ASCII decimal with optional sign, point and exponent whose float64
  value is finite: ``1e300`` is valid, ``1e400`` (overflows to inf), nan, inf,
  ``1_0``, non-ASCII digits and empty fields are not; ``1e-400`` is valid (it rounds
  to 0.0, as any decimal rounds to the nearest double);
* EuRoC timestamps are ASCII integers in the int64 range, strictly increasing; TUM
  timestamps decimal seconds (exponent allowed) whose nanoseconds fit int64, strictly
  increasing; quaternions have a norm within 1e-3 of 1;
* fields are separated by ',' (EuRoC) or runs of spaces/tabs (TUM), stripped of
  spaces and tabs only; a line ends at ``\\n``, ``\\r\\n`` or ``\\r``; the first
  content line is a header when its first field has a letter and no digit;
* a truncation inside the last number of the last line yields a shorter number, which
  no reader can tell from a valid file without demanding a final newline (they do
  not); such cases count as valid.

Each test prints its counts (run with ``-s``): cases tried, clear errors, valid
results equal to the reference; and asserts that both outcomes occurred often.
"""

from __future__ import annotations

import collections
import collections.abc
import csv
import decimal
import io
import os
import re
import signal
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from jaxvio.datasets import bal, euroc, sequence

yaml = pytest.importorskip("yaml")

DATA = euroc.DATA_DIR
#: Cases per reader.  CI runs 300 derandomized ones (the same every run); set
#: JAXVIO_FUZZ_EXAMPLES=5000 for a longer, random (not derandomized) search locally.
N_EXAMPLES = int(os.environ.get("JAXVIO_FUZZ_EXAMPLES", "300"))
FUZZ = settings(derandomize="JAXVIO_FUZZ_EXAMPLES" not in os.environ, database=None, deadline=None,
                max_examples=N_EXAMPLES, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


# ----------------------------------------------------------------------------- oracle plumbing

class Bad(Exception):
    """The reference's verdict: the text is invalid; ``lines`` are the offending lines."""

    def __init__(self, lines):
        super().__init__(sorted(lines))
        self.lines = set(lines)


@contextmanager
def time_limit(seconds=10):
    def fire(signum, frame):
        raise TimeoutError(f"reader ran for more than {seconds} s (hang)")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_case(read, path, data: bytes, reference, compare, counts, line_pattern):
    """Write ``data`` to ``path``, read it, judge the outcome against ``reference(data)``."""
    path.write_bytes(data)
    try:
        expected = reference(data)
        ref_bad = None
    except Bad as b:
        expected, ref_bad = None, b.lines
    counts["tried"] += 1
    try:
        with time_limit():
            got = read(path)
    except ValueError as e:
        msg = str(e)
        m = re.match(line_pattern, msg)
        assert m, f"the error does not start with the file and line: {msg!r}"
        line = int(m.group(1))
        assert ref_bad is not None, f"the reader refused text the reference accepts: {msg!r}\n{data!r}"
        assert line in ref_bad, f"the error names line {line}, the reference finds {sorted(ref_bad)}: {msg!r}"
        counts["error"] += 1
        return
    assert ref_bad is None, f"the reader returned on text the reference refuses (lines {sorted(ref_bad)}):\n{data!r}"
    compare(got, expected)
    counts["valid"] += 1


def csv_pattern(path):
    return re.escape(str(path)) + r":(\d+): "


def report(name, counts, min_error=N_EXAMPLES // 5, min_valid=N_EXAMPLES // 10):
    """Print the counts (a crash would have failed the test before this) and check both outcomes occurred."""
    print(f"\nfuzz {name}: {counts['tried']} cases, {counts['error']} clear errors, "
          f"{counts['valid']} valid and equal to the reference, 0 crashes")
    assert counts["error"] + counts["valid"] == counts["tried"]
    assert counts["error"] >= min_error and counts["valid"] >= min_valid, dict(counts)


# ----------------------------------------------------------------------------- corruptions

CHARS = ["0", "1", "5", "9", ".", "-", "+", "e", "E", "x", "n", "a", "_", ",", ";", " ", "\t", ":", "#", "[",
         "]", "'", '"', "\x00", "\x0b", "\x0c", "\x1c", "\x85", "\xa0", "\uff11", "\u0663", "\u2028", "\xe9"]
TOKENS = ["", "nan", "NaN", "-inf", "inf", "Infinity", "1e400", "-1e400", "1.0e400", "1e300", "-1e300", "1e-400",
          "1.2.3", "abc", "1_0", "0x10", "1e", "--1", "+", ".", "\uff11\uff12", "99999999999999999999",
          "9223372036854775807", "-9223372036854775808", "0", "-0", "3", "1.5", "1e5", " 2 ", "4.0", "1e+2", "-.5"]
token = st.one_of(st.sampled_from(TOKENS), st.floats().map(repr), st.integers(-2**70, 2**70).map(str))
pos = st.integers(0, 10**6)
NUMBER_SPAN = re.compile(rb"[-+.0-9][-+0-9.eE]*")  # number-like runs, not the e of a word

mutation = st.one_of(
    st.tuples(st.just("truncate"), pos),
    st.tuples(st.just("char"), pos, pos, st.sampled_from(CHARS)),
    st.tuples(st.just("insert"), pos, pos, st.sampled_from(CHARS)),
    st.tuples(st.just("delete"), pos, pos),
    st.tuples(st.just("number"), pos, pos, token),
    st.tuples(st.just("number"), pos, pos, token),
    st.tuples(st.just("drop_field"), pos, pos),
    st.tuples(st.just("add_field"), pos, token),
    st.tuples(st.just("drop_line"), pos),
    st.tuples(st.just("dup_line"), pos, pos),
    st.tuples(st.just("swap_lines"), pos, pos),
    st.tuples(st.just("garbage"), pos, st.binary(min_size=1, max_size=3)),
    st.tuples(st.just("crlf")),
)


def corrupt(data: bytes, muts, sep: bytes | None) -> bytes:
    """Apply the edits in order; ``sep`` is the field separator (``None``: whitespace)."""
    for m in muts:
        kind = m[0]
        lines = data.split(b"\n")
        if kind == "truncate":
            data = data[: m[1] % (len(data) + 1)]
            continue
        if kind == "garbage":
            k = m[1] % (len(data) + 1)
            data = data[:k] + m[2] + data[k:]
            continue
        if kind == "crlf":
            data = data.replace(b"\n", b"\r\n")
            continue
        i = m[1] % len(lines)
        line = lines[i]
        if kind in ("char", "insert", "delete"):
            c = m[2] % (len(line) + 1)
            if kind == "char":
                line = line[:c] + m[3].encode() + line[c + 1:]
            elif kind == "insert":
                line = line[:c] + m[3].encode() + line[c:]
            else:
                line = line[:c] + line[c + 1:]
            lines[i] = line
        elif kind == "number":
            spans = list(NUMBER_SPAN.finditer(line))
            if spans:
                s = spans[m[2] % len(spans)]
                lines[i] = line[: s.start()] + m[3].encode() + line[s.end():]
        elif kind == "drop_field":
            fields = line.split(sep) if sep else line.split()
            if fields:
                del fields[m[2] % len(fields)]
                lines[i] = (sep or b" ").join(fields)
        elif kind == "add_field":
            lines[i] = line + (sep or b" ") + m[2].encode()
        elif kind == "drop_line":
            del lines[i]
        elif kind == "dup_line":
            lines.insert(m[2] % (len(lines) + 1), line)
        elif kind == "swap_lines":
            j = m[2] % len(lines)
            lines[i], lines[j] = lines[j], lines[i]
        data = b"\n".join(lines)
    return data


edits = st.lists(mutation, min_size=1, max_size=3)


# ----------------------------------------------------------------------------- reference helpers

def ref_lines(data: bytes, encoding="utf-8") -> list[str]:
    """Lines by Python's universal newlines; undecodable bytes are Bad at their line."""
    def universal(b):
        return io.TextIOWrapper(io.BytesIO(b), encoding=encoding, newline=None).read()

    try:
        data.decode(encoding)
    except UnicodeDecodeError as e:
        raise Bad({universal(data[: e.start]).count("\n") + 1}) from None
    text = universal(data)
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    return lines


NUM_CHARS = set("0123456789+-.eE")


def ref_float(tok):
    """A finite float64, or ``None`` (numpy's parser on the number characters only)."""
    if not tok or not set(tok) <= NUM_CHARS:
        return None
    try:
        with np.errstate(over="ignore"):
            x = np.float64(tok)
    except ValueError:
        return None
    return float(x) if np.isfinite(x) else None


def ref_int(tok, lo=-2**63, hi=2**63 - 1):
    body = tok[1:] if tok[:1] in ("+", "-") else tok
    if not body or not set(body) <= set("0123456789"):
        return None
    v = int(tok)
    return v if lo <= v <= hi else None


def ref_is_header(first_field):
    return re.search("[A-Za-z_]", first_field) is not None and not any(ch in "0123456789" for ch in first_field)


def ref_rows(data, sep):
    """Data rows ``[(line, fields)]`` of a table (comments, blanks, a header skipped)."""
    rows, seen = [], False
    lines = ref_lines(data)
    for n, line in enumerate(lines, start=1):
        s = line.strip(" \t")
        if not s or s[0] == "#":
            continue
        if sep == ",":
            fields = [f.strip(" \t") for f in next(csv.reader([s], delimiter=",", quoting=csv.QUOTE_NONE))]
            if fields[-1] == "":
                fields.pop()
        else:
            fields = [f for f in s.replace("\t", " ").split(" ") if f]
        if not seen:
            seen = True
            if ref_is_header(fields[0]):
                continue
        rows.append((n, fields))
    if not rows:
        raise Bad({max(len(lines), 1)})
    return rows


def ref_table(data, ncols, sep, stamp, increasing=True):
    """``(lines, stamps, values (N, ncols - 1))``; ``stamp`` parses the first field or returns None;
    ``increasing``: stamps must strictly increase."""
    rows = ref_rows(data, sep)
    width = len(rows[0][1])
    bad = set()
    stamps, values, lines = [], [], []
    for n, fields in rows:
        if len(fields) != width or width not in ncols:
            bad.add(n)
            continue
        t = stamp(fields[0])
        vals = [ref_float(f) for f in fields[1:]]
        if t is None or any(v is None for v in vals):
            bad.add(n)
            continue
        stamps.append(t)
        values.append(vals)
        lines.append(n)
    if bad:
        raise Bad(bad)
    not_after = {lines[k] for k in range(1, len(stamps)) if stamps[k] <= stamps[k - 1]}
    if increasing and not_after:
        raise Bad(not_after)
    return lines, stamps, np.array(values, dtype=np.float64).reshape(len(values), width - 1)


def ref_time(stamps):
    t0 = stamps[0]
    return np.array([(s - t0) / 1e9 for s in stamps], dtype=np.float64)


def check_quaternions(lines, q):
    off = {n for n, row in zip(lines, q) if abs(float(np.sqrt(sum(float(x) * float(x) for x in row))) - 1.0) > 1e-3}
    if off:
        raise Bad(off)


def assert_equal(got, want):
    assert len(got) == len(want)
    for a, b in zip(got, want):
        if b is None:
            assert a is None
        else:
            np.testing.assert_array_equal(a, b)


def base_text(path, n_rows):
    return b"\n".join(path.read_bytes().split(b"\n")[: n_rows + 1]) + b"\n"


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# ----------------------------------------------------------------------------- EuRoC IMU

IMU_BASE = base_text(DATA / "V1_02_segment" / "imu0.csv", 6)


def ref_imu(data):
    lines, stamps, x = ref_table(data, (7,), ",", ref_int)
    return np.array(stamps, dtype=np.int64), ref_time(stamps), x[:, 0:3], x[:, 3:6]


def test_fuzz_read_imu(fuzz_dir):
    """``read_imu`` on corrupted EuRoC ``imu0.csv`` rows: error with file:line or the csv/numpy reference's values."""
    path, counts = fuzz_dir / "fuzz_imu0.csv", collections.Counter()

    @FUZZ
    @given(edits)
    @example([("insert", 1, 30, "x")])  # first data row damaged: was skipped as a header, silently
    @example([("garbage", 40, b"\xff")])  # not UTF-8: was a bare UnicodeDecodeError, no file or line
    @example([("number", 2, 0, "99999999999999999999")])  # stamp beyond int64: was an OverflowError
    @example([("number", 2, 3, "1_0")])  # Python's float takes '1_0' as 10.0: was read as 10.0
    @example([("truncate", 0)])  # empty file: 'no data rows' had no line
    @example([("number", 1, 0, "-9223372036854775808")])  # stamps 1e19 ns apart: int64 differences wrap around
    def case(muts):
        run_case(euroc.read_imu, path, corrupt(IMU_BASE, muts, b","), ref_imu,
                 lambda g, w: assert_equal((g.timestamps_ns, g.t, g.gyro, g.acc), w), counts, csv_pattern(path))

    case()
    report("read_imu", counts)


# ----------------------------------------------------------------------------- EuRoC ground truth

GT_BASES = [base_text(DATA / "V1_02_segment" / "gt0.csv", 4),
            base_text(DATA / "V1_01_rest" / "groundtruth_20hz.csv", 4)]


def ref_groundtruth(data):
    lines, stamps, x = ref_table(data, (17, 8), ",", ref_int)
    check_quaternions(lines, x[:, 3:7])
    full = x.shape[1] == 16
    return (np.array(stamps, dtype=np.int64), ref_time(stamps), x[:, 0:3], x[:, 3:7],
            x[:, 7:10] if full else None, x[:, 10:13] if full else None, x[:, 13:16] if full else None)


def test_fuzz_read_groundtruth(fuzz_dir):
    """``read_groundtruth`` on corrupted ASL / RPNG ground truth: error with file:line or the reference's values
    (17 or 8 columns, unit quaternions to 1e-3)."""
    path, counts = fuzz_dir / "fuzz_gt.csv", collections.Counter()

    @FUZZ
    @given(st.sampled_from(GT_BASES), edits)
    @example(GT_BASES[0], [("char", 1, 0, "\u0663")])  # an Arabic-Indic digit 3: was read as the digit 3
    def case(base, muts):
        run_case(euroc.read_groundtruth, path, corrupt(base, muts, b","), ref_groundtruth,
                 lambda g, w: assert_equal((g.timestamps_ns, g.t, g.p, g.q, g.v, g.bias_gyro, g.bias_acc), w),
                 counts, csv_pattern(path))

    case()
    report("read_groundtruth", counts)


# ----------------------------------------------------------------------------- TUM

def _tum_base():
    rows = [r.split(b",") for r in base_text(DATA / "V1_02_segment" / "gt0.csv", 5).split(b"\n")[1:] if r]
    out = [b"# timestamp tx ty tz qx qy qz qw"]
    for r in rows:
        ns = int(r[0])
        stamp = f"{ns // 10**9}.{ns % 10**9:09d}".encode()
        out.append(b" ".join([stamp, r[1], r[2], r[3], r[5], r[6], r[7], r[4]]))
    return b"\n".join(out) + b"\n"


TUM_BASE = _tum_base()


def ref_seconds(tok):
    if ref_float(tok) is None:
        return None
    ns = (decimal.Decimal(tok) * 10**9).to_integral_value(rounding=decimal.ROUND_HALF_UP)
    return int(ns) if -2**63 <= ns <= 2**63 - 1 else None


def ref_tum(data):
    lines, stamps, x = ref_table(data, (8,), None, ref_seconds)
    q = x[:, [6, 3, 4, 5]]
    check_quaternions(lines, q)
    return np.array(stamps, dtype=np.int64), ref_time(stamps), x[:, 0:3], q


def test_fuzz_read_tum(fuzz_dir):
    """``read_tum`` on corrupted TUM trajectories: error with file:line or the reference's values (stamps exact
    to the nanosecond by ``decimal``, quaternion reordered to w, x, y, z)."""
    path, counts = fuzz_dir / "fuzz_traj.txt", collections.Counter()

    @FUZZ
    @given(edits)
    @example([("number", 1, 0, "1.40371552492214e9")])  # exponent stamp: was rounded through float64 (256 ns)
    @example([("number", 1, 0, "1e30")])  # stamp beyond int64 ns: was an OverflowError
    def case(muts):
        run_case(euroc.read_tum, path, corrupt(TUM_BASE, muts, None), ref_tum,
                 lambda g, w: assert_equal((g.timestamps_ns, g.t, g.p, g.q), w), counts, csv_pattern(path))

    case()
    report("read_tum", counts)


# ----------------------------------------------------------------------------- sensor.yaml

YAML_BASES = [(DATA / "sensors" / name).read_bytes() for name in ("cam0_sensor.yaml", "imu0_sensor.yaml")]
DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


Y = "tag:yaml.org,2002:"


def spellings(*words):
    return {v for w in words for v in (w, w.capitalize(), w.upper())}


NULL, TRUE, FALSE = spellings("null") | {"", "~"}, spellings("true", "yes", "on"), spellings("false", "no", "off")


class RefLoader(yaml.BaseLoader):
    """PyYAML's structure only: untagged plain scalars keep the tag ``untagged``, to be typed here."""

    def resolve(self, kind, value, implicit):
        return "untagged" if kind is yaml.ScalarNode and implicit[0] else super().resolve(kind, value, implicit)


def plain_kind(v):
    """The type of an untagged plain scalar (euroc.parse_yaml's docstring): null, bool, decimal int or float, str."""
    return ("null" if v in NULL else "bool" if v in TRUE | FALSE else "int" if re.fullmatch("[+-]?[0-9]+", v)
            else "float" if DECIMAL.fullmatch(v) else "str")


def build(node, bad):
    """The Python value of a composed node; ``bad`` for a duplicate key or a tag parse_yaml does not take."""
    if isinstance(node, yaml.ScalarNode):
        v = node.value
        kind = plain_kind(v) if node.tag == "untagged" else node.tag[len(Y):] if node.tag.startswith(Y) else None
        if kind not in ("null", "bool", "int", "float", "str"):
            raise bad
        if node.tag != "untagged" and kind != "str" and plain_kind(v) not in (kind, "int" if kind == "float" else kind):
            raise bad  # an explicit !!int etc. on text that is not one
        if kind == "null":
            return None
        if kind == "bool":
            return v in TRUE
        return int(v) if kind == "int" else float(v) if kind == "float" else v
    if isinstance(node, yaml.SequenceNode):
        if node.tag != Y + "seq":
            raise bad
        return [build(x, bad) for x in node.value]
    if node.tag not in (Y + "map", Y + "opencv-matrix"):
        raise bad
    out = {}
    for k, v in node.value:
        key = build(k, bad)
        if not isinstance(key, collections.abc.Hashable) or key in out:
            raise bad
        out[key] = build(v, bad)
    return out


def finite(v):
    if isinstance(v, int) and not isinstance(v, bool):
        try:
            float(v)  # a 400-digit int has no float64 value
        except OverflowError:
            return False
        return True
    return isinstance(v, float) and np.isfinite(v)


def ref_sensor(data):
    """The checked SensorConfig fields, from PyYAML; ``Bad(all lines)`` when PyYAML or a field check refuses."""
    lines = ref_lines(data)  # undecodable: Bad at the line of the byte
    anywhere = Bad(set(range(1, max(len(lines), 1) + 1)))  # a line of the file
    opencv = lines and re.fullmatch(r"%YAML[: ]1\.[0-9]+ *", lines[0])  # OpenCV's first line, not YAML's syntax
    text = "\n".join(lines[1:] if opencv else lines)
    try:
        node = yaml.compose(text, Loader=RefLoader)
    except yaml.YAMLError:
        raise anywhere from None
    if not isinstance(node, yaml.MappingNode):
        raise anywhere
    d = build(node, anywhere)
    out = {}
    T = d.get("T_BS")
    if "T_BS" in d:
        if not (isinstance(T, dict) and isinstance(T.get("data"), list) and len(T["data"]) == 16
                and all(finite(x) for x in T["data"]) and type(T.get("rows", 4)) is int and T.get("rows", 4) == 4
                and type(T.get("cols", 4)) is int and T.get("cols", 4) == 4):
            raise anywhere
        out["T_BS"] = np.array(T["data"], dtype=np.float64).reshape(4, 4)
    for key, lo, strict in (("rate_hz", 0.0, True), ("gyroscope_noise_density", 0.0, False),
                            ("gyroscope_random_walk", 0.0, False), ("accelerometer_noise_density", 0.0, False),
                            ("accelerometer_random_walk", 0.0, False)):
        v = d.get(key)
        if v is not None and not (finite(v) and (v > lo if strict else v >= lo)):
            raise anywhere
        out[key] = None if v is None else float(v)
    for key, n, integer in (("resolution", 2, True), ("intrinsics", 4, False),
                            ("distortion_coefficients", None, False)):
        v = d.get(key)
        if v is not None:
            if not (isinstance(v, list) and (n is None or len(v) == n)
                    and all(finite(x) and (not integer or (type(x) is int and x >= 1)) for x in v)):
                raise anywhere
        out[key] = None if v is None else (tuple(v) if integer else np.array(v, dtype=np.float64))
    for key in ("sensor_type", "camera_model", "distortion_model"):
        out[key] = d.get(key)
    out["comment"] = None if d.get("comment") is None else str(d.get("comment"))
    return out


def compare_sensor(got, want):
    for key, value in want.items():
        g = getattr(got, key)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(g, value, err_msg=key)
        else:
            assert g == value and type(g) is type(value), (key, g, value)
    if "T_BS" not in want:
        assert got.T_BS is None


def test_fuzz_read_sensor_yaml(fuzz_dir):
    """``read_sensor_yaml`` (and ``parse_yaml``) on corrupted ASL ``sensor.yaml``: an error naming the file and a
    line of it, or the fields PyYAML's structure and the documented checks give (module docstring)."""
    path, counts = fuzz_dir / "fuzz_sensor.yaml", collections.Counter()

    @FUZZ
    @given(st.sampled_from(YAML_BASES), edits)
    @example(YAML_BASES[0], [("number", 9, 0, "nan")])  # was a NaN in T_BS, silently
    @example(YAML_BASES[0], [("number", 15, 0, "1e400")])  # was rate_hz = inf, silently
    @example(YAML_BASES[0], [("number", 16, 0, "7.5")])  # resolution 7.5: was truncated to 7 by int()
    @example(YAML_BASES[0], [("number", 7, 0, "")])  # T_BS cols missing: the error had no line
    @example(YAML_BASES[0], [("number", 15, 0, "9" * 400)])  # an int beyond float64: an OverflowError
    @example(YAML_BASES[0], [("insert", 3, 9, "'")])  # an unclosed quote: YAML refuses it
    @example(YAML_BASES[0], [("insert", 3, 18, ":")])  # 'VI-Sensor: cam0' in a plain value: YAML refuses it
    @example(YAML_BASES[0], [("insert", 21, 0, "\t")])  # a line of one tab (blank for jaxvio): YAML refuses it
    def case(base, muts):
        run_case(euroc.read_sensor_yaml, path, corrupt(base, muts, b", "), ref_sensor, compare_sensor, counts,
                 csv_pattern(path))

    case()
    report("read_sensor_yaml", counts)


# ----------------------------------------------------------------------------- BAL

BAL_BASES = [bal.shipped("dubrovnik-3-7-pre.txt").read_bytes(), bal.shipped("dubrovnik-1-1-pre.txt").read_bytes()]
BAL_SPACE = re.compile(r"[ \t\n\v\f]+")


def ref_bal(data):
    """numpy reference of the BAL layout: header C P K, K observations, 9C + 3P values."""
    lines = ref_lines(data, encoding="ascii")
    odd = {n for n, line in enumerate(lines, start=1) if re.search(r"[^\x20-\x7e\t\v\f]", line)}
    if odd:
        raise Bad(odd)
    toks = [(tok, n) for n, line in enumerate(lines, start=1) for tok in BAL_SPACE.split(line) if tok]
    if len(toks) < 3:
        raise Bad({toks[-1][1] if toks else 1})
    header = [ref_int(t) for t, _ in toks[:3]]
    if any(h is None or h < 1 for h in header):
        raise Bad({n for _, n in toks[:3]})
    C, P, K = header
    expected = 3 + 4 * K + 9 * C + 3 * P
    if len(toks) < expected:
        raise Bad({toks[-1][1]})
    if len(toks) > expected:
        raise Bad({toks[expected][1]})
    bad = set()  # the line of each bad token; an index out of range: the observation's first line
    cam_i, pt_i, uv = [], [], []
    for k in range(K):
        (ci, n), (pi, n_p), (u, n_u), (v, n_v) = toks[3 + 4 * k: 7 + 4 * k]
        c, p, uu, vv = ref_int(ci), ref_int(pi), ref_float(u), ref_float(v)
        bad |= {line for x, line in ((c, n), (p, n_p), (uu, n_u), (vv, n_v)) if x is None}
        if (c is not None and not 0 <= c < C) or (p is not None and not 0 <= p < P):
            bad.add(n)
        cam_i.append(c)
        pt_i.append(p)
        uv.append((uu, vv))
    values = [(ref_float(t), n) for t, n in toks[3 + 4 * K:]]
    bad |= {n for x, n in values if x is None}
    if bad:
        raise Bad(bad)
    vals = np.array([x for x, _ in values], dtype=np.float64)
    return (vals[: 9 * C].reshape(C, 9), vals[9 * C:].reshape(P, 3), np.array(cam_i), np.array(pt_i),
            np.array(uv, dtype=np.float64))


def test_fuzz_bal_load(fuzz_dir):
    """``bal.load`` (and so ``bal.parse``) on corrupted BAL text: error with name and line or the reference's
    arrays."""
    path, counts = fuzz_dir / "fuzz-bal.txt", collections.Counter()

    @FUZZ
    @given(st.sampled_from(BAL_BASES), edits)
    @example(BAL_BASES[0], [("number", 2, 0, "99999999999999999999")])  # index beyond int64: was an OverflowError
    @example(BAL_BASES[0], [("garbage", 7, b"\x0c"), ("number", 30, 0, "abc")])  # form feed: lines were off by one
    @example(BAL_BASES[0], [("number", 30, 0, "1_0")])  # numpy takes '1_0' as 10.0: was read as 10.0
    @example(BAL_BASES[0], [("garbage", 40, b"\xff")])  # not ASCII: the error had no line
    def case(base, muts):
        run_case(bal.load, path, corrupt(base, muts, None), ref_bal,
                 lambda g, w: assert_equal((g.cameras, g.points, g.camera_index, g.point_index, g.observations), w),
                 counts, re.escape(path.name) + r": (?:line |truncated: the file ends at line )(\d+)\b")

    case()
    report("bal.load", counts)


# ----------------------------------------------------------------------------- frame times and features

CAM_STAMPS = [1403715523912140000 + 50_000_000 * k for k in range(6)]
FRAMES_BASE = ("#timestamp [ns],filename\n" + "".join(f"{s},{s}.png\n" for s in CAM_STAMPS)).encode()


def ref_frames(data):
    rows = ref_rows(data, ",")
    bad = {n for n, f in rows if len(f) > 2 or ref_int(f[0]) is None}
    if bad:
        raise Bad(bad)
    stamps = [ref_int(f[0]) for _, f in rows]
    not_after = {rows[k][0] for k in range(1, len(rows)) if stamps[k] <= stamps[k - 1]}
    if not_after:
        raise Bad(not_after)
    return np.array(stamps, dtype=np.int64)


def test_fuzz_read_frame_times(fuzz_dir):
    """``sequence.read_frame_times`` on corrupted ``cam0/data.csv``: error with file:line or the reference's stamps."""
    path, counts = fuzz_dir / "fuzz_cam0.csv", collections.Counter()

    @FUZZ
    @given(edits)
    @example([("insert", 1, 5, "x")])  # first stamp damaged: was skipped as a header, silently
    def case(muts):
        run_case(sequence.read_frame_times, path, corrupt(FRAMES_BASE, muts, b","), ref_frames,
                 lambda g, w: np.testing.assert_array_equal(g, w), counts, csv_pattern(path))

    case()
    report("read_frame_times", counts)


FEATURES_BASE = ("#timestamp [ns], landmark_id, u, v\n" + "".join(
    f"{CAM_STAMPS[f]},{lm},{0.01 * lm - 0.1:.6f},{0.2 - 0.03 * f:.6f}\n"
    for f in range(3) for lm in (f, f + 1, 7))).encode()


def ref_features(data):
    lines, stamps, x = ref_table(data, (4,), ",", ref_int, increasing=False)
    frame_of = {s: k for k, s in enumerate(CAM_STAMPS)}
    bad = {n for n, s, (lm, _, _) in zip(lines, stamps, x)
           if s not in frame_of or lm != int(lm) or lm < 0 or lm > 2**53}
    if bad:
        raise Bad(bad)
    seen, dup = set(), set()
    rows = sorted(zip(lines, stamps, x), key=lambda r: frame_of[r[1]])  # stable
    for n, s, (lm, _, _) in rows:
        if (s, lm) in seen:
            dup.add(n)
        seen.add((s, lm))
    if dup:
        raise Bad(dup)
    return (np.array([s for _, s, _ in rows], dtype=np.int64), np.array([frame_of[s] for _, s, _ in rows]),
            np.array([int(r[2][0]) for r in rows], dtype=np.int64), np.array([r[2][1:] for r in rows]))


def test_fuzz_read_features(fuzz_dir):
    """``sequence.read_features`` on corrupted ``features/data.csv``: error with file:line or the reference's
    observations, sorted by frame (stable)."""
    path, counts = fuzz_dir / "fuzz_features.csv", collections.Counter()
    cams = np.array(CAM_STAMPS, dtype=np.int64)

    @FUZZ
    @given(edits)
    @example([("number", 1, 1, "1e300")])  # landmark id beyond int64: was cast to a garbage id
    def case(muts):
        run_case(lambda p: sequence.read_features(p, cams), path, corrupt(FEATURES_BASE, muts, b","), ref_features,
                 lambda g, w: assert_equal((g.timestamps_ns, g.frame, g.landmark, g.uv), w), counts,
                 csv_pattern(path))

    case()
    report("read_features", counts)


def test_bases_are_valid():
    """The uncorrupted inputs read without error and equal their references (the fuzz starts from valid data)."""
    for base, ref in [(IMU_BASE, ref_imu), *[(b, ref_groundtruth) for b in GT_BASES], (TUM_BASE, ref_tum),
                      *[(b, ref_sensor) for b in YAML_BASES], *[(b, ref_bal) for b in BAL_BASES],
                      (FRAMES_BASE, ref_frames), (FEATURES_BASE, ref_features)]:
        ref(base)
