"""Evaluation (the data layer): trajectory metrics (:mod:`.trajectory`, with
:mod:`.alignment` and :mod:`.association`), IMU preintegration against ground truth
(:mod:`.imu`, with :mod:`.imu_segments`), Jacobian checks (:mod:`.jacobians`,
:mod:`.jacobian_suite`) and plots (:mod:`.plotting`).
"""
