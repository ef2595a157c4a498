"""The sliding-window VIO estimator: solve, marginalize, slide (VINS-Mono style).

Per camera frame (``SlidingWindowEstimator.add_frame``):

1. preintegrate the IMU samples since the previous frame at the current bias
   estimate and predict the new state with them (seed eq. 32);
2. store the frame's observations; landmarks seen for the first time get a slot
   hosted in this frame, and are initialized by linear triangulation from every
   window frame that sees them once the rays have enough parallax;
3. solve the window (prior + IMU + visual, one jitted LM run, fixed capacity);
4. when the window is full, marginalize the oldest frame: its IMU factor and the
   visual factors of the landmarks it hosts are folded, with the old prior, into a
   new prior by the Schur complement (:mod:`jaxvio.marginalization`); the landmarks it
   hosted are handed to the next frame that sees them, their depth transferred
   (as VINS-Mono does); the arrays shift by one slot.

Everything that changes shape (landmark bookkeeping, IMU buffers) lives in numpy
on the Python side; what runs every frame (the solve, the marginalization) is
compiled once for the window's capacity.

Assumption of this version: the first frame is initialized from a known state
(ground truth in the simulator); a gauge prior fixes its position and yaw, the four
directions a visual-inertial window cannot observe, and a weak prior its biases.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import imu as _imu
from . import marginalization as _marginalization
from . import observability as _observability
from . import pose as _pose
from . import robust as _robust
from . import validate as _validate
from .problem import (FRAME_DIM, Prior, WindowData, WindowProblem, WindowState, check_window, first_frame_prior,
                      with_prior_gram)
from .solver import Status, Tolerances
from .triangulation import camera_from_body, triangulate
from .solver import lm as _lm
from .solver import xla_options as _xla_options
from .solver.damping import get as _strategy


@dataclasses.dataclass(frozen=True)
class WindowConfig:
    """Capacity and tuning of the estimator (VINS-Mono defaults where it has them)."""

    window_size: int = 10  # N: the window holds N + 1 frames
    max_landmarks: int = 300  # M
    # K: observation entries of one window solve (compacted list).  None: M·N, every landmark
    # seen in every frame but its host (the demo's windows fill ~90 % of that); beyond K the
    # observations of the highest landmark slots are left out of that solve (counted in
    # n_observations_truncated)
    max_observations: int | None = None
    max_iterations: int = 10  # LM iterations per window solve (at most)
    # relative decrease below which a window solve stops (Tolerances.ftol, Ceres's
    # function_tolerance).  With first-order Cauchy weights LM converges linearly (each
    # iteration's decrease 0.1-0.3 times the last); once one gains less than 1e-4 of F
    # (~0.1 of a cost ~1000), ~0.03 is left: a Mahalanobis distance of ~0.25 sigma to the
    # optimum.  Standard sequence, seeds 0-4: 4.8 iterations per solve instead of 10, ATE
    # within 2 % (README)
    ftol: float = 1e-4
    vis_sqrt_info: float = 460.0 / 1.5  # focal / 1.5 px, as VINS-Mono
    kernel: object = _robust.Cauchy(1.0)
    # Cauchy's rho'' < 0 everywhere: Ceres then weights first-order (J~ = sqrt(rho') J). With
    # the clipped Triggs model near-Gauss-Newton steps (small tau) are rejected; first-order
    # with tau = 1e-12 takes ~90 % of the decrease in its first iteration (notebook 04, section 5)
    robust_mode: str = _robust.FIRST_ORDER
    tau: float = 1e-12  # mu0 = tau max diag H; diag H holds the stiff gauge prior and bias random walks
    jacobians: str = "analytic"
    min_parallax: float = 10.0 / 460.0  # [rad] between the extreme rays before a landmark is triangulated
    min_views: int = 3  # observations needed to triangulate
    max_reprojection: float = 3.0 / 460.0  # triangulation / outlier gate on the normalized plane (3 px)
    # per-observation chi-square gate on the whitened visual residual s = |r|^2 (5.99: the 95 %
    # quantile of chi2(2), 3.7 px at 1.5 px sigma).  After each solve an observation above it
    # leaves its track; triangulation drops its worst view while a view fails max_reprojection.
    # None (default): off, only whole landmarks are dropped (VINS-Mono)
    outlier_chi2: float | None = None
    min_depth: float = 0.1
    max_depth: float = 200.0
    prior_position_sigma: float = 1e-3  # gauge prior on the first frame [m]
    prior_yaw_sigma: float = 1e-3  # [rad]
    # initialize() takes a known first state (ground truth in the simulator): roll/pitch
    # and velocity priors on it; None leaves them to the IMU and the camera
    prior_tilt_sigma: float | None = 1e-3  # [rad]
    prior_velocity_sigma: float | None = 1e-2  # [m/s]
    prior_acc_bias_sigma: float = 0.1  # weak prior on the first biases [m/s²]
    prior_gyro_bias_sigma: float = 0.01  # [rad/s]
    bias_repropagate_acc: float = 0.1  # re-integrate a segment when b_a moved more than this [m/s²]
    bias_repropagate_gyro: float = 0.01  # ... or b_g more than this [rad/s]
    marginalization_eps: float = 1e-8
    # VINS-Mono's MIN_PARALLAX (10 px / f): below it the second-newest frame is dropped
    # (MARGIN_SECOND_NEW) instead of the oldest marginalized; None: every frame is a keyframe
    keyframe_parallax: float | None = 10.0 / 460.0
    # longest IMU factor [s]: when dropping the second-newest frame would join its IMU
    # intervals beyond this, the IMU factor between the third-newest and the newest frame
    # is left out instead (VINS-Mono skips factors over 10 s).  Standing still, every new
    # frame is dropped and the joined interval would otherwise grow without end (and the
    # cost and compiled size of its preintegration, redone at each drop, with it); the
    # frames with parallax stay in the window and keep the landmarks' depths.  None: no bound
    max_imu_span: float | None = 10.0

    @property
    def frames(self) -> int:
        return self.window_size + 1

    @property
    def observations(self) -> int:
        """K, the capacity of the compacted observation list."""
        return self.max_landmarks * self.window_size if self.max_observations is None else self.max_observations


# ----------------------------------------------------------------------------- jitted kernels


def window_tolerances(gtol=1e-10, xtol=1e-10, ftol=1e-10, tau=None) -> Tolerances:
    """Stopping tests of the window solve (see :class:`jaxvio.solver.Tolerances`);
    ``tau`` defaults to ``WindowConfig.tau``."""
    tau = WindowConfig.tau if tau is None else tau
    return Tolerances(*(jnp.asarray(v, jnp.float64) for v in (gtol, xtol, ftol, 0.0, tau, 1.0, 1e16)))


@partial(_xla_options.jit, static_argnames=("problem", "max_iterations"))
def _solve_window(problem: WindowProblem, x: WindowState, data: WindowData, max_iterations: int, tol: Tolerances):
    return _lm.solve(problem, x, with_prior_gram(data), tol, strategy=_strategy("nielsen"),
                     max_iterations=max_iterations)


def solve_window(problem: WindowProblem, x: WindowState, data: WindowData, max_iterations: int = 10,
                 tol: Tolerances | None = None, *, check: bool = True):
    """One LM solve of the window (the solver's loop, Nielsen damping), compiled once
    per capacity.  ``check`` validates the window first (:func:`jaxvio.problem.check_window`);
    a point that moves behind a camera during the solve gives a zero-weight, flagged
    residual, never NaN.  Returns the solver's :class:`jaxvio.solver.Result`."""
    if check:
        check_window(x, data)
    tol = window_tolerances() if tol is None else tol
    return _solve_window(problem, x, data, max_iterations, tol)


def solve_failed(res) -> bool:
    """Whether a window solve's result must be discarded (host side).

    Discarded: status ``NON_FINITE`` (the linearization at the start was not finite),
    or a non-finite state or cost in the result.  Every other status keeps the
    solver's ``x``: LM only moves to points of finite, lower cost, so a ``DAMPING_LIMIT``
    or ``MAX_ITERATIONS`` result is never worse than its start (those are counted in
    :meth:`SlidingWindowEstimator.solve_summary`, not discarded).
    """
    if int(res.status) == Status.NON_FINITE or not np.isfinite(float(res.cost)):
        return True
    return not all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree_util.tree_leaves(res.x))


