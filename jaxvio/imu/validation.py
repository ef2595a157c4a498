"""Input checks of the preintegration entry points, and the gap warning.

:func:`~jaxvio.imu.preintegrate` (and :func:`~jaxvio.imu.preintegrate_batch`, per segment) checks its inputs (when
they are concrete, i.e. outside ``jit``) and raises ``ValueError`` naming the argument: shapes, fewer than two samples,
non-real dtypes, non-finite values, non-increasing or duplicate timestamps.  Real
inputs of any precision are widened to float64 (float32 data give the result of
their float64 copy exactly); with JAX's 64-bit mode off it raises ``RuntimeError``
(:func:`jaxvio.validate.require_x64`).  Intervals longer than
``max_gap`` are reported (:class:`ImuGapWarning` or ``ValueError``, ``on_gap=``).  Inputs
are never modified.  Timestamps are seconds; subtract a reference time from large
absolute stamps first (a float64 at 1.4e9 s resolves only ~2e-7 s).
"""

from __future__ import annotations

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import validate as _validate

_REAL = "real numbers (float64 preferred)"


class ImuGapWarning(UserWarning):
    """An interval between IMU samples is longer than ``max_gap``."""


def _concrete(x):
    """``np.asarray(x)`` if ``x`` has a concrete value, else ``None`` (a tracer)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # pragma: no cover - other abstract values
        return None


def _real(name, c, what=_REAL):
    """``ValueError`` unless the concrete value ``c`` holds real numbers (float or integer)."""
    if c.dtype.kind not in "fiu":
        raise ValueError(f"{name} must hold {what}, got dtype {c.dtype}")


def _validate_samples(t, acc, gyr):
    """Shape and value checks; returns float64 copies (:func:`_as_float64`)."""
    t_shape, a_shape, g_shape = jnp.shape(t), jnp.shape(acc), jnp.shape(gyr)
    if len(t_shape) != 1:
        raise ValueError(f"t must be a 1-D array of timestamps, got shape {t_shape}")
    n = t_shape[0]
    if n < 2:
        raise ValueError(f"t: at least two IMU samples are needed for a segment, got {n}")
    for name, shape in (("acc", a_shape), ("gyr", g_shape)):
        if shape != (n, 3):
            raise ValueError(f"{name} must have shape (len(t), 3) = ({n}, 3), got {shape}")
    tc = _concrete(t)
    if tc is not None:
        _validate.monotonic(tc, "t")  # finite, strictly increasing (names the first bad pair)
    for name, x in (("acc", acc), ("gyr", gyr)):
        xc = _concrete(x)
        if xc is not None:
            _real(name, xc)
            bad = ~np.isfinite(xc).all(axis=1)
            if bad.any():
                raise ValueError(f"{name} has non-finite samples (first at row {int(np.argmax(bad))})")
    return tuple(_as_float64(a) for a in (t, acc, gyr))


def _as_float64(a):
    """A float64 copy: numpy for a concrete value (no device round trip per call; jit takes
    numpy arrays), ``jnp`` for a tracer."""
    return jnp.asarray(a, dtype=jnp.float64) if isinstance(a, jax.core.Tracer) else np.array(a, dtype=np.float64)


def _validate_bias(name, b):
    if jnp.shape(b) != (3,):
        raise ValueError(f"{name} must have shape (3,), got {jnp.shape(b)}")
    bc = _concrete(b)
    if bc is not None:
        _real(name, bc)
        if not np.isfinite(bc).all():
            raise ValueError(f"{name} must be finite, got {bc}")
    return _as_float64(b)


def _validate_segment(t, acc, gyr, b_a, b_g):
    """:func:`_validate_samples` and :func:`_validate_bias` of one segment's arrays, in that order."""
    return (*_validate_samples(t, acc, gyr), _validate_bias("b_a", b_a), _validate_bias("b_g", b_g))


def _report_gap(msg, on_gap):
    """Raise (``on_gap="raise"``) or warn about the gap ``msg``, the warning pointing at the
    caller of the public function (two frames above the gap check)."""
    if on_gap == "raise":
        raise ValueError(msg)
    warnings.warn(msg + " (integrated across with one midpoint step)", ImuGapWarning, stacklevel=4)


def _check_gaps(t, max_gap, on_gap):
    tc = _concrete(t)
    if tc is None:
        return
    d = np.diff(tc)
    limit = 5.0 * float(np.median(d)) if max_gap is None else float(max_gap)
    big = np.nonzero(d > limit)[0]
    if big.size == 0:
        return
    k = int(big[np.argmax(d[big])])
    msg = (
        f"t: {big.size} IMU interval(s) longer than max_gap = {limit:.6g} s; the longest is "
        f"{d[k]:.6g} s between t[{k}] = {tc[k]!r} and t[{k + 1}] = {tc[k + 1]!r}"
    )
    _report_gap(msg, on_gap)


