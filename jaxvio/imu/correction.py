"""Bias correction (seed eqs. 77-78), re-propagation, prediction (seed eq. 32) and plain integration.

:func:`correct` applies seed eq. 77 with ``J`` from eq. 78 (``J ← F J``)::

    α(b) ≈ α + J^α_ba δb_a + J^α_bg δb_g,   β(b) ≈ β + J^β_ba δb_a + J^β_bg δb_g,
    q(b) ≈ q ⊗ Exp(J^q_bg δb_g)

(the seed's ``[1, ½ J δb_g]`` is replaced by the exact ``Exp``).  Its error is
``O(|δb|²)``.  :func:`repropagate` integrates the raw samples again at a new
linearisation bias; the samples are stored in the result by default
(``keep_samples=True``) or passed in.  :func:`update_bias` re-propagates only when the
bias moved beyond thresholds (``lax.cond``, usable under ``jit``).

:func:`predict` propagates a state ``i`` to ``j`` with the corrected deltas (seed eq. 32);
:func:`integrate` gives only the deltas of the midpoint scheme (seed eq. 34), no ``J``, no ``Σ``.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
from jax import lax

from .. import validate as _validate
from ..factors.state_layout import POSE_P, POSE_Q, SB_BA, SB_BG, SB_V
from ..lie import so3
from .midpoint import G_W, DeltaState, _step_state
from .preintegration import ImuSamples, Preintegrated, _build
from .validation import _concrete, _validate_segment


@jax.jit
def _integrate_core(t, acc, gyr, b_a, b_g):
    dts = t[1:] - t[:-1]

    def body(x, xs):
        dt, a0, w0, a1, w1 = xs
        return _step_state(x, a0, w0, a1, w1, dt)[0], None

    x, _ = lax.scan(body, DeltaState.start(b_a, b_g), (dts, acc[:-1], gyr[:-1], acc[1:], gyr[1:]))
    return x


def integrate(t, acc, gyr, b_a, b_g):
    """Only the deltas ``(α, β, q)`` of the midpoint scheme (no Jacobian, no covariance)."""
    _validate.require_x64("integrate")
    x = _integrate_core(*_validate_segment(t, acc, gyr, b_a, b_g))
    return x.alpha, x.beta, x.q


def correct(pre: Preintegrated, b_a, b_g):
    """First-order bias correction (seed eq. 77) to new biases ``b_a``, ``b_g``.

    Returns ``(alpha, beta, q)``; exact at ``pre.b_a, pre.b_g``, error ``O(|δb|²)``.
    """
    dba = jnp.asarray(b_a) - pre.b_a
    dbg = jnp.asarray(b_g) - pre.b_g
    alpha = pre.alpha + pre.J_alpha_ba @ dba + pre.J_alpha_bg @ dbg
    beta = pre.beta + pre.J_beta_ba @ dba + pre.J_beta_bg @ dbg
    q = so3.mul(pre.q, so3.exp(pre.J_q_bg @ dbg))
    return alpha, beta, q


def repropagate(pre: Preintegrated, b_a, b_g, *, samples: Optional[ImuSamples] = None, t=None, acc=None, gyr=None):
    """Integrate the segment again at new linearisation biases.

    The raw samples come from ``samples`` / ``(t, acc, gyr)`` if given, else from
    ``pre.samples`` (``ValueError`` if neither).  Noise, Jacobian method and
    propagation are those of ``pre``.  Works under ``jit``.
    """
    if samples is None and t is not None:
        samples = ImuSamples(t, acc, gyr)
    if samples is None:
        samples = pre.samples
    if samples is None:
        raise ValueError(
            "repropagate needs the raw samples: pass samples=/t=, acc=, gyr= or preintegrate with keep_samples=True"
        )
    t, acc, gyr, b_a, b_g = _validate_segment(*samples, b_a, b_g)
    return _build(
        t, acc, gyr, b_a, b_g, pre.noise, pre.method, pre.propagation, pre.sample_period, pre.samples is not None
    )


def update_bias(pre: Preintegrated, b_a, b_g, *, acc_threshold: float = 0.1, gyro_threshold: float = 0.01):
    """Re-propagate at ``(b_a, b_g)`` if ``‖b_a − pre.b_a‖ > acc_threshold`` [m/s²] or
    ``‖b_g − pre.b_g‖ > gyro_threshold`` [rad/s]; else return ``pre`` (bias
    correction by :func:`correct` stays accurate).  Needs stored samples; uses
    ``lax.cond`` so it also works under ``jit`` (both branches are then traced).
    """
    if pre.samples is None:
        raise ValueError("update_bias needs a Preintegrated with samples (keep_samples=True)")
    for name, v in (("acc_threshold", acc_threshold), ("gyro_threshold", gyro_threshold)):
        if _concrete(v) is not None:
            _validate.positive(v, name, allow_zero=True)
    b_a = jnp.asarray(b_a, dtype=jnp.float64)
    b_g = jnp.asarray(b_g, dtype=jnp.float64)
    moved = (jnp.linalg.norm(b_a - pre.b_a) > acc_threshold) | (jnp.linalg.norm(b_g - pre.b_g) > gyro_threshold)
    return lax.cond(moved, lambda p: repropagate(p, b_a, b_g), lambda p: p, pre)


@jax.jit
def predict(pose_i, sb_i, pre: Preintegrated, gravity=G_W):
    """State at ``j`` from state ``i`` and the (bias-corrected) deltas (seed eq. 32).

    Returns ``(pose_j (7,), sb_j (9,))``; the biases are carried over.  Compiled (the
    estimator and dead reckoning call it once per frame).
    """
    p_i, q_i = pose_i[POSE_P], pose_i[POSE_Q]
    v_i, ba, bg = sb_i[SB_V], sb_i[SB_BA], sb_i[SB_BG]
    alpha, beta, dq = correct(pre, ba, bg)
    g = jnp.asarray(gravity)
    dt = pre.dt
    p_j = p_i + v_i * dt - 0.5 * g * dt * dt + so3.rotate(q_i, alpha)
    v_j = v_i - g * dt + so3.rotate(q_i, beta)
    q_j = so3.normalize(so3.mul(q_i, dq))
    return jnp.concatenate([p_j, q_j]), jnp.concatenate([v_j, ba, bg])
