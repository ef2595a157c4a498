"""The estimator as one pure, compiled function: ``state, out = step(spec, params, state, frame)``.

Over fixed-capacity arrays and under ``jit``: :class:`SlidingWindowEstimator` calls it
once per frame (:data:`compiled_step`), a run is a ``lax.scan`` over frames
(:func:`jaxvio.vio.estimator.scan.run`), and a batch of runs of the same shape one
compiled call (:func:`jaxvio.vio.estimator.scan.run_batch`):

1. the new IMU interval is preintegrated at the newest bias estimate and predicts the
   new frame (seed eq. 32; :mod:`~jaxvio.vio.estimator.imu_buffers`);
2. the frame's track ids take landmark slots, the pending tracks that are ready are
   triangulated (:mod:`~jaxvio.vio.estimator.slots`); intervals whose bias moved are
   integrated again;
3. the window is solved (the compiled LM of :mod:`~jaxvio.vio.estimator.solve`); a failed
   solve keeps the previous state; the outlier gates run on the result; the health
   monitor (:mod:`~jaxvio.vio.estimator.health`) checks the solved window;
4. a full window slides, a ``lax.switch`` on the keyframe decision: MARGIN_OLD
   marginalizes the oldest frame, MARGIN_SECOND_NEW drops the second-newest, both by
   :func:`jaxvio.vio.marginalization.marginalize_frame`.

The rules and their parameters are those of :class:`WindowConfig`;
:func:`jaxvio.vio.estimator.scan.stack_frames` builds the frames from a user's
measurements, checking them at the boundary.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ... import imu as _imu
from .. import marginalization as _marginalization
from ..covariance import covariance_from_system
from ...lie import pose as _pose
from ..prior import Prior
from ..problem import WindowData, WindowState
from ...solver import xla_options as _xla_options
from ...factors.state_layout import FRAME_DIM, POSE_SIZE, SPEED_BIAS_DIM
from ..triangulation import camera_from_body
from . import health as _health
from . import imu_buffers as _imu_buf
from . import slots as _slots
from .config import gauge_prior
from .spec import TRACED, Params, StepSpec, config
from .solve import compiled_solve, solve_failed, visual_errors, window_tolerances

_COUNTERS = ("failed", "landmarks_removed", "observations_rejected", "dropped", "observations_truncated")
@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StepState:
    """The estimator's state: frame slots ``poses (F, 7)``, ``sbs (F, 9)``, ``times (F,)``,
    the first ``n`` filled; the landmark ``table``; the ``imu`` intervals; the marginalization
    ``prior``; the run's ``counters`` (``failed``, ``landmarks_removed``,
    ``observations_rejected``, ``dropped``, ``observations_truncated``); and the health
    monitor's ``health`` (:class:`jaxvio.vio.estimator.health.HealthState`: ``flags`` raised so
    far, ``first_t`` the first flagged frame's time)."""

    poses: jnp.ndarray
    sbs: jnp.ndarray
    times: jnp.ndarray
    n: jnp.ndarray
    table: _slots.SlotTable
    imu: _imu_buf.ImuBuffers
    prior: Prior
    counters: dict
    health: _health.HealthState


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Frame:
    """One camera frame: time ``t``; the IMU samples since the previous frame,
    ``imu_t (S_in,)``, ``imu_acc``, ``imu_gyr (S_in, 3)``, the first ``imu_count`` used;
    observations ``ids (P,)``, normalized ``uv (P, 2)``, ``valid (P,)``; ``real`` false for
    the padding of the last chunk of a run (the step leaves the state alone)."""

    t: jnp.ndarray
    imu_t: jnp.ndarray
    imu_acc: jnp.ndarray
    imu_gyr: jnp.ndarray
    imu_count: jnp.ndarray
    ids: jnp.ndarray
    uv: jnp.ndarray
    valid: jnp.ndarray
    real: jnp.ndarray


