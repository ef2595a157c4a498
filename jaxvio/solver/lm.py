"""Levenberg-Marquardt (Madsen, Nielsen & Tingleff, Algorithm 3.16) as a descent of :mod:`.loop`.

The step solves ``(H + D) δ = b`` with the strategy's damping ``D`` (seed eq. 4 / 8);
the gain ratio is ``ρ = (F(x) − F(x ⊞ δ)) / (L(0) − L(δ))`` with the model decrease
``L(0) − L(δ) = ½ δᵀ(D δ + b)`` (seed eqs. 10-11); the strategy
(:mod:`.damping`) accepts on ``ρ`` above its threshold and updates ``μ``.
The step test ``‖δ‖ ≤ ε₂(‖x‖ + ε₂)`` stops the loop.

Safety:

* a *bad trial* (failed Cholesky, non-finite step, cost or new linearization) is a
  rejected step (``ρ = −∞``) after which ``μ`` at least doubles, whatever the strategy
  (gavin1's cap of 1e7 and gavin2's ``λ + |ΔF|/α`` would otherwise stall or turn NaN);
  so repeated failures end at ``mu_max`` with ``DAMPING_LIMIT``, never in a NaN ``μ``;
* the step test and the predicted-decrease test count as convergence only for a
  finite trial: a step that shrank (and a model decrease ``≈ ‖b‖²/μ`` that vanished)
  because every trial was NaN is not a solution;
* ``μ₀ = τ · max diag H`` falls back to ``τ`` when that is not positive (an all-zero
  Gauss-Newton Hessian, e.g. Triggs-clipped outliers), so damping can grow.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp

from . import loop
from .common import Tolerances
from .damping import Strategy
from .result import Result

ALPHA_MIN = 0.1  # lower bound of Gavin's quadratic line-search factor


class Damping(NamedTuple):
    mu: jnp.ndarray
    nu: jnp.ndarray


class Step(NamedTuple):
    D: jnp.ndarray  # the damping of (H + D) δ = b
    dx: jnp.ndarray  # δ (α δ after Gavin's line search)
    ok: jnp.ndarray  # the linear solve succeeded
    small: jnp.ndarray  # ‖δ‖ ≤ ε₂(‖x‖ + ε₂)
    alpha: jnp.ndarray  # Gavin's line-search factor (1 without it)
    predicted: jnp.ndarray  # the model decrease L(0) − L(δ) = ½ δᵀ(D δ + b) (seed eq. 11)


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt:
    """The damped Gauss-Newton step with a damping :class:`~.damping.Strategy`."""

    strategy: Strategy
    initial_solves = 0

    @property
    def single_evaluation(self) -> bool:
        return not self.strategy.quadratic_line_search

    def linearization(self, problem):
        return problem.linearize

    def derive(self, system):
        return ()

    def init(self, system, tol: Tolerances) -> Damping:
        mu0 = self.strategy.initial(tol.tau, system.diag())
        return Damping(mu=jnp.where(mu0 > 0, mu0, tol.tau), nu=jnp.asarray(2.0))

    def propose(self, problem, s: loop.LoopState, data, tol: Tolerances, evaluate: bool = True) -> loop.Proposal:
        D = self.strategy.damping(s.descent.mu, s.system.diag())
        dx, ok = s.system.solve(D)
        step = jnp.linalg.norm(dx)
        small = step <= tol.xtol * (problem.norm(s.x) + tol.xtol)
        x_new = problem.retract(s.x, dx)
        alpha = jnp.asarray(1.0)
        F_new = problem.cost(x_new, data) if evaluate else s.cost
        if self.strategy.quadratic_line_search:
            # Gavin type 2: one quadratic line search along δ, then evaluate at αδ.
            bh = jnp.dot(s.system.b, dx)
            den = (F_new - s.cost) + 2.0 * bh
            alpha = jnp.where(jnp.isfinite(den) & (den > 0) & (bh > 0), bh / den, 1.0)
            # Safeguard (not in Gavin): a wild overshoot gives α → 0, a null step and
            # no change of λ, so the loop would stall; keep α ≥ 0.1.
            alpha = jnp.maximum(alpha, ALPHA_MIN)
            dx = alpha * dx
            x_new = problem.retract(s.x, dx)
            step = jnp.linalg.norm(dx)
            F_new = problem.cost(x_new, data)
        pred = 0.5 * jnp.dot(dx, D * dx + s.system.b)  # seed eq. 11
        return loop.Proposal(x_new=x_new, cost=F_new, step_norm=step, info=Step(D, dx, ok, small, alpha, pred))

    def judge(self, problem, s, p, tol):
        t = p.info
        finite = t.ok & jnp.isfinite(p.cost)  # the trial point exists
        rho = jnp.where(finite & (t.predicted > 0), (s.cost - p.cost) / t.predicted, -jnp.inf)
        return rho, (rho > self.strategy.threshold) & ~(t.small & finite)

    def update(self, problem, s, p, rho, want, accept, x, tol) -> loop.Verdict:
        t, (mu, nu) = p.info, s.descent
        finite = t.ok & jnp.isfinite(p.cost)
        new_mu, new_nu = self.strategy.update(mu, nu, rho, accept, t.alpha, jnp.where(finite, p.cost - s.cost, 0.0))
        bad = ~finite | (want & ~accept)  # failed solve, NaN/Inf trial or new linearization
        new_mu = jnp.where(bad, jnp.maximum(new_mu, 2.0 * mu), new_mu)
        return loop.Verdict(state=Damping(new_mu, new_nu), converged_step=t.small & finite,
                            diverged=~jnp.isfinite(new_mu) | (new_mu > tol.mu_max),
                            predicted=jnp.where(finite, t.predicted, -1.0),  # a NaN trial says nothing about the model
                            failed=None, solves=jnp.int32(1), trace_mu=mu)


def solve(problem, x0, data, tol: Tolerances, *, strategy: Strategy, max_iterations: int,
          keep_system: bool = False) -> Result:
    """:func:`.loop.solve` with the LM descent and damping ``strategy``."""
    return loop.solve(problem, x0, data, tol, descent=LevenbergMarquardt(strategy), max_iterations=max_iterations,
                      keep_system=keep_system)
