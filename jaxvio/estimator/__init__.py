"""The sliding-window VIO estimator (VINS-Mono style), one module per concept.

* :mod:`~jaxvio.estimator.config`: :class:`WindowConfig`, the capacity and tuning;
* :mod:`~jaxvio.estimator.inputs`: the checks of what a user hands it;
* :mod:`~jaxvio.estimator.imu_intervals`: raw IMU and preintegration between frames;
* :mod:`~jaxvio.estimator.landmarks`: landmark slots, triangulation, re-hosting;
* :mod:`~jaxvio.estimator.gates`: outlier gates after a solve;
* :mod:`~jaxvio.estimator.keyframes`: the parallax test that picks the slide;
* :mod:`~jaxvio.estimator.solve`: the compiled kernels (window solve, errors) and their
  compilation counts;
* :mod:`~jaxvio.estimator.diagnostics`: what a run records;
* :mod:`~jaxvio.estimator.estimator`: :class:`SlidingWindowEstimator`, the class that
  drives them frame by frame.

The marginalization itself is :mod:`jaxvio.marginalization`, the problem it solves
:class:`jaxvio.problem.WindowProblem`.
"""

from .config import WindowConfig
from .diagnostics import Diagnostics
from .estimator import FrameEstimate, SlidingWindowEstimator
from .solve import compilation_counts, solve_failed, solve_window, window_tolerances

__all__ = ["Diagnostics", "FrameEstimate", "SlidingWindowEstimator", "WindowConfig", "compilation_counts",
           "solve_failed", "solve_window", "window_tolerances"]
