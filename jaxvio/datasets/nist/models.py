"""The 27 StRD models, ``yhat = model(name)(b, x)`` (conventions: :mod:`jaxvio.datasets.nist`).

Each takes the parameter vector b (shape (p,)) and the predictor x (shape (n,), or
(n, 2) for Nelson) and returns the model value yhat (shape (n,)).  NIST numbers
parameters from 1; b[0] below is NIST's b1.
"""

from __future__ import annotations

from typing import Callable

import jax.numpy as jnp


def _misra1a(b, x):
    """y = b1 * (1 - exp(-b2*x))  (Misra1a and BoxBOD)"""
    return b[0] * (1.0 - jnp.exp(-b[1] * x))


def _chwirut(b, x):
    """y = exp(-b1*x) / (b2 + b3*x)  (Chwirut1 and Chwirut2)"""
    return jnp.exp(-b[0] * x) / (b[1] + b[2] * x)


def _lanczos(b, x):
    """y = b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x)  (Lanczos1, 2 and 3)"""
    return b[0] * jnp.exp(-b[1] * x) + b[2] * jnp.exp(-b[3] * x) + b[4] * jnp.exp(-b[5] * x)


def _gauss(b, x):
    """y = b1*exp(-b2*x) + b3*exp(-(x-b4)^2 / b5^2) + b6*exp(-(x-b7)^2 / b8^2)  (Gauss1, 2, 3)"""
    return (
        b[0] * jnp.exp(-b[1] * x)
        + b[2] * jnp.exp(-((x - b[3]) ** 2) / b[4] ** 2)
        + b[5] * jnp.exp(-((x - b[6]) ** 2) / b[7] ** 2)
    )


def _danwood(b, x):
    """y = b1 * x^b2"""
    return b[0] * x ** b[1]


def _misra1b(b, x):
    """y = b1 * (1 - (1 + b2*x/2)^(-2))"""
    return b[0] * (1.0 - (1.0 + 0.5 * b[1] * x) ** (-2))


def _kirby2(b, x):
    """y = (b1 + b2*x + b3*x^2) / (1 + b4*x + b5*x^2)"""
    return (b[0] + b[1] * x + b[2] * x**2) / (1.0 + b[3] * x + b[4] * x**2)


def _hahn1(b, x):
    """y = (b1 + b2*x + b3*x^2 + b4*x^3) / (1 + b5*x + b6*x^2 + b7*x^3)  (Hahn1 and Thurber)"""
    num = b[0] + b[1] * x + b[2] * x**2 + b[3] * x**3
    den = 1.0 + b[4] * x + b[5] * x**2 + b[6] * x**3
    return num / den


def _nelson(b, x):
    """log(y) = b1 - b2*x1 * exp(-b3*x2);  x[:, 0] = x1, x[:, 1] = x2.

    Returns the model for log(y).
    """
    x1 = x[:, 0]
    x2 = x[:, 1]
    return b[0] - b[1] * x1 * jnp.exp(-b[2] * x2)


def _mgh17(b, x):
    """y = b1 + b2*exp(-x*b4) + b3*exp(-x*b5)"""
    return b[0] + b[1] * jnp.exp(-x * b[3]) + b[2] * jnp.exp(-x * b[4])


def _misra1c(b, x):
    """y = b1 * (1 - (1 + 2*b2*x)^(-1/2))"""
    return b[0] * (1.0 - (1.0 + 2.0 * b[1] * x) ** (-0.5))


def _misra1d(b, x):
    """y = b1*b2*x / (1 + b2*x)"""
    return b[0] * b[1] * x / (1.0 + b[1] * x)


def _roszman1(b, x):
    """y = b1 - b2*x - atan2(b3, x - b4) / pi

    NIST writes ``arctan[b3/(x-b4)]``; the certified values are for the
    two-argument branch (all x - b4 < 0 in the data), see :mod:`jaxvio.datasets.nist`.
    """
    return b[0] - b[1] * x - jnp.arctan2(b[2], x - b[3]) / jnp.pi


