"""One segment's preintegration: :func:`preintegrate` and its result :class:`Preintegrated`.

The deltas ``(α, β, q)`` of the midpoint steps (seed eq. 34), ``J`` (seed eq. 78, the bias
columns of seed eq. 77) and the covariance (seed eq. 44), by the block-structured
recursion of :mod:`jaxvio.imu.propagation`.  A segment is padded to a power of two of
samples (:func:`_bucket`, 16 to :data:`MAX_PIECE`), the padding's steps masked out, so that
few lengths compile; a longer one is integrated in pieces of :data:`MAX_PIECE` samples.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from .. import validate as _validate
from ..factors.state_layout import R_BA, R_BG, R_P, R_Q, R_V
from .midpoint import _JACOBIANS
from .noise import ImuNoise, _pytree_dataclass
from .propagation import _finish, _propagate, _sample_periods, _start, _steps
from .validation import _check_gaps, _validate_segment

Array = jnp.ndarray


class ImuSamples(NamedTuple):
    """Raw samples of a segment: ``t`` (K+1,), ``acc``, ``gyr`` (K+1, 3)."""

    t: Array
    acc: Array
    gyr: Array


@_pytree_dataclass("method", "propagation", "sample_period")
@dataclasses.dataclass(frozen=True)
class Preintegrated:
    """Result of :func:`preintegrate` (a pytree); of :func:`preintegrate_batch` with a
    leading segment axis on every leaf.

    Static (not leaves): ``method`` (the ``jacobian=`` option used, ``"exact"`` or
    ``"first_order"``), ``propagation`` (``"correlated"`` / ``"independent"``),
    ``sample_period``; :func:`repropagate` reuses them.

    Fields: ``alpha``, ``beta`` (3,), ``q`` (4,) = ``q_{b_i b_j}``; ``dt`` = ``t_K − t_0``;
    ``jacobian`` (15×15) ``∂δx_K/∂δx_0`` (its bias columns are ``J`` of seed eq. 77);
    ``covariance`` (15×15) of ``[δα, δθ, δβ, δb_a, δb_g]``; ``b_a``, ``b_g`` the
    linearisation biases; ``count`` the number of samples; ``max_gap`` the longest
    sample interval; ``noise`` the :class:`ImuNoise`; ``samples`` the raw
    :class:`ImuSamples` (or ``None`` with ``keep_samples=False``).

    Segments of different lengths stack (for ``vmap``) only without samples.
    """

    alpha: Array
    beta: Array
    q: Array
    dt: Array
    jacobian: Array
    covariance: Array
    b_a: Array
    b_g: Array
    count: Array
    max_gap: Array
    noise: ImuNoise
    samples: Optional[ImuSamples]
    method: str = "exact"
    propagation: str = "correlated"
    sample_period: Optional[float] = None

    # Jacobian blocks of seed eq. 77 (the error state is ordered as the IMU residual: jaxvio.factors.state_layout)
    J_alpha_ba = property(lambda self: self.jacobian[..., R_P, R_BA])
    J_alpha_bg = property(lambda self: self.jacobian[..., R_P, R_BG])
    J_q_bg = property(lambda self: self.jacobian[..., R_Q, R_BG])
    J_beta_ba = property(lambda self: self.jacobian[..., R_V, R_BA])
    J_beta_bg = property(lambda self: self.jacobian[..., R_V, R_BG])


_PROPAGATIONS = ("correlated", "independent")


def _bucket(n: int) -> int:
    """Padded sample count: the next power of two, at least 16 (few compilations)."""
    return max(16, 1 << (int(n) - 1).bit_length())


def _pad_samples(t, acc, gyr):
    """Pad a segment to :func:`_bucket` samples.  The padding continues the time grid
    with the last interval and repeats the last sample; its steps are masked out in
    :func:`_preintegrate_core`, so the result equals the unpadded one exactly."""
    extra = _bucket(t.shape[0]) - t.shape[0]
    if extra == 0:
        return t, acc, gyr
    if all(isinstance(a, np.ndarray) for a in (t, acc, gyr)):
        return _pad(np, t, acc, gyr, extra)  # numpy input: no dispatch
    return _padded(t, acc, gyr, extra)


def _pad(xp, t, acc, gyr, extra):
    """:func:`_pad_samples`' padding with the array module ``xp`` (numpy or ``jnp``)."""
    step = t[-1] - t[-2]
    t = xp.concatenate([t, t[-1] + step * xp.arange(1, extra + 1, dtype=t.dtype)])
    acc = xp.concatenate([acc, xp.repeat(acc[-1:], extra, axis=0)])
    gyr = xp.concatenate([gyr, xp.repeat(gyr[-1:], extra, axis=0)])
    return t, acc, gyr


#: :func:`_pad` of JAX arrays as one compiled call (a few small ops).
_padded = jax.jit(partial(_pad, jnp), static_argnums=3)


#: One (padded) segment: midpoint preintegration over its first ``n_steps`` intervals.
_preintegrate_core = jax.jit(_propagate, static_argnames=("method", "propagation", "sample_period"))
#: The piece kernels of :func:`_preintegrate_pieces`: the recursion's start, steps and finish.
_piece_start = jax.jit(_start, static_argnames=("method",))
_piece_steps = jax.jit(_steps, static_argnames=("method", "propagation"))
_piece_finish = jax.jit(_finish, static_argnames=("method", "propagation"))


