"""jaxvio's benchmarks, run with ``jaxvio bench NAME [options]`` (``jaxvio bench NAME --help``).

Each benchmark is a module of this package with ``main(argv=None)``; it prints Markdown
tables.  The peers it compares against (GTSAM, scipy's MINPACK) are optional: a
benchmark imports a peer only when it needs it, and runs without it (saying which
package is missing) when it is not installed.  ``pip install "jaxvio[bench]"`` installs
them all.  This module imports none of the benchmarks: :data:`BENCHMARKS` names them.
"""

#: benchmark name (the module ``jaxvio.bench.<name>``) -> what it measures
BENCHMARKS = {
    "window": "one sliding-window solve (compile, per iteration, HLO, FLOP/s), GTSAM's LM on the same window",
    "batch": "many windows in one vmapped solve (jaxvio.vio.batch.solve_windows) against one by one",
    "step": "the compiled estimator step as a lax.scan against the add_frame loop, and a Monte Carlo batch",
    "imu": "IMU preintegration: accuracy, throughput against GTSAM, the EuRoC chi-square",
    "bal": "bundle adjustment of the shipped BAL problems, jaxvio against GTSAM",
    "nist": "the 27 NIST StRD problems: every solver and damping strategy against MINPACK (scipy)",
    "curve": "the curve-fitting homework, every solver against MINPACK (scipy), compile time apart",
    "seeds": "accuracy of the VIO over noise seeds of the standard sequence (one by one, or batched in one call)",
    "nees": "consistency of the VIO's covariance: NEES of position and orientation over Monte Carlo runs",
    "outliers": "gross visual outliers: each robust kernel with and without the reprojection and chi-square gates",
    "euroc": "semi-real VIO on EuRoC (real IMU, synthetic features) and where IMU and ground truth disagree",
    "portability": "NIST LREs under older instruction sets and other LAPACK kernels (another CPU's rounding)",
}