def _validate_batch(t, acc, gyr, b_a, b_g, counts):
    """Shapes, dtypes and values of :func:`preintegrate_batch`'s arrays (values only where
    concrete).  Returns float64 arrays (NumPy where concrete), the biases as (S, 3) and
    ``counts`` as (S,) int64 or None."""
    t_shape = jnp.shape(t)
    if len(t_shape) != 2:
        raise ValueError(f"t must have shape (S, n): S segments of n timestamps, got shape {t_shape}")
    S, n = t_shape
    if S < 1:
        raise ValueError("t: at least one segment is needed, got S = 0")
    if n < 2:
        raise ValueError(f"t: at least two IMU samples per segment are needed, got n = {n}")
    for name, x in (("acc", acc), ("gyr", gyr)):
        if jnp.shape(x) != (S, n, 3):
            raise ValueError(f"{name} must have shape (S, n, 3) = ({S}, {n}, 3) like t, got {jnp.shape(x)}")
    for name, b in (("b_a", b_a), ("b_g", b_g)):
        if jnp.shape(b) not in ((3,), (S, 3)):
            raise ValueError(f"{name} must have shape (3,) or (S, 3) = ({S}, 3), got {jnp.shape(b)}")
    if counts is not None and jnp.shape(counts) != (S,):
        raise ValueError(f"counts must have shape (S,) = ({S},), got {jnp.shape(counts)}")
    out, conc = {}, {}
    for name, x in (("t", t), ("acc", acc), ("gyr", gyr), ("b_a", b_a), ("b_g", b_g)):
        c = conc[name] = _concrete(x)
        if c is None:
            out[name] = jnp.asarray(x, dtype=jnp.float64)
        else:
            _real(name, c, "real timestamps" if name == "t" else _REAL)
            out[name] = conc[name] = np.asarray(c, dtype=np.float64)
    for name in ("b_a", "b_g"):
        c = conc[name]
        if c is not None:
            if not np.isfinite(c).all():
                where = tuple(int(i) for i in np.argwhere(~np.isfinite(c))[0])
                raise ValueError(f"{name} must be finite, got a non-finite value at index {where}")
            out[name] = np.broadcast_to(c, (S, 3))
        else:
            out[name] = jnp.broadcast_to(out[name], (S, 3))
    cc = None
    if counts is not None:
        cc = _concrete(counts)
        if cc is not None:
            if cc.dtype.kind not in "iu":
                raise ValueError(f"counts must hold integers (samples per segment), got dtype {cc.dtype}")
            bad = (cc < 2) | (cc > n)
            if bad.any():
                s = int(np.argmax(bad))
                raise ValueError(f"counts must lie in [2, n = {n}]; counts[{s}] = {int(cc[s])}")
        counts = jnp.asarray(counts, dtype=jnp.int64)
    valid = None if cc is None else np.arange(n)[None, :] < np.asarray(cc)[:, None]
    tc = conc["t"]
    if tc is not None:
        fin = np.isfinite(tc)
        bad = ~fin if valid is None else valid & ~fin
        if bad.any():
            s, k = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"t has non-finite timestamps (first at t[{s}, {k}])")
        d = np.diff(tc, axis=1)
        bad = d <= 0 if valid is None else valid[:, 1:] & ~(d > 0)
        if bad.any():
            s, k = (int(i) for i in np.argwhere(bad)[0])
            what = "duplicate timestamps" if d[s, k] == 0 else "timestamps that are not increasing"
            raise ValueError(f"t must be strictly increasing within each segment; segment {s} has {what}: "
                             f"t[{s}, {k + 1}] = {float(tc[s, k + 1])!r}, t[{s}, {k}] = {float(tc[s, k])!r}")
    for name in ("acc", "gyr"):
        xc = conc[name]
        if xc is not None and not np.isfinite(xc).all():
            bad = ~np.isfinite(xc).all(axis=2)
            if valid is not None:
                bad &= valid
            if bad.any():
                s, k = (int(i) for i in np.argwhere(bad)[0])
                raise ValueError(f"{name} has non-finite samples (first at {name}[{s}, {k}])")
    return out["t"], out["acc"], out["gyr"], out["b_a"], out["b_g"], counts


def _check_gaps_batch(t, counts, max_gap, on_gap):
    tc = _concrete(t)
    if tc is None or (max_gap is not None and math.isinf(float(max_gap))):
        return
    if counts is not None and _concrete(counts) is None:
        return
    S, n = tc.shape
    d = np.diff(tc, axis=1)
    valid = None if counts is None else np.arange(n - 1)[None, :] < np.asarray(counts)[:, None] - 1
    if max_gap is not None:
        limit = np.full(S, float(max_gap))
    elif valid is None:
        limit = 5.0 * np.median(d, axis=1)
    else:
        limit = 5.0 * np.nanmedian(np.where(valid, d, np.nan), axis=1)
    big = d > limit[:, None]
    if valid is not None:
        big &= valid
    if not big.any():
        return
    s = int(np.argmax(big.any(axis=1)))
    k = int(np.argmax(np.where(big[s], d[s], -np.inf)))
    msg = (f"t: {int(big.sum())} IMU interval(s) in {int(big.any(axis=1).sum())} segment(s) longer than max_gap; "
           f"the first such segment is {s} (limit {limit[s]:.6g} s), its longest interval {d[s, k]:.6g} s between "
           f"t[{s}, {k}] = {float(tc[s, k])!r} and t[{s}, {k + 1}] = {float(tc[s, k + 1])!r}")
    _report_gap(msg, on_gap)