def _preintegrate_pieces(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period):
    """A segment of more than :data:`MAX_PIECE` samples, in pieces of that many (the last
    padded as :func:`_pad_samples` pads, its extra steps masked out); consecutive pieces
    share their boundary sample.  The sample periods are those of the whole segment, so
    the result is the one-piece recursion's, step for step."""
    xp = np if all(isinstance(a, np.ndarray) for a in (t, acc, gyr)) else jnp
    n, K = MAX_PIECE, t.shape[0] - 1
    dts = t[1:] - t[:-1]
    per = _sample_periods(dts, sample_period, xp)
    carry = _piece_start(acc[0], b_a, method=method)
    for s in range(0, K, n - 1):
        e = min(s + n - 1, K)  # the piece's last sample
        tc, ac, gc, pc = t[s: e + 1], acc[s: e + 1], gyr[s: e + 1], per[s: e + 1]
        if e - s + 1 < n:
            tc, ac, gc = _pad(xp, tc, ac, gc, n - (e - s + 1))
            pc = xp.concatenate([pc, xp.repeat(pc[-1:], n - pc.shape[0])])
        carry = _piece_steps(carry, tc, ac, gc, pc, b_a, b_g, noise, method=method, propagation=propagation,
                             n_steps=np.int32(e - s))
    r = _piece_finish(carry, per[-1], noise, method=method, propagation=propagation)
    return dict(r, dt=t[-1] - t[0], max_gap=xp.max(dts))


def _check_options(noise, jacobian, propagation, sample_period, max_gap, on_gap):
    """The keyword options shared by :func:`preintegrate` and :func:`preintegrate_batch`;
    returns ``(propagation, sample_period)`` resolved."""
    if not isinstance(noise, ImuNoise):
        raise TypeError(f"noise must be an ImuNoise, got {type(noise).__name__}")
    if jacobian not in _JACOBIANS:
        raise ValueError(f"jacobian must be one of {tuple(_JACOBIANS)}, got {jacobian!r}")
    if propagation is None:
        propagation = "independent" if noise.mode == "vins" else "correlated"
    if propagation not in _PROPAGATIONS:
        raise ValueError(f"propagation must be one of {_PROPAGATIONS} or None, got {propagation!r}")
    if on_gap not in ("warn", "raise"):
        raise ValueError(f"on_gap must be 'warn' or 'raise', got {on_gap!r}")
    if max_gap is not None and not (float(max_gap) > 0):  # math.inf disables the gap check
        raise ValueError(f"max_gap must be positive, got {max_gap!r}")
    if sample_period is not None:
        try:
            sample_period = _validate.positive(sample_period, "sample_period")
        except ValueError:
            raise ValueError(f"sample_period must be a positive finite number, got {sample_period!r}") from None
    return propagation, sample_period


def preintegrate(t, acc, gyr, b_a, b_g, noise: ImuNoise, *, jacobian: str = "exact", propagation: Optional[str] = None,
                 sample_period: Optional[float] = None, max_gap: Optional[float] = None, on_gap: str = "warn",
                 keep_samples: bool = True) -> Preintegrated:
    """Preintegrate the samples of one segment ``[t_0, t_K]`` with ``lax.scan``.

    Args:
      t: (K+1,) strictly increasing timestamps [s].
      acc, gyr: (K+1, 3) raw accelerometer [m/s²] and gyroscope [rad/s] samples.
      b_a, b_g: (3,) linearisation biases.
      noise: :class:`ImuNoise`.
      jacobian: ``"exact"`` (default) or ``"first_order"`` step Jacobians
        (:func:`midpoint_step`); used for ``J ← F J`` and the covariance.
      propagation: ``"correlated"`` (per-sample noise, default for continuous
        densities) or ``"independent"`` (per-step noise, VINS-Mono; default for
        ``ImuNoise.vins``).  See the module docstring.
      sample_period: the IMU's sample period for the per-sample variance ``σ²/Δt``;
        default the mean of each sample's adjacent intervals.
      max_gap: longest allowed sample interval [s]; default 5 × the median interval;
        ``math.inf`` disables the check.
      on_gap: ``"warn"`` (:class:`ImuGapWarning`, then integrate) or ``"raise"``.
      keep_samples: store the samples in the result for :func:`repropagate`.

    Returns:
      :class:`Preintegrated`; ``J`` starts from ``I`` and ``Σ`` from ``0``.
    """
    _validate.require_x64("preintegrate")
    propagation, sample_period = _check_options(noise, jacobian, propagation, sample_period, max_gap, on_gap)
    t, acc, gyr, b_a, b_g = _validate_segment(t, acc, gyr, b_a, b_g)
    _check_gaps(t, max_gap, on_gap)
    return _build(t, acc, gyr, b_a, b_g, noise, jacobian, propagation, sample_period, keep_samples)


#: Samples per compiled piece of one segment.  A longer segment (a camera gap, or minutes
#: at rest) is integrated piece by piece, the recursion's state carried from one to the
#: next (:func:`_preintegrate_pieces`), so no length compiles more than the buckets up to
#: this one and one piece kernel.  10 s at 200 Hz is one piece.
MAX_PIECE = 2048


def _build(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, keep_samples):
    if t.shape[0] > MAX_PIECE:
        r = _preintegrate_pieces(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period)
    else:
        tp, ap, gp = _pad_samples(t, acc, gyr)
        # (numpy scalars: a jnp scalar made here would cost an eager dispatch per call)
        r = _preintegrate_core(tp, ap, gp, b_a, b_g, noise, method, propagation, sample_period,
                               np.int32(t.shape[0] - 1))
    return Preintegrated(**r, b_a=b_a, b_g=b_g, count=np.asarray(t.shape[0]), noise=noise,
                         samples=ImuSamples(t, acc, gyr) if keep_samples else None, method=method,
                         propagation=propagation, sample_period=sample_period)