_sqrt_information = jax.jit(_imu.sqrt_information)
_IDENTITY_POSE = np.asarray(_pose.identity())  # [p, q] of an empty slot (numpy: copied on assignment)


@partial(jax.jit, static_argnames=("problem",))
def _visual_errors(problem: WindowProblem, x: WindowState, data: WindowData):
    """Unwhitened reprojection error norms (normalized plane) and active flags, (K,)."""
    r, act = problem.visual_residuals(x, data)
    return jnp.linalg.norm(r, axis=1) / data.vis_sqrt_info, act


@dataclasses.dataclass
class FrameEstimate:
    t: float
    pose: np.ndarray
    speed_bias: np.ndarray


def _check_config(c: WindowConfig) -> None:
    """The settings of a :class:`WindowConfig` that would break the estimator; ``ValueError``."""
    if not isinstance(c, WindowConfig):
        raise ValueError(f"config must be a WindowConfig, got {type(c).__name__}")
    for name, lo in (("window_size", 2), ("max_landmarks", 1), ("max_iterations", 1), ("min_views", 2),
                     ("max_observations", 1)):
        v = getattr(c, name)
        if name == "max_observations" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"WindowConfig.{name} must be an integer >= {lo}, got {v!r}")
    for name in ("vis_sqrt_info", "tau", "min_depth", "max_depth", "max_reprojection", "prior_position_sigma",
                 "prior_yaw_sigma", "prior_acc_bias_sigma", "prior_gyro_bias_sigma", "marginalization_eps"):
        v = getattr(c, name)
        if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
            raise ValueError(f"WindowConfig.{name} must be a finite positive number, got {v!r}")
    for name in ("prior_tilt_sigma", "prior_velocity_sigma", "keyframe_parallax", "outlier_chi2", "max_imu_span"):
        v = getattr(c, name)
        if v is not None and not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
            raise ValueError(f"WindowConfig.{name} must be None or a finite positive number, got {v!r}")
    if not c.max_depth > c.min_depth:
        raise ValueError(f"WindowConfig.max_depth ({c.max_depth}) must exceed min_depth ({c.min_depth})")
    if isinstance(c.ftol, bool) or not (isinstance(c.ftol, (int, float, np.floating)) and np.isfinite(c.ftol)
                                        and 0 <= c.ftol < 1):
        raise ValueError(f"WindowConfig.ftol must be a number in [0, 1), got {c.ftol!r}")
    if c.jacobians not in ("analytic", "autodiff"):
        raise ValueError(f"WindowConfig.jacobians must be 'analytic' or 'autodiff', got {c.jacobians!r}")
    if c.robust_mode not in _robust.MODES:
        raise ValueError(f"WindowConfig.robust_mode must be one of {_robust.MODES}, got {c.robust_mode!r}")


