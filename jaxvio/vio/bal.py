"""Bundle adjustment of BAL problems with the same LM loop as every other problem.

Variables: ``C`` cameras ``c_i = [ω, t, f, k1, k2]`` (9) and ``P`` points ``X_j`` (3),
both updated additively (``c + δc``, ``X + δX``, as Ceres does for BAL).  Tangent
layout ``[δc_0 … δc_{C−1}, δX_0 … δX_{P−1}]`` (``9C + 3P``).

One residual block per observation ``k`` (camera ``i_k`` sees point ``j_k`` at pixel
``u_k``): :func:`jaxvio.factors.bal.residual`, optionally robustified
(:mod:`jaxvio.solver.robust`, default plain L2); the cost is ``F = ½ Σ_k ρ(‖r_k‖²)``, which
for L2 is Ceres' (and GTSAM's) cost.

The observations are one factor group (:data:`BAL_FACTOR`, camera on the dense side,
point on the landmark side); :meth:`BALProblem.linearize` hands it to the assembly
engine (:func:`jaxvio.solver.assembly.schur_system`, the same that assembles the
sliding window), which evaluates the residuals and the analytic Jacobians with one
``vmap`` over all observations and sums them per camera and per point into a
:class:`jaxvio.solver.schur.SchurSystem`:

* ``H_pp``: the ``9C × 9C`` camera block (dense; block diagonal, since an observation
  touches one camera),
* ``H_pl``: a :class:`~jaxvio.solver.schur.BlockSparseCross` with one ``9 × 3`` block
  ``J_cᵀ J_p`` per observation,
* ``H_ll``: ``(P, 3, 3)`` point blocks.

The damped solve eliminates the points (Schur complement on the 3×3 blocks, from the
pairs of observations that share a point), then a dense Cholesky of the reduced
``9C × 9C`` system: Ceres' DENSE_SCHUR.  :func:`solve_bal` runs
:func:`jaxvio.solver.lm.solve` on it under ``jit``.

Damping: the default strategy :data:`CERES_LM` is LM with ``D = μ diag(JᵀJ)``,
``μ₀ = 1e-4`` and Nielsen's update (``μ·max(⅓, 1 − (2ρ − 1)³)`` on success, ``μ·ν``,
``ν·2`` on failure), which is Ceres' LEVENBERG_MARQUARDT with its default initial
trust region radius 1e4 (``μ = 1/radius``).  Ceres clamps ``diag(JᵀJ)`` to
``[1e-6, 1e32]``; here it is floored at ``1e-12 · max diag`` (``jaxvio.solver.damping``).
Any named strategy of :mod:`jaxvio.solver.damping` can be passed instead.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..solver import robust as _robust
from ..factors import bal as _factor
from ..solver import lm as _lm
from ..solver import xla_options as _xla_options
from ..solver.common import Tolerances
from ..solver.damping import Strategy
from ..solver.damping import get as _strategy
from ..solver.result import MESSAGES, Result, Status
from ..solver import assembly as _assembly
from ..solver import factor_group as _fg
from ..solver.factor_group import Factor, FactorGroup, Var
from ..solver.schur import pair_layout

CAMERA_DIM = 9
POINT_DIM = 3

#: The BAL reprojection factor: camera (dense side, 9 additive coordinates) and point
#: (landmark side, 3); :func:`jaxvio.factors.bal.residual` and its analytic Jacobians.
def _residual(v, z, c):
    return _factor.residual(v[0], v[1], z[0])


def _jacobian(v, z, c):
    return _factor.jacobians(v[0], v[1], z[0])


BAL_FACTOR = Factor("bal_reprojection", _residual, (Var("cameras", "p", 0, CAMERA_DIM), Var("points", "l", 0, POINT_DIM)),
                    (0, 1), _jacobian)

#: Ceres-like LM: ``D = μ diag(JᵀJ)``, ``μ₀ = τ = 1e-4``, Nielsen's update, accept if ``ρ > 0``.
CERES_LM = dataclasses.replace(_strategy("nielsen"), scaled=True, default_tau=1e-4)

__all__ = ["BALState", "BALObservations", "BALProblem", "BALSolution", "CERES_LM", "bal_tolerances", "make_inputs",
           "check_bal", "initial_cost", "solve_bal"]


# ----------------------------------------------------------------------------- pytrees


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BALState:
    """Estimated variables: ``cameras (C, 9)``, ``points (P, 3)``."""

    cameras: jnp.ndarray
    points: jnp.ndarray


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BALObservations:
    """The measurements: camera and point of each observation, its pixel, and the pairs
    of observations that share a point, laid out by :func:`jaxvio.solver.schur.pair_layout`."""

    camera_index: jnp.ndarray  # (K,) int32
    point_index: jnp.ndarray  # (K,) int32
    uv: jnp.ndarray  # (K, 2) pixels
    pair_a: jnp.ndarray  # (n_chunks·chunk,) int32
    pair_c: jnp.ndarray  # (n_chunks·chunk,) int32
    chunk_block: jnp.ndarray  # (n_chunks,) int32


# ----------------------------------------------------------------------------- inputs


def check_bal(cameras, points, camera_index, point_index, uv) -> None:
    """Validate a BAL problem at the Python boundary; raises ``ValueError`` saying what is wrong.

    Shapes ``(C, 9)``, ``(P, 3)``, ``(K,)``, ``(K,)``, ``(K, 2)`` with ``C, P, K ≥ 1``;
    integer indices in range; finite values.
    """
    cams, pts, ci, pi, uv = (np.asarray(a) for a in (cameras, points, camera_index, point_index, uv))
    if cams.ndim != 2 or cams.shape[1] != CAMERA_DIM or cams.shape[0] < 1:
        raise ValueError(f"bal: cameras must have shape (C, 9) with C >= 1, got {cams.shape}")
    if pts.ndim != 2 or pts.shape[1] != POINT_DIM or pts.shape[0] < 1:
        raise ValueError(f"bal: points must have shape (P, 3) with P >= 1, got {pts.shape}")
    K = uv.shape[0] if uv.ndim == 2 else -1
    if uv.ndim != 2 or uv.shape[1] != 2 or K < 1:
        raise ValueError(f"bal: observations must have shape (K, 2) with K >= 1, got {uv.shape}")
    for name, a in (("camera_index", ci), ("point_index", pi)):
        if a.shape != (K,):
            raise ValueError(f"bal: {name} has shape {a.shape}, expected ({K},) (one per observation)")
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"bal: {name} must be integers, got dtype {a.dtype}")
    for name, a, n in (("camera_index", ci, cams.shape[0]), ("point_index", pi, pts.shape[0])):
        bad = np.flatnonzero((a < 0) | (a >= n))
        if bad.size:
            raise ValueError(f"bal: {name}[{bad[0]}] = {a[bad[0]]} is outside [0, {n}) ({bad.size} such)")
    for name, a in (("cameras", cams), ("points", pts), ("observations", uv)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"bal: {name} contain non-finite values (first at flat index "
                             f"{int(np.flatnonzero(~np.isfinite(a.ravel()))[0])})")


def make_inputs(problem_data) -> tuple[BALState, BALObservations]:
    """``(x0, observations)`` from a :class:`jaxvio.datasets.bal.BALData` (validated)."""
    d = problem_data
    check_bal(d.cameras, d.points, d.camera_index, d.point_index, d.observations)
    pa, pc, cb = pair_layout(np.asarray(d.camera_index), np.asarray(d.point_index), int(np.shape(d.cameras)[0]))
    x0 = BALState(jnp.asarray(d.cameras, jnp.float64), jnp.asarray(d.points, jnp.float64))
    obs = BALObservations(jnp.asarray(d.camera_index, jnp.int32), jnp.asarray(d.point_index, jnp.int32),
                          jnp.asarray(d.observations, jnp.float64), jnp.asarray(pa), jnp.asarray(pc), jnp.asarray(cb))
    return x0, obs


def bal_tolerances(gtol=1e-10, xtol=1e-8, ftol=1e-6, tau=1e-4, mu_max=1e16) -> Tolerances:
    """Stopping tests of :func:`solve_bal`: Ceres' defaults (function tolerance 1e-6,
    parameter tolerance 1e-8, gradient tolerance 1e-10 on ``‖g‖∞``), ``τ = μ₀ = 1e-4``."""
    return Tolerances(*(jnp.asarray(v, jnp.float64) for v in (gtol, xtol, ftol, 0.0, tau, 1.0, mu_max)))


# ----------------------------------------------------------------------------- the problem


@dataclasses.dataclass(frozen=True)
class BALProblem:
    """Static description of a BAL problem (hashable: it keys the jit cache).

    ``kernel``: robust kernel of :mod:`jaxvio.solver.robust` (default :class:`~jaxvio.solver.robust.L2`,
    plain least squares); ``robust_mode``: ``"first_order"`` or ``"triggs"``
    (:func:`jaxvio.solver.robust.weigh`).
    """

    kernel: object = _robust.L2()
    robust_mode: str = _robust.FIRST_ORDER

    def group(self, data: BALObservations) -> FactorGroup:
        """All observations as one factor group (camera index, point index)."""
        fac = dataclasses.replace(BAL_FACTOR, kernel=self.kernel, robust_mode=self.robust_mode)
        return FactorGroup((data.camera_index, data.point_index), (data.uv,), jnp.ones(()),
                           jnp.ones(data.camera_index.shape, bool), (), fac)

    # ---- manifold ---------------------------------------------------------------
    @staticmethod
    def retract(x: BALState, dx):
        n = x.cameras.size
        return BALState(x.cameras + dx[:n].reshape(x.cameras.shape), x.points + dx[n:].reshape(x.points.shape))

    @staticmethod
    def norm(x: BALState):
        return jnp.sqrt(jnp.sum(x.cameras**2) + jnp.sum(x.points**2))

    # ---- residuals and cost ----------------------------------------------------------
    def residuals(self, x: BALState, data: BALObservations):
        """``(K, 2)`` reprojection errors in pixels."""
        return _fg.residuals(self.group(data), x)[0]

    def cost(self, x: BALState, data: BALObservations):
        return _fg.cost(self.group(data), x)

    # ---- assembly -----------------------------------------------------------------------
    def linearize(self, x: BALState, data: BALObservations):
        """``(SchurSystem, cost)`` from the assembly engine; cameras that no observation
        touches get an identity block (they stay put), and so do unobserved points."""
        C, P = x.cameras.shape[0], x.points.shape[0]
        seen = jnp.zeros(C, bool).at[data.camera_index].set(True)
        layout = _assembly.Layout(C, CAMERA_DIM, P, POINT_DIM, CAMERA_DIM, cross="block_sparse")
        return _assembly.schur_system((self.group(data),), x, layout, p_live=seen,
                                      pairs=(data.pair_a, data.pair_c, data.chunk_block))


# ----------------------------------------------------------------------------- solve


@dataclasses.dataclass(frozen=True)
class BALSolution:
    """Outcome of :func:`solve_bal`.

    ``result``: the solver's :class:`~jaxvio.solver.Result` (its ``x`` a :class:`BALState`);
    ``iterations``: LM iterations (trial steps, each one linear solve); ``accepted_steps``:
    the successful ones; ``compile_s``: tracing + XLA compilation; ``run_s``: median wall
    time of the compiled solve over ``run_times_s`` (``repeats`` runs).
    """

    result: Result
    initial_cost: float
    final_cost: float
    iterations: int
    accepted_steps: int
    status: Status
    compile_s: float
    run_s: float
    run_times_s: tuple

    @property
    def message(self) -> str:
        return MESSAGES[self.status]


@partial(_xla_options.jit, static_argnames=("problem", "strategy", "max_iterations"))
def _solve_bal(problem: BALProblem, x: BALState, data: BALObservations, tol: Tolerances, strategy: Strategy,
               max_iterations: int) -> Result:
    return _lm.solve(problem, x, data, tol, strategy=strategy, max_iterations=max_iterations)


_cost = jax.jit(lambda problem, x, data: problem.cost(x, data), static_argnums=0)


def initial_cost(problem_data, problem: BALProblem | None = None) -> float:
    """``F`` at the file's starting point (``½ Σ ‖r‖²`` for L2)."""
    x0, obs = make_inputs(problem_data)
    return float(_cost(BALProblem() if problem is None else problem, x0, obs))


