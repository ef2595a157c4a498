"""SO(3) with unit Hamilton quaternions, stored ``[w, x, y, z]``.

Conventions (see ``docs/DESIGN.md``):

* ``q_ab`` rotates a vector from frame ``b`` into frame ``a``: ``v_a = q_ab ⊗ v_b ⊗ q_ab*``.
* Perturbations are on the right: ``q ⊞ δθ = q ⊗ Exp(δθ)``, i.e. ``R · exp([δθ]×)``
  (seed eqs. 57, 64-70).

Shapes and arrays.  Every function takes leading batch axes: quaternions ``(..., 4)``,
vectors ``(..., 3)``, matrices ``(..., 3, 3)``; the batch axes of several arguments
broadcast against each other (``mul(q, Q)`` with ``q`` (4,) and ``Q`` (N, 4) gives
(N, 4)).  A single element is the batch shape ``()``, and inside ``jax.vmap`` or
``jax.jit`` a function sees exactly the single-element program it always did.  The
array library follows the inputs: when no argument is a JAX array (or tracer) the
function computes with NumPy and returns NumPy arrays, so host code (the simulator,
trajectory evaluation) runs the same formulas on thousands of rows without JAX's
dispatch; otherwise it computes with ``jax.numpy``.  A wrong trailing shape raises a
``ValueError`` naming the argument.

All functions are smooth at and near the zero angle: their values *and* their
derivatives (``jax.grad``, ``jax.jacfwd``) are finite and correct at exactly zero,
because the small-angle branches are Taylor series in ``θ²`` and the large-angle
branches only ever see a safe, non-zero ``θ``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

Array = jnp.ndarray

# Below this θ² the Taylor branches are used.  With float64, the dropped terms of
# every series below are O(θ⁴) ≈ 1e-16 relative at θ² = 1e-8.
_SMALL = 1e-8


def _xp(*arrays):
    """``jax.numpy`` when any argument holds a JAX array or tracer, else ``numpy``."""
    for a in arrays:
        if isinstance(a, jax.Array) or (
            isinstance(a, (list, tuple)) and any(isinstance(x, jax.Array) for x in jax.tree_util.tree_leaves(a))
        ):
            return jnp
    return np


def _arg(xp, a, tail: tuple, name: str):
    """``a`` as an array of namespace ``xp`` whose trailing axes are ``tail``."""
    a = xp.asarray(a)
    if a.shape[a.ndim - len(tail):] != tail or a.ndim < len(tail):
        want = ", ".join(["..."] + [str(n) for n in tail])
        raise ValueError(f"{name} must have shape ({want}), got {a.shape}")
    return a


def _dot(xp, a, b):
    """``a · b`` over the last axis.

    With JAX an ``einsum``, which rounds as ``jnp.dot`` does for one element (and in
    ``vmap``); with NumPy a sum of the products in index order, which ``einsum`` is not.
    """
    if xp is np:
        return np.sum(a * b, axis=-1)
    return jnp.einsum("...i,...i->...", a, b)


def _assemble(xp, rows):
    """Arrays of one shape ``(...)`` in a list (or a list of lists) → ``(..., n)`` (``(..., n, m)``).

    Built by ``xp.array`` and then moved behind the batch axes: for a single element that is
    the program ``jnp.array(rows)`` builds, so results under ``jit``/``vmap`` keep their bits.
    """
    k = 2 if isinstance(rows[0], list) else 1
    return xp.moveaxis(xp.array(rows), tuple(range(k)), tuple(range(-k, 0)))


def _bc(s, core: int = 1):
    """Per-element scalars ``s`` (...) shaped to broadcast against ``(..., n)`` (``core=1``)
    or ``(..., n, m)`` (``core=2``) arrays.

    A single element's scalar is left as it is, so that the single-element program is
    the one this module always built (the order of the terms of second derivatives
    depends on it).
    """
    return s if s.ndim == 0 else s.reshape(s.shape + (1,) * core)


def _safe_theta(xp, theta_sq):
    """Return ``(small, θ)`` with ``θ`` replaced by 1 where ``θ²`` is small.

    The ``where`` keeps NaN gradients out of ``sqrt`` at zero: the large-angle branch
    is evaluated at a harmless value where it is not used.
    """
    small = theta_sq < _SMALL
    return small, xp.sqrt(xp.where(small, 1.0, theta_sq))


def identity(dtype=jnp.float64) -> Array:
    """The identity rotation ``[1, 0, 0, 0]`` (a JAX array)."""
    return jnp.array([1.0, 0.0, 0.0, 0.0], dtype=dtype)


def hat(v: Array) -> Array:
    """Skew-symmetric matrices ``[v]×`` (..., 3, 3) with ``[v]× u = v × u``."""
    xp = _xp(v)
    v = _arg(xp, v, (3,), "v")
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = xp.zeros_like(x)
    rows = [[zero, -z, y], [z, zero, -x], [-y, x, zero]]
    return _assemble(xp, rows)


def vee(m: Array) -> Array:
    """Inverse of :func:`hat`: ``½ (m − mᵀ)`` read as a vector (..., 3)."""
    xp = _xp(m)
    m = _arg(xp, m, (3, 3), "m")
    return 0.5 * _assemble(xp, [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]])


def mul(q1: Array, q2: Array) -> Array:
    """Hamilton product ``q1 ⊗ q2``: ``w = w1 w2 − v1·v2``, ``v = w1 v2 + w2 v1 + v1 × v2``."""
    xp = _xp(q1, q2)
    q1, q2 = _arg(xp, q1, (4,), "q1"), _arg(xp, q2, (4,), "q2")
    w1, v1 = q1[..., 0], q1[..., 1:]
    w2, v2 = q2[..., 0], q2[..., 1:]
    w = w1 * w2 - _dot(xp, v1, v2)
    v = _bc(w1) * v2 + _bc(w2) * v1 + xp.cross(v1, v2)
    return xp.concatenate([w[..., None], v], axis=-1)


def conj(q: Array) -> Array:
    """Conjugate ``q* = [w, −v]`` (the inverse of a unit quaternion)."""
    xp = _xp(q)
    q = _arg(xp, q, (4,), "q")
    return q * xp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


#: ``q⁻¹ = q*`` for unit quaternions; the same function as :func:`conj`.
inverse = conj


def normalize(q: Array) -> Array:
    """Scale each quaternion ``q`` to unit norm: ``q / ‖q‖``."""
    xp = _xp(q)
    q = _arg(xp, q, (4,), "q")
    return q / _bc(xp.linalg.norm(q, axis=-1))


def rotate(q: Array, v: Array) -> Array:
    """``R(q) v`` without forming ``R``: ``v + 2w (u × v) + 2 u × (u × v)``, ``q = [w, u]``."""
    xp = _xp(q, v)
    q, v = _arg(xp, q, (4,), "q"), _arg(xp, v, (3,), "v")
    w, u = q[..., 0], q[..., 1:]
    t = 2.0 * xp.cross(u, v)
    return v + _bc(w) * t + xp.cross(u, t)


def to_matrix(q: Array) -> Array:
    """Rotation matrices ``R(q)`` (..., 3, 3) of unit quaternions."""
    xp = _xp(q)
    q = _arg(xp, q, (4,), "q")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return _assemble(xp, rows)


def from_matrix(R: Array) -> Array:
    """Unit quaternions (``w ≥ 0``) of rotation matrices (..., 3, 3), by Shepperd's method.

    Of the four algebraically equivalent formulas, the one with the largest
    denominator (``1 + trace``, or ``1 + 2 R_ii − trace``) is used, which keeps the
    division well conditioned for every rotation, 180° turns included.
    """
    xp = _xp(R)
    R = _arg(xp, R, (3, 3), "R")

    def r(i, j):
        return R[..., i, j]

    tr = r(0, 0) + r(1, 1) + r(2, 2)
    cands = [
        [1 + tr, r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1)],
        [r(2, 1) - r(1, 2), 1 + 2 * r(0, 0) - tr, r(0, 1) + r(1, 0), r(0, 2) + r(2, 0)],
        [r(0, 2) - r(2, 0), r(0, 1) + r(1, 0), 1 + 2 * r(1, 1) - tr, r(1, 2) + r(2, 1)],
        [r(1, 0) - r(0, 1), r(0, 2) + r(2, 0), r(1, 2) + r(2, 1), 1 + 2 * r(2, 2) - tr],
    ]
    C = _assemble(xp, cands)  # (..., 4, 4), row i = candidate i
    # Candidate i has 4 q_i² as its i-th entry; pick the largest.
    i = xp.asarray(xp.argmax(_assemble(xp, [cands[k][k] for k in range(4)]), axis=-1))
    if i.ndim == 0:  # one matrix: plain indexing, the program this function always built
        c = C[i]
        c_i = c[i]
    else:
        c = xp.take_along_axis(C, i[..., None, None], axis=-2)[..., 0, :]
        c_i = xp.take_along_axis(c, i[..., None], axis=-1)[..., 0]
    q = c / _bc(2.0 * xp.sqrt(c_i))
    return q * _bc(xp.where(q[..., 0] < 0, -1.0, 1.0))


def exp(phi: Array) -> Array:
    """``Exp(φ) = [cos(θ/2), sin(θ/2) φ/θ]`` with ``θ = ‖φ‖``.

    Small-angle branch: ``cos(θ/2) ≈ 1 − θ²/8 + θ⁴/384``,
    ``sin(θ/2)/θ ≈ 1/2 − θ²/48 + θ⁴/3840``.
    """
    xp = _xp(phi)
    phi = _arg(xp, phi, (3,), "phi")
    theta_sq = _dot(xp, phi, phi)
    small, theta = _safe_theta(xp, theta_sq)
    half = 0.5 * theta
    w = xp.where(small, 1.0 - theta_sq / 8.0 + theta_sq**2 / 384.0, xp.cos(half))
    k = xp.where(small, 0.5 - theta_sq / 48.0 + theta_sq**2 / 3840.0, xp.sin(half) / theta)
    return xp.concatenate([w[..., None], _bc(k) * phi], axis=-1)


def log(q: Array) -> Array:
    """``Log(q) = 2 atan2(‖v‖, w) v/‖v‖``, an angle in ``[0, π]``.

    ``q`` and ``−q`` are the same rotation: ``q`` is flipped to ``w ≥ 0`` first, so
    ``log(q) == log(−q)``.  Small-angle branch: ``2 atan2(s, w)/s ≈ (2/w)(1 − s²/(3w²))``
    with ``s = ‖v‖``.
    """
    xp = _xp(q)
    q = _arg(xp, q, (4,), "q")
    q = q * _bc(xp.where(q[..., 0] < 0, -1.0, 1.0))
    w, v = q[..., 0], q[..., 1:]
    s_sq = _dot(xp, v, v)
    small, s = _safe_theta(xp, s_sq)
    w_safe = xp.where(small, w, 1.0)
    k = xp.where(
        small,
        2.0 / w_safe * (1.0 - s_sq / (3.0 * w_safe * w_safe)),
        2.0 * xp.arctan2(s, w) / s,
    )
    return _bc(k) * v


def angle(q: Array) -> Array:
    """Rotation angle ``θ = 2 atan2(‖v‖, |w|) ∈ [0, π]`` of ``q = [w, v]`` (``= ‖Log q‖``).

    Like a norm it has no derivative at ``θ = 0``; there ``jax.grad`` gives 0, not NaN.
    """
    xp = _xp(q)
    q = _arg(xp, q, (4,), "q")
    s_sq = _dot(xp, q[..., 1:], q[..., 1:])
    nonzero = s_sq > 0
    s = xp.sqrt(xp.where(nonzero, s_sq, 1.0))
    return xp.where(nonzero, 2.0 * xp.arctan2(s, xp.abs(q[..., 0])), 0.0)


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
    xp = _xp(phi)
    phi = _arg(xp, phi, (3,), "phi")
    theta_sq = _dot(xp, phi, phi)
    small, theta = _safe_theta(xp, theta_sq)
    a = xp.where(small, 0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0, (1 - xp.cos(theta)) / (theta * theta))
    b = xp.where(
        small, 1.0 / 6.0 - theta_sq / 120.0 + theta_sq**2 / 5040.0, (theta - xp.sin(theta)) / theta**3
    )
    K = hat(phi)
    return xp.eye(3) - _bc(a, 2) * K + _bc(b, 2) * (K @ K)


def right_jacobian_inv(phi: Array) -> Array:
    """``J_r⁻¹(φ) = I + ½[φ]× + (1/θ² − (1 + cos θ)/(2 θ sin θ)) [φ]×²``.

    Small-angle coefficient of ``[φ]×²``: ``1/12 + θ²/720 + θ⁴/30240``.
    Valid for ``θ < 2π``.
    """
    xp = _xp(phi)
    phi = _arg(xp, phi, (3,), "phi")
    theta_sq = _dot(xp, phi, phi)
    small, theta = _safe_theta(xp, theta_sq)
    c = xp.where(
        small,
        1.0 / 12.0 + theta_sq / 720.0 + theta_sq**2 / 30240.0,
        1.0 / (theta * theta) - (1 + xp.cos(theta)) / (2 * theta * xp.sin(theta)),
    )
    K = hat(phi)
    return xp.eye(3) + 0.5 * K + _bc(c, 2) * (K @ K)


def left_jacobian(phi: Array) -> Array:
    """Left Jacobian ``J_l(φ) = J_r(−φ)``."""
    xp = _xp(phi)
    return right_jacobian(-_arg(xp, phi, (3,), "phi"))


def _mul_matrix(q: Array, sign: float) -> Array:
    """``[[w, −vᵀ], [v, w I + sign [v]×]]`` (..., 4, 4) of ``q = [w, v]``."""
    xp = _xp(q)
    q = _arg(xp, q, (4,), "q")
    w, v = q[..., 0], q[..., 1:]
    top = xp.concatenate([w[..., None], -v], axis=-1)[..., None, :]
    bottom = xp.concatenate([v[..., :, None], _bc(w, 2) * xp.eye(3) + sign * hat(v)], axis=-1)
    return xp.concatenate([top, bottom], axis=-2)


def quat_left(q: Array) -> Array:
    """``[q]_L`` with ``q ⊗ p = [q]_L p``: ``[[w, −vᵀ], [v, w I + [v]×]]``."""
    return _mul_matrix(q, 1)


def quat_right(q: Array) -> Array:
    """``[q]_R`` with ``p ⊗ q = [q]_R p``: ``[[w, −vᵀ], [v, w I − [v]×]]``."""
    return _mul_matrix(q, -1)


def plus(q: Array, dtheta: Array) -> Array:
    """Right retraction ``q ⊞ δθ = q ⊗ Exp(δθ)``."""
    return mul(q, exp(dtheta))


def minus(q1: Array, q2: Array) -> Array:
    """``q1 ⊟ q2 = Log(q2* ⊗ q1)``, so that ``q2 ⊞ (q1 ⊟ q2) = q1``."""
    return log(mul(conj(q2), q1))
