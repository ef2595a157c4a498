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

Jacobians, all with respect to the tangents of :mod:`jaxvio.lie.pose`
(``p + δp``, ``R·Exp(δθ)``), chained through ``∂r/∂f_cj`` (seed eq. 63):

* pose i:  ``δp: R_bcᵀ R_wbjᵀ`` (64),  ``δθ: −R_bcᵀ R_wbjᵀ R_wbi [f_bi]×`` (67)
* pose j:  ``δp: −R_bcᵀ R_wbjᵀ`` (68), ``δθ: R_bcᵀ [f_bj]×`` (70)
* T_bc:    ``δp: R_bcᵀ (R_wbjᵀ R_wbi − I)`` (71),
  ``δθ: −R_cjci [f_ci]× + [R_cjci f_ci]× + [R_bcᵀ(R_wbjᵀ(R_wbi p_bc + p_wbi − p_wbj) − p_bc)]×``
  (74-75) with ``R_cjci = R_bcᵀ R_wbjᵀ R_wbi R_bc``
* λ:       ``−(1/λ) R_cjci f_ci`` (76)

The same in camera terms, as the window evaluates it: with ``T_wc = T_wb T_bc`` of each
frame computed once per frame (:func:`camera_frame`), ``f_w = R_wci f_ci + p_wci``,
``f_cj = R_wcjᵀ (f_w − p_wcj)``, and eqs. 67 and 70 become
``δθ_i: −R_wcjᵀ [f_w − p_wbi]× R_wbi`` and ``δθ_j: R_wcjᵀ [f_w − p_wbj]× R_wbj``
(``R [v]× Rᵀ = [R v]×``).  That form is written on scalars (:mod:`jaxvio.lie.mat3`), so that
under ``vmap`` it is elementwise arithmetic.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..lie import mat3, so3

Z_MIN = 1e-3  # smallest depth [m] in the target camera that is projected
LAMBDA_MIN = 1e-6  # smallest inverse depth [1/m] accepted (a point 1000 km away)

#: Length of :func:`camera_frame`'s output: ``[R_wb (9), p_wb (3), R_wc (9), p_wc (3)]``.
CAMERA_FRAME_DIM = 24


def camera_frame(pose, T_bc):
    """``[R_wb, p_wb, R_wc, p_wc]`` flattened (24,): the body and camera frames of one pose
    (``T_wc = T_wb T_bc``), computed once per frame and gathered per observation."""
    R_wb, R_bc = mat3.from_quaternion(pose[3:]), mat3.from_quaternion(T_bc[3:])
    R_wc = mat3.matmul(R_wb, R_bc)
    p_wc = mat3.add(mat3.matvec(R_wb, mat3.vec(T_bc[:3])), mat3.vec(pose[:3]))
    return jnp.stack([e for row in R_wb for e in row] + list(mat3.vec(pose[:3]))
                     + [e for row in R_wc for e in row] + list(p_wc))


def _unpack(c):
    R = lambda o: tuple(tuple(c[o + 3 * i + j] for j in range(3)) for i in range(3))  # noqa: E731
    return R(0), (c[9], c[10], c[11]), R(12), (c[21], c[22], c[23])


def _transfer(cam_i, cam_j, inv_depth, uv_i):
    """``(f_ci, f_w, f_cj, λ, valid)`` for a landmark at inverse depth ``λ`` on host ray ``uv_i``."""
    _, _, R_wci, p_wci = _unpack(cam_i)
    _, _, R_wcj, p_wcj = _unpack(cam_j)
    lam_ok = inv_depth > LAMBDA_MIN
    lam = jnp.where(lam_ok, inv_depth, 1.0)
    f_ci = (uv_i[0] / lam, uv_i[1] / lam, 1.0 / lam)
    f_w = mat3.add(mat3.matvec(R_wci, f_ci), p_wci)
    f_cj = mat3.tmatvec(R_wcj, mat3.sub(f_w, p_wcj))
    return f_ci, f_w, f_cj, lam, lam_ok & (f_cj[2] > Z_MIN)


def valid_in_frames(cam_i, cam_j, inv_depth, uv_i):
    """Whether the landmark can be projected: ``λ > LAMBDA_MIN`` and ``z > Z_MIN`` in frame j."""
    return _transfer(cam_i, cam_j, inv_depth, uv_i)[4]


def residual_in_frames(cam_i, cam_j, inv_depth, uv_i, uv_j):
    """``[x/z − u_j, y/z − v_j]`` (seed eq. 24) from two :func:`camera_frame` vectors;
    zero where the point cannot be projected."""
    _, _, (x, y, z), _, valid = _transfer(cam_i, cam_j, inv_depth, uv_i)
    zi = 1.0 / jnp.where(valid, z, 1.0)
    m = jnp.where(valid, 1.0, 0.0)
    return jnp.stack([m * (x * zi - uv_j[0]), m * (y * zi - uv_j[1])])


