"""The IMU factor between keyframes ``i`` and ``j`` (seed eqs. 33, 77, 79-87).

Variables: ``pose = [p_wb, q_wb]`` (7,) with tangent ``[δp, δθ]`` (``q ⊗ Exp(δθ)``),
speed-bias ``sb = [v_w, b_a, b_g]`` (9,) with additive tangent.  With the deltas
corrected to the biases of ``i`` (:func:`jaxvio.imu.correct`; gravity ``g``
defaults to :data:`jaxvio.imu.G_W`)::

    r_p  = R_iᵀ (p_j − p_i − v_i Δt + ½ g Δt²) − α(b_i)
    r_q  = 2 s · vec(q(b_i)* ⊗ q_i* ⊗ q_j),   s = sign of the real part
    r_v  = R_iᵀ (v_j − v_i + g Δt) − β(b_i)
    r_ba = b_aj − b_ai,   r_bg = b_gj − b_gi

``s`` makes ``r_q`` the same for ``q_j`` and ``−q_j`` (both are the same rotation);
it is ``+1`` whenever the rotation error is below 180°, where ``r_q`` is the seed's.

Analytic Jacobians (``e = q(b_i)* ⊗ q_i* ⊗ q_j``, ``[·]_L``/``[·]_R`` the quaternion
product matrices, ``M[v]`` the lower-right 3×3 block, ``x_p = p_j − p_i − v_i Δt + ½ g Δt²``,
``x_v = v_j − v_i + g Δt``, ``φ_c = J^q_bg (b_gi − b̄_g)``)::

    ∂r_p/∂δp_i = −R_iᵀ      ∂r_p/∂δθ_i = [R_iᵀ x_p]×   ∂r_p/∂δv_i = −R_iᵀ Δt
    ∂r_p/∂δb_ai = −J^α_ba   ∂r_p/∂δb_gi = −J^α_bg      ∂r_p/∂δp_j = R_iᵀ
    ∂r_q/∂δθ_i = −s ([q(b_i)*]_L [q_i* ⊗ q_j]_R)[v]     ∂r_q/∂δθ_j = s [e]_L[v]
    ∂r_q/∂δb_gi = −s [e]_R[v] J_r(φ_c) J^q_bg
    ∂r_v/∂δθ_i = [R_iᵀ x_v]×   ∂r_v/∂δv_i = −R_iᵀ   ∂r_v/∂δb_ai = −J^β_ba
    ∂r_v/∂δb_gi = −J^β_bg      ∂r_v/∂δv_j = R_iᵀ
    ∂r_ba/∂δb_ai = −I, ∂r_ba/∂δb_aj = I,  ∂r_bg/∂δb_gi = −I, ∂r_bg/∂δb_gj = I

(the seed's eq. 87 drops ``J_r(φ_c)``, exact only at ``φ_c = 0``; it is kept here
because the correction uses ``Exp``).  Whitening: :func:`sqrt_information` returns
``L`` with ``LᵀL = Σ⁻¹`` (lower triangular), so ``‖L r‖² = rᵀ Σ⁻¹ r``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg  # noqa: F401

from ..lie import so3
from ..imu import G_W, correct
from .state_layout import POSE_P, POSE_Q, SB_BA, SB_BG, SB_V


def _split(pose_i, sb_i, pose_j, sb_j):
    return (pose_i[POSE_P], pose_i[POSE_Q], sb_i[SB_V], sb_i[SB_BA], sb_i[SB_BG],
            pose_j[POSE_P], pose_j[POSE_Q], sb_j[SB_V], sb_j[SB_BA], sb_j[SB_BG])


def _gravity(gravity):
    return jnp.asarray(G_W if gravity is None else gravity, dtype=jnp.float64)


def residual(pose_i, sb_i, pose_j, sb_j, pre, gravity=G_W):
    """The 15-vector ``[r_p, r_q, r_v, r_ba, r_bg]`` (module docstring)."""
    p_i, q_i, v_i, ba_i, bg_i, p_j, q_j, v_j, ba_j, bg_j = _split(pose_i, sb_i, pose_j, sb_j)
    g = _gravity(gravity)
    dt = pre.dt
    alpha, beta, dq = correct(pre, ba_i, bg_i)
    qi_inv = so3.conj(q_i)
    r_p = so3.rotate(qi_inv, p_j - p_i - v_i * dt + 0.5 * g * dt * dt) - alpha
    e = so3.mul(so3.conj(dq), so3.mul(qi_inv, q_j))
    s = jnp.where(e[0] < 0, -1.0, 1.0)
    r_q = 2.0 * s * e[1:]
    r_v = so3.rotate(qi_inv, v_j - v_i + g * dt) - beta
    return jnp.concatenate([r_p, r_q, r_v, ba_j - ba_i, bg_j - bg_i])


def jacobians(pose_i, sb_i, pose_j, sb_j, pre, gravity=G_W):
    """``(J_pose_i 15×6, J_sb_i 15×9, J_pose_j 15×6, J_sb_j 15×9)`` of :func:`residual`."""
    p_i, q_i, v_i, ba_i, bg_i, p_j, q_j, v_j, ba_j, bg_j = _split(pose_i, sb_i, pose_j, sb_j)
    g = _gravity(gravity)
    dt = pre.dt
    _, _, dq = correct(pre, ba_i, bg_i)
    Ri_t = so3.to_matrix(q_i).T
    x_p = p_j - p_i - v_i * dt + 0.5 * g * dt * dt
    x_v = v_j - v_i + g * dt
    X = so3.mul(so3.conj(q_i), q_j)
    e = so3.mul(so3.conj(dq), X)
    s = jnp.where(e[0] < 0, -1.0, 1.0)
    phi_c = pre.J_q_bg @ (bg_i - pre.b_g)

    I = jnp.eye(3)
    Z = jnp.zeros((3, 3))
    dq_i = -s * (so3.quat_left(so3.conj(dq)) @ so3.quat_right(X))[1:, 1:]
    dq_j = s * so3.quat_left(e)[1:, 1:]
    dq_bg = -s * so3.quat_right(e)[1:, 1:] @ so3.right_jacobian(phi_c) @ pre.J_q_bg

    J_pose_i = jnp.block(
        [
            [-Ri_t, so3.hat(Ri_t @ x_p)],
            [Z, dq_i],
            [Z, so3.hat(Ri_t @ x_v)],
            [Z, Z],
            [Z, Z],
        ]
    )
    J_sb_i = jnp.block(
        [
            [-Ri_t * dt, -pre.J_alpha_ba, -pre.J_alpha_bg],
            [Z, Z, dq_bg],
            [-Ri_t, -pre.J_beta_ba, -pre.J_beta_bg],
            [Z, -I, Z],
            [Z, Z, -I],
        ]
    )
    J_pose_j = jnp.block([[Ri_t, Z], [Z, dq_j], [Z, Z], [Z, Z], [Z, Z]])
    J_sb_j = jnp.block([[Z, Z, Z], [Z, Z, Z], [Ri_t, Z, Z], [Z, I, Z], [Z, Z, I]])
    return J_pose_i, J_sb_i, J_pose_j, J_sb_j


def sqrt_information(pre_or_cov, *, rel_floor: float = 1e-12):
    """Lower-triangular ``L`` with ``LᵀL = Σ⁻¹`` for a preintegration's covariance.

    Accepts a :class:`~jaxvio.imu.Preintegrated` or a covariance matrix.  Robust to
    near-singular ``Σ`` (e.g. a one-step segment, where ``δα = ½δt δβ`` exactly, or
    zero bias noise): ``Σ`` is symmetrised and scaled to unit diagonal
    (``C = D^{-½} Σ D^{-½}``), the eigenvalues of ``C`` are clipped from below at
    ``rel_floor · λ_max`` and ``L = chol(C)⁻¹ D^{-½}``.  Directions with (near) zero
    variance therefore get a large but finite weight ``~1/√(rel_floor)``.  Exact
    (to round-off) when ``cond(C) < 1/rel_floor``.
    """
    P = getattr(pre_or_cov, "covariance", pre_or_cov)
    P = jnp.asarray(P, dtype=jnp.float64)
    P = 0.5 * (P + P.T)
    d = jnp.diag(P)
    dmax = jnp.max(d)
    d = jnp.where(d > rel_floor * dmax, d, jnp.where(dmax > 0, rel_floor * dmax, 1.0))
    si = 1.0 / jnp.sqrt(d)
    C = si[:, None] * P * si[None, :]
    lam, V = jnp.linalg.eigh(C)
    lam = jnp.maximum(lam, rel_floor * jnp.max(lam))
    C = (V * lam) @ V.T
    Lc = jnp.linalg.cholesky(0.5 * (C + C.T))
    Lc_inv = jax.scipy.linalg.solve_triangular(Lc, jnp.eye(P.shape[0]), lower=True)
    return Lc_inv * si[None, :]


def whitened_residual(pose_i, sb_i, pose_j, sb_j, pre, gravity=G_W, sqrt_info=None):
    """``L r`` with ``L = sqrt_information(pre)`` unless given."""
    L = sqrt_information(pre) if sqrt_info is None else sqrt_info
    return L @ residual(pose_i, sb_i, pose_j, sb_j, pre, gravity)


def whitened_jacobians(pose_i, sb_i, pose_j, sb_j, pre, gravity=G_W, sqrt_info=None):
    """``L J`` for each block of :func:`jacobians`."""
    L = sqrt_information(pre) if sqrt_info is None else sqrt_info
    return tuple(L @ J for J in jacobians(pose_i, sb_i, pose_j, sb_j, pre, gravity))


__all__ = ["residual", "jacobians", "sqrt_information", "whitened_residual", "whitened_jacobians"]