def initial(spec: StepSpec, noise: _imu.ImuNoise, T_bc, gravity, t0: float, pose0, speed_bias0):
    """``(params, state)`` of a run that starts at ``t0`` from the known ``pose0 (7,)`` and
    ``speed_bias0 (9,)`` with the gauge prior of
    :meth:`SlidingWindowEstimator.initialize` (the caller validates the inputs)."""
    c = spec.config
    F, M = c.frames, c.max_landmarks
    poses, sbs, times = np.tile(np.asarray(_pose.identity()), (F, 1)), np.zeros((F, SPEED_BIAS_DIM)), np.full(F, np.nan)
    poses[0], sbs[0], times[0] = pose0, speed_bias0, t0
    prior = gauge_prior(c, poses, sbs)
    params = Params(noise, jnp.asarray(T_bc, jnp.float64), jnp.asarray(gravity, jnp.float64),
                    window_tolerances(ftol=c.ftol, tau=c.tau), _imu_buf.placeholder(noise),
                    {k: jnp.asarray(getattr(c, k)) for k in TRACED if getattr(c, k) is not None})
    state = StepState(jnp.asarray(poses), jnp.asarray(sbs), jnp.asarray(times), jnp.asarray(1, jnp.int32),
                      _slots.SlotTable.empty(M, F), _imu_buf.ImuBuffers.empty(F, spec.interval_samples, noise),
                      jax.tree_util.tree_map(jnp.asarray, prior),
                      {k: jnp.zeros((), jnp.int64) for k in _COUNTERS}, _health.start(c.health, t0, speed_bias0))
    return params, state


def window_data(spec: StepSpec, params: Params, s: StepState):
    """The window of ``s`` as :class:`jaxvio.vio.problem.WindowData`, and the observations left
    out beyond the capacity ``K``."""
    c = config(spec, params)
    F, M = c.frames, c.max_landmarks
    m, f, uv, mask, left_out = _slots.entries(s.table, s.n, c.observations)
    data = WindowData(
        frame_mask=jnp.arange(F) < s.n, imu_pre=s.imu.rows, imu_sqrt_info=s.imu.L,
        imu_mask=(jnp.arange(F - 1) < s.n - 1) & s.imu.has, host=s.table.host,
        uv_host=s.table.uv[jnp.arange(M), s.table.host], lm_mask=s.table.active, obs_landmark=m, obs_frame=f,
        obs_uv=uv, obs_mask=mask, T_bc=params.T_bc, gravity=params.gravity,
        vis_sqrt_info=jnp.asarray(c.vis_sqrt_info, jnp.float64), prior=s.prior)
    return data, left_out


def variables(s: StepState) -> WindowState:
    """The window solve's variables ``x`` held in ``s``."""
    return WindowState(s.poses, s.sbs, s.table.inv_depth)


def _count(s: StepState, **inc) -> dict:
    return {k: v + inc.get(k, 0) for k, v in s.counters.items()}


def _remove_slot(s: StepState, c: int, **kw) -> StepState:
    """``s`` without frame slot ``c``: the slots above it move down one, the last is empty."""
    keep = np.arange(s.poses.shape[0]) != c
    poses = jnp.concatenate([s.poses[keep], _pose.identity()[None]])
    sbs = jnp.concatenate([s.sbs[keep], jnp.zeros((1, SPEED_BIAS_DIM))])
    return dataclasses.replace(s, poses=poses, sbs=sbs, times=jnp.append(s.times[keep], jnp.nan), n=s.n - 1, **kw)


def _no_slide(spec, params, s):
    return s, (jnp.asarray(jnp.nan, jnp.float64), jnp.zeros(POSE_SIZE), jnp.zeros(SPEED_BIAS_DIM), jnp.asarray(False))


