"""Evaluation (the data layer): trajectory metrics (:mod:`.trajectory`), IMU
preintegration against ground truth (:mod:`.imu`), Jacobian checks
(:mod:`.jacobians`, :mod:`.jacobian_suite`) and plots (:mod:`.plotting`).
"""
