"""Benchmark: the curve-fitting homework, jaxvio against MINPACK (jaxvio bench curve)."""

from jaxvio.bench.curve import main

if __name__ == "__main__":
    main()
