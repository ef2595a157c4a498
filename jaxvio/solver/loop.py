"""The one solver loop: a descent proposes a trial point, the loop accepts or rejects it.

Every method of :func:`jaxvio.solver.least_squares` is this loop with another
*descent* (:mod:`.lm`, :mod:`.dogleg`, :mod:`.linesearch`).  One iteration, inside
``lax.while_loop``:

1. ``descent.propose``: a step ``h`` from the current linearization, the trial point
   ``x ⊞ h`` and its cost (seed eq. 4 / 8 for LM, Powell's dogleg, a backtracking line
   search);
2. ``descent.judge``: the gain ratio ``ρ`` (seed eq. 10, ``None`` for a line search)
   and whether the descent wants the trial point;
3. a wanted point is linearized (one linearization per accepted step); it is accepted
   only when that linearization, and what the descent derives from it, is finite;
   rejected, ``x`` *and its linearization* stay;
4. ``descent.update``: the descent's own state (``μ``, ``Δ``) and its say on the
   stopping tests (converged step, divergence, predicted decrease);
5. the stopping tests of :func:`.common.after_step_status` and one row of the
   :class:`.result.Trace`.

``x`` is only ever replaced by a point whose cost and linearization are finite, so
it never holds NaN; a non-finite linearization at ``x0`` stops before the first
iteration (``NON_FINITE``).  An accepted point keeps the cost its trial was judged by,
``F(x ⊞ h)``, not the cost its linearization reports: the two can differ in the last
bits (another order of summation), and the cost of the loop then falls at every
accepted step, as the gain ratio promised.

A descent is a small frozen dataclass (hashable: it is a static argument of ``jit``)
with ``linearization(problem)`` (``problem.linearize``, or Newton's exact system),
``derive(system)`` (what it caches per linearization), ``init(system, tol)`` (its
state at ``x0``), ``propose``, ``judge``, ``update`` (steps 1, 2 and 4) and the
attributes ``initial_solves`` and ``single_evaluation``.

A problem whose steps are nearly always accepted (the sliding window) sets
``linearize_trials = True``; for a descent that evaluates its trial point once
(``descent.single_evaluation``), the loop then linearizes every trial point and takes
its cost from that linearization, so an accepted step costs one evaluation of the
residuals instead of two.  The loop is rotated so that its body holds the one
linearization of the program (of the pending trial, or of ``x0`` in the first pass),
which halves what XLA compiles.  The iterates are the same.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .batching import batch_cond
from .common import Tolerances, after_step_status, all_finite, initial_status, system_finite, tree_select
from .result import Result, Status, Trace


class LoopState(NamedTuple):
    """Where the loop stands after ``k`` iterations."""

    x: Any  # the current point (always finite)
    cost: jnp.ndarray  # F(x)
    system: Any  # the linearization at x (a linear system, see :mod:`.linear`)
    derived: Any  # what the descent derives from that linearization (dogleg's legs), or ()
    descent: Any  # the descent's own state (LM's μ, ν; dogleg's Δ), or ()
    k: jnp.ndarray
    status: jnp.ndarray
    solves: jnp.ndarray  # linear solves so far
    accepted: jnp.ndarray  # accepted steps so far
    g_inf: jnp.ndarray  # ‖b‖∞ at x
    trace: Trace


class Proposal(NamedTuple):
    """A descent's trial: the point, its cost and the step's norm."""

    x_new: Any
    cost: jnp.ndarray  # F(x_new) (a placeholder until the rotated loop linearizes it)
    step_norm: jnp.ndarray
    info: Any  # the descent's own record of the step (read back by its judge and update)


class Verdict(NamedTuple):
    """A descent's say on one iteration, after the accept decision."""

    state: Any  # its next state
    converged_step: jnp.ndarray  # the step test fired on a finite trial
    diverged: jnp.ndarray  # damping ran away (DAMPING_LIMIT)
    predicted: Any  # the model decrease (-1 for a non-finite trial), or None
    failed: Any  # the line search found no decrease (LINE_SEARCH_FAILED), or None
    solves: jnp.ndarray  # linear solves this iteration
    trace_mu: jnp.ndarray  # the trace's ``mu`` column: μ, Δ or α


def start(problem, descent, x, system, cost, tol: Tolerances, max_iterations: int) -> LoopState:
    """The loop state at ``x`` from its linearization."""
    g_inf = jnp.max(jnp.abs(system.b))
    return LoopState(x=x, cost=cost, system=system, derived=descent.derive(system), descent=descent.init(system, tol),
                     k=jnp.int32(0), status=initial_status(g_inf, cost, tol, system_finite(system)),
                     solves=jnp.int32(descent.initial_solves), accepted=jnp.int32(0), g_inf=g_inf,
                     trace=Trace.empty(max_iterations))


