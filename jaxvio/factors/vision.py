"""Inverse-depth reprojection factor on the normalized image plane (seed eqs. 21-24, 60-76).

A landmark is first seen in host frame ``i`` at normalized coordinates
``(u_i, v_i)`` with inverse depth ``λ``; it is transferred to target frame ``j``
through ``T_bc⁻¹ · T_wbj⁻¹ · T_wbi · T_bc`` (seed eq. 23):

    f_ci = [u_i, v_i, 1] / λ
    f_bi = R_bc f_ci + p_bc                (seed eq. 61)
    f_w  = R_wbi f_bi + p_wbi
    f_bj = R_wbjᵀ (f_w − p_wbj)
    f_cj = R_bcᵀ (f_bj − p_bc) = [x, y, z]
    r    = [x/z − u_j, y/z − v_j]          (seed eq. 24)

A point with ``z`` (in frame ``j``) or ``λ`` below a small positive bound cannot be
projected: its residual and Jacobians are zero and its ``valid`` flag false, so it
carries no weight and produces no NaN or inf.

Jacobians, all with respect to the tangents of :mod:`jaxvio.pose`
(``p + δp``, ``R·Exp(δθ)``), chained through ``∂r/∂f_cj`` (seed eq. 63):

* pose i:  ``δp: R_bcᵀ R_wbjᵀ`` (64),  ``δθ: −R_bcᵀ R_wbjᵀ R_wbi [f_bi]×`` (67)
* pose j:  ``δp: −R_bcᵀ R_wbjᵀ`` (68), ``δθ: R_bcᵀ [f_bj]×`` (70)
* T_bc:    ``δp: R_bcᵀ (R_wbjᵀ R_wbi − I)`` (71),
  ``δθ: −R_cjci [f_ci]× + [R_cjci f_ci]× + [R_bcᵀ(R_wbjᵀ(R_wbi p_bc + p_wbi − p_wbj) − p_bc)]×``
  (74-75) with ``R_cjci = R_bcᵀ R_wbjᵀ R_wbi R_bc``
* λ:       ``−(1/λ) R_cjci f_ci`` (76)
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import so3

Z_MIN = 1e-3  # smallest depth [m] in the target camera that is projected
LAMBDA_MIN = 1e-6  # smallest inverse depth [1/m] accepted (a point 1000 km away)


def _chain(pose_i, pose_j, T_bc, inv_depth, uv_i):
    R_wbi, R_wbj, R_bc = so3.to_matrix(pose_i[3:]), so3.to_matrix(pose_j[3:]), so3.to_matrix(T_bc[3:])
    lam_ok = inv_depth > LAMBDA_MIN
    lam = jnp.where(lam_ok, inv_depth, 1.0)
    f_ci = jnp.array([uv_i[0], uv_i[1], 1.0]) / lam
    f_bi = R_bc @ f_ci + T_bc[:3]
    f_w = R_wbi @ f_bi + pose_i[:3]
    f_bj = R_wbj.T @ (f_w - pose_j[:3])
    f_cj = R_bc.T @ (f_bj - T_bc[:3])
    valid = lam_ok & (f_cj[2] > Z_MIN)
    return dict(R_wbi=R_wbi, R_wbj=R_wbj, R_bc=R_bc, lam=lam, f_ci=f_ci, f_bi=f_bi, f_w=f_w, f_bj=f_bj, f_cj=f_cj,
                valid=valid)


def point_in_target(pose_i, pose_j, T_bc, inv_depth, uv_i):
    """``f_cj``: the landmark in the target camera frame (seed eq. 23)."""
    return _chain(pose_i, pose_j, T_bc, inv_depth, uv_i)["f_cj"]


def residual_and_valid(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j):
    """``(r, valid)``; ``r = 0`` where the point cannot be projected."""
    c = _chain(pose_i, pose_j, T_bc, inv_depth, uv_i)
    x, y, z = c["f_cj"]
    z = jnp.where(c["valid"], z, 1.0)
    r = jnp.array([x / z - uv_j[0], y / z - uv_j[1]])
    return jnp.where(c["valid"], r, 0.0), c["valid"]


def residual(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j):
    """Reprojection error ``[x/z − u_j, y/z − v_j]`` (2,) of seed eq. 24 (zero when invalid)."""
    return residual_and_valid(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j)[0]


def jacobians(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j):
    """Analytic ``(J_pose_i 2×6, J_pose_j 2×6, J_T_bc 2×6, J_inv_depth 2×1)`` (seed eqs. 63-76)."""
    c = _chain(pose_i, pose_j, T_bc, inv_depth, uv_i)
    R_wbi, R_wbj, R_bc = c["R_wbi"], c["R_wbj"], c["R_bc"]
    x, y, z = c["f_cj"]
    z = jnp.where(c["valid"], z, 1.0)
    dr_df = jnp.array([[1.0 / z, 0.0, -x / (z * z)], [0.0, 1.0 / z, -y / (z * z)]])  # eq. 63
    A = R_bc.T @ R_wbj.T  # R_cb · R_bjw
    R_cjci = A @ R_wbi @ R_bc
    d_pi = A  # eq. 64
    d_thi = -A @ R_wbi @ so3.hat(c["f_bi"])  # eq. 67
    d_pj = -A  # eq. 68
    d_thj = R_bc.T @ so3.hat(c["f_bj"])  # eq. 70
    d_pbc = R_bc.T @ (R_wbj.T @ R_wbi - jnp.eye(3))  # eq. 71
    tail = R_bc.T @ (R_wbj.T @ (R_wbi @ T_bc[:3] + pose_i[:3] - pose_j[:3]) - T_bc[:3])
    d_thbc = -R_cjci @ so3.hat(c["f_ci"]) + so3.hat(R_cjci @ c["f_ci"]) + so3.hat(tail)  # eqs. 74-75
    d_lam = -(1.0 / c["lam"]) * (R_cjci @ c["f_ci"])  # eq. 76
    mask = jnp.where(c["valid"], 1.0, 0.0)
    J_i = mask * dr_df @ jnp.concatenate([d_pi, d_thi], axis=1)
    J_j = mask * dr_df @ jnp.concatenate([d_pj, d_thj], axis=1)
    J_bc = mask * dr_df @ jnp.concatenate([d_pbc, d_thbc], axis=1)
    J_l = mask * (dr_df @ d_lam)[:, None]
    return J_i, J_j, J_bc, J_l
