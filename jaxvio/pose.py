"""Poses ``T = [p, q]`` stored as 7-vectors ``[p_x, p_y, p_z, q_w, q_x, q_y, q_z]``.

A pose ``T_ab`` maps points of frame ``b`` into frame ``a``: ``x_a = R_ab x_b + p_ab``.
The tangent is ``[δp, δθ]`` (6,) with ``p ⊞ δp = p + δp`` (in frame ``a``) and
``q ⊞ δθ = q ⊗ Exp(δθ)`` (right perturbation), the convention of VINS-Mono and of
the seed lecture (eqs. 64-75).
"""

from __future__ import annotations

import jax.numpy as jnp

from . import so3

Array = jnp.ndarray


def make(p: Array, q: Array) -> Array:
    """Stack a translation (3,) and a quaternion (4,) into a pose (7,)."""
    return jnp.concatenate([jnp.asarray(p), jnp.asarray(q)])


def identity(dtype=jnp.float64) -> Array:
    return jnp.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=dtype)


def translation(T: Array) -> Array:
    return T[..., :3]


def rotation(T: Array) -> Array:
    return T[..., 3:7]


def plus(T: Array, d: Array) -> Array:
    """``T ⊞ [δp, δθ] = [p + δp, q ⊗ Exp(δθ)]``."""
    return make(T[:3] + d[:3], so3.plus(T[3:], d[3:]))


def minus(T1: Array, T2: Array) -> Array:
    """``T1 ⊟ T2`` such that ``T2 ⊞ (T1 ⊟ T2) = T1``."""
    return jnp.concatenate([T1[:3] - T2[:3], so3.minus(T1[3:], T2[3:])])


def compose(T_ab: Array, T_bc: Array) -> Array:
    """``T_ac = T_ab · T_bc``."""
    p = so3.rotate(T_ab[3:], T_bc[:3]) + T_ab[:3]
    return make(p, so3.mul(T_ab[3:], T_bc[3:]))


def inverse(T_ab: Array) -> Array:
    """``T_ba = T_ab⁻¹ = [−R_abᵀ p_ab, q_ab*]``."""
    qi = so3.conj(T_ab[3:])
    return make(-so3.rotate(qi, T_ab[:3]), qi)


def transform(T_ab: Array, x_b: Array) -> Array:
    """``x_a = R_ab x_b + p_ab``."""
    return so3.rotate(T_ab[3:], x_b) + T_ab[:3]


def to_matrix(T: Array) -> Array:
    """Homogeneous 4×4 matrix of a pose."""
    top = jnp.concatenate([so3.to_matrix(T[3:]), T[:3, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]])], axis=0)
