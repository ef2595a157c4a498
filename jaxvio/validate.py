"""Checks shared by jaxvio's public entry points (the table is in ``docs/validation.md``).

Each check runs in NumPy, on concrete values, at the Python boundary: before any
jitted code and never inside it.  A failed check raises ``ValueError`` whose message
starts with the argument's name and says what to pass instead (``RuntimeError`` for
the global JAX setting of :func:`require_x64`).  Nothing passed in is modified: the
functions return new float64 arrays.

Precision policy
----------------
jaxvio estimates in float64 (importing it sets ``jax_enable_x64``).  Real inputs of
any precision (float16, float32, integers) are accepted and widened to float64 at the
boundary; widening is exact, so a float32 input gives bit for bit the result of its
float64 copy, and differs from the result for the unrounded data only by what the
float32 rounding of the data itself causes (measured bounds: ``docs/validation.md``).
Complex, boolean, string and object arrays are rejected.  If the user turns 64-bit
mode off after importing jaxvio, the entry points that run jitted estimation refuse
to run (:func:`require_x64`) instead of silently computing in float32.
"""

from __future__ import annotations

import math
import warnings

import jax
import numpy as np

__all__ = [
    "QuaternionNormWarning",
    "require_x64",
    "as_float64_array",
    "unit_quaternions",
    "monotonic",
    "positive",
    "indices",
]


class QuaternionNormWarning(UserWarning):
    """A quaternion that was not of unit norm (but close to it) has been normalized."""


def require_x64(where: str) -> None:
    """``RuntimeError`` unless JAX's 64-bit mode (``jax_enable_x64``) is on.

    With it off, ``jnp.asarray(x, jnp.float64)`` silently gives float32 and every
    tolerance of the solvers would be meaningless, so the entry points stop here.
    """
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(
            f"{where}: JAX 64-bit mode is off (jax_enable_x64 = False), but jaxvio estimates in float64; "
            "turn it back on with jax.config.update('jax_enable_x64', True) (or set JAX_ENABLE_X64=1 "
            "before JAX is imported)"
        )


def _format_shape(shape) -> str:
    parts = ["N" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def _shape_matches(got, want) -> bool:
    """``want`` holds ints and wildcards (``None`` or a letter such as ``"N"``)."""
    if len(got) != len(want):
        return False
    return all(not isinstance(w, int) or g == w for g, w in zip(got, want))


def as_float64_array(a, name: str, shape=None, *, finite: bool = True) -> np.ndarray:
    """A new float64 array holding ``a`` (widened exactly if it is float16/32 or integer).

    Args:
      a: array-like of real numbers.
      name: the argument's name, for messages.
      shape: expected shape; entries are ints or wildcards (``None`` / ``"N"``).
      finite: reject NaN and ±inf.

    Raises ``ValueError`` for complex, boolean or non-numeric data, a wrong shape, or
    non-finite values (naming the first bad index).
    """
    try:
        arr = np.asarray(a)
    except Exception as e:  # ragged nested lists and the like
        raise ValueError(f"{name} must be an array of real numbers ({e})") from None
    kind = arr.dtype.kind
    if kind not in "fiu":  # float, signed and unsigned int
        what = {"c": "complex", "b": "boolean"}.get(kind, "non-numeric")
        raise ValueError(f"{name} must hold real numbers (float64 preferred), got {what} dtype {arr.dtype}")
    if shape is not None and not _shape_matches(arr.shape, tuple(shape)):
        raise ValueError(f"{name} must have shape {_format_shape(shape)}, got {arr.shape}")
    out = np.array(arr, dtype=np.float64)  # always a copy
    if finite:
        bad = ~np.isfinite(out)
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0]) if out.ndim else ()
            at = "" if not where else f", the first at index {where[0] if len(where) == 1 else where}"
            raise ValueError(f"{name} contains non-finite values (NaN or inf){at}")
    return out


