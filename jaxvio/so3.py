"""SO(3) with unit Hamilton quaternions, stored ``[w, x, y, z]``.

Conventions (see ``docs/DESIGN.md``):

* ``q_ab`` rotates a vector from frame ``b`` into frame ``a``: ``v_a = q_ab ⊗ v_b ⊗ q_ab*``.
* Perturbations are on the right: ``q ⊞ δθ = q ⊗ Exp(δθ)``, i.e. ``R · exp([δθ]×)``
  (seed eqs. 57, 64-70).

Every function works on a single element; use ``jax.vmap`` for batches.  All
functions are smooth at and near the zero angle: their values *and* their
derivatives (``jax.grad``, ``jax.jacfwd``) are finite and correct at exactly zero,
because the small-angle branches are Taylor series in ``θ²`` and the large-angle
branches only ever see a safe, non-zero ``θ``.
"""

from __future__ import annotations

import jax.numpy as jnp

Array = jnp.ndarray

# Below this θ² the Taylor branches are used.  With float64, the dropped terms of
# every series below are O(θ⁴) ≈ 1e-16 relative at θ² = 1e-8.
_SMALL = 1e-8


def _safe_theta(theta_sq: Array) -> tuple[Array, Array]:
    """Return ``(small, θ)`` with ``θ`` replaced by 1 where ``θ²`` is small.

    The ``where`` keeps NaN gradients out of ``sqrt`` at zero: the large-angle branch
    is evaluated at a harmless value where it is not used.
    """
    small = theta_sq < _SMALL
    return small, jnp.sqrt(jnp.where(small, 1.0, theta_sq))


def identity(dtype=jnp.float64) -> Array:
    """The identity rotation ``[1, 0, 0, 0]``."""
    return jnp.array([1.0, 0.0, 0.0, 0.0], dtype=dtype)


def hat(v: Array) -> Array:
    """Skew-symmetric matrix ``[v]×`` with ``[v]× u = v × u``."""
    x, y, z = v[0], v[1], v[2]
    zero = jnp.zeros_like(x)
    return jnp.array([[zero, -z, y], [z, zero, -x], [-y, x, zero]])


def vee(m: Array) -> Array:
    """Inverse of :func:`hat` (uses the antisymmetric part of ``m``)."""
    return 0.5 * jnp.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def mul(q1: Array, q2: Array) -> Array:
    """Hamilton product ``q1 ⊗ q2``: ``w = w1 w2 − v1·v2``, ``v = w1 v2 + w2 v1 + v1 × v2``."""
    w1, v1 = q1[0], q1[1:]
    w2, v2 = q2[0], q2[1:]
    w = w1 * w2 - jnp.dot(v1, v2)
    v = w1 * v2 + w2 * v1 + jnp.cross(v1, v2)
    return jnp.concatenate([w[None], v])


