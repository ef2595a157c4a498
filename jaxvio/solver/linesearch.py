"""Line-search methods: steepest descent, Gauss-Newton and Newton.

Each iteration picks a descent direction ``d`` and a step length ``α`` by
backtracking (Armijo: ``F(x ⊞ αd) ≤ F(x) + c₁ α gᵀd``, ``c₁ = 1e-4``, halving
``α`` up to 40 times), the line search of the seed's first section
(``α* = argmin_α F(x + α d)``).

* ``"steepest_descent"``: ``d = −g``, first trial ``α = ‖g‖²/(gᵀ H g)``, the exact
  minimizer of the Gauss-Newton model along ``−g``.
* ``"gauss_newton"``: ``H d = −g`` with ``H = JᵀJ`` (seed eq. 8), ``α = 1`` first.
* ``"newton"``: ``∇²F d = −g`` with the exact Hessian of the cost (seed eq. 3),
  falling back to ``−g`` where ``∇²F`` is not positive definite.

Safety: a non-finite linearization at ``x0`` stops at once (``NON_FINITE``); trial
points with a NaN/Inf cost fail the Armijo test and ``α`` is halved.  A step that is
small only because the halvings ran out (no finite, decreasing point was found) is a
``LINE_SEARCH_FAILED``, not a converged step; the step test ``‖δ‖ ≤ ε₂(‖x‖ + ε₂)``
converges when the full first trial ``α₀ d`` is that small, or an accepted step is.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .common import Tolerances, after_step_status, initial_status, system_finite, to_result, tree_select
from .result import Result, Status, Trace

C1 = 1e-4
MAX_HALVINGS = 40
METHODS = ("steepest_descent", "gauss_newton", "newton")


def solve(problem, x0, data, tol: Tolerances, *, method: str, max_iterations: int) -> Result:
    lin = problem.exact_system if method == "newton" else problem.linearize
    system, cost = lin(x0, data)
    g_inf = jnp.max(jnp.abs(system.b))
    state = dict(x=x0, cost=cost, system=system, k=jnp.int32(0),
                 status=initial_status(g_inf, cost, tol, system_finite(system)),
                 solves=jnp.int32(0), accepted=jnp.int32(0), g_inf=g_inf, trace=Trace.empty(max_iterations))

    def direction(sys):
        b = sys.b
        if method == "steepest_descent":
            gHg = jnp.dot(b, sys.matvec(b))
            a0 = jnp.where(gHg > 0, jnp.dot(b, b) / jnp.where(gHg > 0, gHg, 1.0), 1.0)
            return b, a0, jnp.int32(0)
        d, ok = sys.solve(jnp.zeros_like(b))
        descent = ok & (jnp.dot(d, b) > 0)
        return jnp.where(descent, d, b), jnp.asarray(1.0), jnp.int32(1)

    def body(s):
        x, F, sys = s["x"], s["cost"], s["system"]
        d, a0, nsolve = direction(sys)
        slope = -jnp.dot(sys.b, d)  # gᵀd < 0

        def ls_cond(c):
            a, Fa, i = c
            return (i < MAX_HALVINGS) & ~(jnp.isfinite(Fa) & (Fa <= F + C1 * a * slope))

        def ls_body(c):
            a, _, i = c
            a = 0.5 * a
            return a, problem.cost(problem.retract(x, a * d), data), i + 1

        a, Fa, _ = jax.lax.while_loop(ls_cond, ls_body, (a0, problem.cost(problem.retract(x, a0 * d), data), 0))
        found = jnp.isfinite(Fa) & (Fa <= F + C1 * a * slope)
        h = a * d
        step = jnp.linalg.norm(h)
        eps = tol.xtol * (problem.norm(x) + tol.xtol)
        small = (jnp.linalg.norm(a0 * d) <= eps) | (found & (step <= eps))
        x_new = problem.retract(x, h)
        want = found & ~small
        new_sys, F_lin = jax.lax.cond(want, lambda: lin(x_new, data), lambda: (sys, F))
        accept = want & system_finite(new_sys) & jnp.isfinite(F_lin)
        x = tree_select(accept, x_new, x)
        sys = tree_select(accept, new_sys, sys)
        F_next = jnp.where(accept, F_lin, F)
        g_inf = jnp.max(jnp.abs(sys.b))
        status = after_step_status(k=s["k"], max_iterations=max_iterations, accepted=accept, small_step=small,
                                   grad_inf=g_inf, cost=F_next, old_cost=F, tol=tol, diverged=jnp.asarray(False))
        status = jnp.where(~found & ~small & (status == Status.RUNNING), Status.LINE_SEARCH_FAILED, status)
        solves = s["solves"] + nsolve
        trace = s["trace"].record(s["k"], cost=F_next, mu=a, rho=jnp.nan, accepted=accept, grad_inf=g_inf,
                                  step_norm=step, linear_solves=solves)
        return dict(x=x, cost=F_next, system=sys, k=s["k"] + 1, status=status.astype(jnp.int32), solves=solves,
                    accepted=s["accepted"] + accept.astype(jnp.int32), g_inf=g_inf, trace=trace)

    s = jax.lax.while_loop(lambda s: s["status"] == Status.RUNNING, body, state)
    return to_result(s, cost)
