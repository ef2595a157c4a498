"""Powell's dogleg trust-region method (Madsen, Nielsen & Tingleff, Algorithm 3.21), a descent of :mod:`.loop`.

With ``g = −b`` the gradient, the steepest-descent step is ``h_sd = α b`` with
``α = ‖g‖² / (gᵀ H g)`` (the minimizer of the model along ``−g``) and the
Gauss-Newton step solves ``H h_gn = b``.  Inside the trust radius ``Δ``:

* ``‖h_gn‖ ≤ Δ``:      ``h = h_gn``
* ``‖α g‖ ≥ Δ``:       ``h = (Δ/‖g‖) b``  (also when ``gᵀHg ≤ 0``: no curvature along ``−g``)
* otherwise:          ``h = h_sd + β (h_gn − h_sd)`` with ``‖h‖ = Δ``
  (``h = h_sd`` when the Gauss-Newton solve failed: ``H`` not positive definite).

Gain ratio with the model decrease ``L(0) − L(h) = bᵀh − ½ hᵀ H h``; radius update
``ρ > ¾ → Δ = max(Δ, 3‖h‖)``, ``ρ < ¼ → Δ = Δ/2``.  ``h_gn`` and ``h_sd`` (the *legs*)
depend only on the linearization: they are derived once per accepted step, so a
rejected step costs no new solve.

Safety: a NaN/Inf trial is rejected (``ρ = −∞``, ``Δ`` halves); when ``Δ`` (or ``‖h‖``)
has shrunk below ``ε₂(‖x‖ + ε₂)`` on a *non-finite* trial, the loop stops with
``DAMPING_LIMIT`` (``1/Δ`` ran away) rather than reporting a converged step, and the
predicted-decrease test ignores non-finite trials likewise.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp

from . import loop
from .common import Tolerances


class Legs(NamedTuple):
    h_sd: jnp.ndarray  # the Cauchy step α b
    h_gn: jnp.ndarray  # the Gauss-Newton step H⁻¹ b
    curved: jnp.ndarray  # gᵀHg > 0: the model has a minimum along −g
    gn_ok: jnp.ndarray  # the Gauss-Newton solve succeeded (H numerically positive definite)


class Step(NamedTuple):
    h: jnp.ndarray
    small: jnp.ndarray  # ‖h‖ ≤ ε₂(‖x‖ + ε₂)
    predicted: jnp.ndarray  # the model decrease L(0) − L(h) = bᵀh − ½ hᵀ H h


def legs(system) -> Legs:
    """The two legs at a linearization.  Without positive curvature along ``−g`` the
    model falls without bound there, so the Cauchy step is the whole trust radius; if
    the Gauss-Newton solve fails, the steepest-descent leg is used alone."""
    b = system.b
    gHg = jnp.dot(b, system.matvec(b))
    curved = gHg > 0
    alpha = jnp.where(curved, jnp.dot(b, b) / jnp.where(curved, gHg, 1.0), 0.0)
    h_gn, ok = system.solve(jnp.zeros_like(b))
    return Legs(alpha * b, h_gn, curved, ok)


def dogleg_step(legs: Legs, b, radius):
    """The dogleg step inside the trust radius (the three cases of the module doc)."""
    h_sd, h_gn, curved, gn_ok = legs
    n_gn, n_sd, n_b = jnp.linalg.norm(h_gn), jnp.linalg.norm(h_sd), jnp.linalg.norm(b)
    sd_clip = radius / jnp.maximum(n_b, 1e-300) * b
    d = h_gn - h_sd
    dd, ad = jnp.dot(d, d), jnp.dot(h_sd, d)
    c = jnp.dot(h_sd, h_sd) - radius**2
    beta = (-ad + jnp.sqrt(jnp.maximum(ad * ad - dd * c, 0.0))) / jnp.maximum(dd, 1e-300)
    blend = h_sd + beta * d
    to_edge = ~curved | (n_sd >= radius)
    return jnp.where(gn_ok & (n_gn <= radius), h_gn, jnp.where(to_edge, sd_clip, jnp.where(gn_ok, blend, h_sd)))


@dataclasses.dataclass(frozen=True)
class Dogleg:
    """Powell's dogleg; its state is the trust radius ``Δ``."""

    initial_solves = 1  # the Gauss-Newton leg at x0
    single_evaluation = True

    def linearization(self, problem):
        return problem.linearize

    def derive(self, system) -> Legs:
        return legs(system)

    def init(self, system, tol: Tolerances):
        return jnp.asarray(tol.radius0, jnp.float64)

    def propose(self, problem, s: loop.LoopState, data, tol: Tolerances, evaluate: bool = True) -> loop.Proposal:
        h = dogleg_step(s.derived, s.system.b, s.descent)
        step = jnp.linalg.norm(h)
        small = step <= tol.xtol * (problem.norm(s.x) + tol.xtol)
        x_new = problem.retract(s.x, h)
        F_new = problem.cost(x_new, data) if evaluate else s.cost
        pred = jnp.dot(s.system.b, h) - 0.5 * jnp.dot(h, s.system.matvec(h))
        return loop.Proposal(x_new=x_new, cost=F_new, step_norm=step, info=Step(h, small, pred))

    def judge(self, problem, s, p, tol):
        pred = p.info.predicted
        rho = jnp.where(jnp.isfinite(p.cost) & (pred > 0), (s.cost - p.cost) / pred, -jnp.inf)
        return rho, (rho > 0) & ~p.info.small

    def update(self, problem, s, p, rho, want, accept, x, tol) -> loop.Verdict:
        radius, step = s.descent, p.step_norm
        radius = jnp.where(rho > 0.75, jnp.maximum(radius, 3.0 * step), jnp.where(rho < 0.25, 0.5 * radius, radius))
        tiny_radius = radius <= tol.xtol * (problem.norm(x) + tol.xtol)
        finite = jnp.isfinite(p.cost)
        stuck = p.info.small | tiny_radius
        return loop.Verdict(state=radius, converged_step=stuck & finite, diverged=stuck & ~finite,
                            predicted=jnp.where(finite, p.info.predicted, -1.0), failed=None,
                            solves=accept.astype(jnp.int32), trace_mu=s.descent)
