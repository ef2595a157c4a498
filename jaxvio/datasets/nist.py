"""The NIST StRD nonlinear-regression suite: 27 certified least-squares problems.

The Statistical Reference Datasets (StRD) of NIST's Information Technology
Laboratory give, for each problem, a model ``y = f(b, x) + e``, observations,
two starting points ("Start 1", far from the solution, and "Start 2", closer)
and *certified* parameter values computed in high precision.  They are the
standard test of a nonlinear least-squares solver's accuracy.

The 27 ``.dat`` files ship inside jaxvio (package data ``jaxvio/data/nist``) and
are read with :mod:`importlib.resources`; see ``jaxvio/data/nist/README.md`` for
their provenance and checksums.

Usage::

    from jaxvio.datasets import nist

    p = nist.load("Misra1a")
    f = nist.residual(p)             # f(b) = model(b, x) - y, shape (n_obs,)
    b = my_solver(f, p.start1)
    digits = nist.lre(b, p.certified)  # correct significant digits

Conventions:

* ``residual`` is ``f(b) = model(b, x) - y``; NIST's residual sum of squares is
  ``RSS = sum_i f_i(b)^2`` (no factor 1/2).
* Nelson's model is written for ``log y``: ``log[y] = b1 - b2*x1*exp[-b3*x2]``.
  For that problem :attr:`NistProblem.y` is ``log`` of the data column (the
  column as printed is kept in :attr:`NistProblem.y_data`), so the residual is
  ``model(b, x) - log(y_data)`` and its RSS is the certified one.
* Roszman1's ``arctan[b3/(x-b4)]`` is the two-argument branch
  ``atan2(b3, x - b4)``: every observation has ``x - b4 < 0``, and only that
  branch reproduces the certified RSS (the one-argument ``arctan`` differs by
  ``pi``, i.e. shifts ``b1`` by 1).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import re
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import validate as _validate

__all__ = [
    "NistProblem",
    "names",
    "load",
    "model",
    "residual",
    "residual_with_args",
    "rss",
    "lre",
    "lre_per_parameter",
    "LRE_MAX_DIGITS",
]

# Largest LRE reported: an estimate equal to the certified value gets this many digits.
LRE_MAX_DIGITS = 15.0


# --------------------------------------------------------------------------------------
# The 27 models.  Each takes the parameter vector b (shape (p,)) and the predictor
# x (shape (n,), or (n, 2) for Nelson) and returns the model value yhat (shape (n,)).
# NIST numbers parameters from 1; b[0] below is NIST's b1.
# --------------------------------------------------------------------------------------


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
    two-argument branch (all x - b4 < 0 in the data), see the module docstring.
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


# --------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class NistProblem:
    """One StRD problem, with the certified results.

    Arrays are read-only float64 numpy arrays.
    """

    name: str
    x: np.ndarray  # predictor(s): (n_obs,) or (n_obs, 2) for Nelson
    y: np.ndarray  # response the model fits: (n_obs,); log of y_data for Nelson
    y_data: np.ndarray  # response column as printed in the file
    start1: np.ndarray  # (p,)
    start2: np.ndarray  # (p,)
    certified: np.ndarray  # certified parameter values, (p,)
    certified_sd: np.ndarray  # certified standard deviations, (p,)
    certified_rss: float  # certified residual sum of squares sum f_i^2
    certified_residual_sd: float  # sqrt(RSS / (n_obs - p))
    degrees_of_freedom: int  # as printed (Rat43's file says 9; n_obs - p = 11)
    difficulty: str  # "Lower" | "Average" | "Higher"
    model_class: str  # e.g. "Exponential", "Rational", "Miscellaneous"
    data_kind: str  # "Observed" | "Generated"
    expression: str  # the model as NIST writes it
    model: Callable  # yhat = model(b, x)

    @property
    def n_obs(self) -> int:
        return int(self.y.shape[0])

    @property
    def n_params(self) -> int:
        return int(self.certified.shape[0])

    @property
    def starts(self) -> tuple[np.ndarray, np.ndarray]:
        """``(start1, start2)``."""
        return (self.start1, self.start2)

    def __repr__(self) -> str:
        return (
            f"NistProblem({self.name!r}, n_obs={self.n_obs}, n_params={self.n_params}, "
            f"difficulty={self.difficulty!r})"
        )


_PARAM_RE = re.compile(r"^\s*b(\d+)\s*=\s*(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$")
_RANGE_RE = re.compile(r"(Starting Values|Certified Values|Data)\s*\(lines\s+(\d+)\s+to\s+(\d+)\)")


def _value_after(lines: list[str], label: str) -> str:
    for line in lines:
        if line.strip().startswith(label):
            return line.split(":", 1)[1].strip()
    raise ValueError(f"{label!r} not found")


def _read_text(name: str) -> str:
    res = importlib.resources.files("jaxvio").joinpath("data", "nist", f"{name}.dat")
    # newline=None (universal newlines) handles the files' CRLF line endings.
    with res.open("r", encoding="ascii", newline=None) as fh:
        return fh.read()


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _parse(name: str, text: str) -> NistProblem:
    lines = text.splitlines()
    header = "\n".join(lines[:40])

    ranges = {m.group(1): (int(m.group(2)), int(m.group(3))) for m in _RANGE_RE.finditer(header)}
    if "Data" not in ranges:
        raise ValueError(f"{name}: no data line range in the header")

    # Parameter lines: "bK = start1 start2 certified certified_sd".
    params = []
    for line in lines[40:60]:
        m = _PARAM_RE.match(line)
        if m:
            params.append((int(m.group(1)), *map(float, m.groups()[1:])))
    if not params or [k for k, *_ in params] != list(range(1, len(params) + 1)):
        raise ValueError(f"{name}: could not read the parameter lines")
    table = np.array([row[1:] for row in params], dtype=np.float64)

    rss = float(_value_after(lines[40:60], "Residual Sum of Squares"))
    rsd = float(_value_after(lines[40:60], "Residual Standard Deviation"))
    dof = int(_value_after(lines[40:60], "Degrees of Freedom"))
    n_obs = int(_value_after(lines[40:60], "Number of Observations"))

    first, last = ranges["Data"]
    data = np.array(
        [[float(v) for v in line.split()] for line in lines[first - 1 : last] if line.strip()],
        dtype=np.float64,
    )
    if data.shape[0] != n_obs:
        raise ValueError(f"{name}: read {data.shape[0]} observations, header says {n_obs}")

    y_data = data[:, 0]
    x = data[:, 1] if data.shape[1] == 2 else data[:, 1:]
    y = np.log(y_data) if name == "Nelson" else y_data

    m = re.search(r"(Lower|Average|Higher) Level of Difficulty", header)
    difficulty = m.group(1) if m else ""
    m = re.search(r"Model:\s+(\w+) Class", header)
    model_class = m.group(1) if m else ""
    m = re.search(r"(Observed|Generated) Data", header)
    data_kind = m.group(1) if m else ""

    # The model expression: the lines after the "N Parameters" line up to the "+ e".
    expr_lines = []
    in_model = False
    for line in lines[:40]:
        s = line.strip()
        if re.match(r"\d+ Parameters", s):
            in_model = True
            continue
        if in_model and s and not s.startswith("pi ="):
            expr_lines.append(s)
            if s.endswith("e") and "+" in s:
                break
    expression = " ".join(expr_lines)

    return NistProblem(
        name=name,
        x=_readonly(x),
        y=_readonly(y),
        y_data=_readonly(y_data),
        start1=_readonly(table[:, 0]),
        start2=_readonly(table[:, 1]),
        certified=_readonly(table[:, 2]),
        certified_sd=_readonly(table[:, 3]),
        certified_rss=rss,
        certified_residual_sd=rsd,
        degrees_of_freedom=dof,
        difficulty=difficulty,
        model_class=model_class,
        data_kind=data_kind,
        expression=expression,
        model=_MODELS[name],
    )


@functools.lru_cache(maxsize=None)
def _load_cached(name: str) -> NistProblem:
    return _parse(name, _read_text(name))


def load(name: str) -> NistProblem:
    """Read problem ``name`` (case-insensitive) from the packaged ``.dat`` file.

    Raises ``ValueError`` (listing the valid names) for an unknown name.
    """
    return _load_cached(_canonical(name))


def _as_problem(problem) -> NistProblem:
    return load(problem) if isinstance(problem, str) else problem


def residual(problem: NistProblem | str) -> Callable:
    """The residual function ``f(b) = model(b, x) - y`` of a problem, shape (n_obs,).

    ``x`` and ``y`` are captured as float64 constants; ``f`` is traceable by JAX
    (``jax.jit``, ``jax.jacfwd``).  ``sum(f(b)**2)`` is NIST's RSS.
    """
    p = _as_problem(problem)
    fn = p.model
    x = jnp.asarray(p.x, dtype=jnp.float64)
    y = jnp.asarray(p.y, dtype=jnp.float64)

    def f(b):
        return fn(jnp.asarray(b, dtype=jnp.float64), x) - y

    f.__name__ = f"nist_residual_{p.name}"
    f.__qualname__ = f.__name__
    return f


@functools.lru_cache(maxsize=None)
def _data_residual(fn: Callable) -> Callable:
    def f(b, x, y):
        return fn(b, x) - y

    f.__name__ = f"nist_residual_{fn.__name__.lstrip('_')}"
    f.__qualname__ = f.__name__
    return f


@functools.lru_cache(maxsize=None)
def _data_jacobian(fn: Callable) -> Callable:
    return jax.jacfwd(_data_residual(fn))


def residual_with_args(problem: NistProblem | str) -> tuple[Callable, Callable, tuple]:
    """``(f, jac, (x, y))`` with ``f(b, x, y) = model(b, x) - y`` and ``jac = jacfwd(f)``.

    The data are passed as arguments instead of being captured, and ``f``/``jac``
    are the same Python objects for every problem that shares a model form (the
    three Gauss problems, the three Lanczos problems, Misra1a and BoxBOD, Chwirut1
    and Chwirut2, Hahn1 and Thurber).  A solver that caches its compiled program on
    the residual function (``jaxvio.solver.least_squares(f, b0, args=(x, y))``)
    then compiles once per model form and array shape, not once per call.
    """
    p = _as_problem(problem)
    x = np.asarray(p.x, dtype=np.float64)
    y = np.asarray(p.y, dtype=np.float64)
    return _data_residual(p.model), _data_jacobian(p.model), (x, y)


def rss(problem: NistProblem | str, b) -> float:
    """Residual sum of squares ``sum_i (model(b, x_i) - y_i)^2`` (no factor 1/2).

    ``b`` must be ``n_params`` finite real numbers (``ValueError`` otherwise).
    """
    p = _as_problem(problem)
    b = _validate.as_float64_array(b, "b", (p.n_params,))
    r = residual(p)(b)
    return float(jnp.sum(r * r))


# --------------------------------------------------------------------------------------
# Log relative error
# --------------------------------------------------------------------------------------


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