class SlidingWindowEstimator:
    """Sliding-window VIO over a stream of camera frames with IMU in between.

    Usage::

        est = SlidingWindowEstimator(noise, T_bc, config)
        est.initialize(t0, pose0, speed_bias0)
        for each frame: est.add_frame(t, (t_imu, acc, gyr), landmark_ids, uv)
        est.online        # newest-frame estimate after each solve
        est.final         # each frame's estimate when it left the window

    ``noise`` is a :class:`jaxvio.imu.ImuNoise`; ``T_bc`` the camera-in-body pose.
    """

    def __init__(self, noise, T_bc, config: WindowConfig = WindowConfig(), gravity=None):
        _validate.require_x64("SlidingWindowEstimator")
        _check_config(config)
        if not isinstance(noise, _imu.ImuNoise):
            raise ValueError(f"noise must be a jaxvio.imu.ImuNoise (continuous-time densities), got "
                             f"{type(noise).__name__}")
        T_bc = _validate.as_float64_array(T_bc, "T_bc", (7,))
        T_bc[3:] = _validate.unit_quaternions(T_bc[3:], "T_bc quaternion")
        self.cfg = config
        self.noise = noise
        self.T_bc = T_bc
        self.gravity = _validate.as_float64_array(_imu.G_W if gravity is None else gravity, "gravity", (3,))
        self.problem = WindowProblem(kernel=config.kernel, jacobians=config.jacobians, robust_mode=config.robust_mode)
        F, M = config.frames, config.max_landmarks
        self.F, self.M = F, M
        self.poses = np.tile(_IDENTITY_POSE, (F, 1))
        self.sbs = np.zeros((F, 9))
        self.inv_depth = np.ones(M)
        self.times = np.full(F, np.nan)
        self.n = 0  # filled frame slots
        self.segments = [None] * (F - 1)  # raw (t, acc, gyr) between slot k and k+1
        self.pres = [None] * (F - 1)
        self.sqrt_infos = [None] * (F - 1)  # whitening of each IMU factor, computed once per preintegration
        self.lm_id = np.full(M, -1, dtype=np.int64)
        self.lm_active = np.zeros(M, bool)
        self.host = np.zeros(M, dtype=np.int32)
        self.obs_uv = np.zeros((M, F, 2))
        self.obs_mask = np.zeros((M, F), bool)
        self.slot_of = {}
        self.prior = Prior(np.zeros((FRAME_DIM * F, FRAME_DIM * F)), np.zeros(FRAME_DIM * F),
                           self.poses.copy(), self.sbs.copy())
        self.online: list[FrameEstimate] = []
        self.final: list[FrameEstimate] = []
        self.solve_status: list[int] = []
        self.solve_iterations: list[int] = []
        self.solve_times: list[float] = []  # wall time of each window solve [s] (the first includes compilation)
        self.cost_history: list[tuple[float, float]] = []
        self.n_outliers_removed = 0
        self.n_failed_solves = 0  # solves whose result was discarded (previous state kept), see _solve
        self.n_observations_rejected = 0  # by the chi-square gate (WindowConfig.outlier_chi2)
        self.n_dropped = 0  # frames removed by MARGIN_SECOND_NEW
        self.K = config.observations
        self.n_observations_truncated = 0  # observations beyond the capacity K, left out of a solve
        self._entries = (np.zeros(0, np.int64), np.zeros(0, np.int64))  # (slot, frame) of the last window's entries
        self._truncated = 0  # observations the last window_data() left out (over K)
        self._tol = window_tolerances(ftol=config.ftol, tau=config.tau)
        self._dummy_pre = jax.tree_util.tree_map(np.asarray, _imu.preintegrate(
            np.array([0.0, 0.005]), np.tile([0.0, 0.0, 9.81], (2, 1)), np.zeros((2, 3)), np.zeros(3), np.zeros(3),
            noise, keep_samples=False))

    # ---- setup -----------------------------------------------------------------------
    def initialize(self, t0, pose0, speed_bias0):
        """Start the window at time ``t0`` [s] from a known ``pose0`` (7,) ``T_wb`` and
        ``speed_bias0`` (9,) ``[v, b_a, b_g]``.  Inputs are widened to float64 (copies); the
        quaternion is normalized (:func:`jaxvio.validate.unit_quaternions`: a warning when
        it is off by more than 1e-6, ``ValueError`` beyond 1e-2); ``ValueError`` names a bad
        argument and leaves the estimator unchanged."""
        _validate.require_x64("initialize")
        t0 = float(_validate.as_float64_array(t0, "initialize: t0", ()))
        pose0 = _validate.as_float64_array(pose0, "initialize: pose0", (7,))
        sb0 = _validate.as_float64_array(speed_bias0, "initialize: speed_bias0", (9,))
        pose0[3:] = _validate.unit_quaternions(pose0[3:], "initialize: pose0 quaternion", stacklevel=2)
        self.poses[0], self.sbs[0], self.times[0], self.n = pose0, sb0, float(t0), 1
        c = self.cfg  # gauge prior: position (3), yaw (1), biases (6) of frame 0; tilt, velocity
        self.prior = first_frame_prior(self.F, self.poses, self.sbs, position=c.prior_position_sigma,
                                       yaw=c.prior_yaw_sigma, tilt=c.prior_tilt_sigma,
                                       velocity=c.prior_velocity_sigma, acc_bias=c.prior_acc_bias_sigma,
                                       gyro_bias=c.prior_gyro_bias_sigma)
        self.online.append(FrameEstimate(float(t0), pose0.copy(), sb0.copy()))

    # ---- per frame -------------------------------------------------------------------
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
        _validate.require_x64("add_frame")
        t = float(_validate.as_float64_array(t, "add_frame: t", ()))
        if not (isinstance(imu_samples, (tuple, list)) and len(imu_samples) == 3):
            raise ValueError("add_frame: imu_samples must be a tuple (t, acc, gyr) of the IMU samples since the "
                             "previous frame")
        t_imu = _validate.monotonic(imu_samples[0], "add_frame: imu_samples t")
        acc = _validate.as_float64_array(imu_samples[1], "add_frame: imu_samples acc", (t_imu.shape[0], 3))
        gyr = _validate.as_float64_array(imu_samples[2], "add_frame: imu_samples gyr", (t_imu.shape[0], 3))
        if t_imu.shape[0] < 2:
            raise ValueError("add_frame: imu_samples t: at least two IMU samples are needed between two frames")
        ids_in = np.asarray(landmark_ids)
        if ids_in.ndim != 1 or (ids_in.size and not np.issubdtype(ids_in.dtype, np.integer)):
            raise ValueError(f"add_frame: landmark_ids must be a 1-D integer array, got dtype {ids_in.dtype}, "
                             f"shape {ids_in.shape}")
        landmark_ids = ids_in.astype(np.int64)
        if np.any(landmark_ids < 0):
            raise ValueError("add_frame: landmark ids must be >= 0 (a new id starts a new track)")
        if np.unique(landmark_ids).size != landmark_ids.size:
            raise ValueError("add_frame: a landmark id appears twice in one frame; pass one observation per landmark")
        uv = _validate.as_float64_array(uv, "add_frame: uv", finite=False)
        if uv.shape != (landmark_ids.shape[0], 2):
            raise ValueError(f"add_frame: uv must be (n, 2) for n landmark ids, got {uv.shape} for {landmark_ids.shape}")
        if not np.all(np.isfinite(uv)):
            raise ValueError("add_frame: uv contains non-finite observations")
        if not t > self.times[self.n - 1]:
            raise ValueError(f"add_frame: frame time {t} is not after the previous frame {self.times[self.n - 1]}")
        # the segment must span [previous frame, t]; allow one sample interval (un-interpolated ends)
        t_prev, slack = self.times[self.n - 1], float(np.median(np.diff(t_imu)))
        if abs(t_imu[0] - t_prev) > slack or abs(t_imu[-1] - t) > slack:
            raise ValueError(f"add_frame: imu_samples t spans [{float(t_imu[0])!r}, {float(t_imu[-1])!r}] s but must "
                             f"run from the previous frame ({float(t_prev)!r} s) to this one ({t!r} s), within one "
                             "sample interval (same clock and units as the frame times)")
        k = self.n  # new slot
        last = k - 1
        pre = _imu.preintegrate(t_imu, acc, gyr, self.sbs[last, 3:6], self.sbs[last, 6:9], self.noise)
        pose_new, sb_new = _imu.predict(self.poses[last], self.sbs[last], pre, self.gravity)
        self.poses[k], self.sbs[k], self.times[k] = np.asarray(pose_new), np.asarray(sb_new), float(t)
        self.segments[last] = (t_imu, acc, gyr)
        self._set_pre(last, pre)
        self.n += 1
        self._add_observations(k, landmark_ids, uv)
        self._triangulate_new()
        self._repropagate_moved_biases()
        self._solve()
        self.online.append(FrameEstimate(float(t), self.poses[k].copy(), self.sbs[k].copy()))
        if self.n == self.F:
            if self._second_newest_is_keyframe():
                self._marginalize_and_slide()
            else:
                self._drop_second_newest()

    # ---- keyframes -------------------------------------------------------------------
    def _second_newest_is_keyframe(self) -> bool:
        """VINS-Mono's test: the landmarks seen in both the third- and the second-newest
        frame moved on average by at least ``keyframe_parallax`` (normalized plane)
        between them; too few common landmarks also make it a keyframe."""
        p = self.cfg.keyframe_parallax
        if p is None:
            return True
        a, b = self.F - 3, self.F - 2
        both = self.obs_mask[:, a] & self.obs_mask[:, b] & (self.lm_id >= 0)
        if both.sum() < 20:
            return True
        parallax = np.linalg.norm(self.obs_uv[both, a] - self.obs_uv[both, b], axis=1).mean()
        return parallax >= p

    def _drop_second_newest(self):
        """MARGIN_SECOND_NEW: slot F−2 leaves the window without a visual trace.

        Its observations are discarded (VINS-Mono does the same), its two IMU segments
        are joined and integrated again from slot F−3, the prior's information on it
        is marginalized out (Schur complement of the prior alone), and slot F−1 moves
        into its place.
        """
        F = self.F
        c = F - 2
        # prior: its information on frame c marginalized at the current estimate, F−1 → F−2
        self.prior = jax.tree_util.tree_map(np.asarray, _marginalization.marginalize_frame(
            self.problem, self._numpy_state(), self.window_data(), c, self.cfg.marginalization_eps, factors=False))
        # IMU: join the segments c−1 → c and c → F−1 (the shared sample once), unless that
        # is longer than max_imu_span or c−1 → c has no IMU factor already: then there is none
        span = self.times[F - 1] - self.times[c - 1]
        if self.segments[c - 1] is None or (self.cfg.max_imu_span is not None and span > self.cfg.max_imu_span):
            self.segments[c - 1], self.pres[c - 1], self.sqrt_infos[c - 1] = None, None, None
        else:
            t1, a1, g1 = self.segments[c - 1]
            t2, a2, g2 = self.segments[c]
            seg = (np.concatenate([t1, t2[1:]]), np.concatenate([a1, a2[1:]]), np.concatenate([g1, g2[1:]]))
            self.segments[c - 1] = seg
            self._set_pre(c - 1, _imu.preintegrate(*seg, self.sbs[c - 1, 3:6], self.sbs[c - 1, 6:9], self.noise))
        self.segments[c], self.pres[c], self.sqrt_infos[c] = None, None, None
        # landmarks hosted in the dropped frame move to the newest one, if it sees them
        T_wc = self._camera_poses()
        hosted = np.flatnonzero((self.lm_id >= 0) & (self.host == c))
        seen = self.obs_mask[hosted, F - 1]
        self._rehost(hosted[seen], c, np.full(int(seen.sum()), F - 1), T_wc)
        for s in hosted[~seen]:
            self._free(s)
        # slot F−1 → F−2
        self.poses[c], self.sbs[c], self.times[c] = self.poses[F - 1], self.sbs[F - 1], self.times[F - 1]
        self.poses[F - 1], self.sbs[F - 1], self.times[F - 1] = _IDENTITY_POSE, 0.0, np.nan
        self.obs_uv[:, c], self.obs_mask[:, c] = self.obs_uv[:, F - 1], self.obs_mask[:, F - 1]
        self.obs_uv[:, F - 1], self.obs_mask[:, F - 1] = 0.0, False
        self.host = np.where(self.host == F - 1, c, self.host).astype(np.int32)
        self.n -= 1
        self.n_dropped += 1

    def _add_observations(self, k, ids, uv):
        for lid, u in zip(ids, uv):
            s = self.slot_of.get(int(lid))
            if s is None:
                free = np.flatnonzero(self.lm_id < 0)
                if free.size == 0:
                    continue  # window full of landmarks: ignore new ones
                s = int(free[0])
                self.slot_of[int(lid)] = s
                self.lm_id[s], self.lm_active[s], self.host[s] = lid, False, k
                self.obs_mask[s] = False
            self.obs_uv[s, k] = u
            self.obs_mask[s, k] = True

    def _camera_poses(self):
        """``(R_wc (F, 3, 3), p_wc (F, 3))`` of every slot, in one batched pass."""
        return camera_from_body(self.poses, self.T_bc)

    def _triangulate_new(self):
        T_wc = None
        for s in np.flatnonzero((self.lm_id >= 0) & ~self.lm_active):
            frames = np.flatnonzero(self.obs_mask[s, : self.n])
            if frames.size < 2:
                continue
            rays = np.concatenate([self.obs_uv[s, frames], np.ones((frames.size, 1))], axis=1)
            if T_wc is None:
                R_wc, p_wc = T_wc = self._camera_poses()
            # parallax between the first and last ray, rotated into a common frame
            a, b = R_wc[frames[0]] @ rays[0], R_wc[frames[-1]] @ rays[-1]
            ang = np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
            if ang < self.cfg.min_parallax:
                continue
            if frames.size < self.cfg.min_views:
                continue
            while True:
                X = triangulate(list(zip(R_wc[frames], p_wc[frames])), self.obs_uv[s, frames])
                # the point must lie in front of every camera and reproject within the gate
                Xcs = np.array([R_wc[j].T @ (X - p_wc[j]) for j in frames])
                with np.errstate(all="ignore"):  # a point at depth 0 is rejected below
                    err = np.linalg.norm(Xcs[:, :2] / Xcs[:, 2:3] - self.obs_uv[s, frames], axis=1)
                if (self.cfg.outlier_chi2 is None or frames.size <= self.cfg.min_views
                        or not np.all(np.isfinite(err)) or err.max() <= self.cfg.max_reprojection):
                    break
                worst = int(np.argmax(err))  # drop the worst view from the track and try again
                self.obs_mask[s, frames[worst]] = False
                frames = np.delete(frames, worst)
            h = int(frames[0])
            if not (np.all(np.isfinite(Xcs)) and np.all(Xcs[:, 2] > self.cfg.min_depth)
                    and Xcs[0, 2] < self.cfg.max_depth):
                continue
            if err.max() > self.cfg.max_reprojection:
                continue
            Xc = Xcs[0]
            self.host[s] = h
            self.inv_depth[s] = 1.0 / Xc[2]
            self.lm_active[s] = True

    def _repropagate_moved_biases(self):
        c = self.cfg
        for k in range(self.n - 1):
            pre = self.pres[k]
            if pre is None:  # no IMU factor between frames k and k+1 (max_imu_span)
                continue
            dba = np.max(np.abs(self.sbs[k, 3:6] - np.asarray(pre.b_a)))
            dbg = np.max(np.abs(self.sbs[k, 6:9] - np.asarray(pre.b_g)))
            if dba > c.bias_repropagate_acc or dbg > c.bias_repropagate_gyro:
                t, acc, gyr = self.segments[k]
                self._set_pre(k, _imu.preintegrate(t, acc, gyr, self.sbs[k, 3:6], self.sbs[k, 6:9], self.noise))

    def _set_pre(self, k, pre):
        # kept as numpy, so that window_data stacks them without a device transfer per leaf
        self.pres[k] = jax.tree_util.tree_map(np.asarray, dataclasses.replace(pre, samples=None))
        self.sqrt_infos[k] = np.asarray(_sqrt_information(pre.covariance))

    def _observation_entries(self):
        """``(slot, frame)`` of the observations that enter the window (active landmarks,
        live frames, not the host), at most ``K``: the oldest landmark slots first."""
        use = self.obs_mask & self.lm_active[:, None]
        use[:, self.n:] = False
        use[np.arange(self.M), self.host] = False
        m, f = np.nonzero(use)
        self._truncated = max(int(m.size) - self.K, 0)
        return m[: self.K], f[: self.K]

    def window_data(self) -> WindowData:
        F, K = self.F, self.K
        pres = [p if p is not None else self._dummy_pre for p in self.pres]
        stacked = jax.tree_util.tree_map(lambda *a: np.stack(a), *pres)
        L = np.stack([L if L is not None else np.eye(FRAME_DIM) for L in self.sqrt_infos])
        m, f = self._observation_entries()
        self._entries = (m, f)
        n = m.size
        o_lm, o_fr, o_uv, o_mask = np.zeros(K, np.int32), np.zeros(K, np.int32), np.zeros((K, 2)), np.zeros(K, bool)
        o_lm[:n], o_fr[:n], o_uv[:n], o_mask[:n] = m, f, self.obs_uv[m, f], True
        # numpy copies (the estimator changes its own arrays in place); jit moves them to the device
        return WindowData(
            frame_mask=np.arange(F) < self.n,
            imu_pre=stacked,
            imu_sqrt_info=L,
            imu_mask=(np.arange(F - 1) < self.n - 1) & np.array([p is not None for p in self.pres]),
            host=self.host.copy(),
            uv_host=self.obs_uv[np.arange(self.M), self.host],
            lm_mask=self.lm_active.copy(),
            obs_landmark=o_lm,
            obs_frame=o_fr,
            obs_uv=o_uv,
            obs_mask=o_mask,
            T_bc=np.array(self.T_bc, np.float64),
            gravity=np.array(self.gravity, np.float64),
            vis_sqrt_info=np.float64(self.cfg.vis_sqrt_info),
            prior=Prior(*(np.array(a, np.float64) for a in (self.prior.J, self.prior.r, self.prior.poses_lin,
                                                           self.prior.speed_bias_lin))),
        )

    def state(self) -> WindowState:
        return WindowState(jnp.asarray(self.poses), jnp.asarray(self.sbs), jnp.asarray(self.inv_depth))

    def _numpy_state(self) -> WindowState:
        # for the compiled kernels: numpy copies, handed to jit as they are (jnp.asarray costs
        # a dispatch per array)
        return WindowState(self.poses.copy(), self.sbs.copy(), self.inv_depth.copy())

    # ---- diagnostics -----------------------------------------------------------------
    @property
    def last_status(self) -> Status | None:
        """Status of the latest window solve (``None`` before the first)."""
        return Status(self.solve_status[-1]) if self.solve_status else None

    def observability(self, **options):
        """What the current window could not observe (eigen-analysis of its Hessian at the
        current estimate): an :class:`jaxvio.observability.ObservabilityReport`, with the
        options of :func:`jaxvio.observability.window_observability`.  The 4 gauge
        directions (x, y, z, yaw) are expected to be undetermined; ``report.unobservable``
        names what else is (``tilt``, ``scale``, ``inverse_depth``, blocks such as
        ``acc_bias``)."""
        return _observability.window_observability(self, **options)

    def solve_summary(self) -> dict:
        """The window solves so far: ``solves`` (total), ``failed`` (results discarded by
        :func:`solve_failed`, previous state kept), ``converged`` (a ``CONVERGED_*``
        status), and one count per :class:`jaxvio.solver.Status` name that occurred."""
        st = np.asarray(self.solve_status, dtype=np.int64)
        out = dict(solves=int(st.size), failed=int(self.n_failed_solves),
                   converged=int(sum(Status(int(v)).converged for v in st)))
        for v, c in zip(*np.unique(st, return_counts=True)):
            out[Status(int(v)).name] = int(c)
        return out

    def _solve(self):
        data = self.window_data()
        self.n_observations_truncated += self._truncated
        x0 = self._numpy_state()
        t0 = time.perf_counter()
        # check=False: the estimator built this window from inputs validated in add_frame
        # (check_window would cost ~0.3 ms a frame); inside jit a non-finite start is NON_FINITE
        res = jax.block_until_ready(solve_window(self.problem, x0, data, max_iterations=self.cfg.max_iterations,
                                                 tol=self._tol, check=False))
        self.solve_times.append(time.perf_counter() - t0)
        status = int(res.status)
        self.solve_status.append(status)
        self.solve_iterations.append(int(res.iterations))
        self.cost_history.append((float(res.initial_cost), float(res.cost)))
        x = res.x
        if solve_failed(res):
            self.n_failed_solves += 1
            return  # keep the previous state: a failed solve never corrupts the window
        self.poses = np.array(x.poses)
        self.sbs = np.array(x.speed_bias)
        self.inv_depth = np.array(x.inv_depth)
        # drop landmarks that ended behind the camera, implausibly close, or whose mean
        # reprojection error is above the gate (VINS-Mono's outlier rejection)
        bad = self.lm_active & ((self.inv_depth < 1.0 / self.cfg.max_depth) | (self.inv_depth > 1.0 / self.cfg.min_depth))
        r_k, act_k = (np.asarray(a) for a in _visual_errors(self.problem, x, data))
        m, f = self._entries
        r, act = np.zeros((self.M, self.F)), np.zeros((self.M, self.F), bool)
        r[m, f], act[m, f] = r_k[: m.size], act_k[: m.size]
        n_obs = act.sum(axis=1)
        if self.cfg.outlier_chi2 is None:
            mean_err = np.where(n_obs > 0, (r * act).sum(axis=1) / np.maximum(n_obs, 1), 0.0)
            bad |= self.lm_active & (mean_err > self.cfg.max_reprojection)
        else:
            # a landmark whose *median* error is above the gate has a wrong depth (or host
            # observation): dropped whole; in the others, single observations failing the
            # chi-square test leave their track
            srt = np.sort(np.where(act, r, np.inf), axis=1)
            med = srt[np.arange(self.M), np.maximum(n_obs - 1, 0) // 2]  # lower median of the active ones
            bad |= self.lm_active & (n_obs > 0) & (med > self.cfg.max_reprojection)
            out = act & ~bad[:, None] & ((r * self.cfg.vis_sqrt_info) ** 2 > self.cfg.outlier_chi2)
            self.obs_mask[out] = False
            self.n_observations_rejected += int(out.sum())
        self.n_outliers_removed += int(bad.sum())
        for s in np.flatnonzero(bad):
            self._free(s)

    def _rehost(self, slots, old, new, T_wc):
        """Hand landmarks ``slots`` from host slot ``old`` to the slots ``new`` (one each),
        transferring their depths (VINS-Mono's depth shift); frees those whose transferred
        depth is implausible.  Vectorized over the landmarks."""
        slots, new = np.asarray(slots, np.int64), np.asarray(new, np.int64)
        act = self.lm_active[slots]
        if act.any():
            s, n = slots[act], new[act]
            R_wc, p_wc = T_wc
            R0, p0, R1, p1 = R_wc[old], p_wc[old], R_wc[n], p_wc[n]
            f_c0 = np.concatenate([self.obs_uv[s, old], np.ones((s.size, 1))], axis=1) / self.inv_depth[s, None]
            Xc = np.einsum("kji,kj->ki", R1, f_c0 @ R0.T + p0 - p1)  # R1ᵀ (R0 f + p0 − p1)
            ok = (self.cfg.min_depth < Xc[:, 2]) & (Xc[:, 2] < self.cfg.max_depth)
            self.inv_depth[s[ok]] = 1.0 / Xc[ok, 2]
            for k in s[~ok]:
                self._free(k)
            keep = np.ones(slots.size, bool)
            keep[np.flatnonzero(act)[~ok]] = False
            slots, new = slots[keep], new[keep]
        self.host[slots] = new

    def _free(self, s):
        self.slot_of.pop(int(self.lm_id[s]), None)
        self.lm_id[s], self.lm_active[s] = -1, False
        self.obs_mask[s] = False

    def _marginalize_and_slide(self):
        data = self.window_data()
        self.prior = jax.tree_util.tree_map(np.asarray, _marginalization.marginalize_oldest(
            self.problem, self._numpy_state(), data, self.cfg.marginalization_eps))
        self.final.append(FrameEstimate(float(self.times[0]), self.poses[0].copy(), self.sbs[0].copy()))
        # re-host landmarks hosted in slot 0 to the next frame that sees them
        T_wc = self._camera_poses()
        hosted = np.flatnonzero((self.lm_id >= 0) & (self.host == 0))
        later = self.obs_mask[hosted, 1: self.n]
        seen = later.any(axis=1)
        self._rehost(hosted[seen], 0, np.argmax(later[seen], axis=1) + 1, T_wc)
        for s in hosted[~seen]:
            self._free(s)
        # slide every per-frame array by one slot
        self.poses = np.concatenate([self.poses[1:], _IDENTITY_POSE[None]])
        self.sbs = np.concatenate([self.sbs[1:], np.zeros((1, 9))])
        self.times = np.append(self.times[1:], np.nan)
        self.segments = self.segments[1:] + [None]
        self.pres = self.pres[1:] + [None]
        self.sqrt_infos = self.sqrt_infos[1:] + [None]
        self.obs_uv = np.concatenate([self.obs_uv[:, 1:], np.zeros((self.M, 1, 2))], axis=1)
        self.obs_mask = np.concatenate([self.obs_mask[:, 1:], np.zeros((self.M, 1), bool)], axis=1)
        self.host = np.where(self.lm_id >= 0, self.host - 1, 0).astype(np.int32)
        self.n -= 1
