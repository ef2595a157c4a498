"""Damping-factor strategies for Levenberg-Marquardt, selectable by name or declared as data.

Each strategy says how the damping term ``D`` of ``(H + D) δ = b`` is formed, which
gain ratio accepts a step, where ``μ`` starts and how it is updated from the gain
ratio ``ρ = (F(x) − F(x + δ)) / (L(0) − L(δ))`` (seed eq. 10), with the model
decrease ``L(0) − L(δ) = ½ δᵀ(D δ + b)`` (seed eq. 11).

==========  =====================  =========  ==============================================
name        damping ``D``          accept if  update
==========  =====================  =========  ==============================================
nielsen     ``μ I``                ``ρ > 0``  seed eq. 13: ``μ·max(1/3, 1−(2ρ−1)³), ν = 2``;
                                              rejected: ``μ·ν, ν·2``  (Madsen-Nielsen)
marquardt   ``μ I``                ``ρ > 0``  seed eq. 12 (Marquardt 1963): ``ρ < ¼ → 2μ``,
                                              ``ρ > ¾ → μ/3``
gavin1      ``λ diag(JᵀJ)``        ``ρ > ε₄`` Gavin §4.1.1 type 1: ``λ/9`` (≥ 1e-7) on accept,
                                              ``11λ`` (≤ 1e7) on reject
gavin2      ``λ I``                ``ρ > ε₄`` type 2: quadratic line search ``α`` along ``δ``,
                                              ``λ/(1+α)`` (≥ 1e-7) on accept,
                                              ``max(λ + |ΔF|/α, 2λ)`` on reject
                                              (``α`` kept ≥ 0.1, see :mod:`.lm`)
gavin3      ``λ I``                ``ρ > ε₄`` type 3: Nielsen's update with Gavin's threshold
==========  =====================  =========  ==============================================

Gavin's ``ε₄ = 0.1``.  Initial values: ``μ₀ = τ·max diag(JᵀJ)`` for the ``λ I``
strategies (seed), ``λ₀ = τ`` for gavin1 (whose damping is already scaled by the
diagonal).  Gavin caps type 2's λ at 1e7 in absolute terms; here it is not capped,
because ``λ₀ = τ·max diag(JᵀJ)`` can itself exceed 1e7 on badly scaled problems and a
cap would then *lower* λ after a rejected step.  And a rejected type-2 step at least
doubles λ (not in Gavin): near the solution ``|ΔF|`` is rounding noise (1e-14·F), so
``λ + |ΔF|/α`` leaves λ as it was and the same step is rejected until
``max_iterations``; whether that happens depended on the last bits of the cost, i.e.
on the CPU.  Default ``τ``: 1e-3 for nielsen/marquardt, 1e-2 (Gavin's ``λ₀``) for
the gavin strategies.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp

GAVIN_EPS4 = 0.1
LAMBDA_MIN, LAMBDA_MAX = 1e-7, 1e7


def _nielsen(mu, nu, rho, accepted, alpha, dcost):
    """Seed eq. 13 (Madsen-Nielsen); gavin3 uses it with Gavin's threshold."""
    grow = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
    mu_acc, mu_rej = mu * grow, mu * nu
    return jnp.where(accepted, mu_acc, mu_rej), jnp.where(accepted, 2.0, 2.0 * nu)


def _marquardt(mu, nu, rho, accepted, alpha, dcost):
    """Seed eq. 12 (Marquardt 1963)."""
    return jnp.where(rho < 0.25, 2.0 * mu, jnp.where(rho > 0.75, mu / 3.0, mu)), nu


def _gavin1(mu, nu, rho, accepted, alpha, dcost):
    """Gavin §4.1.1 type 1."""
    return jnp.where(accepted, jnp.maximum(mu / 9.0, LAMBDA_MIN), jnp.minimum(mu * 11.0, LAMBDA_MAX)), nu


def _gavin2(mu, nu, rho, accepted, alpha, dcost):
    """Gavin type 2, after the quadratic line search ``α``."""
    mu = jnp.where(accepted, jnp.maximum(mu / (1.0 + alpha), LAMBDA_MIN),
                   jnp.maximum(mu + jnp.abs(dcost) / alpha, 2.0 * mu))
    return mu, nu


@dataclasses.dataclass(frozen=True)
class Strategy:
    """One damping strategy (a row of the table above)."""

    name: str
    scaled: bool  # D = μ diag(H) rather than μ I
    threshold: float  # accept when ρ > threshold
    default_tau: float
    rule: Callable  # (μ, ν, ρ, accepted, α, ΔF) -> (μ, ν)
    quadratic_line_search: bool = False

    def damping(self, mu, diag):
        if self.scaled:
            # keep a floor so that a zero column of J still gets some damping
            return mu * jnp.maximum(diag, 1e-12 * jnp.maximum(jnp.max(diag), 1e-300))
        return mu * jnp.ones_like(diag)

    def initial(self, tau, diag):
        if self.scaled:
            return jnp.asarray(tau, diag.dtype)
        return tau * jnp.max(diag)

    def update(self, mu, nu, rho, accepted, alpha=1.0, dcost=0.0):
        """Return the next ``(μ, ν)`` from the gain ratio ``ρ`` of the last step."""
        return self.rule(mu, nu, rho, accepted, alpha, dcost)


STRATEGIES = {
    "nielsen": Strategy("nielsen", False, 0.0, 1e-3, _nielsen),
    "marquardt": Strategy("marquardt", False, 0.0, 1e-3, _marquardt),
    "gavin1": Strategy("gavin1", True, GAVIN_EPS4, 1e-2, _gavin1),
    "gavin2": Strategy("gavin2", False, GAVIN_EPS4, 1e-2, _gavin2, quadratic_line_search=True),
    "gavin3": Strategy("gavin3", False, GAVIN_EPS4, 1e-2, _nielsen),
}


def get(name) -> Strategy:
    """The strategy called ``name`` in :data:`STRATEGIES`; a :class:`Strategy` is returned as it is
    (a user's own: ``Strategy("mine", scaled=False, threshold=0.0, default_tau=1e-3, rule=f)``)."""
    if isinstance(name, Strategy):
        return name
    try:
        return STRATEGIES[name]
    except KeyError:
        raise ValueError(f"unknown damping strategy {name!r}; choose one of {sorted(STRATEGIES)}") from None