def jacobians_in_frames(cam_i, cam_j, inv_depth, uv_i, uv_j):
    """``(J_pose_i 2×6, J_pose_j 2×6, J_λ 2×1)`` of :func:`residual_in_frames` (seed eqs. 63-70, 76)."""
    R_wbi, p_wbi, _, _ = _unpack(cam_i)
    R_wbj, p_wbj, R_wcj, p_wcj = _unpack(cam_j)
    f_ci, f_w, (x, y, z), lam, valid = _transfer(cam_i, cam_j, inv_depth, uv_i)
    zi = 1.0 / jnp.where(valid, z, 1.0)
    m = jnp.where(valid, 1.0, 0.0)
    D = ((m * zi, 0.0, -m * x * zi * zi), (0.0, m * zi, -m * y * zi * zi))  # ∂r/∂f_cj (eq. 63)
    DA = mat3.matmul(D, mat3.transpose(R_wcj))  # ∂r/∂p_w = D R_wcjᵀ (eq. 64)
    d_thi = mat3.scale(-1.0, mat3.matmul(mat3.matmul_hat(DA, mat3.sub(f_w, p_wbi)), R_wbi))  # eq. 67
    d_thj = mat3.matmul(mat3.matmul_hat(DA, mat3.sub(f_w, p_wbj)), R_wbj)  # eq. 70
    J_i = mat3.array(tuple(DA[r] + d_thi[r] for r in range(2)))
    J_j = mat3.array(tuple(tuple(-e for e in DA[r]) + d_thj[r] for r in range(2)))
    # eq. 76: ∂f_cj/∂λ = −(1/λ) R_wcjᵀ R_wci f_ci = −(1/λ) R_wcjᵀ (f_w − p_wci)
    _, _, _, p_wci = _unpack(cam_i)
    g = mat3.matvec(DA, mat3.sub(f_w, p_wci))
    J_l = jnp.stack([-g[0] / lam, -g[1] / lam])[:, None]
    return J_i, J_j, J_l


def point_in_target(pose_i, pose_j, T_bc, inv_depth, uv_i):
    """``f_cj``: the landmark in the target camera frame (seed eq. 23)."""
    f_cj = _transfer(camera_frame(pose_i, T_bc), camera_frame(pose_j, T_bc), inv_depth, uv_i)[2]
    return jnp.stack(f_cj)


def residual_and_valid(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j):
    """``(r, valid)``; ``r = 0`` where the point cannot be projected."""
    ci, cj = camera_frame(pose_i, T_bc), camera_frame(pose_j, T_bc)
    return residual_in_frames(ci, cj, inv_depth, uv_i, uv_j), valid_in_frames(ci, cj, inv_depth, uv_i)


def residual(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j):
    """Reprojection error ``[x/z − u_j, y/z − v_j]`` (2,) of seed eq. 24 (zero when invalid)."""
    return residual_and_valid(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j)[0]


def _extrinsic_jacobian(pose_i, pose_j, T_bc, inv_depth, uv_i):
    """``∂r/∂T_bc`` (2×6), seed eqs. 71-75."""
    R_wbi, R_wbj, R_bc = so3.to_matrix(pose_i[3:]), so3.to_matrix(pose_j[3:]), so3.to_matrix(T_bc[3:])
    ci, cj = camera_frame(pose_i, T_bc), camera_frame(pose_j, T_bc)
    f_ci, _, (x, y, z), lam, valid = _transfer(ci, cj, inv_depth, uv_i)
    f_ci = jnp.stack(f_ci)
    z = jnp.where(valid, z, 1.0)
    dr_df = jnp.where(valid, 1.0, 0.0) * jnp.array([[1.0 / z, 0.0, -x / (z * z)], [0.0, 1.0 / z, -y / (z * z)]])
    R_cjci = R_bc.T @ R_wbj.T @ R_wbi @ R_bc
    d_pbc = R_bc.T @ (R_wbj.T @ R_wbi - jnp.eye(3))  # eq. 71
    tail = R_bc.T @ (R_wbj.T @ (R_wbi @ T_bc[:3] + pose_i[:3] - pose_j[:3]) - T_bc[:3])
    d_thbc = -R_cjci @ so3.hat(f_ci) + so3.hat(R_cjci @ f_ci) + so3.hat(tail)  # eqs. 74-75
    return dr_df @ jnp.concatenate([d_pbc, d_thbc], axis=1)


def jacobians(pose_i, pose_j, T_bc, inv_depth, uv_i, uv_j):
    """Analytic ``(J_pose_i 2×6, J_pose_j 2×6, J_T_bc 2×6, J_inv_depth 2×1)`` (seed eqs. 63-76)."""
    J_i, J_j, J_l = jacobians_in_frames(camera_frame(pose_i, T_bc), camera_frame(pose_j, T_bc), inv_depth, uv_i, uv_j)
    return J_i, J_j, _extrinsic_jacobian(pose_i, pose_j, T_bc, inv_depth, uv_i), J_l
