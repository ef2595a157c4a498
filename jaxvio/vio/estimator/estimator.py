"""The sliding-window VIO estimator, a thin Python class over the package's pieces.

Per camera frame (:meth:`SlidingWindowEstimator.add_frame`):

1. preintegrate the IMU samples since the previous frame at the current bias estimate
   and predict the new state with them (seed eq. 32; :mod:`~jaxvio.vio.estimator.imu_intervals`);
2. store the frame's observations; tracks seen for the first time get a landmark slot,
   and are triangulated once their rays have enough parallax
   (:mod:`~jaxvio.vio.estimator.landmarks`);
3. solve the window (prior + IMU + visual, one compiled LM run at fixed capacity,
   :mod:`~jaxvio.vio.estimator.solve`), then gate outliers (:mod:`~jaxvio.vio.estimator.gates`);
4. once the window is full, slide (:mod:`~jaxvio.vio.estimator.keyframes` decides how):
   marginalize the oldest frame into the prior (its IMU factor and the visual factors of
   the landmarks it hosts, by the Schur complement of :mod:`jaxvio.vio.marginalization`),
   handing its landmarks to the next frame that sees them; or drop the second-newest
   frame, joining its two IMU intervals.

Assumption of this version: the first frame is initialized from a known state
(ground truth in the simulator); a gauge prior fixes its position and yaw, the four
directions a visual-inertial window cannot observe, and a weak prior its biases.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from ... import imu as _imu
from .. import marginalization as _marginalization
from .. import observability as _observability
from ..covariance import covariance_from_system_jit
from ...lie import pose as _pose
from ... import validate as _validate
from ..prior import empty_prior
from ..problem import WindowData, WindowState
from ...solver import Status
from ...factors.state_layout import FRAME_DIM, SPEED_BIAS_DIM
from ..triangulation import camera_from_body
from . import diagnostics as _diag
from . import health as _health
from . import inputs as _inputs
from .config import WindowConfig, check_config, gauge_prior
from .gates import apply_gates
from .imu_intervals import ImuIntervals
from .keyframes import is_keyframe
from .landmarks import Landmarks, triangulate_pending
from .solve import solve_failed, solve_window, visual_errors, window_tolerances

_IDENTITY_POSE = np.asarray(_pose.identity())  # [p, q] of an empty slot (numpy: copied on assignment)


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


def _numpy(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


class SlidingWindowEstimator:
    """Sliding-window VIO over a stream of camera frames with IMU in between.

    Usage::

        est = SlidingWindowEstimator(noise, T_bc, config)
        est.initialize(t0, pose0, speed_bias0)
        for each frame: est.add_frame(t, (t_imu, acc, gyr), landmark_ids, uv)
        est.online        # newest-frame estimate after each solve
        est.final         # each frame's estimate when it left the window
        est.diagnostics   # per solve and per frame (jaxvio.vio.estimator.diagnostics)
        est.health        # the health monitor's flags so far (jaxvio.vio.estimator.health)

    ``noise`` is a :class:`jaxvio.imu.ImuNoise`; ``T_bc`` the camera-in-body pose.  The
    window's frames are ``poses (F, 7)``, ``sbs (F, 9)``, ``times (F,)``, the first ``n``
    filled; ``landmarks`` its landmark slots, ``imu`` its IMU intervals, ``prior`` its
    marginalization prior.  ``last_solve_input`` and ``last_slide_input`` keep the
    ``(state, window data)`` that entered the latest solve and the latest slide.
    """

    def __init__(self, noise, T_bc, config: WindowConfig = WindowConfig(), gravity=None):
        _validate.require_x64("SlidingWindowEstimator")
        check_config(config)
        self.noise, self.T_bc, self.gravity = _inputs.sensors(noise, T_bc, gravity)
        self.cfg = config
        self.problem = config.problem()
        F, M = config.frames, config.max_landmarks
        self.F, self.M, self.K = F, M, config.observations
        self.poses, self.sbs, self.times = np.tile(_IDENTITY_POSE, (F, 1)), np.zeros((F, SPEED_BIAS_DIM)), np.full(F, np.nan)
        self.n = 0  # filled frame slots
        self.landmarks, self.imu = Landmarks.empty(M, F), ImuIntervals.empty(F, noise)
        self.prior = empty_prior(self.poses, self.sbs)
        self.online: list[FrameEstimate] = []
        self.final: list[FrameEstimate] = []
        self.diagnostics = _diag.Diagnostics()
        self.last_solve_input = self.last_slide_input = None
        self._health = None
        self._tol = window_tolerances(ftol=config.ftol, tau=config.tau)

    def initialize(self, t0, pose0, speed_bias0):
        """Start the window at time ``t0`` [s] from a known ``pose0`` (7,) ``T_wb`` and
        ``speed_bias0`` (9,) ``[v, b_a, b_g]``.  Inputs are widened to float64 (copies); the
        quaternion is normalized (:func:`jaxvio.validate.unit_quaternions`: a warning when
        it is off by more than 1e-6, ``ValueError`` beyond 1e-2); ``ValueError`` names a bad
        argument and leaves the estimator unchanged."""
        t0, pose0, sb0 = _inputs.initial_state(t0, pose0, speed_bias0)
        self.poses[0], self.sbs[0], self.times[0], self.n = pose0, sb0, t0, 1
        self.prior = gauge_prior(self.cfg, self.poses, self.sbs)
        self.online.append(FrameEstimate(t0, pose0.copy(), sb0.copy()))
        self._health = _health.start(self.cfg.health, t0, sb0)
        self.diagnostics.health_t0 = float(t0)

    def add_frame(self, t, imu_samples, landmark_ids, uv):
        """Process one camera frame: IMU segment since the last frame, its observations.

        ``imu_samples = (t, acc, gyr)`` covers the previous frame time to ``t``;
        ``landmark_ids (n,)`` are non-negative integers, ``uv (n, 2)`` normalized image
        coordinates.  An id not seen before starts a new track (triangulated once it has
        ``min_views`` observations with ``min_parallax``); ids of tracks that were dropped
        start afresh.  Bad input raises ``ValueError`` and leaves the estimator unchanged.
        """
        if self.n == 0:
            raise RuntimeError("call initialize() before add_frame()")
        t, segment, ids, uv = _inputs.frame_input(t, imu_samples, landmark_ids, uv, self.times[self.n - 1])
        k = self.n
        pre = self.imu.integrate(k - 1, segment, self.sbs[k - 1])
        pose_new, sb_new = _imu.predict(self.poses[k - 1], self.sbs[k - 1], pre, self.gravity)
        self.poses[k], self.sbs[k], self.times[k], self.n = np.asarray(pose_new), np.asarray(sb_new), t, k + 1
        self.landmarks.add(k, ids, uv)
        triangulate_pending(self.landmarks, self.n, self.camera_poses, self.cfg)
        self.imu.repropagate(self.sbs, self.n, self.cfg)
        cov = self._solve()
        self.online.append(FrameEstimate(t, self.poses[k].copy(), self.sbs[k].copy(), cov))
        full = self.n == self.F
        keyframe = full and is_keyframe(self.landmarks, self.F - 3, self.F - 2, self.cfg.keyframe_parallax)
        self.diagnostics.slides.append(self._slide(keyframe) if full else "")

    def camera_poses(self):
        """``(R_wc (F, 3, 3), p_wc (F, 3))`` of every frame slot, in one batched pass."""
        return camera_from_body(self.poses, self.T_bc)

    def window_data(self) -> WindowData:
        """The window's measurements as the compiled kernels take them (numpy copies)."""
        return _window_data(self)[0]

    def state(self) -> WindowState:
        """The window's variables ``x`` (device arrays)."""
        return jax.tree_util.tree_map(jnp.asarray, _numpy_state(self))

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
        return 0 if self._health is None else int(self._health.flags)

    def _solve(self):
        """Solve the window, gate, check its health; returns the newest frame's covariance."""
        data, left_out = _window_data(self)
        x0 = _numpy_state(self)
        self.last_solve_input, log = (x0, data), self.diagnostics
        log.observations_truncated += left_out
        t0 = time.perf_counter()
        # check=False: add_frame validated the inputs; inside jit a non-finite start is NON_FINITE
        res = jax.block_until_ready(solve_window(self.problem, x0, data, self.cfg.max_iterations, self._tol,
                                                 check=False))
        log.record_solve(res, time.perf_counter() - t0)
        failed = bool(solve_failed(res))
        x, cost = (x0, res.initial_cost) if failed else (res.x, res.cost)
        # as the compiled step: the visual flags of the solver's result, the rest of the kept state
        errors, active = (np.asarray(a) for a in visual_errors(self.problem, res.x, data))
        lms, t = self.landmarks, float(self.times[self.n - 1])
        self._health, report = _health.window_assess_jit(
            self.problem, self.cfg.health, self._health, t, x, data, cost, active, lms.uv, lms.seen, lms.live, self.n,
            *_health.bias_noise(self.cfg, self.noise))
        log.record_health(jax.device_get(report), t)
        if failed:  # keep the previous state: a failed solve never corrupts the window
            log.failed += 1
        else:
            self.poses, self.sbs, self.landmarks.inv_depth = (np.array(a) for a in (res.x.poses, res.x.speed_bias,
                                                                                     res.x.inv_depth))
            removed, rejected = apply_gates(self.landmarks, errors, active, _entries(data), self.cfg)
            log.landmarks_removed += removed
            log.observations_rejected += rejected
        log.active_landmarks.append(int(self.landmarks.active.sum()))
        if not self.cfg.covariance:
            return None
        if failed:  # no covariance of a state the estimator did not keep
            return np.full((FRAME_DIM, FRAME_DIM), np.nan)
        # a copy: np.asarray of a device array can be a view that keeps the device buffer alive
        return np.array(covariance_from_system_jit(res.system, self.n - 1, data.frame_mask)[0])

    def _slide(self, keyframe: bool) -> str:
        """Slide the full window: marginalize the oldest frame when the second-newest is a
        keyframe (MARGIN_OLD), drop the second-newest otherwise (MARGIN_SECOND_NEW)."""
        F, c, eps = self.F, 0 if keyframe else self.F - 2, self.cfg.marginalization_eps
        x, data = self.last_slide_input = (_numpy_state(self), self.window_data())
        self.prior = _numpy(_marginalization.marginalize_frame(self.problem, x, data, c, eps, factors=keyframe))
        cameras = self.camera_poses()
        if keyframe:
            self.final.append(FrameEstimate(float(self.times[0]), self.poses[0].copy(), self.sbs[0].copy()))
            self.landmarks.slide_oldest(self.n, cameras, self.cfg)
            self.imu.slide()
        else:
            span, limit = self.times[F - 1] - self.times[c - 1], self.cfg.max_imu_span
            self.imu.join(c, self.sbs[c - 1], keep=limit is None or span <= limit)
            self.landmarks.drop(c, F - 1, cameras, self.cfg)
            self.diagnostics.dropped += 1
        self.poses, self.sbs, self.times = _remove_slot(c, self.poses, self.sbs, self.times)
        self.n -= 1
        return _diag.MARGINALIZE_OLDEST if keyframe else _diag.DROP_SECOND_NEWEST


