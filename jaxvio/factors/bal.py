"""Snavely's camera of the BAL problems: reprojection error in pixels.

A camera is ``c = [ω (3), t (3), f, k1, k2]`` (angle-axis rotation, translation, focal
length, radial distortion), a point ``X`` (3,) in the world.  The camera looks down
its −z axis::

    P    = R(ω) X + t                       R(ω) by Rodrigues
    p    = −P_xy / P_z
    r(p) = 1 + k1 ‖p‖² + k2 ‖p‖⁴
    u    = f · r(p) · p                     predicted pixel (origin at the image centre)
    residual = u − observed

Parametrization: the camera is updated *additively*, ``c + δc`` (so the rotation as
``ω + δω``), as Ceres does for BAL, and the point as ``X + δX``; both Jacobians are
with respect to those increments.  Chain rule, with ``n = ‖p‖²``::

    ∂u/∂p = f (r I + 2 (k1 + 2 k2 n) p pᵀ)
    ∂p/∂P = [[−1/P_z, 0, P_x/P_z²], [0, −1/P_z, P_y/P_z²]]
    ∂P/∂ω = −R(ω) [X]× J_r(ω)        (R(ω + δω) ≈ R(ω) Exp(J_r(ω) δω))
    ∂P/∂t = I,   ∂P/∂X = R(ω)
    ∂u/∂f = r p,   ∂u/∂k1 = f n p,   ∂u/∂k2 = f n² p

``R(ω) = I + (sin θ/θ) [ω]× + ((1 − cos θ)/θ²) [ω]×²`` with ``θ = ‖ω‖``; below
``θ² = 1e-8`` both coefficients are Taylor series in ``θ²``, so the value and every
derivative are finite and exact at ``ω = 0``.  There is no guard on ``P_z``: a point
in the camera plane gives a non-finite residual, and the LM loop rejects a step that
produces one.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..lie import so3

_SMALL = 1e-8  # θ² below which the Taylor branches are used (dropped terms ~θ⁴)


def rotation(omega):
    """``R(ω)`` (3×3), Rodrigues' formula with a small-angle branch."""
    th2 = jnp.dot(omega, omega)
    small = th2 < _SMALL
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    a = jnp.where(small, 1.0 - th2 / 6.0 + th2**2 / 120.0, jnp.sin(th) / th)  # sin θ / θ
    b = jnp.where(small, 0.5 - th2 / 24.0 + th2**2 / 720.0, (1.0 - jnp.cos(th)) / (th * th))  # (1 − cos θ)/θ²
    K = so3.hat(omega)
    return jnp.eye(3) + a * K + b * (K @ K)


def point_in_camera(camera, point):
    """``P = R(ω) X + t``."""
    return rotation(camera[:3]) @ point + camera[3:6]


def project(camera, point):
    """The predicted pixel ``f · r(p) · p`` (2,)."""
    P = point_in_camera(camera, point)
    p = -P[:2] / P[2]
    f, k1, k2 = camera[6], camera[7], camera[8]
    n = jnp.dot(p, p)
    return f * (1.0 + k1 * n + k2 * n * n) * p


def residual(camera, point, observed):
    """Reprojection error ``predicted − observed`` (2,) in pixels."""
    return project(camera, point) - observed


def jacobians(camera, point, observed):
    """Analytic ``(∂r/∂camera 2×9, ∂r/∂point 2×3)`` for the additive updates."""
    omega, f, k1, k2 = camera[:3], camera[6], camera[7], camera[8]
    R = rotation(omega)
    P = R @ point + camera[3:6]
    x, y, z = P
    p = -P[:2] / z
    n = jnp.dot(p, p)
    r = 1.0 + k1 * n + k2 * n * n
    du_dp = f * (r * jnp.eye(2) + 2.0 * (k1 + 2.0 * k2 * n) * jnp.outer(p, p))
    dp_dP = jnp.array([[-1.0 / z, 0.0, x / (z * z)], [0.0, -1.0 / z, y / (z * z)]])
    du_dP = du_dp @ dp_dP
    dP_domega = -R @ so3.hat(point) @ so3.right_jacobian(omega)
    J_camera = jnp.concatenate(
        [du_dP @ dP_domega, du_dP, (r * p)[:, None], (f * n * p)[:, None], (f * n * n * p)[:, None]], axis=1)
    J_point = du_dP @ R
    return J_camera, J_point
