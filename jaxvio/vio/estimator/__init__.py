"""The sliding-window VIO estimator (VINS-Mono style), one module per concept.

* :mod:`~jaxvio.vio.estimator.config`: :class:`WindowConfig`, the capacity and tuning;
* :mod:`~jaxvio.vio.estimator.inputs`: the checks of what a user hands it;
* :mod:`~jaxvio.vio.estimator.imu_buffers`: raw IMU and preintegration between frames;
* :mod:`~jaxvio.vio.estimator.slots`: landmark slots, triangulation, outlier gates,
  re-hosting, the parallax test that picks the slide;
* :mod:`~jaxvio.vio.estimator.solve`: the compiled window solve and its errors;
* :mod:`~jaxvio.vio.estimator.health`: the health monitor after each solve (IMU χ², biases
  against the noise model, cost jumps, a still image against a turning estimate) and
  :class:`HealthConfig`, its thresholds;
* :mod:`~jaxvio.vio.estimator.spec`: what the step is compiled for (:class:`StepSpec`) and
  the run's traced constants;
* :mod:`~jaxvio.vio.estimator.step`: all of it as one pure compiled function,
  ``state, out = step(spec, params, state, frame)``, over fixed-capacity arrays;
* :mod:`~jaxvio.vio.estimator.diagnostics`: what a run records;
* :mod:`~jaxvio.vio.estimator.estimator`: :class:`SlidingWindowEstimator`, the Python class that
  runs the step frame by frame;
* :mod:`~jaxvio.vio.estimator.scan`: frames checked and stacked at the boundary, a run as a
  ``lax.scan`` of the step in compiled chunks, a batch of runs in one call.

The marginalization itself is :mod:`jaxvio.vio.marginalization`, the problem it solves
:class:`jaxvio.vio.problem.WindowProblem`.
"""

from .config import WindowConfig
from .diagnostics import Diagnostics
from .health import HealthConfig
from .estimator import FrameEstimate, SlidingWindowEstimator, compilation_counts
from .solve import solve_failed, solve_window, window_tolerances
from .spec import StepSpec

__all__ = ["Diagnostics", "FrameEstimate", "HealthConfig", "SlidingWindowEstimator", "StepSpec", "WindowConfig",
           "compilation_counts", "solve_failed", "solve_window", "window_tolerances"]
