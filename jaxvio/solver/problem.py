"""A dense least-squares problem: residual blocks over a parameter pytree.

``DenseProblem`` turns a user's ``residual_fn(x, *args)`` (with optional analytic
Jacobian, per-leaf manifolds, square-root information and a robust kernel) into the
small protocol every solver loop uses:

* ``cost(x, data)``                 ``F(x) = ½ Σ_k ρ(‖L_k r_k(x)‖²)``
* ``linearize(x, data)``            ``(system, F(x))`` with ``system`` a
  :class:`~jaxvio.solver.linear.QRSystem` (``J̃ = QR``) or a
  :class:`~jaxvio.solver.linear.DenseSystem` (Triggs-corrected ``H``, ``b``),
  as ``linear_solver`` says
* ``exact_system(x, data)``         the same with the exact Hessian of ``F`` (Newton)
* ``retract(x, δ)``                 ``x ⊞ δ`` leaf by leaf
* ``norm(x)``                       ``‖x‖`` for the step test

Structured problems (sliding window, bundle adjustment) implement the same
protocol with a Schur-complement system instead of a dense one.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from . import robust as _robust
from ..lie.manifold import EUCLIDEAN, Manifold
from . import assembly as _assembly
from .linear import DenseSystem

LINEAR_SOLVERS = ("auto", "qr", "cholesky")


def tree_norm(x) -> jnp.ndarray:
    return jnp.sqrt(sum(jnp.sum(jnp.square(leaf)) for leaf in jax.tree_util.tree_leaves(x)))


@dataclasses.dataclass(frozen=True)
class DenseProblem:
    residual_fn: Callable
    jac: Callable | None
    manifolds: tuple  # one Manifold per leaf of x
    dims: tuple  # tangent dim per leaf
    kernel: object
    robust_mode: str
    linear_solver: str  # "qr" or "cholesky" (resolved by make_problem)

    # ---- tangent space -------------------------------------------------------
    @property
    def tangent_dim(self) -> int:
        return int(sum(self.dims))

    def retract(self, x, dx):
        leaves, tree = jax.tree_util.tree_flatten(x)
        out, off = [], 0
        for leaf, m, d in zip(leaves, self.manifolds, self.dims):
            out.append(m.retract(leaf, dx[off : off + d]))
            off += d
        return jax.tree_util.tree_unflatten(tree, out)

    norm = staticmethod(tree_norm)

    # ---- residuals -----------------------------------------------------------
    def blocks(self, x, data):
        """Whitened residual blocks ``f_k = L_k r_k`` as an array ``(K, d)``."""
        args, sqrt_info = data
        r = jnp.asarray(self.residual_fn(x, *args))
        r = r.reshape(r.shape[0], -1) if r.ndim >= 1 else r.reshape(1, 1)
        if sqrt_info is not None:
            r = jnp.einsum("ij,kj->ki", sqrt_info, r) if sqrt_info.ndim == 2 else jnp.einsum("kij,kj->ki", sqrt_info, r)
        return r

    def cost(self, x, data):
        f = self.blocks(x, data)
        rho = jax.vmap(lambda fk: self.kernel(jnp.dot(fk, fk))[0])(f)
        return 0.5 * jnp.sum(rho)

    def jacobian(self, x, data):
        """Whitened Jacobian blocks ``(K, d, n)`` in the tangent space."""
        args, sqrt_info = data
        n = self.tangent_dim
        if self.jac is not None:
            J = jnp.asarray(self.jac(x, *args))
        else:
            J = jax.jacfwd(lambda d: jnp.asarray(self.residual_fn(self.retract(x, d), *args)))(
                jnp.zeros(n, dtype=jnp.float64)
            )
        J = J.reshape(J.shape[0], -1, n)
        if sqrt_info is not None:
            J = jnp.einsum("ij,kjn->kin", sqrt_info, J) if sqrt_info.ndim == 2 else jnp.einsum("kij,kjn->kin", sqrt_info, J)
        return J

    def linearize(self, x, data):
        """The whitened blocks and Jacobians through the assembly engine's dense output
        (:func:`jaxvio.solver.assembly.dense_system`: the same robust weighting as the
        window and BAL)."""
        return _assembly.dense_system(self.kernel, self.robust_mode, self.blocks(x, data), self.jacobian(x, data),
                                      self.linear_solver)

    def exact_system(self, x, data):
        """Exact gradient and Hessian of ``F`` in the tangent space (for Newton)."""
        n = self.tangent_dim
        F = lambda d: self.cost(self.retract(x, d), data)  # noqa: E731
        d0 = jnp.zeros(n, dtype=jnp.float64)
        return DenseSystem(jax.hessian(F)(d0), -jax.grad(F)(d0)), F(d0)


def resolve_linear_solver(linear_solver: str, kernel, robust_mode: str) -> str:
    """``"auto"`` → ``"qr"`` where the weighted system has a square-root form, else ``"cholesky"``.

    QR needs residual blocks ``(J̃, f̃)`` with ``J̃ᵀJ̃ = H`` and ``J̃ᵀf̃ = −b``: plain
    least squares, or any kernel with first-order weighting.  A down-weighting kernel
    with the Triggs correction has none (its clipped weight can keep a gradient with
    no curvature), so it is solved from the normal equations by Cholesky.
    """
    if linear_solver not in LINEAR_SOLVERS:
        raise ValueError(f"linear_solver must be one of {LINEAR_SOLVERS}, got {linear_solver!r}")
    sqrt_form = isinstance(kernel, _robust.L2) or robust_mode == _robust.FIRST_ORDER
    if linear_solver == "auto":
        return "qr" if sqrt_form else "cholesky"
    if linear_solver == "qr" and not sqrt_form:
        raise ValueError(
            "linear_solver='qr' needs a square-root form of the weighted system, which a robust kernel with "
            "robust_mode='triggs' does not have; use linear_solver='cholesky' (or 'auto'), or robust_mode='first_order'"
        )
    return linear_solver


def make_problem(residual_fn, x0, *, jac=None, manifolds=None, kernel=None, robust_mode="triggs",
                 linear_solver="auto") -> DenseProblem:
    leaves = jax.tree_util.tree_leaves(x0)
    if manifolds is None:
        manifolds = [EUCLIDEAN] * len(leaves)
    elif isinstance(manifolds, Manifold):
        manifolds = [manifolds] * len(leaves)
    manifolds = tuple(manifolds)
    if len(manifolds) != len(leaves):
        raise ValueError(
            f"manifolds: got {len(manifolds)} entries but x0 has {len(leaves)} leaves; "
            "pass one Manifold per leaf (in jax.tree_util.tree_leaves order) or a single Manifold"
        )
    dims = []
    for i, (leaf, m) in enumerate(zip(leaves, manifolds)):
        if not isinstance(m, Manifold):
            raise TypeError(f"manifolds[{i}] must be a jaxvio.lie.manifold.Manifold, got {type(m).__name__}")
        if m.ambient is not None and jnp.size(leaf) != m.ambient:
            raise ValueError(
                f"x0 leaf {i} has {jnp.size(leaf)} entries but manifold {m.name!r} expects {m.ambient}"
            )
        dims.append(m.tangent_dim(leaf))
    if robust_mode not in _robust.MODES:
        raise ValueError(f"robust_mode must be one of {_robust.MODES}, got {robust_mode!r}")
    kernel = _robust.get(kernel)
    linear_solver = resolve_linear_solver(linear_solver, kernel, robust_mode)
    return DenseProblem(residual_fn, jac, manifolds, tuple(dims), kernel, robust_mode, linear_solver)
