"""Line-search descents of :mod:`.loop`: steepest descent, Gauss-Newton and Newton.

Each iteration picks a descent direction ``d`` and a step length ``α`` by
backtracking (Armijo: ``F(x ⊞ αd) ≤ F(x) + c₁ α gᵀd``, ``c₁ = 1e-4``, halving
``α`` up to 40 times), the line search of the seed's first section
(``α* = argmin_α F(x + α d)``).

* ``"steepest_descent"``: ``d = −g``, first trial ``α = ‖g‖²/(gᵀ H g)``, the exact
  minimizer of the Gauss-Newton model along ``−g``.
* ``"gauss_newton"``: ``H d = −g`` with ``H = JᵀJ`` (seed eq. 8), ``α = 1`` first.
* ``"newton"``: ``∇²F d = −g`` with the exact Hessian of the cost (seed eq. 3),
  falling back to ``−g`` where ``∇²F`` is not positive definite.

Safety: trial points with a NaN/Inf cost fail the Armijo test and ``α`` is halved.  A
step that is small only because the halvings ran out (no finite, decreasing point was
found) is a ``LINE_SEARCH_FAILED``, not a converged step; the step test
``‖δ‖ ≤ ε₂(‖x‖ + ε₂)`` converges when the full first trial ``α₀ d`` is that small, or
an accepted step is.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import loop
from .common import Tolerances

C1 = 1e-4
MAX_HALVINGS = 40
METHODS = ("steepest_descent", "gauss_newton", "newton")


class Search(NamedTuple):
    alpha: jnp.ndarray  # the step length found
    found: jnp.ndarray  # it satisfies Armijo's test at a finite cost
    small: jnp.ndarray  # the step test fired
    solves: jnp.ndarray  # linear solves for the direction (0 or 1)


@dataclasses.dataclass(frozen=True)
class LineSearch:
    """A direction (``method``) and Armijo backtracking along it."""

    method: str
    initial_solves = 0
    single_evaluation = False  # the search evaluates several trial points

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"line-search method must be one of {METHODS}, got {self.method!r}")

    def linearization(self, problem):
        return problem.exact_system if self.method == "newton" else problem.linearize

    def derive(self, system):
        return ()

    def init(self, system, tol: Tolerances):
        return ()

    def direction(self, system):
        """``(d, α₀, linear solves)``."""
        b = system.b
        if self.method == "steepest_descent":
            gHg = jnp.dot(b, system.matvec(b))
            a0 = jnp.where(gHg > 0, jnp.dot(b, b) / jnp.where(gHg > 0, gHg, 1.0), 1.0)
            return b, a0, jnp.int32(0)
        d, ok = system.solve(jnp.zeros_like(b))
        descent = ok & (jnp.dot(d, b) > 0)
        return jnp.where(descent, d, b), jnp.asarray(1.0), jnp.int32(1)

    def propose(self, problem, s: loop.LoopState, data, tol: Tolerances, evaluate: bool = True) -> loop.Proposal:
        x, F = s.x, s.cost
        d, a0, nsolve = self.direction(s.system)
        slope = -jnp.dot(s.system.b, d)  # gᵀd < 0

        def armijo(a, Fa):
            return jnp.isfinite(Fa) & (Fa <= F + C1 * a * slope)

        def halve(c):
            a, _, i = c
            a = 0.5 * a
            return a, problem.cost(problem.retract(x, a * d), data), i + 1

        a, Fa, _ = jax.lax.while_loop(lambda c: (c[2] < MAX_HALVINGS) & ~armijo(c[0], c[1]), halve,
                                      (a0, problem.cost(problem.retract(x, a0 * d), data), 0))
        found = armijo(a, Fa)
        h = a * d
        step = jnp.linalg.norm(h)
        eps = tol.xtol * (problem.norm(x) + tol.xtol)
        small = (jnp.linalg.norm(a0 * d) <= eps) | (found & (step <= eps))
        return loop.Proposal(x_new=problem.retract(x, h), cost=Fa, step_norm=step,
                             info=Search(alpha=a, found=found, small=small, solves=nsolve))

    def judge(self, problem, s, p, tol):
        return None, p.info.found & ~p.info.small

    def update(self, problem, s, p, rho, want, accept, x, tol) -> loop.Verdict:
        t = p.info
        return loop.Verdict(state=(), converged_step=t.small, diverged=jnp.asarray(False), predicted=None,
                            failed=~t.found & ~t.small, solves=t.solves, trace_mu=t.alpha)
