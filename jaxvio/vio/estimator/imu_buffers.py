"""The IMU between the window's frame slots as fixed-capacity JAX arrays, for the
compiled step (:mod:`jaxvio.vio.estimator.step`).

Pure functions of an :class:`ImuBuffers` pytree.  Interval ``k`` joins frame slots ``k``
and ``k + 1``; it keeps its raw samples in a buffer of
``S`` samples (the first ``count[k]`` used), so it can be integrated again at a new
bias (:func:`repropagate`) or joined with the next one (:func:`join`).  Each
preintegration is a loop over its own samples (:func:`jaxvio.imu.preintegrate_masked`),
so a long buffer costs nothing for a short interval.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ... import imu as _imu
from ...factors.state_layout import FRAME_DIM, SB_BA, SB_BG
from .config import WindowConfig
from .solve import sqrt_information


def placeholder(noise: _imu.ImuNoise) -> _imu.Preintegrated:
    """The preintegration that stands in for an interval without an IMU factor (masked out
    of the window): 5 ms at rest."""
    pre = _imu.preintegrate(jnp.array([0.0, 0.005]), jnp.tile(jnp.array([0.0, 0.0, 9.81]), (2, 1)), jnp.zeros((2, 3)),
                            jnp.zeros(3), jnp.zeros(3), noise, keep_samples=False)
    return dataclasses.replace(pre, samples=None)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ImuBuffers:
    """``t (F − 1, S)``, ``acc``, ``gyr (F − 1, S, 3)`` the samples of each interval, the first
    ``count (F − 1,)`` of them used; ``has (F − 1,)`` whether it carries an IMU factor;
    ``rows`` its :class:`jaxvio.imu.Preintegrated` (stacked, a placeholder where it has no
    factor) and ``L (F − 1, 15, 15)`` the whitening of its covariance."""

    t: jnp.ndarray
    acc: jnp.ndarray
    gyr: jnp.ndarray
    count: jnp.ndarray
    has: jnp.ndarray
    rows: _imu.Preintegrated
    L: jnp.ndarray

    @classmethod
    def empty(cls, frames: int, samples: int, noise: _imu.ImuNoise) -> "ImuBuffers":
        n, one = frames - 1, placeholder(noise)
        rows = jax.tree_util.tree_map(lambda a: jnp.stack([a] * n), one)
        return cls(jnp.zeros((n, samples)), jnp.zeros((n, samples, 3)), jnp.zeros((n, samples, 3)),
                   jnp.zeros(n, jnp.int32), jnp.zeros(n, bool), jax.tree_util.tree_map(jnp.asarray, rows),
                   jnp.tile(jnp.eye(FRAME_DIM), (n, 1, 1)))


def _set_row(b: ImuBuffers, k, pre, L, has) -> ImuBuffers:
    rows = jax.tree_util.tree_map(lambda R, v: R.at[k].set(v), b.rows, pre)
    return dataclasses.replace(b, rows=rows, L=b.L.at[k].set(L), has=b.has.at[k].set(has))


def put(b: ImuBuffers, k, t, acc, gyr, count) -> ImuBuffers:
    """Interval ``k`` holds the ``count`` samples ``t (S_in,)``, ``acc``, ``gyr (S_in, 3)``."""
    S_in = t.shape[0]
    return dataclasses.replace(b, t=b.t.at[k, :S_in].set(t), acc=b.acc.at[k, :S_in].set(acc),
                               gyr=b.gyr.at[k, :S_in].set(gyr), count=b.count.at[k].set(count))


def integrate(b: ImuBuffers, k, speed_bias, noise, propagation: str):
    """Preintegrate interval ``k`` at the biases of ``speed_bias = [v, b_a, b_g]``; returns
    ``(buffers, preintegration)``."""
    pre = _imu.preintegrate_masked(b.t[k], b.acc[k], b.gyr[k], b.count[k], speed_bias[SB_BA], speed_bias[SB_BG], noise,
                                   propagation=propagation)
    return _set_row(b, k, pre, sqrt_information(pre.covariance), True), pre


def clear(b: ImuBuffers, k, placeholder) -> ImuBuffers:
    """Interval ``k`` without an IMU factor."""
    b = _set_row(b, k, placeholder, jnp.eye(FRAME_DIM), False)
    return dataclasses.replace(b, count=b.count.at[k].set(0))


def repropagate(b: ImuBuffers, speed_biases, n, cfg: WindowConfig, noise, propagation: str) -> ImuBuffers:
    """Integrate again each of the ``n − 1`` live intervals whose start frame's bias moved
    from its linearization point by more than ``bias_repropagate_acc`` /
    ``bias_repropagate_gyro`` (the first-order bias correction, seed eq. 77, is trusted
    below that).  A loop
    over those intervals only (usually none), not a ``cond`` per interval: under ``vmap``
    a ``cond`` runs both branches."""
    dba = jnp.max(jnp.abs(speed_biases[:-1, SB_BA] - b.rows.b_a), axis=1)
    dbg = jnp.max(jnp.abs(speed_biases[:-1, SB_BG] - b.rows.b_g), axis=1)
    k = jnp.arange(b.count.shape[0])
    redo = b.has & (k < n - 1) & ((dba > cfg.bias_repropagate_acc) | (dbg > cfg.bias_repropagate_gyro))
    order = jnp.nonzero(redo, size=k.shape[0], fill_value=0)[0]

    def one(i, b):
        return integrate(b, order[i], speed_biases[order[i]], noise, propagation)[0]

    return jax.lax.fori_loop(0, redo.sum(), one, b)


def join(b: ImuBuffers, c: int, speed_bias, keep, placeholder, noise, propagation: str) -> ImuBuffers:
    """Frame slot ``c`` leaves; intervals ``c − 1`` and ``c``
    become one (their shared sample once), integrated at ``speed_bias``.  Without a factor
    on ``c − 1``, with ``keep`` false, or when the joined samples do not fit the buffer,
    the joined interval has no IMU factor."""
    S = b.t.shape[1]
    n1, n2 = b.count[c - 1], b.count[c]
    i = jnp.arange(S)
    j = jnp.clip(i - n1 + 1, 0, S - 1)
    first = i < n1
    joined = dataclasses.replace(
        b, t=b.t.at[c - 1].set(jnp.where(first, b.t[c - 1], b.t[c, j])),
        acc=b.acc.at[c - 1].set(jnp.where(first[:, None], b.acc[c - 1], b.acc[c, j])),
        gyr=b.gyr.at[c - 1].set(jnp.where(first[:, None], b.gyr[c - 1], b.gyr[c, j])),
        count=b.count.at[c - 1].set(n1 + n2 - 1))
    ok = b.has[c - 1] & keep & (n1 + n2 - 1 <= S)
    b = jax.lax.cond(ok, lambda: integrate(joined, c - 1, speed_bias, noise, propagation)[0],
                     lambda: clear(b, c - 1, placeholder))
    return clear(b, c, placeholder)


def slide(b: ImuBuffers, placeholder) -> ImuBuffers:
    """Interval 0 leaves with frame slot 0; the others shift down by one."""
    shifted = jax.tree_util.tree_map(lambda a: jnp.concatenate([a[1:], a[-1:]]), b)
    return clear(shifted, shifted.count.shape[0] - 1, placeholder)


def with_capacity(b: ImuBuffers, samples: int) -> ImuBuffers:
    """``b`` with room for ``samples`` samples per interval (at least its own)."""
    pad = max(samples - b.t.shape[1], 0)
    grow = lambda a: jnp.pad(a, [(0, 0), (0, pad)] + [(0, 0)] * (a.ndim - 2))  # noqa: E731
    return dataclasses.replace(b, t=grow(b.t), acc=grow(b.acc), gyr=grow(b.gyr))
