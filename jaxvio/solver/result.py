"""Termination reasons, the per-iteration trace, and the result of a solve."""

from __future__ import annotations

import dataclasses
import enum

import jax
import jax.numpy as jnp
import numpy as np


class Status(enum.IntEnum):
    """Why the loop stopped.  ``CONVERGED_*`` are successes."""

    RUNNING = 0
    CONVERGED_GRADIENT = 1  # ‖g‖∞ ≤ gtol
    CONVERGED_STEP = 2  # ‖δ‖ ≤ xtol (‖x‖ + xtol)
    CONVERGED_COST = 3  # cost ≤ ½ cost_tol²  (‖f‖ ≤ cost_tol)
    CONVERGED_RELATIVE_DECREASE = 4  # (F − F_new)/F ≤ ftol on an accepted step
    MAX_ITERATIONS = 5  # k = max_iterations
    DAMPING_LIMIT = 6  # μ (or 1/Δ) ran away: no step decreases the cost
    LINE_SEARCH_FAILED = 7  # no acceptable step length along a descent direction
    NON_FINITE = 8  # the linearization itself became non-finite

    @property
    def converged(self) -> bool:
        return self in (
            Status.CONVERGED_GRADIENT,
            Status.CONVERGED_STEP,
            Status.CONVERGED_COST,
            Status.CONVERGED_RELATIVE_DECREASE,
        )


MESSAGES = {
    Status.RUNNING: "running",
    Status.CONVERGED_GRADIENT: "converged: gradient norm below gtol",
    Status.CONVERGED_STEP: "converged: step below xtol",
    Status.CONVERGED_COST: "converged: cost below cost_tol",
    Status.CONVERGED_RELATIVE_DECREASE: "converged: relative cost decrease below ftol",
    Status.MAX_ITERATIONS: "stopped: max_iterations reached",
    Status.DAMPING_LIMIT: "stopped: damping limit reached (no step reduces the cost)",
    Status.LINE_SEARCH_FAILED: "stopped: line search found no decrease",
    Status.NON_FINITE: "stopped: non-finite linearization",
}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trace:
    """Per-iteration record in fixed-size arrays of length ``max_iterations``.

    Entry ``k`` describes iteration ``k`` (one trial step, one linear solve for the
    damped methods); entries at ``k ≥ iterations`` are padding (``valid`` false).
    ``cost`` and ``grad_inf`` are the values *after* the iteration.
    """

    cost: jnp.ndarray
    mu: jnp.ndarray  # damping (LM), trust radius Δ (dogleg), step length α (line search)
    rho: jnp.ndarray  # gain ratio (NaN where it is not defined)
    accepted: jnp.ndarray
    grad_inf: jnp.ndarray
    step_norm: jnp.ndarray
    linear_solves: jnp.ndarray  # cumulative
    valid: jnp.ndarray

    @staticmethod
    def empty(n: int, dtype=jnp.float64) -> "Trace":
        z = jnp.zeros(n, dtype)
        return Trace(z, z, jnp.full(n, jnp.nan, dtype), jnp.zeros(n, bool), z, z, jnp.zeros(n, jnp.int32),
                     jnp.zeros(n, bool))

    def record(self, k, *, cost, mu, rho, accepted, grad_inf, step_norm, linear_solves) -> "Trace":
        return Trace(
            self.cost.at[k].set(cost),
            self.mu.at[k].set(mu),
            self.rho.at[k].set(rho),
            self.accepted.at[k].set(accepted),
            self.grad_inf.at[k].set(grad_inf),
            self.step_norm.at[k].set(step_norm),
            self.linear_solves.at[k].set(linear_solves),
            self.valid.at[k].set(True),
        )

    def trimmed(self) -> dict:
        """The valid rows as numpy arrays (host side)."""
        v = np.asarray(self.valid)
        return {f.name: np.asarray(getattr(self, f.name))[v] for f in dataclasses.fields(self) if f.name != "valid"}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Result:
    """Outcome of :func:`jaxvio.solver.least_squares`.

    ``cost`` is ``½ Σ ρ(‖r_i‖²)`` at ``x`` (``½ Σ r²`` without a kernel).  ``system`` is the
    linear system of the last linearization at ``x`` (:mod:`jaxvio.solver.linear`) when the
    loop was run with ``keep_system=True``, else None.
    """

    x: object
    cost: jnp.ndarray
    initial_cost: jnp.ndarray
    iterations: jnp.ndarray
    accepted_steps: jnp.ndarray
    linear_solves: jnp.ndarray
    grad_inf: jnp.ndarray
    status: jnp.ndarray
    trace: Trace
    system: object = None  # the linearization at x, where the solve was asked to keep it (keep_system)

    @property
    def message(self) -> str:
        s = np.asarray(self.status)
        if s.ndim:
            return "; ".join(MESSAGES[Status(int(v))] for v in s.ravel())
        return MESSAGES[Status(int(s))]

    @property
    def converged(self):
        s = np.asarray(self.status)
        return np.isin(s, [1, 2, 3, 4])

    @property
    def success(self):
        return self.converged
