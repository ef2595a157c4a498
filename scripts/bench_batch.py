"""Benchmark: many windows in one vmapped solve (jaxvio bench batch; --help for options)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

from jaxvio.bench.batch import main  # noqa: E402

if __name__ == "__main__":
    main()
