"""Many segments at once (:func:`preintegrate_batch`) and a segment of a fixed-capacity buffer
inside ``jit`` (:func:`preintegrate_masked`): the recursion of :mod:`jaxvio.imu.propagation`
(seed eqs. 34, 44, 78) with the segment axis last.

:func:`preintegrate_batch` integrates S segments of n samples (optionally ragged, ``counts=``)
in chunks of 128 segments, one ``lax.scan`` over the samples per chunk, and gives per
segment the result of :func:`~jaxvio.imu.preintegrate` (to 1e-12, measured ~1e-18).  On
XLA:CPU three implementation choices mattered (measured): no ``jnp.stack``/transposes inside
the loop (products as sums of broadcast products), values used by several products stored
once (``mat``: a division by a runtime 1.0), the scan carry packed into a few arrays; the
chunk size keeps a chunk's working set in the L2 cache.  Throughput against GTSAM: ``scripts/bench_imu.py``.
"""

from __future__ import annotations

from functools import partial
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .. import validate as _validate
from .noise import ImuNoise
from .preintegration import ImuSamples, Preintegrated, _check_options, _piece_steps, _preintegrate_core
from .propagation import _propagate
from .soa import _at
from .validation import _check_gaps_batch, _concrete, _validate_batch


def preintegrate_masked(t, acc, gyr, count, b_a, b_g, noise: ImuNoise, *, jacobian: str = "exact",
                        propagation: Optional[str] = None, sample_period: Optional[float] = None) -> Preintegrated:
    """:func:`preintegrate` of the first ``count`` samples of fixed-capacity buffers
    ``t`` (S,), ``acc``, ``gyr`` (S, 3), for use inside ``jit`` (the estimator's compiled
    step, :mod:`jaxvio.vio.estimator.step`).  ``count`` (2 ≤ count ≤ S) may be traced: the
    recursion is a loop of ``count − 1`` steps, so a short segment in a long buffer costs
    its own steps only.  Values are not checked (the caller validates at its boundary).
    The result equals :func:`preintegrate` of ``t[:count]`` (without samples; ``count`` and
    ``max_gap`` as arrays)."""
    propagation, sample_period = _check_options(noise, jacobian, propagation, sample_period, None, "warn")
    t, acc, gyr = (jnp.asarray(a, jnp.float64) for a in (t, acc, gyr))
    i = jnp.arange(t.shape[0])
    last = jnp.asarray(count, jnp.int32) - 1
    inside = i <= last
    # the samples beyond count continue the time grid with the last interval and repeat the
    # last reading, as _pad does, so that the last sample's period is the unpadded one
    step = t[last] - t[last - 1]
    tp = jnp.where(inside, t, t[last] + step * (i - last))
    ap, gp = (jnp.where(inside[:, None], a, a[last]) for a in (acc, gyr))
    r = _propagate(tp, ap, gp, b_a, b_g, noise, jacobian, propagation, sample_period, last, dynamic=True)
    return Preintegrated(**r, b_a=jnp.asarray(b_a), b_g=jnp.asarray(b_g), count=jnp.asarray(count), noise=noise,
                         samples=None, method=jacobian, propagation=propagation, sample_period=sample_period)


#: Segments per chunk in :func:`preintegrate_batch`: a chunk's working set (some hundred
#: 3×3 blocks of 8·128 bytes) stays in the CPU's L2 cache.  1024 segments in one piece
#: were 1.7× slower, 32-64 per chunk lose to the per-kernel overhead (measured).
SEGMENT_CHUNK = 128


@partial(jax.jit, static_argnames=("S", "method", "propagation", "sample_period", "ragged"))
def _preintegrate_batch_core(t, acc, gyr, b_a, b_g, noise, counts, S, method, propagation, sample_period, ragged):
    """Chunks of C segments, structure of arrays: ``t`` (nc, n, C), ``acc``, ``gyr``
    (nc, n, 3, C), ``b_a``, ``b_g`` (nc, 3, C), ``counts`` (nc, C) (used only if ``ragged``);
    the chunks are integrated one after the other (``lax.map``).  Returns the fields of
    the :class:`Preintegrated` for the first S segments, segments first."""
    n = t.shape[1]

    def lanes_first(x):  # (..., C) → (C, ...), per chunk (a 2-D transpose)
        return jnp.swapaxes(x.reshape(-1, x.shape[-1]), 0, 1).reshape((x.shape[-1],) + x.shape[:-1])

    def chunk(args):
        t, acc, gyr, b_a, b_g, counts = args
        n_steps = None
        if ragged:
            # continue each segment past its last sample as _pad_samples does (grid with the
            # last interval, last sample repeated); those steps are masked out
            last = counts - 1
            k = jnp.arange(n)[:, None]
            t_last, t_prev = _at(t, last), _at(t, last - 1)
            t = jnp.where(k > last, t_last + (t_last - t_prev) * (k - last).astype(t.dtype), t)
            pad = (k > last)[:, None, :]
            acc = jnp.where(pad, jnp.take_along_axis(acc, last[None, None, :], axis=0), acc)
            gyr = jnp.where(pad, jnp.take_along_axis(gyr, last[None, None, :], axis=0), gyr)
            n_steps = last
        r = _propagate(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps)
        names = ("alpha", "beta", "q", "jacobian", "covariance")
        return {k: lanes_first(r[k]) if k in names else r[k] for k in names + ("dt", "max_gap")}

    out = lax.map(chunk, (t, acc, gyr, b_a, b_g, counts))
    out = {k: v.reshape((-1,) + v.shape[2:])[:S] for k, v in out.items()}
    for name, b in (("b_a", b_a), ("b_g", b_g)):
        out[name] = jnp.moveaxis(b, -1, 1).reshape(-1, 3)[:S]
    out["count"] = counts.reshape(-1)[:S] if ragged else jnp.full(S, n)
    out["noise"] = jax.tree_util.tree_map(lambda v: jnp.broadcast_to(jnp.asarray(v, dtype=jnp.float64), (S,)), noise)
    return out


