"""Text and numeric tables as the EuRoC readers parse them (one set of rules for every CSV).

Parsing is tolerant of ``#`` comment lines, blank lines, a header line without ``#``
(a first line whose first field has letters and no digit), spaces and tabs around
fields and CRLF line endings.  Numbers are ASCII decimals (sign, point, exponent) with
a finite float64 value: ``1e300`` is read, ``1e400``, nan, inf, ``1_0`` and non-ASCII
digits are refused; timestamps must fit int64 nanoseconds.  A malformed row, a byte
that is not UTF-8 or a file without data rows raises ``ValueError`` naming the file
and the 1-based line number (``<file>:<line>: ...``).

Timestamps.  EuRoC stamps are integer nanoseconds (about 1.4e18).  They are kept as
``int64`` (``timestamps_ns``) and the float time ``t`` [s] is computed as
``(timestamps_ns − t0_ns) / 1e9`` with the subtraction done in integers: at this
magnitude float64 resolves only 256 ns steps, and float32 nothing useful at all.
``t0_ns`` defaults to the file's first stamp; pass the same ``t0_ns`` to several
readers to put IMU and ground truth on one time base.
"""

from __future__ import annotations

import math
import os
import re
from typing import Iterator

import numpy as np

PathLike = str | os.PathLike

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


def _rows(lines: list[str], sep: str | None) -> Iterator[tuple[int, str, list[str]]]:
    """``(lineno, stripped line, fields)`` of each data row: blank lines and ``#`` lines
    are skipped, and so is a first content line that looks like a header
    (:func:`_looks_like_header`)."""
    seen_content = False
    for lineno, line in enumerate(lines, start=1):
        s = line.strip(" \t")
        if not s or s.startswith("#"):
            continue
        toks = _split_fields(s, sep)
        if not seen_content:
            seen_content = True
            if _looks_like_header(toks[0]):
                continue
        yield lineno, s, toks


def _no_rows(path, lines: list[str], what: str) -> ValueError:
    return ValueError(f"{path}:{max(len(lines), 1)}: no {what} rows (the file ends at line {len(lines)} with only "
                      "comments, blank lines or a header)")


def _read_table(path: PathLike, ncols: tuple[int, ...], sep: str | None, int_first: bool):
    """Rows of a numeric table (:func:`_rows`): ``(first_column, rest (N, ncols − 1),
    line numbers (N,), n_columns)``.  Every row must have the same number of columns,
    one of ``ncols``."""
    path = str(path)
    firsts, rows = [], []
    width = None
    lines = _read_lines(path)
    for lineno, s, toks in _rows(lines, sep):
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
        raise _no_rows(path, lines, "data")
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
