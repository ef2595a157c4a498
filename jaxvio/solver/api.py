"""``least_squares``: the one entry point to every solver in jaxvio.

Validation happens here, at the Python boundary (shapes, dtypes, finiteness of
the start); everything after it runs in one jitted ``lax.while_loop``.  The jitted
program is cached on the residual function, the method and ``max_iterations``:
calling again with new data of the same shapes (through ``args``) or new
tolerances does not recompile.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import damping as _damping
from . import dogleg as _dogleg
from . import linesearch as _linesearch
from . import lm as _lm
from .common import Tolerances
from .problem import DenseProblem, make_problem
from .result import Result

METHODS = ("lm", "dogleg", "gauss_newton", "newton", "steepest_descent")
_ALIASES = {"gn": "gauss_newton", "sd": "steepest_descent", "levenberg_marquardt": "lm"}


def run(problem, x0, data, tol: Tolerances, *, method: str, strategy: str, max_iterations: int) -> Result:
    """The un-jitted solver core: usable inside ``jit`` and ``vmap`` by other modules."""
    if method == "lm":
        return _lm.solve(problem, x0, data, tol, strategy=_damping.get(strategy), max_iterations=max_iterations)
    if method == "dogleg":
        return _dogleg.solve(problem, x0, data, tol, max_iterations=max_iterations)
    return _linesearch.solve(problem, x0, data, tol, method=method, max_iterations=max_iterations)


_run_jit = jax.jit(run, static_argnames=("problem", "method", "strategy", "max_iterations"))


@partial(jax.jit, static_argnums=0)
def _probe(problem: DenseProblem, x, data):
    return problem.cost(x, data)


def _as_float_tree(tree, name):
    def conv(leaf):
        a = np.asarray(leaf)
        if a.dtype == object or not np.issubdtype(a.dtype, np.number):
            raise TypeError(f"{name} must contain numeric arrays, got a leaf of dtype {a.dtype}")
        if np.issubdtype(a.dtype, np.floating) and a.dtype != np.float64:
            raise TypeError(
                f"{name} has a {a.dtype} leaf; jaxvio estimates in float64 — pass float64 arrays "
                "(e.g. np.asarray(x, dtype=np.float64))"
            )
        a = a.astype(np.float64) if not np.issubdtype(a.dtype, np.floating) else a
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains non-finite values (NaN or inf)")
        return jnp.array(a)  # a copy: the caller's array is never touched

    return jax.tree_util.tree_map(conv, tree)


def least_squares(
    residual_fn,
    x0,
    *,
    args=(),
    method: str = "lm",
    strategy: str = "nielsen",
    jac=None,
    manifolds=None,
    loss=None,
    sqrt_info=None,
    robust_mode: str = "triggs",
    max_iterations: int = 100,
    gtol: float = 1e-10,
    xtol: float = 1e-10,
    ftol: float = 1e-10,
    cost_tol: float = 0.0,
    tau: float | None = None,
    radius0: float = 1.0,
    mu_max: float = 1e32,
) -> Result:
    """Minimize ``F(x) = ½ Σ_k ρ(‖L_k r_k(x)‖²)`` in the spirit of ``scipy.optimize.least_squares``.

    Args:
      residual_fn: ``residual_fn(x, *args)`` → residuals, shape ``(m,)`` (each entry
        its own block) or ``(K, d)`` (``K`` blocks of dimension ``d``; the robust
        kernel acts on each block's squared norm).
      x0: starting point, an array or a pytree of arrays (float64).
      args: extra arguments (data) passed to ``residual_fn`` and ``jac``; traced,
        so new data of the same shapes reuses the compiled solver.
      method: ``"lm"`` (default), ``"dogleg"``, ``"gauss_newton"`` (``"gn"``),
        ``"newton"``, ``"steepest_descent"`` (``"sd"``).
      strategy: LM damping update (``method="lm"`` only): ``"nielsen"`` (seed eq. 13),
        ``"marquardt"`` (eq. 12), ``"gavin1"``, ``"gavin2"``, ``"gavin3"``; see
        :mod:`jaxvio.solver.damping`.
      jac: optional ``jac(x, *args)`` → Jacobian in the tangent space, shape
        ``(m, n)`` or ``(K, d, n)``; default ``jax.jacfwd`` through the retraction.
      manifolds: one :class:`jaxvio.manifold.Manifold` per leaf of ``x0`` (or one
        for all); default Euclidean.
      loss: robust kernel (an instance from :mod:`jaxvio.robust`, or its name).
      sqrt_info: square-root information ``L`` (``LᵀL = Σ⁻¹``), ``(d, d)`` for all
        blocks or ``(K, d, d)`` per block.
      robust_mode: ``"triggs"`` (W = ρ'I + 2ρ''ffᵀ, safeguarded) or ``"first_order"``.
      max_iterations: ``k_max``; also the length of the trace arrays.
      gtol, xtol, ftol, cost_tol: the stopping tests ε₁, ε₂, ε₄, ε₃ (see
        :class:`jaxvio.solver.common.Tolerances`).
      tau: ``μ₀ = τ · max diag(JᵀJ)``; default per strategy.
      radius0: initial trust radius (dogleg).

    Returns:
      :class:`~jaxvio.solver.result.Result` with ``x``, ``cost``, ``iterations``,
      ``status`` (:class:`~jaxvio.solver.result.Status`), ``message`` and ``trace``.

    Raises:
      ValueError / TypeError naming the argument for bad input, and ValueError
      when the residual is non-finite at ``x0``.
    """
    if not callable(residual_fn):
        raise TypeError("residual_fn must be callable as residual_fn(x, *args)")
    method = _ALIASES.get(method, method)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _damping.get(strategy)
    if not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise ValueError(f"max_iterations must be a positive int, got {max_iterations!r}")
    for name, v in dict(gtol=gtol, xtol=xtol, ftol=ftol, cost_tol=cost_tol, radius0=radius0, mu_max=mu_max).items():
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if tau is None:
        tau = _damping.get(strategy).default_tau
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau must be a finite number > 0, got {tau!r}")
    if not isinstance(args, tuple):
        raise TypeError("args must be a tuple of extra arguments for residual_fn")

    x0 = _as_float_tree(x0, "x0")
    args = _as_float_tree(args, "args") if args else ()
    problem = make_problem(residual_fn, x0, jac=jac, manifolds=manifolds, kernel=loss, robust_mode=robust_mode)

    # Shapes, checked without running anything.
    try:
        r_shape = jax.eval_shape(residual_fn, x0, *args).shape
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"residual_fn(x0, *args) failed: {e}") from e
    if len(r_shape) not in (1, 2) or r_shape[0] == 0:
        raise ValueError(f"residual_fn must return shape (m,) or (K, d) with m, K > 0; got {r_shape}")
    K = r_shape[0]
    d = r_shape[1] if len(r_shape) == 2 else 1
    n = problem.tangent_dim
    if jac is not None:
        j_shape = jax.eval_shape(jac, x0, *args).shape
        ok = j_shape in ((K * d, n), (K, d, n)) or (d == 1 and j_shape == (K, n))
        if not ok:
            raise ValueError(f"jac returned shape {j_shape}; expected ({K * d}, {n}) or ({K}, {d}, {n})")
    if sqrt_info is not None:
        sqrt_info = _as_float_tree(sqrt_info, "sqrt_info")
        if sqrt_info.shape not in ((d, d), (K, d, d)):
            raise ValueError(f"sqrt_info has shape {sqrt_info.shape}; expected ({d}, {d}) or ({K}, {d}, {d})")
    data = (args, sqrt_info)

    c0 = float(_probe(problem, x0, data))
    if not np.isfinite(c0):
        raise ValueError(
            f"the residual is not finite at x0 (cost = {c0}); check x0 and the data — "
            "the solver needs a finite starting cost"
        )
    tol = Tolerances(*(jnp.asarray(v, jnp.float64) for v in (gtol, xtol, ftol, cost_tol, tau, radius0, mu_max)))
    return _run_jit(problem, x0, data, tol, method=method, strategy=strategy, max_iterations=int(max_iterations))
