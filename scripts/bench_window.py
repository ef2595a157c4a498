"""Benchmark: one sliding-window solve, jaxvio against GTSAM (jaxvio bench window; --help for options)."""

from jaxvio.bench.window import main

if __name__ == "__main__":
    main()
