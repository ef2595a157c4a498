"""Benchmark: the compiled estimator step against the Python estimator (jaxvio bench step)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

from jaxvio.bench.step import main  # noqa: E402

if __name__ == "__main__":
    main()
