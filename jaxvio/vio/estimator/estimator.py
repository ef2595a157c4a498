"""The sliding-window VIO estimator as a Python class: a thin wrapper of the compiled step.

:meth:`SlidingWindowEstimator.add_frame` checks a camera frame at the boundary
(:mod:`~jaxvio.vio.estimator.inputs`), packs it into fixed-capacity arrays and runs one
compiled :func:`jaxvio.vio.estimator.step.step` on it: preintegration and prediction,
landmark slots and triangulation, the window solve, the outlier gates, the health checks,
and the slide (MARGIN_OLD or MARGIN_SECOND_NEW).  The state lives in a
:class:`~jaxvio.vio.estimator.step.StepState`; the class keeps the per-frame outputs
(:attr:`online`, :attr:`final`, :attr:`diagnostics`) and reads the window back for users
(:attr:`poses`, :attr:`landmarks`, :meth:`window_data`, :meth:`observability`).

Assumption of this version: the first frame is initialized from a known state
(ground truth in the simulator, or :func:`jaxvio.vio.initialization.static_initialize`);
a gauge prior fixes its position and yaw, the four directions a visual-inertial window
cannot observe, and a weak prior its biases.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from ... import validate as _validate
from .. import observability as _observability
from ..problem import WindowData, WindowState
from ...solver import Status
from . import inputs as _inputs
from . import imu_buffers as _imu_buf
from . import step as _step
from .config import WindowConfig, check_config
from .diagnostics import Diagnostics
from .scan import pack
from .spec import StepSpec
from .solve import compilation_counts as _solve_counts


@dataclasses.dataclass
class FrameEstimate:
    """A frame's estimate: time ``t``, ``pose (7,)``, ``speed_bias (9,)``; for an online
    estimate its marginal ``covariance (15, 15)`` in the tangent ``[δp, δθ, δv, δb_a, δb_g]``
    (:func:`jaxvio.vio.covariance.frame_covariance`; NaN where not positive definite or
    after a failed solve, None when ``WindowConfig.covariance`` is off, for the first frame
    and for the final estimates)."""

    t: float
    pose: np.ndarray
    speed_bias: np.ndarray
    covariance: np.ndarray | None = None


def compilation_counts() -> dict[str, int]:
    """How many programs each of the estimator's compiled kernels holds (one per input shape
    and static argument it was called with): ``step`` and ``step_keeping_inputs``
    (:data:`~jaxvio.vio.estimator.step.compiled_step`), ``window_data``, the window solve's kernels and the
    preintegration's (:func:`jaxvio.vio.estimator.solve.compilation_counts`).  After warm-up a
    run at fixed capacity should add none; a growing count is a recompilation."""
    kernels = dict(step=_step.compiled_step, step_keeping_inputs=_step.compiled_step_keeping_inputs,
                   window_data=_step.window_data_jit)
    return {**{name: f._cache_size() for name, f in kernels.items()}, **_solve_counts()}


def _admitted(frame, tracks):
    """``frame`` with the observations the step stores: those of live tracks (``tracks``, the
    slots' ids, −1 free) and, in the order given, as many new ids as there are free slots;
    the step ignores the others (the drop policy for more tracks than ``max_landmarks``),
    so a frame never holds more than ``max_landmarks``."""
    t, imu, ids, uv = frame
    known = np.isin(ids, tracks[tracks >= 0])
    keep = known | (np.cumsum(~known) <= np.sum(tracks < 0))
    return t, imu, ids[keep], uv[keep]


def _grown(capacity: int, need: int) -> int:
    while capacity < need:  # doubling: a few compilations at most, however the input grows
        capacity *= 2
    return capacity


class SlidingWindowEstimator:
    """Sliding-window VIO over a stream of camera frames with IMU in between.

    Usage::

        est = SlidingWindowEstimator(noise, T_bc, config)
        est.initialize(t0, pose0, speed_bias0)
        for each frame: est.add_frame(t, (t_imu, acc, gyr), landmark_ids, uv)
        est.online        # newest-frame estimate after each solve
        est.final         # each frame's estimate when it left the window
        est.diagnostics   # per frame (jaxvio.vio.estimator.diagnostics)
        est.health        # the health monitor's flags so far (jaxvio.vio.estimator.health)

    ``noise`` is a :class:`jaxvio.imu.ImuNoise`; ``T_bc`` the camera-in-body pose.  A frame
    holds ``max_landmarks`` observations (:func:`_admitted`) and 32 IMU samples, doubled for
    a frame with more (one compilation each); an interval ``interval_samples``, doubled at
    the first frame until ``max_imu_span`` fits at its IMU rate, and for a longer frame (a
    joined interval that would need more has no IMU factor).  The window: ``poses (F, 7)``,
    ``sbs (F, 9)``, ``times (F,)``, the first ``n`` filled; ``landmarks``
    (:class:`~jaxvio.vio.estimator.slots.SlotTable`), ``imu``
    (:class:`~jaxvio.vio.estimator.imu_buffers.ImuBuffers`), ``prior``: numpy copies of the
    ``step_state`` (:class:`~jaxvio.vio.estimator.step.StepState`; each step reuses its buffers).
    With ``keep_inputs=True``, ``last_solve_input`` and ``last_slide_input``: the ``(x,
    window data)`` that entered the latest solve and slide (a slower compiled step).
    """

    def __init__(self, noise, T_bc, config: WindowConfig = WindowConfig(), gravity=None, interval_samples=2048,
                 keep_inputs=False):
        _validate.require_x64("SlidingWindowEstimator")
        check_config(config)
        self.noise, self.T_bc, self.gravity = _inputs.sensors(noise, T_bc, gravity)
        self.spec = StepSpec.create(config, noise, interval_samples)
        self.cfg, self.problem = config, self.spec.problem
        self.F, self.M, self.K = config.frames, config.max_landmarks, config.observations
        self.online, self.final = [], []  # FrameEstimate lists
        self.diagnostics = Diagnostics()
        self.params = self.step_state = self._t = None
        self._samples, self._tracks = 32, np.full(self.M, -1)  # IMU samples per frame; the slots' track ids
        self.keep_inputs = bool(keep_inputs)
        self._solved_from = self._slid_from = None  # the states the latest solve and slide started from

    def initialize(self, t0, pose0, speed_bias0):
        """Start the window at time ``t0`` [s] from a known ``pose0`` (7,) ``T_wb`` and
        ``speed_bias0`` (9,) ``[v, b_a, b_g]``.  Inputs are widened to float64 (copies); the
        quaternion is normalized (:func:`jaxvio.validate.unit_quaternions`: a warning when
        it is off by more than 1e-6, ``ValueError`` beyond 1e-2); ``ValueError`` names a bad
        argument and leaves the estimator unchanged."""
        t0, pose0, sb0 = _inputs.initial_state(t0, pose0, speed_bias0)
        self.params, self.step_state = _step.initial(self.spec, self.noise, self.T_bc, self.gravity, t0, pose0, sb0)
        self._t = t0
        self.online.append(FrameEstimate(t0, pose0.copy(), sb0.copy()))
        self.diagnostics.health_t0 = t0

    def add_frame(self, t, imu_samples, landmark_ids, uv):
        """Process one camera frame: IMU segment since the last frame, its observations.

        ``imu_samples = (t, acc, gyr)`` covers the previous frame time to ``t``;
        ``landmark_ids (n,)`` are non-negative integers, ``uv (n, 2)`` normalized image
        coordinates.  An id not seen before starts a new track (triangulated once it has
        ``min_views`` observations with ``min_parallax``); ids of tracks that were dropped
        start afresh.  Bad input raises ``ValueError`` and leaves the estimator unchanged.
        """
        if self.step_state is None:
            raise RuntimeError("call initialize() before add_frame()")
        frame = _admitted(_inputs.frame_input(t, imu_samples, landmark_ids, uv, self._t), self._tracks)
        t_imu = frame[1][0]
        S = self._samples = _grown(self._samples, t_imu.shape[0])
        span = self.cfg.max_imu_span  # the buffer holds an interval joined up to it (at the first frame's rate)
        need = max(S, 0 if self.diagnostics.status or span is None else int(span / np.median(np.diff(t_imu))) + 8)
        if need > self.spec.interval_samples:  # a longer frame than the buffer holds: a larger one
            self.spec = dataclasses.replace(self.spec, interval_samples=_grown(self.spec.interval_samples, need))
            imu = _imu_buf.with_capacity(self.step_state.imu, self.spec.interval_samples)
            self.step_state = dataclasses.replace(self.step_state, imu=imu)
        fr = jax.tree_util.tree_map(lambda a: a[0], pack([frame], S, self.M))
        t0 = time.perf_counter()
        if self.keep_inputs:
            state, out, advanced, solved = _step.compiled_step_keeping_inputs(self.spec, self.params, self.step_state, fr)
        else:
            state, out = _step.compiled_step(self.spec, self.params, self.step_state, fr)  # the old state is donated
        out, counters, self._tracks = jax.device_get((out, state.counters, state.table.track))
        self.diagnostics.record_step(out, counters, time.perf_counter() - t0)
        if self.keep_inputs:
            self._solved_from = advanced
            self._slid_from = solved if out["keyframe"] >= 0 else self._slid_from
        self.step_state, self._t = state, frame[0]
        cov = np.array(out["covariance"]) if self.cfg.covariance else None
        self.online.append(FrameEstimate(frame[0], np.array(out["pose"]), np.array(out["speed_bias"]), cov))
        t_left, pose, sb, left = out["final"]
        if left:
            self.final.append(FrameEstimate(float(t_left), np.array(pose), np.array(sb)))

    def _read(self, name):
        return None if self.step_state is None else jax.device_get(getattr(self.step_state, name))

    poses, sbs, times, prior, landmarks, imu = (property(lambda self, k=k: self._read(k))
                                                for k in ("poses", "sbs", "times", "prior", "table", "imu"))

    @property
    def n(self) -> int:
        """Filled frame slots (0 before :meth:`initialize`)."""
        return 0 if self.step_state is None else int(self.step_state.n)

    def window_data(self) -> WindowData:
        """The window's measurements as the compiled kernels take them (numpy copies)."""
        return jax.device_get(_step.window_data_jit(self.spec, self.params, self.step_state))

    def state(self) -> WindowState:
        """The window's variables ``x`` (device arrays: copies, the step reuses the state's)."""
        return jax.tree_util.tree_map(lambda a: a.copy(), _step.variables(self.step_state))

    def _input(self, s):
        if s is not None:
            return jax.device_get((_step.variables(s), _step.window_data_jit(self.spec, self.params, s)))

    #: ``(x, window data)`` (numpy) that entered the latest window solve, and of the solved
    #: window the latest slide took (None before them; kept with ``keep_inputs=True``).
    last_solve_input = property(lambda self: self._input(self._solved_from))
    last_slide_input = property(lambda self: self._input(self._slid_from))

    @property
    def last_status(self) -> Status | None:
        """Status of the latest window solve (``None`` before the first)."""
        return Status(self.diagnostics.status[-1]) if self.diagnostics.status else None

    def observability(self, **options):
        """What the current window could not observe: an
        :class:`jaxvio.vio.observability.ObservabilityReport` (options of
        :func:`jaxvio.vio.observability.window_observability`).  The 4 gauge directions (x, y,
        z, yaw) are expected to be undetermined; ``report.unobservable`` names what else is."""
        return _observability.window_observability(self, **options)

    def solve_summary(self) -> dict:
        """The window solves so far (:meth:`jaxvio.vio.estimator.diagnostics.Diagnostics.summary`),
        ``health`` included (``health["ok"]`` false once a check of
        :mod:`jaxvio.vio.estimator.health` fired)."""
        return self.diagnostics.summary()

    @property
    def health(self) -> int:
        """The health bits raised so far (OR over the solves; 0: healthy;
        :func:`jaxvio.vio.estimator.health.describe` says them in words)."""
        return 0 if self.step_state is None else int(self.step_state.health.flags)
