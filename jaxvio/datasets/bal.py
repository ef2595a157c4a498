"""Reader for the "Bundle Adjustment in the Large" (BAL) text format.

BAL (S. Agarwal, N. Snavely, S. M. Seitz, R. Szeliski, *Bundle Adjustment in the
Large*, ECCV 2010, https://grail.cs.washington.edu/projects/bal/) problems are plain
text, optionally bzip2-compressed (``.bz2``)::

    <n_cameras> <n_points> <n_observations>
    <camera_index> <point_index> <x> <y>      n_observations times
    <camera parameter>                        9 · n_cameras values
    <point coordinate>                        3 · n_points values

Each camera has 9 parameters: angle-axis rotation ``ω`` (3), translation ``t`` (3),
focal length ``f`` and radial distortion ``k1, k2``.  Observations are in pixels with
the origin at the image centre.  The projection model is in :mod:`jaxvio.factors.bal`.

The file is read as a stream of whitespace-separated tokens (the small gtsam copies
put blank lines between the blocks, the big files one value per line), but every
error names the 1-based line of the offending token (``<name>: line <n>: ...``; only
``\n``, ``\r\n`` and ``\r`` end a line).  :func:`load` raises ``ValueError`` on a
malformed header, a truncated file, trailing data, a byte that is not printable ASCII
or whitespace, a token that is not a number (ASCII decimals: ``1_0`` and non-ASCII
digits are refused), an index out of range or beyond int64, and a non-finite value
(nan, inf, ``1e400``; ``1e300`` is a valid double).

Five problems ship with jaxvio (``jaxvio/data/bal``, provenance and checksums in its
README); :func:`shipped` gives their paths::

    from jaxvio.datasets import bal
    problem = bal.load(bal.shipped("problem-16-22106-pre.txt.bz2"))
"""

from __future__ import annotations

import bz2
import dataclasses
import os
import re
from pathlib import Path

import numpy as np

__all__ = ["BALData", "DATA_DIR", "SHIPPED", "load", "parse", "shipped"]

#: The BAL problems shipped with jaxvio (``jaxvio/data/bal``).
DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "bal"

#: File names of the shipped problems.
SHIPPED = (
    "problem-16-22106-pre.txt.bz2",
    "problem-21-11315-pre.txt.bz2",
    "problem-49-7776-pre.txt.bz2",
    "dubrovnik-3-7-pre.txt",
    "dubrovnik-1-1-pre.txt",
)

CAMERA_DIM = 9
POINT_DIM = 3


