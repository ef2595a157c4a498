"""Benchmark: the NIST StRD problems, jaxvio's solvers against MINPACK (jaxvio bench nist)."""

from jaxvio.bench.nist import main

if __name__ == "__main__":
    main()
