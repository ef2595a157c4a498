"""What the estimator is configured with: capacity and tuning (:class:`WindowConfig`),
and the check that refuses settings that would break it (:func:`check_config`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...solver import robust as _robust
from ..prior import first_frame_prior
from ..problem import WindowProblem
from .health import HealthConfig, check_health_config


@dataclasses.dataclass(frozen=True)
class WindowConfig:
    """Capacity and tuning of the estimator (VINS-Mono defaults where it has them)."""

    window_size: int = 10  # N: the window holds N + 1 frames
    max_landmarks: int = 300  # M
    # K: observation entries of one window solve (compacted list).  None: M·N, every landmark
    # seen in every frame but its host (the demo's windows fill ~90 % of that); beyond K the
    # observations of the highest landmark slots are left out of that solve (counted in
    # diagnostics.observations_truncated)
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
    # per-observation chi-square gate on the whitened visual residual s = |r|^2 (5.99, the default:
    # the 95 % quantile of chi2(2), 3.7 px at 1.5 px sigma).  After each solve an observation above
    # it leaves its track and a landmark whose median error exceeds max_reprojection is dropped;
    # triangulation drops its worst view while a view fails max_reprojection.  None: VINS-Mono's
    # gate instead, which drops a whole landmark whose mean error exceeds max_reprojection
    outlier_chi2: float | None = 5.99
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
    # the health monitor's thresholds after each solve (jaxvio.vio.estimator.health): IMU chi-square,
    # biases against the noise model, cost jumps, a turning estimate before a still image
    health: HealthConfig = HealthConfig()
    # export each new frame's marginal covariance (15 x 15, jaxvio.vio.covariance) after its
    # solve: a Cholesky solve per frame on the solve's last linearization
    covariance: bool = True
    # first-estimate Jacobians (WindowProblem.fej): the frames the marginalization prior holds
    # are linearized at the point the prior was formed at, so the window keeps its four
    # unobservable directions (x, y, z, yaw) instead of gaining spurious information on yaw.
    # Off by default: on the 10-minute 5 Hz run the ATE grows from 0.38 m to 2.56 m with it
    # (first estimates of frames 0.2 s apart are poor, and LM stops converging by ftol;
    # README, "First-estimate Jacobians"); on the 30 Hz standard sequence it changes nothing
    fej: bool = False
    # what MARGIN_OLD does with the triangulated landmarks of the frame it removes, whose
    # factors (every observation of them in the window) it puts into the prior:
    # "rehost" (VINS-Mono): they move to the next frame that sees them with their depth
    # transferred, and their observations in the window are used again, so that information is
    # counted twice; "restart": they leave the window, and a track that goes on starts again as a
    # new landmark from its next observation, so each observation is used once
    landmark_handoff: str = "rehost"

    def problem(self) -> WindowProblem:
        """The :class:`jaxvio.vio.problem.WindowProblem` these settings describe."""
        return WindowProblem(kernel=self.kernel, jacobians=self.jacobians, robust_mode=self.robust_mode, fej=self.fej)

    @property
    def frames(self) -> int:
        return self.window_size + 1

    @property
    def observations(self) -> int:
        """K, the capacity of the compacted observation list."""
        return self.max_landmarks * self.window_size if self.max_observations is None else self.max_observations


def check_config(c: WindowConfig) -> None:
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
    for name in ("covariance", "fej"):
        if not isinstance(getattr(c, name), bool):
            raise ValueError(f"WindowConfig.{name} must be True or False, got {getattr(c, name)!r}")
    if c.landmark_handoff not in ("rehost", "restart"):
        raise ValueError(f"WindowConfig.landmark_handoff must be 'rehost' or 'restart', got {c.landmark_handoff!r}")
    if c.jacobians not in ("analytic", "autodiff"):
        raise ValueError(f"WindowConfig.jacobians must be 'analytic' or 'autodiff', got {c.jacobians!r}")
    if c.robust_mode not in _robust.MODES:
        raise ValueError(f"WindowConfig.robust_mode must be one of {_robust.MODES}, got {c.robust_mode!r}")
    check_health_config(c.health)



def gauge_prior(c: WindowConfig, poses, speed_biases):
    """The first frame's prior with the config's sigmas (:func:`jaxvio.vio.prior.first_frame_prior`:
    position (3), yaw (1), biases (6) of frame 0; tilt and velocity where set)."""
    return first_frame_prior(c.frames, poses, speed_biases, position=c.prior_position_sigma, yaw=c.prior_yaw_sigma,
                             tilt=c.prior_tilt_sigma, velocity=c.prior_velocity_sigma,
                             acc_bias=c.prior_acc_bias_sigma, gyro_bias=c.prior_gyro_bias_sigma)
