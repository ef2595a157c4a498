"""The StRD problems: the packaged ``.dat`` files, read into :class:`NistProblem`, and
their residuals (conventions: :mod:`jaxvio.datasets.nist`)."""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import re
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ... import validate as _validate
from .models import _MODELS, _canonical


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


def _first_group(pattern: str, text: str) -> str:
    m = re.search(pattern, text)
    return m.group(1) if m else ""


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
    params, block = [], lines[40:60]
    for line in block:
        m = _PARAM_RE.match(line)
        if m:
            params.append((int(m.group(1)), *map(float, m.groups()[1:])))
    if not params or [k for k, *_ in params] != list(range(1, len(params) + 1)):
        raise ValueError(f"{name}: could not read the parameter lines")
    table = np.array([row[1:] for row in params], dtype=np.float64)

    rss = float(_value_after(block, "Residual Sum of Squares"))
    rsd = float(_value_after(block, "Residual Standard Deviation"))
    dof = int(_value_after(block, "Degrees of Freedom"))
    n_obs = int(_value_after(block, "Number of Observations"))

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
        difficulty=_first_group(r"(Lower|Average|Higher) Level of Difficulty", header),
        model_class=_first_group(r"Model:\s+(\w+) Class", header),
        data_kind=_first_group(r"(Observed|Generated) Data", header),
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