def advance(problem, descent, s: LoopState, p: Proposal, relinearize, tol: Tolerances, max_iterations: int):
    """Steps 2-5 for the proposal ``p``; ``relinearize(want) -> (system, cost, derived)``
    is the linearization at the trial point (or the current one when not wanted)."""
    rho, want = descent.judge(problem, s, p, tol)
    new_sys, F_lin, new_derived = relinearize(want)
    accept = want & system_finite(new_sys) & all_finite(new_derived) & jnp.isfinite(F_lin)
    if rho is not None:
        rho = jnp.where(want & ~accept, -jnp.inf, rho)
    x = tree_select(accept, p.x_new, s.x)
    system = tree_select(accept, new_sys, s.system)
    derived = tree_select(accept, new_derived, s.derived)
    cost = jnp.where(accept, p.cost, s.cost)  # the cost the step was judged by (see the module doc)
    v = descent.update(problem, s, p, rho, want, accept, x, tol)
    g_inf = jnp.max(jnp.abs(system.b))
    status = after_step_status(k=s.k, max_iterations=max_iterations, accepted=accept, small_step=v.converged_step,
                               grad_inf=g_inf, cost=cost, old_cost=s.cost, tol=tol, diverged=v.diverged,
                               predicted=v.predicted)
    if v.failed is not None:
        status = jnp.where(v.failed & (status == Status.RUNNING), Status.LINE_SEARCH_FAILED, status)
    solves = s.solves + v.solves
    trace = s.trace.record(s.k, cost=cost, mu=v.trace_mu, rho=jnp.nan if rho is None else rho, accepted=accept,
                           grad_inf=g_inf, step_norm=p.step_norm, linear_solves=solves)
    return LoopState(x=x, cost=cost, system=system, derived=derived, descent=v.state, k=s.k + 1,
                     status=status.astype(jnp.int32), solves=solves, accepted=s.accepted + accept.astype(jnp.int32),
                     g_inf=g_inf, trace=trace)


def _result(s: LoopState, initial_cost, keep_system: bool) -> Result:
    return Result(x=s.x, cost=s.cost, initial_cost=initial_cost, iterations=s.k, accepted_steps=s.accepted,
                  linear_solves=s.solves, grad_inf=s.g_inf, status=s.status, trace=s.trace,
                  system=s.system if keep_system else None)


def _running(s: LoopState):
    return s.status == Status.RUNNING


def solve(problem, x0, data, tol: Tolerances, *, descent, max_iterations: int, keep_system: bool = False) -> Result:
    """Minimize ``problem``'s cost from ``x0`` with ``descent`` (un-jitted: usable inside
    ``jit`` and ``vmap``).  Returns a :class:`.result.Result`, with the linearization at its
    ``x`` in ``system`` when ``keep_system`` (e.g. for a covariance at the solution)."""
    # one jitted linearization for every call below: its jaxpr, traced once for the
    # shapes, is reused in the loop body (the window's takes ~0.6 s to trace)
    linearize = jax.jit(descent.linearization(problem))

    def linearize_and_derive(x_new, d):
        system, cost = linearize(x_new, d)
        return system, cost, descent.derive(system)

    if getattr(problem, "linearize_trials", False) and descent.single_evaluation:
        return _solve_linearizing_trials(problem, descent, x0, data, tol, linearize_and_derive, max_iterations,
                                         keep_system)
    system, cost = linearize(x0, data)
    state = start(problem, descent, x0, system, cost, tol, max_iterations)

    def body(s):
        p = descent.propose(problem, s, data, tol)

        def relinearize(want):
            # batch_cond, not lax.cond: under vmap a cond on any(want), not a select that
            # re-linearizes every element at every iteration
            return batch_cond(want, lambda xn, d, kept: linearize_and_derive(xn, d), lambda xn, d, kept: kept,
                              p.x_new, data, (s.system, s.cost, s.derived))

        return advance(problem, descent, s, p, relinearize, tol, max_iterations)

    return _result(jax.lax.while_loop(_running, body, state), cost, keep_system)


def _solve_linearizing_trials(problem, descent, x0, data, tol, linearize_and_derive, max_iterations, keep_system):
    """The same iterations, rotated: the body linearizes the pending trial point (``x0``
    in the first pass), judges it, and proposes the next one without evaluating it."""
    zeros = lambda tree: jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), tree)  # noqa: E731
    system0, cost0 = zeros(jax.eval_shape(lambda x, d: linearize_and_derive(x, d)[:2], x0, data))
    state = start(problem, descent, x0, system0, cost0, tol, max_iterations)
    pending = zeros(jax.eval_shape(lambda s: descent.propose(problem, s, data, tol, evaluate=False), state))
    init = (state, pending._replace(x_new=x0), jnp.asarray(True), cost0)

    def body(c):
        s, p, first, initial_cost = c
        system, cost, derived = linearize_and_derive(p.x_new, data)
        begin = start(problem, descent, p.x_new, system, cost, tol, max_iterations)
        step = advance(problem, descent, s, p._replace(cost=cost), lambda want: (system, cost, derived), tol,
                       max_iterations)
        s = tree_select(first, begin, step)  # both are cheap next to the linearization
        p = descent.propose(problem, s, data, tol, evaluate=False)
        return s, p, jnp.asarray(False), jnp.where(first, cost, initial_cost)

    s, _, _, initial_cost = jax.lax.while_loop(lambda c: c[2] | _running(c[0]), body, init)
    return _result(s, initial_cost, keep_system)