def _remove_slot(c: int, poses, sbs, times):
    """The frame arrays without slot ``c``: the slots above it move down one, the last is empty."""
    keep = np.arange(poses.shape[0]) != c
    return (np.concatenate([poses[keep], _IDENTITY_POSE[None]]), np.concatenate([sbs[keep], np.zeros((1, SPEED_BIAS_DIM))]),
            np.append(times[keep], np.nan))


def _numpy_state(est: SlidingWindowEstimator) -> WindowState:
    # numpy copies for the compiled kernels (jnp.asarray costs a dispatch per array)
    return WindowState(est.poses.copy(), est.sbs.copy(), est.landmarks.inv_depth.copy())


def _entries(data: WindowData):
    n = int(data.obs_mask.sum())
    return data.obs_landmark[:n].astype(np.int64), data.obs_frame[:n].astype(np.int64)


def _window_data(est: SlidingWindowEstimator) -> tuple[WindowData, int]:
    """The estimator's window as :class:`jaxvio.vio.problem.WindowData` (numpy copies; ``jit``
    moves them to the device), and how many observations were left out beyond ``K``."""
    F, K, lms = est.F, est.K, est.landmarks
    pre, L, imu_mask = est.imu.stacked(est.n)
    m, f, left_out = lms.entries(est.n, K)
    o_lm, o_fr, o_uv, o_mask = np.zeros(K, np.int32), np.zeros(K, np.int32), np.zeros((K, 2)), np.zeros(K, bool)
    o_lm[: m.size], o_fr[: m.size], o_uv[: m.size], o_mask[: m.size] = m, f, lms.uv[m, f], True
    return WindowData(
        frame_mask=np.arange(F) < est.n, imu_pre=pre, imu_sqrt_info=L, imu_mask=imu_mask,
        host=lms.host.copy(), uv_host=lms.uv_host(), lm_mask=lms.active.copy(),
        obs_landmark=o_lm, obs_frame=o_fr, obs_uv=o_uv, obs_mask=o_mask,
        T_bc=np.array(est.T_bc, np.float64), gravity=np.array(est.gravity, np.float64),
        vis_sqrt_info=np.float64(est.cfg.vis_sqrt_info),
        prior=jax.tree_util.tree_map(np.array, est.prior),
    ), left_out
