"""Runs (the layer under the apps): the estimator over a sequence (:mod:`.vio_run`,
``jaxvio demo``), EuRoC IMU with synthetic features (:mod:`.semireal`; its frames and
ground truth :mod:`.semireal_frames`, its landmarks and tracks :mod:`.semireal_features`),
the curve-fitting homework (:mod:`.curve_fit`).
"""