def _margin_old(spec, params, s):
    c = config(spec, params)
    prior = _marginalization.marginalize_frame(spec.problem, variables(s), window_data(spec, params, s)[0], 0,
                                               c.marginalization_eps, factors=True)
    table = _slots.slide_oldest(s.table, s.n, camera_from_body(s.poses, params.T_bc), c)
    final = (s.times[0], s.poses[0], s.sbs[0], jnp.asarray(True))
    return _remove_slot(s, 0, table=table, imu=_imu_buf.slide(s.imu, params.placeholder), prior=prior), final


def _margin_second_new(spec, params, s):
    c = config(spec, params)
    F, k = c.frames, c.frames - 2
    prior = _marginalization.marginalize_frame(spec.problem, variables(s), window_data(spec, params, s)[0], k,
                                               c.marginalization_eps, factors=False)
    keep = True if c.max_imu_span is None else s.times[F - 1] - s.times[k - 1] <= c.max_imu_span
    imu = _imu_buf.join(s.imu, k, s.sbs[k - 1], keep, params.placeholder, params.noise, spec.propagation)
    table = _slots.drop(s.table, k, F - 1, camera_from_body(s.poses, params.T_bc), c)
    s = _remove_slot(s, k, table=table, imu=imu, prior=prior)
    return dataclasses.replace(s, counters=_count(s, dropped=1)), _no_slide(spec, params, s)[1]


def advance(spec: StepSpec, params: Params, s: StepState, fr: Frame) -> StepState:
    """Steps 1–2 of :func:`step`: the new frame predicted from its IMU interval, its
    observations in the table, the pending tracks triangulated, the intervals whose bias
    moved integrated again: the state the window solve starts from."""
    c = config(spec, params)
    k = s.n
    imu = _imu_buf.put(s.imu, k - 1, fr.imu_t, fr.imu_acc, fr.imu_gyr, fr.imu_count)
    imu, pre = _imu_buf.integrate(imu, k - 1, s.sbs[k - 1], params.noise, spec.propagation)
    pose_new, sb_new = _imu.predict(s.poses[k - 1], s.sbs[k - 1], pre, params.gravity)
    poses, sbs = s.poses.at[k].set(pose_new), s.sbs.at[k].set(sb_new)
    n = k + 1
    table = _slots.add(s.table, k, fr.ids, fr.uv, fr.valid)
    table = _slots.triangulate(table, n, camera_from_body(poses, params.T_bc), c)
    imu = _imu_buf.repropagate(imu, sbs, n, c, params.noise, spec.propagation)
    return dataclasses.replace(s, poses=poses, sbs=sbs, times=s.times.at[k].set(fr.t), n=n, table=table, imu=imu)


def solve(spec: StepSpec, params: Params, s: StepState, t):
    """Step 3 of :func:`step` on the advanced state ``s`` of the frame at time ``t``: the
    window solve (a failed one keeps ``s``), the outlier gates, the health checks and the
    newest frame's covariance; returns the state and the frame's outputs."""
    c = config(spec, params)
    k = s.n - 1
    data, left_out = window_data(spec, params, s)
    x0 = variables(s)
    res = compiled_solve(spec.problem, x0, data, c.max_iterations, params.tol)
    failed = solve_failed(res)
    errors, act = visual_errors(spec.problem, res.x, data)
    solved = dataclasses.replace(s.table, inv_depth=res.x.inv_depth)
    gated, removed, rejected = _slots.gate(solved, errors, act & data.obs_mask, data.obs_landmark, data.obs_frame,
                                          c)
    pick = partial(jax.tree_util.tree_map, lambda old, new: jnp.where(failed, old, new))
    x = pick(x0, res.x)
    health, report = _health.window_assess(spec.problem, c.health, s.health, t, x, data,
                                           jnp.where(failed, res.initial_cost, res.cost), act, s.table.uv,
                                           s.table.seen, s.table.live, s.n, *_health.bias_noise(c, params.noise))
    table = pick(s.table, gated)
    cov = jnp.full((FRAME_DIM,) * 2, jnp.nan)
    if c.covariance:  # at the solve's x, from its last linearization; unknown after a failed solve
        cov = jnp.where(failed, cov, covariance_from_system(res.system, k, data.frame_mask)[0])
    s = dataclasses.replace(s, poses=pick(s.poses, res.x.poses), sbs=pick(s.sbs, res.x.speed_bias), table=table,
                            health=health,
                            counters=_count(s, failed=failed.astype(jnp.int64),
                                            landmarks_removed=jnp.where(failed, 0, removed),
                                            observations_rejected=jnp.where(failed, 0, rejected),
                                            observations_truncated=left_out))
    out = dict(t=t, pose=s.poses[k], speed_bias=s.sbs[k], covariance=cov, status=res.status,
               iterations=res.iterations, initial_cost=res.initial_cost, cost=res.cost,
               active_landmarks=table.active.sum(), health=report.pop("flags"), health_values=report)
    return s, out