def _chunked(x, C):
    """(S, ...) → (nc, ..., C): segments last, in chunks of C, the last chunk filled up by
    repeating the last segment (in NumPy when ``x`` is concrete: faster than XLA here)."""
    c = _concrete(x)
    xp = jnp if c is None else np
    x = x if c is None else c
    S = x.shape[0]
    nc = -(-S // C)
    if nc * C != S:
        x = xp.pad(x, [(0, nc * C - S)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    x = xp.moveaxis(x.reshape((nc, C) + x.shape[1:]), 1, -1)
    return np.ascontiguousarray(x) if xp is np else x


def preintegrate_batch(t, acc, gyr, b_a, b_g, noise: ImuNoise, *, counts=None, jacobian: str = "exact",
                       propagation: Optional[str] = None, sample_period: Optional[float] = None,
                       max_gap: Optional[float] = None, on_gap: str = "warn",
                       keep_samples: bool = False) -> Preintegrated:
    """Preintegrate ``S`` segments at once; the same result as :func:`preintegrate` per segment.

    The segments are integrated side by side, in chunks of 128: one ``lax.scan`` over the
    sample index per chunk, the chunk's segments as the innermost, vectorised axis, with
    the block-structured propagation of :func:`preintegrate` (module docstring).  Jitted:
    one compilation per ``(S, n)`` and options; the noise values are traced, not static.

    Args:
      t: (S, n) timestamps [s], strictly increasing within each segment.
      acc, gyr: (S, n, 3) raw accelerometer [m/s²] and gyroscope [rad/s] samples.
      b_a, b_g: (3,) or (S, 3) linearisation biases.
      noise: :class:`ImuNoise` (shared by all segments).
      counts: optional (S,) integers in ``[2, n]``: segment ``s`` is its first
        ``counts[s]`` samples, the rest of its row is ignored (not checked; any values).
        Default: every segment has all ``n`` samples.
      jacobian, propagation, sample_period, max_gap, on_gap: as in :func:`preintegrate`
        (``max_gap=None``: 5 × each segment's median interval).
      keep_samples: store the (S, n) samples in the result; only without ``counts``.

    Returns:
      A :class:`Preintegrated` whose leaves have the leading axis S (``alpha`` (S, 3),
      ``jacobian`` and ``covariance`` (S, 15, 15), ``count`` (S,), the noise fields
      (S,)); ``jax.tree_util.tree_map(lambda x: x[s], result)`` is segment ``s``.

    Raises:
      ValueError naming the argument (wrong shapes, non-real dtypes, non-finite values or
      non-increasing timestamps within a segment's first ``counts[s]`` samples, counts out
      of range, a gap with ``on_gap="raise"``); TypeError for a noise that is not an
      :class:`ImuNoise`.
    """
    _validate.require_x64("preintegrate_batch")
    propagation, sample_period = _check_options(noise, jacobian, propagation, sample_period, max_gap, on_gap)
    t, acc, gyr, b_a, b_g, counts = _validate_batch(t, acc, gyr, b_a, b_g, counts)
    if keep_samples and counts is not None:
        raise ValueError("keep_samples=True needs segments of equal length (counts=None): the stored (S, n) samples "
                         "of shorter segments would include their unused tail")
    _check_gaps_batch(t, counts, max_gap, on_gap)
    S, n = t.shape
    ragged = counts is not None
    C = min(S, SEGMENT_CHUNK)
    chunks = [_chunked(x, C) for x in (t, acc, gyr, b_a, b_g, counts if ragged else np.zeros(S, np.int64))]
    out = _preintegrate_batch_core(*chunks[:5], noise, chunks[5], S=S, method=jacobian, propagation=propagation,
                                   sample_period=sample_period, ragged=ragged)
    return Preintegrated(
        **out,
        samples=ImuSamples(*(jnp.asarray(x) for x in (t, acc, gyr))) if keep_samples else None,
        method=jacobian,
        propagation=propagation,
        sample_period=sample_period,
    )


def compilation_counts() -> dict[str, int]:
    """Programs compiled so far by :func:`preintegrate`: one per padded length (a power of
    two, 16 to :data:`MAX_PIECE`) and option set (``preintegrate``), and those of the piece
    kernel for longer segments (``preintegrate_piece``); and by :func:`preintegrate_batch`,
    one per padded batch shape and option set (``preintegrate_batch``): new data of a
    shape already seen, or other noise values, reuse a program."""
    return dict(preintegrate=_preintegrate_core._cache_size(), preintegrate_piece=_piece_steps._cache_size(),
                preintegrate_batch=_preintegrate_batch_core._cache_size())