def solve_bal(problem_data, *, max_iterations: int = 50, kernel=None, robust_mode: str = _robust.FIRST_ORDER,
              strategy: str | Strategy = CERES_LM, tol: Tolerances | None = None, repeats: int = 1) -> BALSolution:
    """Bundle-adjust a BAL problem (:class:`jaxvio.datasets.bal.BALData`) with LM.

    Runs :func:`jaxvio.solver.lm.solve` (jitted; compiled once, then run ``repeats``
    times from the same start).  ``kernel``: robust kernel (instance, name or ``None`` for
    L2); ``strategy``: :data:`CERES_LM` (default) or a name in
    :data:`jaxvio.solver.STRATEGIES`; ``tol``: :func:`bal_tolerances` by default.
    """
    if not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise ValueError(f"max_iterations must be a positive integer, got {max_iterations!r}")
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    if robust_mode not in _robust.MODES:
        raise ValueError(f"unknown robust mode {robust_mode!r}; choose one of {_robust.MODES}")
    strat = _strategy(strategy) if isinstance(strategy, str) else strategy
    problem = BALProblem(_robust.get(kernel), robust_mode)
    tol = bal_tolerances() if tol is None else tol
    x0, obs = make_inputs(problem_data)
    F0 = float(_cost(problem, x0, obs))
    if not np.isfinite(F0):
        raise ValueError(f"bal: the initial cost is not finite ({F0}); a point lies in a camera's plane (P_z = 0)?")

    t0 = time.perf_counter()
    compiled = _solve_bal.lower(problem, x0, obs, tol, strategy=strat, max_iterations=int(max_iterations)).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = jax.block_until_ready(compiled(x0, obs, tol))
        times.append(time.perf_counter() - t0)
    return BALSolution(result=res, initial_cost=float(res.initial_cost), final_cost=float(res.cost),
                       iterations=int(res.iterations), accepted_steps=int(res.accepted_steps),
                       status=Status(int(res.status)), compile_s=compile_s, run_s=float(np.median(times)),
                       run_times_s=tuple(times))
