"""Structure-of-arrays 3-vectors, 3×3 matrices and rotations for the midpoint recursion.

A 3-vector is an array (3, *B), a 3×3 matrix (3, 3, *B) and a scalar (*B): the batch axes B
trail, so every operation below is elementwise over contiguous lanes (with B = () they are
the plain single-element operations).  Products are written as sums of broadcast products,
without jnp.stack / transposes: on XLA:CPU a concatenate or transpose inside a fused loop
made that loop several times slower (measured with jax.profiler on the batched
propagation).  :mod:`jaxvio.lie.mat3` is the same arithmetic on tuples of scalars (for
per-factor code under ``vmap``); :mod:`jaxvio.lie.so3` the reference for the rotations here.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import lax

from ..lie import so3

_SKEW = np.array(
    [[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]], [[0, -1, 0], [1, 0, 0], [0, 0, 0]]],
    dtype=np.float64,
)


def _eye3(ref):
    """I₃ shaped (3, 3, 1, ...) to broadcast against scalars shaped like ``ref``."""
    return jnp.asarray(np.eye(3).reshape((3, 3) + (1,) * jnp.ndim(ref)))


def _hat(v):
    """[v]× = Σᵢ vᵢ Eᵢ with the constant generators Eᵢ (no concatenation)."""
    e = jnp.asarray(_SKEW.reshape((3, 3, 3) + (1,) * (jnp.ndim(v) - 1)))
    return v[0] * e[0] + v[1] * e[1] + v[2] * e[2]


def _mm(a, b):
    """a b."""
    return a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]


def _mmT(a, b):
    """a bᵀ."""
    return a[:, 0, None] * b[None, :, 0] + a[:, 1, None] * b[None, :, 1] + a[:, 2, None] * b[None, :, 2]


def _mTm(a, b):
    """aᵀ b."""
    return a[0, :, None] * b[None, 0] + a[1, :, None] * b[None, 1] + a[2, :, None] * b[None, 2]


def _mv(a, v):
    """a v."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _outer(u, v):
    return u[:, None] * v[None, :]


def _rot(w, v):
    """R of the unit quaternion ``(w, v)``: ``(w² − v·v) I + 2 v vᵀ + 2 w [v]×`` (= so3.to_matrix)."""
    return (w * w - _dot(v, v)) * _eye3(w) + 2.0 * _outer(v, v) + 2.0 * w * _hat(v)


def _qmul(w1, v1, w2, v2):
    """Hamilton product, ``w = w1 w2 − v1·v2``, ``v = w1 v2 + w2 v1 + v1 × v2`` (= so3.mul)."""
    return w1 * w2 - _dot(v1, v2), w1 * v2 + w2 * v1 + _mv(_hat(v1), v2)


def _angle(phi):
    """``(θ², small, θ, sin θ/2, cos θ/2)`` of a rotation vector, each evaluated once.

    ``small`` and the Taylor branches below are those of :mod:`jaxvio.lie.so3`."""
    theta_sq = _dot(phi, phi)
    small = theta_sq < so3._SMALL
    theta = jnp.sqrt(jnp.where(small, 1.0, theta_sq))
    return theta_sq, small, theta, jnp.sin(0.5 * theta), jnp.cos(0.5 * theta)


def _exp_q(phi, ang):
    """``Exp(φ) = (cos θ/2, sin(θ/2)/θ · φ)`` (= so3.exp)."""
    theta_sq, small, theta, s, c = ang
    w = jnp.where(small, 1.0 - theta_sq / 8.0 + theta_sq**2 / 384.0, c)
    k = jnp.where(small, 0.5 - theta_sq / 48.0 + theta_sq**2 / 3840.0, s / theta)
    return w, k * phi


def _right_jacobian(phi, ang):
    """``J_r(φ) = I − (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²`` (= so3.right_jacobian), with
    ``1 − cos θ = 2 sin²(θ/2)``, ``sin θ = 2 sin(θ/2) cos(θ/2)`` and ``[φ]×² = φφᵀ − θ² I``."""
    theta_sq, small, theta, s, c = ang
    a = jnp.where(small, 0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0, 2.0 * s * s / (theta * theta))
    b = jnp.where(
        small, 1.0 / 6.0 - theta_sq / 120.0 + theta_sq**2 / 5040.0, (theta - 2.0 * s * c) / (theta * theta * theta)
    )
    return (1.0 - b * theta_sq) * _eye3(theta_sq) - a * _hat(phi) + b * _outer(phi, phi)


def _take(a, k):
    return lax.dynamic_index_in_dim(a, k, 0, keepdims=False)


def _at(a, idx):
    """``a[idx]`` along axis 0, per lane (``idx`` has the batch shape)."""
    return jnp.take_along_axis(a, jnp.asarray(idx)[None], axis=0)[0]

