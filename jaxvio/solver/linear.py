"""Linear systems of the normal equations ``(H + D) δ = b``.

A *system* is a pytree with four methods used by every solver loop:

* ``diag()``: ``diag(H)`` (for ``μ₀ = τ · max diag(JᵀJ)`` and Marquardt scaling),
* ``gradient()``: ``g = −b`` (the gradient of the cost in the tangent space),
* ``matvec(v)``: ``H v`` (for dogleg's model decrease),
* ``solve(damping)``: ``δ`` solving ``(H + diag(damping)) δ = b``, with an ``ok`` flag.

Two dense versions:

* :class:`QRSystem` keeps the normal equations in square-root form, ``J̃ = Q R``,
  and solves the damped step as the least-squares problem
  ``min ‖[R; √D] δ + [c; 0]‖`` by QR (MINPACK's ``qrsolv``).  Its rounding error
  grows with ``cond(J)``, not ``cond(JᵀJ) = cond(J)²``: a one-step linear fit with
  cond(J) = 3.6e6 keeps 10 digits by QR and 4 by Cholesky.  (On NIST both end at
  the float64 noise floor of the cost, where the last digits depend on the CPU
  whichever solver is used: ``docs/nist_portability.md``.)
* :class:`DenseSystem` holds ``H = JᵀJ`` itself and solves by Cholesky; the
  Hessian of Newton's method and robust kernels with the clipped Triggs weight
  (which has no square-root residual form) need it.

The Schur-complement systems of the window and bundle-adjustment problems
implement the same four methods, so one solver loop serves them all.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve, solve_triangular

from .batching import batch_cond, lapack_map


def _attempt_twice(attempt, first, second, *operands):
    """``attempt(first, *operands)``; if its ``ok`` is false, ``attempt(second(first, *operands), *operands)`` once.

    Returns ``(x, ok)`` with ``x`` zero (never NaN) when both attempts fail.  The retry
    is a :func:`batching.batch_cond`: under ``vmap`` it runs only when some element
    failed (a plain ``cond`` would become a ``select`` that always retries).
    """
    x, ok = attempt(first, *operands)

    def keep(first, x, ok, *ops):
        return x, ok

    def retry(first, x, ok, *ops):
        return attempt(second(first, *ops), *ops)

    x, ok = batch_cond(ok, keep, retry, first, x, ok, *operands)
    return jnp.where(ok, x, 0.0), ok


def _chol_attempt(M, b):
    # M is symmetric, so Mᵀ has the same factor; LAPACK reads one triangle of it in
    # column-major order, which XLA fuses into the op that forms M, without first
    # symmetrizing (M + Mᵀ)/2 (a second, transposed pass over M).
    L = jax.lax.linalg.cholesky(M.T, symmetrize_input=False)
    x = cho_solve((L, True), b)
    return x, jnp.all(jnp.isfinite(x))


# one LAPACK potrf + 2 trsm per window, also under vmap on CPU (see batching.lapack_map)
_chol_attempt_mapped = lapack_map(_chol_attempt)


def cholesky_solve(A: jnp.ndarray, b: jnp.ndarray, jitter: float = 1e-10):
    """Solve ``A x = b`` for symmetric ``A`` by Cholesky (one triangle of ``A`` is read,
    so an ``A`` that is symmetric up to rounding needs no symmetrizing first).

    If the factorization fails (``A`` not numerically positive definite), it is
    retried once with ``jitter · max(|diag A|, 1)`` added to the diagonal.  Returns
    ``(x, ok)``; ``ok`` is false when both attempts fail or ``x`` is not finite, and
    then ``x`` is zero (never NaN).
    """
    def jittered(A, b):
        scale = jnp.maximum(jnp.max(jnp.abs(jnp.diag(A))), 1.0)
        return A + jitter * scale * jnp.eye(A.shape[0], dtype=A.dtype)

    return _attempt_twice(_chol_attempt_mapped, A, jittered, b)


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


def _r_factor(A: jnp.ndarray) -> jnp.ndarray:
    """The ``(k, k)`` triangular factor ``R`` of ``A = QR`` for ``A`` of shape ``(m, k)``.

    Rows of zeros are appended when ``m < k`` (they change neither ``AᵀA`` nor the
    least-squares solutions), so ``R`` is always square; ``Q`` is never formed.
    """
    m, k = A.shape
    if m < k:
        A = jnp.concatenate([A, jnp.zeros((k - m, k), A.dtype)])
    return jnp.linalg.qr(A, mode="r")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class QRSystem:
    """Normal equations in square-root form: ``J̃ = Q R``, ``c = Qᵀ f̃``.

    ``H = RᵀR = J̃ᵀJ̃`` and ``b = −J̃ᵀ f̃ = −Rᵀ c`` (``b`` is kept as computed from
    ``J̃`` and ``f̃`` directly, for the gradient test).  Build it with
    :meth:`from_jacobian`.
    """

    R: jnp.ndarray  # (n, n) upper triangular
    c: jnp.ndarray  # (n,)  Qᵀ f̃
    b: jnp.ndarray  # (n,)  −J̃ᵀ f̃

    @classmethod
    def from_jacobian(cls, J: jnp.ndarray, f: jnp.ndarray) -> "QRSystem":
        """From the stacked ``J̃`` ``(m, n)`` and ``f̃`` ``(m,)``: one QR of ``[J̃ | f̃]``.

        The last column of the triangular factor of ``[J̃ | f̃]`` is ``Qᵀf̃`` (then
        ``‖f̃ − J̃ J̃⁺ f̃‖``), so the orthogonal factor is not needed.
        """
        n = J.shape[1]
        T = _r_factor(jnp.concatenate([J, f[:, None]], axis=1))
        return cls(R=T[:n, :n], c=T[:n, n], b=-(J.T @ f))

    def diag(self):
        return jnp.sum(self.R * self.R, axis=0)

    def gradient(self):
        return -self.b

    def matvec(self, v):
        return self.R.T @ (self.R @ v)

    def solve(self, damping, jitter: float = 1e-10):
        """``δ = argmin ‖[R; diag(√d)] δ + [c; 0]‖``, i.e. ``(RᵀR + diag(d)) δ = −Rᵀc``.

        One QR of the stacked ``(2n, n+1)`` matrix ``[[R, c], [diag(√d), 0]]`` and a
        triangular solve.  A singular factor (``d = 0`` with rank-deficient ``J``) is
        retried once with ``jitter · max(max diag H, 1)`` added to ``d``, as
        :func:`cholesky_solve` does; ``ok`` is false when both fail, and ``δ`` is then
        zero (never NaN).
        """
        n = self.R.shape[0]
        top = jnp.concatenate([self.R, self.c[:, None]], axis=1)

        def attempt(d, top):
            bottom = jnp.concatenate([jnp.diag(jnp.sqrt(jnp.maximum(d, 0.0))), jnp.zeros((n, 1), d.dtype)], axis=1)
            T = _r_factor(jnp.concatenate([top, bottom]))
            x = -solve_triangular(T[:n, :n], T[:n, n], lower=False)
            return x, jnp.all(jnp.isfinite(x))

        def jittered(d, top):
            return d + jitter * jnp.maximum(jnp.max(jnp.sum(top[:, :n] ** 2, axis=0)), 1.0)

        return _attempt_twice(lapack_map(attempt), damping, jittered, top)