@dataclasses.dataclass(frozen=True, eq=False)
class BALData:
    """One BAL problem as read from its file (read-only numpy arrays).

    * ``cameras`` ``(C, 9)`` float64: ``[ω (3), t (3), f, k1, k2]``
    * ``points`` ``(P, 3)`` float64
    * ``camera_index``, ``point_index`` ``(K,)`` int32, ``observations`` ``(K, 2)`` float64 pixels
    * ``name``: the file name it was read from
    """

    cameras: np.ndarray
    points: np.ndarray
    camera_index: np.ndarray
    point_index: np.ndarray
    observations: np.ndarray
    name: str = ""

    @property
    def n_cameras(self) -> int:
        return int(self.cameras.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_observations(self) -> int:
        return int(self.observations.shape[0])

    def __repr__(self) -> str:
        return (f"BALData({self.name!r}, cameras={self.n_cameras}, points={self.n_points}, "
                f"observations={self.n_observations})")


def shipped(name: str) -> Path:
    """Path of a shipped problem, e.g. ``shipped("problem-16-22106-pre.txt.bz2")``."""
    p = DATA_DIR / name
    if not p.exists():
        raise FileNotFoundError(f"{p} (shipped BAL problems: {', '.join(SHIPPED)})")
    return p


#: A number token: ASCII digits, optional sign, point and exponent (``1e300`` is valid,
#: ``1e400`` overflows and is refused as non-finite), or nan / inf (refused as
#: non-finite).  ``1_000`` and non-ASCII digits, which Python and numpy accept, are not.
_FLOAT_TOKEN = re.compile(r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)", re.IGNORECASE)
_INT_TOKEN = re.compile(r"[+-]?[0-9]+")
_INT64_MAX = 2**63 - 1


def _line_of_offset(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def _read_text(path: Path) -> str:
    opener = bz2.open if path.suffix == ".bz2" else open
    try:
        with opener(path, "rb") as fh:
            data = fh.read()
    except (OSError, EOFError) as e:  # bad bz2 stream
        raise ValueError(f"{path.name}: cannot be read as BAL text ({e})") from e
    try:
        return data.decode("ascii")
    except UnicodeDecodeError as e:  # binary junk
        before = _newlines(data[: e.start].decode("ascii"))
        line = _line_of_offset(before, len(before))
        raise ValueError(f"{path.name}: line {line}: byte 0x{data[e.start]:02x} is not ASCII text; "
                         "cannot be read as BAL text") from None


def _newlines(text: str) -> str:
    """Universal newlines: ``\r\n`` and ``\r`` become ``\n`` (as text-mode ``open`` does)."""
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _tokens(text: str) -> tuple[list[str], np.ndarray]:
    """All tokens and the 1-based line number of each (only ``\n`` ends a line)."""
    toks: list[str] = []
    counts = []
    for line in text.split("\n"):
        parts = line.split()
        toks.extend(parts)
        counts.append(len(parts))
    line_of = np.repeat(np.arange(1, len(counts) + 1, dtype=np.int64), counts)
    return toks, line_of


def _convert(toks, line_of, start, stop, dtype, what, name, strict=False):
    """``toks[start:stop]`` as an array of ``dtype``; a bad token is named with its line.

    ``strict``: check every token against the number syntax (needed when the text has
    characters other than digits, signs, points, exponents and whitespace, which
    numpy's own conversion would accept in ``1_000`` or non-ASCII digits).
    """
    chunk = toks[start:stop]
    is_int = dtype is np.int64
    pattern = _INT_TOKEN if is_int else _FLOAT_TOKEN

    def check(i, tok):
        if not pattern.fullmatch(tok):
            kind = "an integer" if is_int else "a number"
            raise ValueError(f"{name}: line {line_of[start + i]}: {what}: {tok!r} is not {kind}")
        if is_int and abs(int(tok)) > _INT64_MAX:
            raise ValueError(f"{name}: line {line_of[start + i]}: {what}: {tok} is out of range")

    if strict:
        for i, tok in enumerate(chunk):
            check(i, tok)
    try:
        return np.array(chunk, dtype=dtype)
    except (ValueError, OverflowError):
        for i, tok in enumerate(chunk):
            check(i, tok)
        raise


def parse(text: str, name: str = "<string>") -> BALData:
    """Parse the text of a BAL file (see :func:`load`)."""
    text = _newlines(text)
    odd = re.search(r"[^\x20-\x7e\t\n\v\f]", text)
    if odd:
        raise ValueError(f"{name}: line {_line_of_offset(text, odd.start())}: character {odd.group()!r} "
                         "has no place in BAL text (numbers and whitespace)")
    strict = re.search(r"[^0-9eE+\-.\s]", text) is not None  # letters (nan, inf, garbage), '_', ...
    toks, line_of = _tokens(text)
    if len(toks) < 3:
        line = int(line_of[-1]) if toks else 1
        raise ValueError(f"{name}: line {line}: the header 'n_cameras n_points n_observations' is missing or "
                         f"incomplete (found {len(toks)} token(s))")
    header = _convert(toks, line_of, 0, 3, np.int64, "header 'n_cameras n_points n_observations'", name, strict)
    C, P, K = (int(v) for v in header)
    if C < 1 or P < 1 or K < 1:
        raise ValueError(f"{name}: line {line_of[0]}: header gives {C} cameras, {P} points, {K} observations; "
                         "each must be at least 1")
    n_obs_tok, n_cam_tok, n_pt_tok = 4 * K, CAMERA_DIM * C, POINT_DIM * P
    expected = 3 + n_obs_tok + n_cam_tok + n_pt_tok
    if len(toks) < expected:
        # say which block the file ends in
        have = len(toks) - 3
        last = int(line_of[-1])
        if have < n_obs_tok:
            where = f"in observation {have // 4} (0-based) of {K}"
        elif have < n_obs_tok + n_cam_tok:
            where = f"in the parameters of camera {(have - n_obs_tok) // CAMERA_DIM} (0-based) of {C}"
        else:
            where = f"in the coordinates of point {(have - n_obs_tok - n_cam_tok) // POINT_DIM} (0-based) of {P}"
        raise ValueError(f"{name}: truncated: the file ends at line {last} {where} "
                         f"({len(toks)} of the {expected} values the header promises)")
    if len(toks) > expected:
        raise ValueError(f"{name}: line {line_of[expected]}: unexpected data after the last point "
                         f"({len(toks) - expected} extra token(s); the header promises {expected} values)")

    o0, c0, p0 = 3, 3 + n_obs_tok, 3 + n_obs_tok + n_cam_tok
    # observation lines: two integer indices, then two floats
    idx_pos = o0 + (4 * np.arange(K)[:, None] + np.arange(2)).ravel()
    uv_pos = idx_pos + 2
    idx_toks = [toks[i] for i in idx_pos]
    idx = _convert(idx_toks, line_of[idx_pos], 0, len(idx_toks), np.int64, "observation index", name,
                   strict).reshape(K, 2)
    uv_toks = [toks[i] for i in uv_pos]
    uv = _convert(uv_toks, line_of[uv_pos], 0, len(uv_toks), np.float64, "observation", name, strict).reshape(K, 2)
    cams = _convert(toks, line_of, c0, p0, np.float64, "camera parameter", name, strict).reshape(C, CAMERA_DIM)
    pts = _convert(toks, line_of, p0, expected, np.float64, "point coordinate", name, strict).reshape(P, POINT_DIM)

    for col, n, label in ((0, C, "camera"), (1, P, "point")):
        bad = np.flatnonzero((idx[:, col] < 0) | (idx[:, col] >= n))
        if bad.size:
            k = int(bad[0])
            raise ValueError(f"{name}: line {line_of[o0 + 4 * k]}: observation {k} has {label} index "
                             f"{idx[k, col]}, outside [0, {n}) ({bad.size} such observation(s))")
    for arr, start, per, label in ((uv, o0, None, "observation"), (cams, c0, CAMERA_DIM, "camera parameter"),
                                   (pts, p0, POINT_DIM, "point coordinate")):
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))
        if bad.size:
            i = int(bad[0])
            if per is None:  # observation i // 2, coordinate i % 2
                tok = o0 + 4 * (i // 2) + 2 + i % 2
                what = f"observation {i // 2}"
            else:
                tok = start + i
                what = f"{label} {i % per} of {'camera' if per == CAMERA_DIM else 'point'} {i // per}"
            raise ValueError(f"{name}: line {line_of[tok]}: {what} is not finite ({toks[tok]!r})")

    def ro(a, dtype):
        a = np.ascontiguousarray(a, dtype=dtype)
        a.setflags(write=False)
        return a

    return BALData(cameras=ro(cams, np.float64), points=ro(pts, np.float64), camera_index=ro(idx[:, 0], np.int32),
                   point_index=ro(idx[:, 1], np.int32), observations=ro(uv, np.float64), name=name)


def load(path: str | os.PathLike) -> BALData:
    """Read a BAL problem from ``path`` (plain text, or bzip2 if it ends in ``.bz2``).

    Raises ``ValueError`` (with the file name and 1-based line number) on a malformed
    header, a truncated file, trailing data, a non-numeric token, a camera or point
    index out of range, or a non-finite value; ``FileNotFoundError`` if there is no file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(path)
    return parse(_read_text(path), name=path.name)
