"""Options and the stopping tests of the solver loop (Madsen-Nielsen)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .result import Status


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Numeric options; traced, so changing them does not recompile.

    * ``gtol``  (ε₁): stop when ``‖g‖∞ ≤ gtol``
    * ``xtol``  (ε₂): stop when ``‖δ‖ ≤ xtol (‖x‖ + xtol)``
    * ``cost_tol`` (ε₃): stop when ``‖f‖ ≤ cost_tol``, i.e. ``F ≤ ½ cost_tol²``
    * ``ftol``  (ε₄): stop when an accepted step lowers ``F`` by less than ``ftol·F``
    * ``tau``: ``μ₀ = τ · max diag(JᵀJ)`` (LM); ``radius0``: initial trust radius (dogleg)
    * ``mu_max``: damping above this stops the loop (``DAMPING_LIMIT``)
    """

    gtol: jnp.ndarray
    xtol: jnp.ndarray
    ftol: jnp.ndarray
    cost_tol: jnp.ndarray
    tau: jnp.ndarray
    radius0: jnp.ndarray
    mu_max: jnp.ndarray


def all_finite(tree) -> jnp.ndarray:
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return jnp.asarray(True)
    return jnp.all(jnp.array([jnp.all(jnp.isfinite(l)) for l in leaves]))


def system_finite(system) -> jnp.ndarray:
    """Whether a linearization can be used: ``system.finite()`` where the system defines
    it (a cheaper test, e.g. of a Gram matrix's diagonal), else every leaf is finite."""
    finite = getattr(system, "finite", None)
    return finite() if finite is not None else all_finite(system)


def tree_select(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


def initial_status(grad_inf, cost, tol: Tolerances, finite=True):
    """Status before the first iteration.

    ``finite`` is false when the linearization at ``x0`` (``H``, ``b``) is not finite,
    e.g. a residual that is finite at ``x0`` but has an infinite derivative there: the
    loop then does not run (``NON_FINITE``, ``x = x0``), since no step can be formed.
    """
    s = jnp.where(
        grad_inf <= tol.gtol,
        Status.CONVERGED_GRADIENT,
        jnp.where(cost <= 0.5 * tol.cost_tol**2, Status.CONVERGED_COST, Status.RUNNING),
    )
    return jnp.where(finite & jnp.isfinite(cost), s, Status.NON_FINITE).astype(jnp.int32)


def after_step_status(*, k, max_iterations, accepted, small_step, grad_inf, cost, old_cost, tol: Tolerances,
                      diverged, predicted=None):
    """Status after iteration ``k`` (0-based); the first test that fires wins.

    The relative-decrease test (ε₄) fires on an accepted step whose actual decrease
    is below ``ftol·F``, and also (as MINPACK does) on any step whose *predicted*
    decrease ``L(0) − L(δ)`` is below ``ftol·F``: the model promises nothing more,
    so further damping changes only shuffle rounding errors.
    """
    rel = (old_cost - cost) / jnp.maximum(old_cost, 1e-300)
    flat = jnp.asarray(False) if predicted is None else (predicted >= 0) & (predicted <= tol.ftol * old_cost)
    s = jnp.int32(Status.RUNNING)
    s = jnp.where(k + 1 >= max_iterations, Status.MAX_ITERATIONS, s)
    s = jnp.where(diverged, Status.DAMPING_LIMIT, s)
    s = jnp.where((accepted & (rel <= tol.ftol)) | flat, Status.CONVERGED_RELATIVE_DECREASE, s)
    s = jnp.where(accepted & (cost <= 0.5 * tol.cost_tol**2), Status.CONVERGED_COST, s)
    s = jnp.where(small_step, Status.CONVERGED_STEP, s)
    s = jnp.where(accepted & (grad_inf <= tol.gtol), Status.CONVERGED_GRADIENT, s)
    return s.astype(jnp.int32)
