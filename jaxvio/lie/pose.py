"""Poses ``T = [p, q]`` stored as 7-vectors ``[p_x, p_y, p_z, q_w, q_x, q_y, q_z]``.

A pose ``T_ab`` maps points of frame ``b`` into frame ``a``: ``x_a = R_ab x_b + p_ab``.
The tangent is ``[δp, δθ]`` (6,) with ``p ⊞ δp = p + δp`` (in frame ``a``) and
``q ⊞ δθ = q ⊗ Exp(δθ)`` (right perturbation), the convention of VINS-Mono and of
the seed lecture (eqs. 64-75).

As in :mod:`jaxvio.lie.so3`, every function takes leading batch axes (poses ``(..., 7)``,
points ``(..., 3)``, tangents ``(..., 6)``) that broadcast against each other, and
computes with NumPy when no argument is a JAX array, with ``jax.numpy`` otherwise.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import so3

Array = jnp.ndarray


def _cat(xp, a, b):
    """``[a, b]`` along the last axis, after broadcasting their batch axes."""
    batch = xp.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    return xp.concatenate(
        [xp.broadcast_to(a, batch + a.shape[-1:]), xp.broadcast_to(b, batch + b.shape[-1:])], axis=-1
    )


def _poses(*named):
    """The namespace of the arguments and the arguments as arrays, shapes checked.

    ``named`` holds ``(array, trailing size, name)`` triples.
    """
    xp = so3._xp(*(a for a, _, _ in named))
    return xp, [so3._arg(xp, a, (n,), name) for a, n, name in named]


def make(p: Array, q: Array) -> Array:
    """Stack translations (..., 3) and quaternions (..., 4) into poses (..., 7)."""
    xp, (p, q) = _poses((p, 3, "p"), (q, 4, "q"))
    return _cat(xp, p, q)


def identity(dtype=jnp.float64) -> Array:
    """The identity pose ``[0, 0, 0, 1, 0, 0, 0]`` (a JAX array)."""
    return jnp.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=dtype)


def translation(T: Array) -> Array:
    """``p`` of poses ``[p, q]``."""
    return T[..., :3]


def rotation(T: Array) -> Array:
    """``q`` of poses ``[p, q]``."""
    return T[..., 3:7]


def plus(T: Array, d: Array) -> Array:
    """``T ⊞ [δp, δθ] = [p + δp, q ⊗ Exp(δθ)]``."""
    xp, (T, d) = _poses((T, 7, "T"), (d, 6, "d"))
    return _cat(xp, T[..., :3] + d[..., :3], so3.plus(T[..., 3:], d[..., 3:]))


def minus(T1: Array, T2: Array) -> Array:
    """``T1 ⊟ T2 = [p1 − p2, q1 ⊟ q2]``, so that ``T2 ⊞ (T1 ⊟ T2) = T1``."""
    xp, (T1, T2) = _poses((T1, 7, "T1"), (T2, 7, "T2"))
    return _cat(xp, T1[..., :3] - T2[..., :3], so3.minus(T1[..., 3:], T2[..., 3:]))


def compose(T_ab: Array, T_bc: Array) -> Array:
    """``T_ac = T_ab · T_bc = [R_ab p_bc + p_ab, q_ab ⊗ q_bc]``."""
    xp, (T_ab, T_bc) = _poses((T_ab, 7, "T_ab"), (T_bc, 7, "T_bc"))
    p = so3.rotate(T_ab[..., 3:], T_bc[..., :3]) + T_ab[..., :3]
    return _cat(xp, p, so3.mul(T_ab[..., 3:], T_bc[..., 3:]))


def inverse(T_ab: Array) -> Array:
    """``T_ba = T_ab⁻¹ = [−R_abᵀ p_ab, q_ab*]``."""
    xp, (T_ab,) = _poses((T_ab, 7, "T_ab"))
    qi = so3.conj(T_ab[..., 3:])
    return _cat(xp, -so3.rotate(qi, T_ab[..., :3]), qi)


def act(T_ab: Array, x_b: Array) -> Array:
    """The pose acting on points: ``x_a = R_ab x_b + p_ab``."""
    xp, (T_ab, x_b) = _poses((T_ab, 7, "T_ab"), (x_b, 3, "x_b"))
    return so3.rotate(T_ab[..., 3:], x_b) + T_ab[..., :3]



def camera_from_body(T_wb: Array, T_bc: Array) -> Array:
    """The camera pose ``T_wc = T_wb · T_bc`` of a body pose and the extrinsic ``T_bc``."""
    return compose(T_wb, T_bc)


def project(T_wc: Array, x_w: Array) -> tuple[Array, Array]:
    """Normalized image coordinates of world points seen from camera poses ``T_wc``.

    With ``x_c = R_wcᵀ (x_w − p_wc)`` the point in the camera frame, returns
    ``(uv, z)``: ``uv = [x_c/z_c, y_c/z_c]`` (..., 2) and the depth ``z = z_c`` (...).
    Only points with ``z > 0`` (in front of the camera) have a projection; for the
    others ``uv`` is ``[x_c, y_c]``, a finite placeholder, so test ``z`` first.
    """
    xp, (T_wc, x_w) = _poses((T_wc, 7, "T_wc"), (x_w, 3, "x_w"))
    x_c = xp.einsum("...ji,...j->...i", so3.to_matrix(T_wc[..., 3:]), x_w - T_wc[..., :3])
    z = x_c[..., 2]
    z_safe = xp.where(z > 0, z, 1.0)
    return x_c[..., :2] / z_safe[..., None], z


def to_matrix(T: Array) -> Array:
    """Homogeneous 4×4 matrices ``[[R, p], [0, 1]]`` (..., 4, 4) of poses."""
    xp, (T,) = _poses((T, 7, "T"))
    top = xp.concatenate([so3.to_matrix(T[..., 3:]), T[..., :3, None]], axis=-1)
    bottom = xp.broadcast_to(xp.asarray([[0.0, 0.0, 0.0, 1.0]], dtype=top.dtype), top.shape[:-2] + (1, 4))
    return xp.concatenate([top, bottom], axis=-2)