def unit_quaternions(q, name: str, *, atol_warn: float = 1e-6, atol_error: float = 1e-2,
                     stacklevel: int = 2) -> np.ndarray:
    """Normalized float64 copy of quaternions ``q`` (..., 4) ``[w, x, y, z]``.

    With ``e = |‖q‖ − 1|`` per quaternion: ``e ≤ atol_warn`` is normalized silently
    (round-off, float32 inputs, files printed with enough digits);
    ``atol_warn < e ≤ atol_error`` is normalized with a :class:`QuaternionNormWarning`;
    ``e > atol_error`` (a zero quaternion, a wrong column order, an unnormalized
    parametrization) raises ``ValueError``.
    """
    a = as_float64_array(q, name)
    if a.ndim == 0 or a.shape[-1] != 4:
        raise ValueError(f"{name} must hold quaternions [w, x, y, z] along its last axis (size 4), got shape {a.shape}")
    norms = np.linalg.norm(a, axis=-1)
    err = np.abs(norms - 1.0)
    if np.any(err > atol_error):
        k = np.unravel_index(int(np.argmax(err)), err.shape)
        at = "" if err.ndim == 0 else f" at index {k[0] if len(k) == 1 else k}"
        raise ValueError(
            f"{name}: quaternion{at} has norm {float(norms[k]):.6g}, too far from 1 to be a rotation "
            f"(|‖q‖ − 1| > {atol_error:g}); pass unit quaternions [w, x, y, z] (check the component order)"
        )
    if np.any(err > atol_warn):
        n = int(np.sum(err > atol_warn))
        warnings.warn(
            f"{name}: {n} quaternion(s) of norm off 1 by up to {float(np.max(err)):.3g} were normalized",
            QuaternionNormWarning, stacklevel=stacklevel + 1,
        )
    return a / norms[..., None]


def monotonic(t, name: str) -> np.ndarray:
    """A float64 copy of the timestamps ``t`` (N,), which must be finite and strictly increasing.

    The message names the first offending pair, e.g. ``t[4] == t[5]`` (a duplicate)
    or ``t[5] = … < t[4] = …``.
    """
    arr = np.asarray(t)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of timestamps, got shape {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must hold real timestamps, got dtype {arr.dtype}")
    out = np.array(arr, dtype=np.float64)
    bad = ~np.isfinite(out)
    if bad.any():
        raise ValueError(f"{name} has non-finite timestamps (first at index {int(np.argmax(bad))})")
    d = np.diff(out)
    if (d == 0).any():
        k = int(np.argmax(d == 0))
        raise ValueError(f"{name} has duplicate timestamps: {name}[{k}] == {name}[{k + 1}] == {float(out[k])!r}")
    if (d < 0).any():
        k = int(np.argmax(d < 0))
        raise ValueError(f"{name} must be strictly increasing: {name}[{k + 1}] = {float(out[k + 1])!r} < "
                         f"{name}[{k}] = {float(out[k])!r}")
    return out


def positive(v, name: str, *, allow_zero: bool = False) -> float:
    """``float(v)`` for a finite real scalar ``v > 0`` (``≥ 0`` with ``allow_zero``)."""
    if isinstance(v, bool) or np.ndim(v) != 0:
        raise ValueError(f"{name} must be a real number, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {v!r}") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {v!r}")
    return x


def indices(a, name: str, n: int) -> np.ndarray:
    """An int64 copy of the index array ``a``, every entry in ``[0, n)``."""
    arr = np.asarray(a)
    if arr.size and arr.dtype.kind not in "iu":
        raise ValueError(f"{name} must be integer indices, got dtype {arr.dtype}")
    out = arr.astype(np.int64)
    bad = (out < 0) | (out >= n)
    if bad.any():
        raise ValueError(f"{name} must lie in [0, {n}); got {out[bad][:5].tolist()} ({int(bad.sum())} out of range)")
    return out
