"""The midpoint step (seed eq. 34), the delta state and its step Jacobians (seed eqs. 45-47).

Conventions (the measurement model, delta and error state): :mod:`jaxvio.imu`.

One midpoint step (seed eq. 34), with ``â_k = ã_k − b_a``::

    ω      = ½(ω̃_k + ω̃_{k+1}) − b_g
    q_{k+1} = normalize(q_k ⊗ Exp(ω δt))
    a      = ½(R_k â_k + R_{k+1} â_{k+1})
    α_{k+1} = α_k + β_k δt + ½ a δt²,   β_{k+1} = β_k + a δt,   biases unchanged.

The seed writes the rotation update as ``q_k ⊗ [1, ½ω δt]``, which is first order and
not unit; here the exact ``Exp(ω δt)`` is used and the product re-normalised (the
difference per step is ``O(|ω δt|²)`` in the quaternion norm).  ``δt`` here is the
sample interval ``t_{k+1} − t_k``.

Two sets of step Jacobians ``F = ∂δx_{k+1}/∂δx_k`` (15×15), ``G = ∂δx_{k+1}/∂n``
(15×18) are provided, selected with ``jacobian=``:

* ``"first_order"``: the blocks of seed eqs. 45-47 exactly as printed, which replace
  ``exp(−[ω δt]×)`` by ``I − [ω]× δt`` and the right Jacobian ``J_r(ω δt)`` by ``I``.
  They differ from the true derivative of the step by ``O(δt²)`` per block.
* ``"exact"`` (default): the same block layout with ``exp(−[ω δt]×)`` and ``J_r(ω δt)``
  kept, which equal ``jax.jacfwd`` of the step (in the error-state coordinates of :mod:`jaxvio.imu`)
  to round-off.  The cost is the same; with it the bias Jacobians of
  :func:`~jaxvio.imu.preintegrate` are the exact derivatives of the integrated deltas.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax.numpy as jnp
import numpy as np

from ..factors.state_layout import R_BA, R_BG, R_P, R_Q, R_V
from ..lie import so3
from .soa import _angle, _dot, _exp_q, _mv, _qmul, _rot

Array = jnp.ndarray

#: Gravity in the world frame, z up (DESIGN.md): ``g_w`` of the measurement model (:mod:`jaxvio.imu`).
G_W = np.array([0.0, 0.0, 9.81])


class DeltaState(NamedTuple):
    """Preintegrated delta state ``(α, q, β, b_a, b_g)`` (a pytree)."""

    alpha: Array
    q: Array
    beta: Array
    b_a: Array
    b_g: Array

    @classmethod
    def start(cls, b_a, b_g) -> "DeltaState":
        """The state at the start of a segment: zero deltas, identity rotation."""
        b_a = jnp.asarray(b_a, dtype=jnp.float64)
        b_g = jnp.asarray(b_g, dtype=jnp.float64)
        z = jnp.zeros(3)
        return cls(z, so3.identity(), z, b_a, b_g)


def state_plus(x: DeltaState, d: Array) -> DeltaState:
    """``x ⊞ [δα, δθ, δβ, δb_a, δb_g]`` with ``q ⊗ Exp(δθ)``."""
    return DeltaState(x.alpha + d[R_P], so3.plus(x.q, d[R_Q]), x.beta + d[R_V], x.b_a + d[R_BA], x.b_g + d[R_BG])


def state_minus(x1: DeltaState, x0: DeltaState) -> Array:
    """``x1 ⊟ x0`` (15,) so that ``x0 ⊞ (x1 ⊟ x0) = x1``."""
    return jnp.concatenate(
        [x1.alpha - x0.alpha, so3.minus(x1.q, x0.q), x1.beta - x0.beta, x1.b_a - x0.b_a, x1.b_g - x0.b_g]
    )


def _no_mat(x):
    return x


def _midpoint(qw, qv, alpha, beta, b_a, b_g, acc0, gyr0, acc1, gyr1, dt, R0=None, at0=None, mat=_no_mat):
    """Seed eq. 34 on structure-of-arrays operands (``q = (qw, qv)``).

    ``R0 = R(q_k)`` and ``at0 = R_k â_k`` may be passed in (they are the previous step's
    ``R1``, ``at1``).  ``mat`` marks the values to be stored (see :func:`_propagate`).
    Returns ``(qw1, qv1, alpha1, beta1)`` and the step's intermediate values.
    """
    w = 0.5 * (gyr0 + gyr1) - b_g
    phi = mat(w * dt)
    theta_sq, small, theta, sh, ch = _angle(phi)
    ang = (theta_sq, small, mat(theta), mat(sh), mat(ch))
    ew, ev = _exp_q(phi, ang)
    ew, ev = mat(ew), mat(ev)
    nw, nv = _qmul(qw, qv, ew, ev)
    n = mat(jnp.sqrt(nw * nw + _dot(nv, nv)))
    qw1, qv1 = mat(nw / n), mat(nv / n)
    a0h, a1h = mat(acc0 - b_a), mat(acc1 - b_a)
    if R0 is None:
        R0 = mat(_rot(qw, qv))
    if at0 is None:
        at0 = mat(_mv(R0, a0h))
    R1 = mat(_rot(qw1, qv1))
    at1 = mat(_mv(R1, a1h))
    a = 0.5 * (at0 + at1)
    alpha1 = alpha + beta * dt + 0.5 * a * dt * dt
    beta1 = beta + a * dt
    aux = dict(w=w, phi=phi, ang=ang, a0h=a0h, a1h=a1h, R0=R0, R1=R1, at0=at0, at1=at1, a=a)
    return (qw1, qv1, alpha1, beta1), aux


def _step_state(x: DeltaState, acc0, gyr0, acc1, gyr1, dt, n=None):
    """Seed eq. 34 with exact ``Exp``; ``n`` is the optional 18-vector of noises."""
    if n is not None:
        acc0, gyr0 = acc0 + n[0:3], gyr0 + n[3:6]
        acc1, gyr1 = acc1 + n[6:9], gyr1 + n[9:12]
    (qw1, qv1, alpha1, beta1), aux = _midpoint(x.q[0], x.q[1:], x.alpha, x.beta, x.b_a, x.b_g, acc0, gyr0, acc1,
                                               gyr1, dt)
    nxt = DeltaState(
        alpha1,
        jnp.concatenate([qw1[None], qv1]),
        beta1,
        x.b_a if n is None else x.b_a + n[12:15] * dt,
        x.b_g if n is None else x.b_g + n[15:18] * dt,
    )
    return nxt, (aux["w"], aux["a0h"], aux["a1h"])


def _assemble(f, g, I, dt):
    """Build F (15×15) and G (15×18) from dicts of 3×3 blocks keyed 'ij' (1-based), with the
    blocks both step Jacobians share: f11 = f33 = f44 = f55 = I, f13 = I δt, g45 = g56 = I δt."""
    Z = jnp.zeros((3, 3))
    f = {**f, "11": I, "13": I * dt, "33": I, "44": I, "55": I}
    g = {**g, "45": I * dt, "56": I * dt}
    F = jnp.block([[f.get(f"{i}{j}", Z) for j in range(1, 6)] for i in range(1, 6)])
    G = jnp.block([[g.get(f"{i}{j}", Z) for j in range(1, 7)] for i in range(1, 6)])
    return F, G


def _jacobians_first_order(q0, q1, w, a0h, a1h, dt):
    """Seed eqs. 45-47, block by block, as printed (first order in ``δt``)."""
    I = jnp.eye(3)
    R0, R1 = so3.to_matrix(q0), so3.to_matrix(q1)
    A0, A1 = so3.hat(a0h), so3.hat(a1h)
    Wx = I - so3.hat(w) * dt  # I − [ω]× δt  ≈ exp(−[ω δt]×)
    dt2 = dt * dt
    f = {"12": -0.25 * (R0 @ A0 * dt2 + R1 @ A1 @ Wx * dt2), "14": -0.25 * (R0 + R1) * dt2,
         "15": -0.25 * (R1 @ A1 * dt2) * (-dt), "22": Wx, "25": -I * dt,
         "32": -0.5 * (R0 @ A0 * dt + R1 @ A1 @ Wx * dt), "34": -0.5 * (R0 + R1) * dt,
         "35": -0.5 * (R1 @ A1 * dt) * (-dt)}
    g12 = -0.25 * (R1 @ A1 * dt2) * (0.5 * dt)
    g32 = -0.5 * (R1 @ A1 * dt) * (0.5 * dt)
    g = {"11": 0.25 * R0 * dt2, "12": g12, "13": 0.25 * R1 * dt2, "14": g12,  # g14 = g12
         "22": 0.5 * I * dt, "24": 0.5 * I * dt,
         "31": 0.5 * R0 * dt, "32": g32, "33": 0.5 * R1 * dt, "34": g32}  # g34 = g32
    return _assemble(f, g, I, dt)


def _jacobians_exact(q0, q1, w, a0h, a1h, dt):
    """The blocks of eqs. 45-47 without the small-angle approximations.

    With ``φ = ω δt``, ``ΔRᵀ = exp(−[φ]×)`` and ``J_r = J_r(φ)``::

        f22 = ΔRᵀ,  f25 = −J_r δt,  g22 = g24 = ½ J_r δt
        f32 = −½(R_k[â_k]× + R_{k+1}[â_{k+1}]× ΔRᵀ) δt,   f12 = ½ δt f32
        f34 = −½(R_k + R_{k+1}) δt,                       f14 = ½ δt f34
        f35 = ½ R_{k+1}[â_{k+1}]× J_r δt²,                f15 = ½ δt f35
        g31 = ½ R_k δt, g33 = ½ R_{k+1} δt, g32 = g34 = −¼ R_{k+1}[â_{k+1}]× J_r δt²
        g11 = ¼ R_k δt², g13 = ¼ R_{k+1} δt², g12 = g14 = ½ δt g32
        f11 = f33 = f44 = f55 = I,  f13 = I δt,  g45 = g56 = I δt
    """
    I = jnp.eye(3)
    R0, R1 = so3.to_matrix(q0), so3.to_matrix(q1)
    A0, A1 = so3.hat(a0h), so3.hat(a1h)
    phi = w * dt
    dRt = so3.to_matrix(so3.exp(phi)).T
    Jr = so3.right_jacobian(phi)
    half = 0.5 * dt
    f32 = -0.5 * (R0 @ A0 + R1 @ A1 @ dRt) * dt
    f34 = -0.5 * (R0 + R1) * dt
    f35 = 0.5 * R1 @ A1 @ Jr * dt * dt
    g32 = -0.25 * R1 @ A1 @ Jr * dt * dt
    f = {"12": half * f32, "14": half * f34, "15": half * f35, "22": dRt, "25": -Jr * dt,
         "32": f32, "34": f34, "35": f35}
    g31, g33 = 0.5 * R0 * dt, 0.5 * R1 * dt
    g = {"11": half * g31, "12": half * g32, "13": half * g33, "14": half * g32,
         "22": 0.5 * Jr * dt, "24": 0.5 * Jr * dt, "31": g31, "32": g32, "33": g33, "34": g32}
    return _assemble(f, g, I, dt)


_JACOBIANS = {"exact": _jacobians_exact, "first_order": _jacobians_first_order}


def midpoint_step(state: DeltaState, acc0, gyr0, acc1, gyr1, dt, *, noise=None, jacobian: Optional[str] = "exact"):
    """One midpoint step ``k → k+1`` (seed eq. 34) and its error-state Jacobians.

    Args:
      state: :class:`DeltaState` at sample ``k``.
      acc0, gyr0, acc1, gyr1: raw samples ``k`` and ``k+1`` (3,).
      dt: ``t_{k+1} − t_k``.
      noise: optional 18-vector ``[n_a,k, n_g,k, n_a,k+1, n_g,k+1, n_ba, n_bg]`` added
        to the samples and (times ``dt``) to the biases; default none.
      jacobian: ``"exact"`` (default), ``"first_order"`` (seed eqs. 45-47 as printed)
        or ``None`` (skip).

    Returns:
      ``(next_state, F, G)`` with ``F`` (15×15), ``G`` (15×18) in the error state
      ``[δα, δθ, δβ, δb_a, δb_g]`` (``None`` when ``jacobian`` is ``None``).
    """
    if jacobian is not None and jacobian not in _JACOBIANS:
        raise ValueError(f"jacobian must be one of {tuple(_JACOBIANS)} or None, got {jacobian!r}")
    nxt, (w, a0h, a1h) = _step_state(state, acc0, gyr0, acc1, gyr1, dt, noise)
    if jacobian is None:
        return nxt, None, None
    F, G = _JACOBIANS[jacobian](state.q, nxt.q, w, a0h, a1h, dt)
    return nxt, F, G
