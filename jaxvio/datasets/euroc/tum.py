"""TUM RGB-D trajectories, ``timestamp tx ty tz qx qy qz qw`` (seconds; quaternion scalar *last*).

TUM stamps (decimal seconds) are parsed digit by digit into exact integer
nanoseconds; quaternions are returned in jaxvio's order ``[w, x, y, z]``.
Parsing and time base: :mod:`jaxvio.datasets.euroc.text`.
"""

from __future__ import annotations

import decimal
import re
from dataclasses import dataclass

import numpy as np

from .asl import _Trajectory
from .text import _INT64_MAX, _INT64_MIN, PathLike, _check_quaternions, _parse_float, _read_table, _timestamps


@dataclass(frozen=True)
class TumTrajectory(_Trajectory):
    """A TUM trajectory: ``timestamps_ns`` (N,) int64 (exact), ``t`` (N,) [s] since
    ``t0_ns``, ``p`` (N, 3), ``q`` (N, 4) ``[w, x, y, z]``."""

    timestamps_ns: np.ndarray
    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    t0_ns: int
    path: str = ""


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
