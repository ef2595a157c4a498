"""The estimator's compiled kernels: the window solve, its failure test, the
reprojection errors its gates read, and a count of what has been compiled.

Each kernel is compiled once for the window's capacity (the shapes of
:class:`jaxvio.vio.problem.WindowData`); :func:`compilation_counts` says how often that
happened, so a test can assert that nothing compiles after warm-up.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ... import imu as _imu
from .. import marginalization as _marginalization
from ...factors import imu as _imu_factor
from ..problem import WindowData, WindowProblem, WindowState, with_prior_gram
from ...solver import Status, Tolerances
from ...solver import lm as _lm
from ...solver import xla_options as _xla_options
from ...solver.damping import get as _strategy
from ..window_check import check_window
from .config import WindowConfig


def window_tolerances(gtol=1e-10, xtol=1e-10, ftol=1e-10, tau=None) -> Tolerances:
    """Stopping tests of the window solve (see :class:`jaxvio.solver.Tolerances`);
    ``tau`` defaults to ``WindowConfig.tau``."""
    tau = WindowConfig.tau if tau is None else tau
    return Tolerances(*(jnp.asarray(v, jnp.float64) for v in (gtol, xtol, ftol, 0.0, tau, 1.0, 1e16)))


@partial(_xla_options.fast_compile_jit, static_argnames=("problem", "max_iterations"))
def compiled_solve(problem: WindowProblem, x: WindowState, data: WindowData, max_iterations: int, tol: Tolerances):
    """The compiled LM solve behind :func:`solve_window` (no input check); the result keeps
    its last linearization (``Result.system``, for :mod:`jaxvio.vio.covariance`)."""
    return _lm.solve(problem, x, with_prior_gram(data), tol, strategy=_strategy("nielsen"),
                     max_iterations=max_iterations, keep_system=True)


def solve_window(problem: WindowProblem, x: WindowState, data: WindowData, max_iterations: int = 10,
                 tol: Tolerances | None = None, *, check: bool = True):
    """One LM solve of the window (the solver's loop, Nielsen damping), compiled once
    per capacity.  ``check`` validates the window first (:func:`jaxvio.vio.window_check.check_window`);
    a point that moves behind a camera during the solve gives a zero-weight, flagged
    residual, never NaN.  Returns the solver's :class:`jaxvio.solver.Result`."""
    if check:
        check_window(x, data)
    tol = window_tolerances() if tol is None else tol
    return compiled_solve(problem, x, data, max_iterations, tol)


@jax.jit
def solve_failed(res):
    """Whether a window solve's result must be discarded, as a boolean scalar array (one
    compiled call on the host, inlined in the compiled step).

    Discarded: status ``NON_FINITE`` (the linearization at the start was not finite),
    or a non-finite state or cost in the result.  Every other status keeps the
    solver's ``x``: LM only moves to points of finite, lower cost, so a ``DAMPING_LIMIT``
    or ``MAX_ITERATIONS`` result is never worse than its start (those are counted in
    :meth:`jaxvio.vio.estimator.SlidingWindowEstimator.solve_summary`, not discarded).
    """
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(res.x)]))
    return (jnp.asarray(res.status) == Status.NON_FINITE) | ~jnp.isfinite(res.cost) | ~finite


@partial(jax.jit, static_argnames=("problem",))
def visual_errors(problem: WindowProblem, x: WindowState, data: WindowData):
    """Unwhitened reprojection error norms ``|r| / vis_sqrt_info`` (normalized plane) of the
    window's observation entries, and their active flags, both ``(K,)``."""
    r, act = problem.visual_residuals(x, data)
    return jnp.linalg.norm(r, axis=1) / data.vis_sqrt_info, act


sqrt_information = jax.jit(_imu_factor.sqrt_information)


def compilation_counts() -> dict[str, int]:
    """How many programs each of the window solve's compiled kernels holds (one per input
    shape and static argument it was called with): ``solve``, ``marginalize``,
    ``errors``, ``sqrt_information``, and the preintegration's
    (:func:`jaxvio.imu.compilation_counts`).  After warm-up a run at fixed capacity should
    add none; a growing count is a recompilation."""
    kernels = dict(solve=compiled_solve, marginalize=_marginalization.marginalize_frame, errors=visual_errors,
                   sqrt_information=sqrt_information)
    return {**{name: f._cache_size() for name, f in kernels.items()}, **_imu.compilation_counts()}
