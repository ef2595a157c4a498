"""Levenberg-Marquardt (Madsen, Nielsen & Tingleff, Algorithm 3.16) under ``jit``.

One iteration, all inside ``lax.while_loop``:

1. solve ``(H + D) δ = b`` with the strategy's damping ``D`` (seed eq. 4 / 8),
2. stop if ``‖δ‖ ≤ ε₂(‖x‖ + ε₂)``,
3. evaluate ``F(x ⊞ δ)`` and the gain ratio ``ρ`` (seed eqs. 10-11);
   a non-finite cost, a failed solve or a non-finite new linearization count as
   ``ρ = −∞`` (rejected like any bad step),
4. accepted: move and re-linearize; rejected: keep ``x`` *and its linearization*,
5. update ``μ`` (strategy) and run the stopping tests.

A problem whose steps are nearly always accepted (the sliding window) sets
``linearize_trials = True``: step 3 then linearizes the trial point at once and takes
its cost from that linearization, so an accepted step costs one evaluation of the
residuals instead of two (a rejected one wastes a linearization).  Under ``vmap`` the
conditional re-linearization runs for every window anyway, so this is never slower
there.  The iterates are the same.

Safety (everything stays inside ``jit``; ``x`` is only ever replaced by a point whose
cost and linearization are finite, so it never holds NaN):

* a non-finite linearization at ``x0`` stops before the first iteration (``NON_FINITE``);
* a *bad trial* (failed Cholesky, non-finite step, cost or new linearization) is a
  rejected step after which ``μ`` at least doubles, whatever the strategy (gavin1's
  cap of 1e7 and gavin2's ``λ + |ΔF|/α`` would otherwise stall or turn NaN); so
  repeated failures end at ``mu_max`` with ``DAMPING_LIMIT``, never in a NaN ``μ``;
* the step test ``‖δ‖ ≤ ε₂(‖x‖ + ε₂)`` and the predicted-decrease test count as
  convergence only for a finite trial: a step that shrank (and a model decrease
  ``≈ ‖b‖²/μ`` that vanished) because every trial was NaN is not a solution;
* ``μ₀ = τ · max diag H`` falls back to ``τ`` when that is not positive (an all-zero
  Gauss-Newton Hessian, e.g. Triggs-clipped outliers), so damping can grow.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .batching import batch_cond
from .common import Tolerances, after_step_status, initial_status, system_finite, to_result, tree_select
from .damping import Strategy
from .result import Result, Status, Trace

ALPHA_MIN = 0.1  # lower bound of Gavin's quadratic line-search factor


def _start(problem, x0, system, cost, tol, strategy, max_iterations):
    """The loop state at ``x0`` from its linearization."""
    g_inf = jnp.max(jnp.abs(system.b))
    mu0 = strategy.initial(tol.tau, system.diag())
    mu0 = jnp.where(mu0 > 0, mu0, tol.tau)
    return dict(
        x=x0, cost=cost, system=system, mu=mu0, nu=jnp.asarray(2.0), k=jnp.int32(0),
        status=initial_status(g_inf, cost, tol, system_finite(system)), solves=jnp.int32(0), accepted=jnp.int32(0),
        g_inf=g_inf, trace=Trace.empty(max_iterations),
    )


def _propose(problem, s, tol, strategy):
    """Steps 1-2: the damped step from ``s`` and its trial point."""
    x, sys = s["x"], s["system"]
    D = strategy.damping(s["mu"], sys.diag())
    dx, ok = sys.solve(D)
    step = jnp.linalg.norm(dx)
    small = step <= tol.xtol * (problem.norm(x) + tol.xtol)
    return dict(D=D, dx=dx, ok=ok, step=step, small=small, x_new=problem.retract(x, dx))


def _decide(s, t, F_new, relinearize, tol, strategy, max_iterations, alpha=None):
    """Steps 3-5 for the trial ``t`` of :func:`_propose` with cost ``F_new``:
    ``relinearize(want) -> (system, cost)`` gives the linearization at the trial point."""
    F, sys = s["cost"], s["system"]
    dx, D, step = t["dx"], t["D"], t["step"]
    alpha = jnp.asarray(1.0) if alpha is None else alpha
    pred = 0.5 * jnp.dot(dx, D * dx + sys.b)  # seed eq. 11
    finite = t["ok"] & jnp.isfinite(F_new)  # the trial point exists
    small = t["small"] & finite
    rho = jnp.where(finite & (pred > 0), (F - F_new) / pred, -jnp.inf)
    want = (rho > strategy.threshold) & ~small
    new_sys, F_lin = relinearize(want)
    accept = want & system_finite(new_sys) & jnp.isfinite(F_lin)
    rho = jnp.where(want & ~accept, -jnp.inf, rho)
    x = tree_select(accept, t["x_new"], s["x"])
    sys = tree_select(accept, new_sys, sys)
    F_next = jnp.where(accept, F_lin, F)
    mu, nu = strategy.update(s["mu"], s["nu"], rho, accept, alpha, jnp.where(finite, F_new - F, 0.0))
    bad = ~finite | (want & ~accept)  # failed solve, NaN/Inf trial or new linearization
    mu = jnp.where(bad, jnp.maximum(mu, 2.0 * s["mu"]), mu)
    g_inf = jnp.max(jnp.abs(sys.b))
    status = after_step_status(
        k=s["k"], max_iterations=max_iterations, accepted=accept, small_step=small, grad_inf=g_inf,
        cost=F_next, old_cost=F, tol=tol, diverged=~jnp.isfinite(mu) | (mu > tol.mu_max),
        predicted=jnp.where(finite, pred, -1.0),  # a NaN trial says nothing about the model
    )
    solves = s["solves"] + 1
    trace = s["trace"].record(
        s["k"], cost=F_next, mu=s["mu"], rho=rho, accepted=accept, grad_inf=g_inf, step_norm=step,
        linear_solves=solves,
    )
    return dict(x=x, cost=F_next, system=sys, mu=mu, nu=nu, k=s["k"] + 1, status=status, solves=solves,
                accepted=s["accepted"] + accept.astype(jnp.int32), g_inf=g_inf, trace=trace)


def solve(problem, x0, data, tol: Tolerances, *, strategy: Strategy, max_iterations: int) -> Result:
    if getattr(problem, "linearize_trials", False) and not strategy.quadratic_line_search:
        return _solve_linearizing_trials(problem, x0, data, tol, strategy=strategy, max_iterations=max_iterations)
    linearize = jax.jit(problem.linearize)  # traced once for both calls (see below)
    system, cost = linearize(x0, data)
    state = _start(problem, x0, system, cost, tol, strategy, max_iterations)

    def body(s):
        t = _propose(problem, s, tol, strategy)
        F_new = problem.cost(t["x_new"], data)
        alpha = None
        if strategy.quadratic_line_search:
            # Gavin type 2: one quadratic line search along δ, then evaluate at αδ.
            F, sys, dx = s["cost"], s["system"], t["dx"]
            bh = jnp.dot(sys.b, dx)
            den = (F_new - F) + 2.0 * bh
            alpha = jnp.where(jnp.isfinite(den) & (den > 0) & (bh > 0), bh / den, 1.0)
            # Safeguard (not in Gavin): a wild overshoot gives α → 0, a null step and
            # no change of λ, so the loop would stall; keep α ≥ 0.1.
            alpha = jnp.maximum(alpha, ALPHA_MIN)
            dx = alpha * dx
            t = dict(t, dx=dx, x_new=problem.retract(s["x"], dx), step=jnp.linalg.norm(dx))
            F_new = problem.cost(t["x_new"], data)

        def relinearize(want):
            # batch_cond, not lax.cond: under vmap a cond on any(want), not a select that
            # re-linearizes every element at every iteration
            return batch_cond(want, lambda xn, d, s_, F_: linearize(xn, d),
                              lambda xn, d, s_, F_: (s_, F_), t["x_new"], data, s["system"], s["cost"])

        return _decide(s, t, F_new, relinearize, tol, strategy, max_iterations, alpha)

    s = jax.lax.while_loop(lambda s: s["status"] == Status.RUNNING, body, state)
    return to_result(s, cost)


def _solve_linearizing_trials(problem, x0, data, tol, *, strategy, max_iterations):
    """The same iterations, for a problem that linearizes every trial point: the loop is
    rotated so that its body holds the one linearization of the program (of the pending
    trial point, or of ``x0`` in the first pass), which halves what XLA compiles."""
    # one jitted linearization for both traces below: its jaxpr, traced for the shapes,
    # is reused in the loop body (the window's linearization takes ~0.6 s to trace)
    linearize = jax.jit(problem.linearize)
    zeros = jax.eval_shape(linearize, x0, data)
    system0, cost0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), zeros)
    state = _start(problem, x0, system0, cost0, tol, strategy, max_iterations)
    n = jax.tree_util.tree_leaves(state["system"].b)[0].shape[0]
    pending = dict(D=jnp.zeros(n), dx=jnp.zeros(n), ok=jnp.asarray(True), step=jnp.asarray(0.0),
                   small=jnp.asarray(False), x_new=x0)
    init = dict(s=state, t=pending, first=jnp.asarray(True), initial_cost=cost0)

    def body(c):
        s, t = c["s"], c["t"]
        lin, F_lin = linearize(t["x_new"], data)
        begin = _start(problem, t["x_new"], lin, F_lin, tol, strategy, max_iterations)
        step = _decide(s, t, F_lin, lambda want: (lin, F_lin), tol, strategy, max_iterations)
        s = tree_select(c["first"], begin, step)  # both are cheap next to the linearization
        t = _propose(problem, s, tol, strategy)
        return dict(s=s, t=t, first=jnp.asarray(False), initial_cost=jnp.where(c["first"], F_lin, c["initial_cost"]))

    c = jax.lax.while_loop(lambda c: c["first"] | (c["s"]["status"] == Status.RUNNING), body, init)
    return to_result(c["s"], c["initial_cost"])
