"""3-vectors and 3×3 matrices as tuples of scalars, for per-factor code under ``vmap``.

A factor is written for one measurement and evaluated for ``K`` of them with
``jax.vmap``.  Written with ``jnp`` matrix products, each ``3×3`` product becomes a
batched ``dot`` of ``K`` tiny matrices, which XLA's CPU backend runs one small kernel
at a time; written on scalars, the whole factor becomes elementwise arithmetic on
``(K,)`` arrays, which fuses into a few loops (measured: the visual factor's residual
and Jacobians 4× faster).  A vector is a tuple ``(x, y, z)``, a matrix a tuple of rows.
"""

from __future__ import annotations

import jax.numpy as jnp


def vec(a):
    """The three entries of a ``(3,)`` array."""
    return a[0], a[1], a[2]


def array(m):
    """A tuple vector / matrix (or a tuple of rows of any length) as a ``jnp`` array."""
    if isinstance(m[0], tuple):
        return jnp.stack([jnp.stack([jnp.asarray(e) for e in row]) for row in m])
    return jnp.stack([jnp.asarray(e) for e in m])


def from_quaternion(q):
    """``R(q)`` for a unit quaternion ``q = [w, x, y, z]`` (Hamilton, as :func:`jaxvio.lie.so3.to_matrix`)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def transpose(A):
    return tuple(tuple(A[j][i] for j in range(3)) for i in range(len(A[0])))


def add(a, b):
    return tuple(u + v for u, v in zip(a, b))


def sub(a, b):
    return tuple(u - v for u, v in zip(a, b))


def scale(s, a):
    """``s a`` for a vector or a matrix."""
    return tuple(scale(s, e) if isinstance(e, tuple) else s * e for e in a)


def matvec(A, v):
    """``A v`` (``A`` with any number of rows of length 3)."""
    return tuple(row[0] * v[0] + row[1] * v[1] + row[2] * v[2] for row in A)


def tmatvec(A, v):
    """``Aᵀ v`` for a 3×3 ``A``."""
    return tuple(A[0][i] * v[0] + A[1][i] * v[1] + A[2][i] * v[2] for i in range(3))


def matmul(A, B):
    """``A B`` for ``A`` (n×3) and ``B`` (3×m)."""
    m = len(B[0])
    return tuple(tuple(row[0] * B[0][j] + row[1] * B[1][j] + row[2] * B[2][j] for j in range(m)) for row in A)


def matmul_hat(A, v):
    """``A [v]×`` for ``A`` (n×3), with ``[v]×`` the cross-product matrix."""
    return tuple((row[1] * v[2] - row[2] * v[1], row[2] * v[0] - row[0] * v[2], row[0] * v[1] - row[1] * v[0])
                 for row in A)
