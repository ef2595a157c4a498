"""Log relative error (LRE): the correct significant digits of an estimate, and the
digits float64 cost comparisons can resolve on a problem (:func:`noise_floor_lre`)."""

from __future__ import annotations

import numpy as np

from .problems import NistProblem, _as_problem, residual_with_args

# Largest LRE reported: an estimate equal to the certified value gets this many digits.
LRE_MAX_DIGITS = 15.0


def lre_per_parameter(estimate, certified, max_digits: float = LRE_MAX_DIGITS) -> np.ndarray:
    """Per-parameter log relative error (number of correct significant digits).

    ``LRE_i = -log10(|b_i - c_i| / |c_i|)`` for certified value ``c_i != 0``, and
    ``-log10|b_i|`` when ``c_i == 0`` (log absolute error).  Each value is clipped
    to ``[0, max_digits]``: an exact match gives ``max_digits`` (default 15), and an
    estimate off by 100 % or more, or non-finite, gives 0.

    Note that NIST prints certified values to 11 significant digits, so LREs above
    about 11 only mean "agrees with the printed value to its last digit".
    """
    b = np.asarray(estimate, dtype=np.float64).reshape(-1)
    c = np.asarray(certified, dtype=np.float64).reshape(-1)
    if b.shape != c.shape:
        raise ValueError(
            f"estimate and certified must have the same shape (one value per parameter), "
            f"got estimate {b.shape} and certified {c.shape}"
        )
    err = np.abs(b - c)
    denom = np.where(c != 0.0, np.abs(c), 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = err / denom
        out = np.where(rel == 0.0, max_digits, -np.log10(rel))
    out = np.where(np.isfinite(b), out, 0.0)
    return np.clip(out, 0.0, max_digits)


def lre(estimate, certified, max_digits: float = LRE_MAX_DIGITS) -> float:
    """Log relative error of an estimate: ``min_i -log10(|b_i - c_i| / |c_i|)``.

    The minimum over parameters of :func:`lre_per_parameter` (each clipped to
    ``[0, max_digits]``, 15 by default).  ``LRE >= 6`` is the usual pass mark:
    every parameter correct to six significant digits.
    """
    return float(np.min(lre_per_parameter(estimate, certified, max_digits)))


def noise_floor_lre(problem: NistProblem | str) -> float:
    """The digits (LRE) that comparing float64 costs can resolve on a problem.

    A solver that accepts a step when the computed cost falls (Levenberg-Marquardt,
    dogleg, a line search) can place the minimizer only as precisely as the
    rounding noise of the computed cost allows.  Each residual
    ``f_i = model(b, x_i) - y_i`` carries an evaluation error of about ``u·|ŷ_i|``
    (``u`` the float64 unit roundoff, ``ŷ_i`` the model value), so near the solution
    ``F = ½Σf_i²`` is known only to

        N = u · (Σ_i |ŷ_i| |f_i| + ½ Σ_i f_i²).

    A relative parameter error ``e`` along the weakest direction of the
    relative-scaled Jacobian ``J_s = J(b*) · diag(b*)`` raises ``F`` by
    ``½ e² σ_min(J_s)²``; it is visible only once that exceeds ``N``, so

        e_floor = √(2N) / σ_min(J_s),   floor = −log10(e_floor)

    (computed at the certified values ``b*``, with the exact ``jax.jacfwd``
    Jacobian).  This is an estimate, not a bound, of where such solvers stop,
    and it depends on the problem alone: on no solver, and on no CPU.  The linear
    algebra's own error (``u·cond(J_s)`` by QR, ``u·cond(J_s)²`` by the normal
    equations) is far smaller on these problems.  Measured under three instruction
    sets and both linear solvers, the lowest LRE of jaxvio's LM is 0.2 to 3.1 digits
    above this floor on each of the 54 runs (``docs/nist_portability.md``).
    """
    p = _as_problem(problem)
    f, jac, (x, y) = residual_with_args(p)
    b = np.asarray(p.certified, dtype=np.float64)
    r = np.asarray(f(b, x, y))
    J = np.asarray(jac(b, x, y)) * b[None, :]
    u = np.finfo(np.float64).eps / 2
    noise = u * (np.sum(np.abs(r + y) * np.abs(r)) + 0.5 * np.sum(r * r))
    sigma_min = np.linalg.svd(J, compute_uv=False)[-1]
    return float(-np.log10(np.sqrt(2.0 * noise) / sigma_min))
