"""Runs (the layer under the apps): the estimator over a sequence (:mod:`.vio_run`,
``jaxvio demo``), EuRoC IMU with synthetic features (:mod:`.semireal`), the
curve-fitting homework (:mod:`.curve_fit`).
"""
