"""Benchmark: bundle adjustment of the shipped BAL problems, jaxvio against GTSAM (jaxvio bench bal)."""

from jaxvio.bench.bal import main

if __name__ == "__main__":
    main()
