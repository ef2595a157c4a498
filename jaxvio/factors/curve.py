"""Curve-fitting factors of the lecture's homework 1.

* ``y = exp(a x² + b x + c)``: residual ``f_i = exp(a x_i² + b x_i + c) − y_i`` and
  Jacobian row ``∂f_i/∂(a, b, c) = e_i · [x_i², x_i, 1]`` with ``e_i = exp(…)``.
* ``y = a x² + b x + c``: ``f_i = a x_i² + b x_i + c − y_i``, Jacobian row
  ``[x_i², x_i, 1]`` (linear least squares; Gauss-Newton solves it in one step).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

TRUTH = (1.0, 2.0, 1.0)


def exp_model(p, x):
    return jnp.exp(p[0] * x**2 + p[1] * x + p[2])


def exp_residual(p, x, y):
    return exp_model(p, x) - y


def exp_jacobian(p, x, y):
    e = exp_model(p, x)
    return jnp.stack([e * x**2, e * x, e], axis=1)


def poly_model(p, x):
    return p[0] * x**2 + p[1] * x + p[2]


def poly_residual(p, x, y):
    return poly_model(p, x) - y


def poly_jacobian(p, x, y):
    return jnp.stack([x**2, x, jnp.ones_like(x)], axis=1)


def make_data(n: int = 100, *, model: str = "exp", truth=TRUTH, sigma: float = 1.0, seed: int = 0):
    """Samples ``x_i = i/n`` (``i = 0…n−1``, so ``[0, 1)``), ``y_i = model(x_i) + N(0, σ²)``."""
    if n < 3:
        raise ValueError(f"n must be >= 3 for three parameters, got {n}")
    rng = np.random.default_rng(seed)
    x = np.arange(n, dtype=np.float64) / n
    f = {"exp": exp_model, "poly": poly_model}[model]
    y = np.asarray(f(np.asarray(truth), x)) + sigma * rng.normal(size=n)
    return x, y
