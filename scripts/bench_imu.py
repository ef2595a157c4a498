"""Benchmark: IMU preintegration, jaxvio against GTSAM (jaxvio bench imu; --help for options)."""

from jaxvio.bench.imu import main

if __name__ == "__main__":
    main()