def slide(spec: StepSpec, params: Params, s: StepState):
    """Step 4 of :func:`step`: a full window slides (``lax.switch`` on the keyframe test);
    returns the state, ``keyframe`` (1 the oldest marginalized, 0 the second-newest dropped,
    −1 window not full) and ``final`` (``(t, pose, speed_bias, left)`` of the frame that left)."""
    F = spec.config.frames
    full = s.n == F
    keyframe = full & _slots.is_keyframe(s.table, F - 3, F - 2, config(spec, params).keyframe_parallax)
    branch = jnp.where(full, jnp.where(keyframe, 1, 2), 0)
    s, final = jax.lax.switch(branch, [partial(f, spec, params) for f in (_no_slide, _margin_old, _margin_second_new)],
                              s)
    return s, jnp.where(full, keyframe.astype(jnp.int32), -1), final


def step(spec: StepSpec, params: Params, s: StepState, fr: Frame):
    """One camera frame (module docstring): :func:`advance`, :func:`solve`, :func:`slide`.
    Returns the new state and the frame's outputs: the online estimate (``t``, ``pose``,
    ``speed_bias`` of the new frame after its solve, its marginal ``covariance`` (15, 15)
    (:func:`jaxvio.vio.covariance.frame_covariance`, NaN where not positive definite or not
    asked for by ``config.covariance``)), the solve's ``status``, ``iterations``,
    ``initial_cost``, ``cost``, the ``active_landmarks`` after the gates, ``keyframe`` and
    ``final`` (:func:`slide`), ``health``, the health bits of the solve (0: healthy), and
    ``health_values``, the monitor's numbers (:func:`jaxvio.vio.estimator.health.assess`)."""
    s, out = solve(spec, params, advance(spec, params, s, fr), fr.t)
    s, out["keyframe"], out["final"] = slide(spec, params, s)
    return s, out


_jit = partial(_xla_options.fast_compile_jit, static_argnames=("spec",))  # the window kernels' compiler options


def _step_keeping_inputs(spec: StepSpec, params: Params, s: StepState, fr: Frame):
    advanced = advance(spec, params, s, fr)
    solved, out = solve(spec, params, advanced, fr.t)
    s, out["keyframe"], out["final"] = slide(spec, params, solved)
    return s, out, advanced, solved


#: :func:`step`, compiled, the state donated (its buffers reused for the new state: a
#: third less time per frame than copying them, measured on the demo's window); the
#: Python estimator's call per frame.  One program per spec and frame capacity.
compiled_step = _xla_options.fast_compile_jit(step, static_argnames=("spec",), donate_argnames=("s",))
#: :data:`compiled_step` that also returns the states it passed through, ``(state, out,
#: advanced, solved)``: the state the window solve started from and the solved one the
#: slide took (``SlidingWindowEstimator(keep_inputs=True)``; the extra outputs cost time).
compiled_step_keeping_inputs = _xla_options.fast_compile_jit(_step_keeping_inputs, static_argnames=("spec",),
                                                             donate_argnames=("s",))


window_data_jit = _jit(lambda spec, params, s: window_data(spec, params, s)[0])
