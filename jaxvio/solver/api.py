"""``least_squares``: the one entry point to every solver in jaxvio.

Validation happens here, at the Python boundary (shapes, dtypes, finiteness of
the start, unit quaternions of ``SO3``/``POSE`` leaves; see ``docs/validation.md``);
everything after it runs in one jitted ``lax.while_loop``.  Real inputs of any
precision are widened to float64 (a copy); with JAX's 64-bit mode off it refuses
to run.  The jitted program is cached on the residual function, the method and
``max_iterations``: calling again with new data of the same shapes (through
``args``) or new tolerances does not recompile.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import damping as _damping
from . import loop as _loop
from .dogleg import Dogleg
from .linesearch import LineSearch
from .lm import LevenbergMarquardt
from .. import validate as _validate
from ..lie.manifold import POSE, SO3
from .common import Tolerances
from .problem import DenseProblem, make_problem
from .result import Result

METHODS = ("lm", "dogleg", "gauss_newton", "newton", "steepest_descent")
_ALIASES = {"gn": "gauss_newton", "sd": "steepest_descent", "levenberg_marquardt": "lm"}

# Default iteration budget: MINPACK's lmder allows 100·(n+1) residual evaluations,
# and one iteration here costs one trial evaluation; capped so that the trace arrays
# of a large dense problem stay small.
ITERATIONS_PER_UNKNOWN = 100
MAX_DEFAULT_ITERATIONS = 10_000


def default_max_iterations(n: int) -> int:
    """``min(100·(n + 1), 10 000)`` for ``n`` unknowns (tangent dimension)."""
    return min(ITERATIONS_PER_UNKNOWN * (n + 1), MAX_DEFAULT_ITERATIONS)


def descent(method: str, strategy="nielsen"):
    """The descent of :mod:`.loop` for a method name (and LM damping strategy)."""
    if method == "lm":
        return LevenbergMarquardt(_damping.get(strategy))
    if method == "dogleg":
        return Dogleg()
    return LineSearch(method)


def run(problem, x0, data, tol: Tolerances, *, method: str, strategy="nielsen", max_iterations: int) -> Result:
    """The un-jitted solver core: usable inside ``jit`` and ``vmap`` by other modules."""
    return _loop.solve(problem, x0, data, tol, descent=descent(method, strategy), max_iterations=max_iterations)


_run_jit = jax.jit(run, static_argnames=("problem", "method", "strategy", "max_iterations"))


@partial(jax.jit, static_argnums=0)
def _probe(problem: DenseProblem, x, data):
    return problem.cost(x, data)


def _as_float_tree(tree, name):
    """A copy of ``tree`` with every leaf a float64 array (float32, integers widened exactly)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    out = [_validate.as_float64_array(leaf, name if len(leaves) == 1 else f"{name} leaf {i}")
           for i, leaf in enumerate(leaves)]
    return jax.tree_util.tree_unflatten(treedef, out)


def _unit_rotations(x0, manifolds):
    """Normalize the quaternion of every ``SO3`` / ``POSE`` leaf (warn when off, error when far)."""
    leaves, treedef = jax.tree_util.tree_flatten(x0)
    for i, (leaf, m) in enumerate(zip(leaves, manifolds)):
        where = "x0" if len(leaves) == 1 else f"x0 leaf {i}"
        if m == SO3:
            leaves[i] = _validate.unit_quaternions(leaf, where, stacklevel=4)
        elif m == POSE:
            leaf = leaf.copy()
            leaf[3:7] = _validate.unit_quaternions(leaf[3:7], f"{where} (pose [p, q]) quaternion", stacklevel=4)
            leaves[i] = leaf
    return jax.tree_util.tree_unflatten(treedef, leaves)


