"""The sliding-window VIO estimator (VINS-Mono style), one module per concept.

* :mod:`~jaxvio.vio.estimator.config`: :class:`WindowConfig`, the capacity and tuning;
* :mod:`~jaxvio.vio.estimator.inputs`: the checks of what a user hands it;
* :mod:`~jaxvio.vio.estimator.imu_intervals`: raw IMU and preintegration between frames;
* :mod:`~jaxvio.vio.estimator.landmarks`: landmark slots, triangulation, re-hosting;
* :mod:`~jaxvio.vio.estimator.gates`: outlier gates after a solve;
* :mod:`~jaxvio.vio.estimator.keyframes`: the parallax test that picks the slide;
* :mod:`~jaxvio.vio.estimator.solve`: the compiled kernels (window solve, errors) and their
  compilation counts;
* :mod:`~jaxvio.vio.estimator.diagnostics`: what a run records;
* :mod:`~jaxvio.vio.estimator.health`: the health monitor after each solve (IMU χ², biases
  against the noise model, cost jumps, a still image against a turning estimate) and
  :class:`HealthConfig`, its thresholds;
* :mod:`~jaxvio.vio.estimator.estimator`: :class:`SlidingWindowEstimator`, the class that
  drives them frame by frame.

The same estimator as one pure compiled function, for ``lax.scan`` over a run and
batches of runs in one call:

* :mod:`~jaxvio.vio.estimator.step`: ``state, out = step(spec, params, state, frame)``;
* :mod:`~jaxvio.vio.estimator.slots` and :mod:`~jaxvio.vio.estimator.imu_buffers`: the landmark
  table and the IMU intervals as fixed-shape JAX arrays;
* :mod:`~jaxvio.vio.estimator.scan`: frames checked and stacked at the boundary, a run in
  compiled chunks, a batch of runs in one call.

The marginalization itself is :mod:`jaxvio.vio.marginalization`, the problem it solves
:class:`jaxvio.vio.problem.WindowProblem`.
"""

from .config import WindowConfig
from .diagnostics import Diagnostics
from .health import HealthConfig
from .estimator import FrameEstimate, SlidingWindowEstimator
from .solve import compilation_counts, solve_failed, solve_window, window_tolerances
from .step import StepSpec

__all__ = ["Diagnostics", "FrameEstimate", "HealthConfig", "SlidingWindowEstimator", "StepSpec", "WindowConfig",
           "compilation_counts", "solve_failed", "solve_window", "window_tolerances"]