def _enso(b, x):
    """y = b1 + b2*cos(2 pi x/12) + b3*sin(2 pi x/12)
    + b5*cos(2 pi x/b4) + b6*sin(2 pi x/b4)
    + b8*cos(2 pi x/b7) + b9*sin(2 pi x/b7)
    """
    w = 2.0 * jnp.pi * x
    return (
        b[0]
        + b[1] * jnp.cos(w / 12.0)
        + b[2] * jnp.sin(w / 12.0)
        + b[4] * jnp.cos(w / b[3])
        + b[5] * jnp.sin(w / b[3])
        + b[7] * jnp.cos(w / b[6])
        + b[8] * jnp.sin(w / b[6])
    )


def _mgh09(b, x):
    """y = b1*(x^2 + x*b2) / (x^2 + x*b3 + b4)"""
    return b[0] * (x**2 + x * b[1]) / (x**2 + x * b[2] + b[3])


def _rat42(b, x):
    """y = b1 / (1 + exp(b2 - b3*x))"""
    return b[0] / (1.0 + jnp.exp(b[1] - b[2] * x))


def _mgh10(b, x):
    """y = b1 * exp(b2 / (x + b3))"""
    return b[0] * jnp.exp(b[1] / (x + b[2]))


def _eckerle4(b, x):
    """y = (b1/b2) * exp(-(1/2) * ((x - b3)/b2)^2)"""
    return (b[0] / b[1]) * jnp.exp(-0.5 * ((x - b[2]) / b[1]) ** 2)


def _rat43(b, x):
    """y = b1 / (1 + exp(b2 - b3*x))^(1/b4)"""
    return b[0] / (1.0 + jnp.exp(b[1] - b[2] * x)) ** (1.0 / b[3])


def _bennett5(b, x):
    """y = b1 * (b2 + x)^(-1/b3)"""
    return b[0] * (b[1] + x) ** (-1.0 / b[2])


# Canonical order: NIST's listing, lower -> average -> higher difficulty.
_MODELS: dict[str, Callable] = {
    "Misra1a": _misra1a,
    "Chwirut2": _chwirut,
    "Chwirut1": _chwirut,
    "Lanczos3": _lanczos,
    "Gauss1": _gauss,
    "Gauss2": _gauss,
    "DanWood": _danwood,
    "Misra1b": _misra1b,
    "Kirby2": _kirby2,
    "Hahn1": _hahn1,
    "Nelson": _nelson,
    "MGH17": _mgh17,
    "Lanczos1": _lanczos,
    "Lanczos2": _lanczos,
    "Gauss3": _gauss,
    "Misra1c": _misra1c,
    "Misra1d": _misra1d,
    "Roszman1": _roszman1,
    "ENSO": _enso,
    "MGH09": _mgh09,
    "Thurber": _hahn1,
    "BoxBOD": _misra1a,
    "Rat42": _rat42,
    "MGH10": _mgh10,
    "Eckerle4": _eckerle4,
    "Rat43": _rat43,
    "Bennett5": _bennett5,
}

_LOWER = {k.lower(): k for k in _MODELS}


def names() -> tuple[str, ...]:
    """The 27 problem names, in NIST's order (lower, average, higher difficulty)."""
    return tuple(_MODELS)


def _canonical(name: str) -> str:
    if isinstance(name, str):
        key = _LOWER.get(name.lower())
        if key is not None:
            return key
    raise ValueError(
        f"unknown NIST StRD problem {name!r}; valid names are: {', '.join(names())}"
    )


def model(name: str) -> Callable:
    """The JAX model function ``yhat = model(name)(b, x)`` of problem ``name``.

    ``b`` has shape ``(p,)``; ``x`` has shape ``(n,)`` (``(n, 2)`` for Nelson).
    For Nelson the returned value is the model for ``log y``.
    """
    return _MODELS[_canonical(name)]