def least_squares(
    residual_fn,
    x0,
    *,
    args=(),
    method: str = "lm",
    strategy: "str | _damping.Strategy" = "nielsen",
    jac=None,
    manifolds=None,
    loss=None,
    sqrt_info=None,
    robust_mode: str = "triggs",
    linear_solver: str = "auto",
    max_iterations: int | None = None,
    gtol: float = 0.0,
    xtol: float = 1e-14,
    ftol: float = 1e-14,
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
      x0: starting point, an array or a pytree of arrays (real; float32 and integers
        are widened to float64).  A leaf on the ``SO3`` / ``POSE`` manifold must hold a
        unit quaternion: within 1e-6 of unit norm it is normalized silently, within
        1e-2 with a :class:`~jaxvio.validate.QuaternionNormWarning`, else ``ValueError``.
      args: extra arguments (data) passed to ``residual_fn`` and ``jac``; traced,
        so new data of the same shapes reuses the compiled solver.
      method: ``"lm"`` (default), ``"dogleg"``, ``"gauss_newton"`` (``"gn"``),
        ``"newton"``, ``"steepest_descent"`` (``"sd"``).
      strategy: LM damping update (``method="lm"`` only): ``"nielsen"`` (seed eq. 13),
        ``"marquardt"`` (eq. 12), ``"gavin1"``, ``"gavin2"``, ``"gavin3"``, or a
        :class:`jaxvio.solver.damping.Strategy` of your own; see :mod:`jaxvio.solver.damping`.
      jac: optional ``jac(x, *args)`` → Jacobian in the tangent space, shape
        ``(m, n)`` or ``(K, d, n)``; default ``jax.jacfwd`` through the retraction.
      manifolds: one :class:`jaxvio.lie.manifold.Manifold` per leaf of ``x0`` (or one
        for all); default Euclidean.
      loss: robust kernel (an instance from :mod:`jaxvio.solver.robust`, or its name).
      sqrt_info: square-root information ``L`` (``LᵀL = Σ⁻¹``), ``(d, d)`` for all
        blocks or ``(K, d, d)`` per block.
      robust_mode: ``"triggs"`` (W = ρ'I + 2ρ''ffᵀ, safeguarded) or ``"first_order"``.
      linear_solver: how the damped step ``(JᵀJ + D) δ = −Jᵀf`` is solved.
        ``"qr"``: as the least-squares problem ``min ‖[J; √D] δ + [f; 0]‖`` by QR
        (MINPACK's way; rounding error ∝ cond(J)); ``"cholesky"``: Cholesky of the
        normal equations (∝ cond(J)²).  ``"auto"`` (default): QR, except for a robust
        kernel with ``robust_mode="triggs"``, whose weighted system has no square-root
        form (Cholesky).  Newton's exact Hessian is always solved by Cholesky.
      max_iterations: ``k_max``; also the length of the trace arrays.  Default
        ``min(100·(n+1), 10000)`` for ``n`` unknowns, the budget of MINPACK's lmder.
      gtol, xtol, ftol, cost_tol: the stopping tests ε₁, ε₂, ε₄, ε₃ (see
        :class:`jaxvio.solver.common.Tolerances`).  The defaults (ε₂ = ε₄ = 1e-14)
        stop where float64 stops paying: the step no longer moves ``x`` or the cost
        (actual or predicted) no longer falls by more than rounding.  Looser values
        stop early on badly scaled problems, where a heavily damped step is short
        long before the solution.  ``gtol`` is absolute (‖g‖∞, in the units of the
        cost), so it is off by default: at 1e-10 it stops the small-residual
        Lanczos problems at 6 digits instead of 10.  See ``docs/nist.md`` for the
        defaults measured against MINPACK's.
      tau: ``μ₀ = τ · max diag(JᵀJ)``; default per strategy.
      radius0: initial trust radius (dogleg).

    Returns:
      :class:`~jaxvio.solver.result.Result` with ``x``, ``cost``, ``iterations``,
      ``status`` (:class:`~jaxvio.solver.result.Status`), ``message`` and ``trace``.

    Raises:
      ValueError naming the argument for bad input (TypeError for a wrong kind of
      object: a non-callable ``residual_fn``, ``args`` not a tuple), ValueError when
      the residual is non-finite at ``x0``, RuntimeError with JAX's 64-bit mode off.
    """
    if not callable(residual_fn):
        raise TypeError("residual_fn must be callable as residual_fn(x, *args)")
    method = _ALIASES.get(method, method)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _damping.get(strategy)
    if max_iterations is not None and (
        isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1
    ):
        raise ValueError(f"max_iterations must be a positive int or None, got {max_iterations!r}")
    for name, v in dict(gtol=gtol, xtol=xtol, ftol=ftol, cost_tol=cost_tol, radius0=radius0, mu_max=mu_max).items():
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if tau is None:
        tau = _damping.get(strategy).default_tau
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau must be a finite number > 0, got {tau!r}")
    if not isinstance(args, tuple):
        raise TypeError("args must be a tuple of extra arguments for residual_fn")

    _validate.require_x64("least_squares")
    x0 = _as_float_tree(x0, "x0")
    args = _as_float_tree(args, "args") if args else ()
    problem = make_problem(residual_fn, x0, jac=jac, manifolds=manifolds, kernel=loss, robust_mode=robust_mode,
                           linear_solver=linear_solver)
    x0 = jax.tree_util.tree_map(jnp.asarray, _unit_rotations(x0, problem.manifolds))
    args = jax.tree_util.tree_map(jnp.asarray, args)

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
        sqrt_info = jnp.asarray(_validate.as_float64_array(sqrt_info, "sqrt_info"))
        if sqrt_info.shape not in ((d, d), (K, d, d)):
            raise ValueError(f"sqrt_info has shape {sqrt_info.shape}; expected ({d}, {d}) or ({K}, {d}, {d})")
    data = (args, sqrt_info)

    c0 = float(_probe(problem, x0, data))
    if not np.isfinite(c0):
        raise ValueError(
            f"the residual is not finite at x0 (cost = {c0}); check x0 and the data — "
            "the solver needs a finite starting cost"
        )
    if max_iterations is None:
        max_iterations = default_max_iterations(n)
    tol = Tolerances(*(jnp.asarray(v, jnp.float64) for v in (gtol, xtol, ftol, cost_tol, tau, radius0, mu_max)))
    return _run_jit(problem, x0, data, tol, method=method, strategy=strategy, max_iterations=int(max_iterations))
