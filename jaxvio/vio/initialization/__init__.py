"""Starting a run without ground truth.

* :mod:`jaxvio.vio.initialization.static` — the first state from the IMU while the body
  rests: gravity direction (roll, pitch), gyro bias, the accelerometer bias along
  gravity, and a test that the body does rest.
"""

from .static import StaticInit, rest_statistics, static_initialize

__all__ = ["StaticInit", "rest_statistics", "static_initialize"]
