"""Linear systems of the normal equations ``(H + D) δ = b``.

A *system* is a pytree with four methods used by every solver loop:

* ``diag()``: ``diag(H)`` (for ``μ₀ = τ · max diag(JᵀJ)`` and Marquardt scaling),
* ``gradient()``: ``g = −b`` (the gradient of the cost in the tangent space),
* ``matvec(v)``: ``H v`` (for dogleg's model decrease),
* ``solve(damping)``: ``δ`` solving ``(H + diag(damping)) δ = b``, with an ``ok`` flag.

:class:`DenseSystem` is the plain dense version; the Schur-complement systems of
the window and bundle-adjustment problems implement the same four methods, so one
solver loop serves them all.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve


def cholesky_solve(A: jnp.ndarray, b: jnp.ndarray, jitter: float = 1e-10):
    """Solve ``A x = b`` for symmetric ``A`` by Cholesky.

    If the factorization fails (``A`` not numerically positive definite), it is
    retried once with ``jitter · max(|diag A|, 1)`` added to the diagonal.  Returns
    ``(x, ok)``; ``ok`` is false when both attempts fail or ``x`` is not finite, and
    then ``x`` is zero (never NaN).
    """
    n = A.shape[0]

    def attempt(M):
        L = jnp.linalg.cholesky(M)
        x = cho_solve((L, True), b)
        return x, jnp.all(jnp.isfinite(x))

    x, ok = attempt(A)

    def retry(_):
        scale = jnp.maximum(jnp.max(jnp.abs(jnp.diag(A))), 1.0)
        return attempt(A + jitter * scale * jnp.eye(n, dtype=A.dtype))

    x, ok = jax.lax.cond(ok, lambda _: (x, ok), retry, None)
    return jnp.where(ok, x, 0.0), ok


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DenseSystem:
    """``H = Σ J̃ᵀ J̃`` (n×n) and ``b = −Σ Jᵀ ρ' f`` (n,)."""

    H: jnp.ndarray
    b: jnp.ndarray

    def diag(self):
        return jnp.diag(self.H)

    def gradient(self):
        return -self.b

    def matvec(self, v):
        return self.H @ v

    def solve(self, damping):
        return cholesky_solve(self.H + jnp.diag(damping), self.b)