def conj(q: Array) -> Array:
    """Conjugate ``q* = [w, −v]`` (the inverse of a unit quaternion)."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


inverse = conj


def normalize(q: Array) -> Array:
    """Scale ``q`` to unit norm."""
    return q / jnp.linalg.norm(q)


def rotate(q: Array, v: Array) -> Array:
    """``R(q) v`` without forming ``R``: ``v + 2w (u × v) + 2 u × (u × v)``, ``q = [w, u]``."""
    w, u = q[0], q[1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def to_matrix(q: Array) -> Array:
    """Rotation matrix ``R(q)`` of a unit quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def from_matrix(R: Array) -> Array:
    """Unit quaternion (``w ≥ 0``) of a rotation matrix, by Shepperd's method.

    Of the four algebraically equivalent formulas, the one with the largest
    denominator (``1 + trace``, or ``1 + 2 R_ii − trace``) is used, which keeps the
    division well conditioned for every rotation, 180° turns included.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = jnp.stack(
        [
            jnp.array([1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]),
            jnp.array([R[2, 1] - R[1, 2], 1 + 2 * R[0, 0] - tr, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]]),
            jnp.array([R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 + 2 * R[1, 1] - tr, R[1, 2] + R[2, 1]]),
            jnp.array([R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 + 2 * R[2, 2] - tr]),
        ]
    )
    # Candidate i has 4 q_i² as its i-th entry; pick the largest.
    i = jnp.argmax(jnp.array([cands[0, 0], cands[1, 1], cands[2, 2], cands[3, 3]]))
    c = cands[i]
    q = c / (2.0 * jnp.sqrt(c[i]))
    return q * jnp.where(q[0] < 0, -1.0, 1.0)


def exp(phi: Array) -> Array:
    """``Exp(φ) = [cos(θ/2), sin(θ/2) φ/θ]`` with ``θ = ‖φ‖``.

    Small-angle branch: ``cos(θ/2) ≈ 1 − θ²/8 + θ⁴/384``,
    ``sin(θ/2)/θ ≈ 1/2 − θ²/48 + θ⁴/3840``.
    """
    theta_sq = jnp.dot(phi, phi)
    small, theta = _safe_theta(theta_sq)
    half = 0.5 * theta
    w = jnp.where(small, 1.0 - theta_sq / 8.0 + theta_sq**2 / 384.0, jnp.cos(half))
    k = jnp.where(small, 0.5 - theta_sq / 48.0 + theta_sq**2 / 3840.0, jnp.sin(half) / theta)
    return jnp.concatenate([w[None], k * phi])


def log(q: Array) -> Array:
    """``Log(q) = 2 atan2(‖v‖, w) v/‖v‖``, an angle in ``[0, π]``.

    ``q`` and ``−q`` are the same rotation: ``q`` is flipped to ``w ≥ 0`` first, so
    ``log(q) == log(−q)``.  Small-angle branch: ``2 atan2(s, w)/s ≈ (2/w)(1 − s²/(3w²))``
    with ``s = ‖v‖``.
    """
    q = q * jnp.where(q[0] < 0, -1.0, 1.0)
    w, v = q[0], q[1:]
    s_sq = jnp.dot(v, v)
    small, s = _safe_theta(s_sq)
    w_safe = jnp.where(small, w, 1.0)
    k = jnp.where(
        small,
        2.0 / w_safe * (1.0 - s_sq / (3.0 * w_safe * w_safe)),
        2.0 * jnp.arctan2(s, w) / s,
    )
    return k * v


def exp_matrix(phi: Array) -> Array:
    """``exp([φ]×)`` as a matrix (Rodrigues)."""
    return to_matrix(exp(phi))


def log_matrix(R: Array) -> Array:
    """``Log`` of a rotation matrix."""
    return log(from_matrix(R))


def right_jacobian(phi: Array) -> Array:
    """Right Jacobian ``J_r(φ) = I − (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²``.

    It satisfies ``Exp(φ + δφ) ≈ Exp(φ) Exp(J_r(φ) δφ)``.
    """
    theta_sq = jnp.dot(phi, phi)
    small, theta = _safe_theta(theta_sq)
    a = jnp.where(small, 0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0, (1 - jnp.cos(theta)) / (theta * theta))
    b = jnp.where(
        small, 1.0 / 6.0 - theta_sq / 120.0 + theta_sq**2 / 5040.0, (theta - jnp.sin(theta)) / theta**3
    )
    K = hat(phi)
    return jnp.eye(3) - a * K + b * (K @ K)


def right_jacobian_inv(phi: Array) -> Array:
    """``J_r⁻¹(φ) = I + ½[φ]× + (1/θ² − (1 + cos θ)/(2 θ sin θ)) [φ]×²``.

    Small-angle coefficient of ``[φ]×²``: ``1/12 + θ²/720 + θ⁴/30240``.
    Valid for ``θ < 2π``.
    """
    theta_sq = jnp.dot(phi, phi)
    small, theta = _safe_theta(theta_sq)
    c = jnp.where(
        small,
        1.0 / 12.0 + theta_sq / 720.0 + theta_sq**2 / 30240.0,
        1.0 / (theta * theta) - (1 + jnp.cos(theta)) / (2 * theta * jnp.sin(theta)),
    )
    K = hat(phi)
    return jnp.eye(3) + 0.5 * K + c * (K @ K)


def left_jacobian(phi: Array) -> Array:
    """Left Jacobian ``J_l(φ) = J_r(−φ)``."""
    return right_jacobian(-phi)


def quat_left(q: Array) -> Array:
    """``[q]_L`` with ``q ⊗ p = [q]_L p``: ``[[w, −vᵀ], [v, w I + [v]×]]``."""
    w, v = q[0], q[1:]
    top = jnp.concatenate([w[None], -v])[None, :]
    bottom = jnp.concatenate([v[:, None], w * jnp.eye(3) + hat(v)], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def quat_right(q: Array) -> Array:
    """``[q]_R`` with ``p ⊗ q = [q]_R p``: ``[[w, −vᵀ], [v, w I − [v]×]]``."""
    w, v = q[0], q[1:]
    top = jnp.concatenate([w[None], -v])[None, :]
    bottom = jnp.concatenate([v[:, None], w * jnp.eye(3) - hat(v)], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def plus(q: Array, dtheta: Array) -> Array:
    """Right retraction ``q ⊞ δθ = q ⊗ Exp(δθ)``."""
    return mul(q, exp(dtheta))


def minus(q1: Array, q2: Array) -> Array:
    """``q1 ⊟ q2 = Log(q2* ⊗ q1)``, so that ``q2 ⊞ (q1 ⊟ q2) = q1``."""
    return log(mul(conj(q2), q1))
