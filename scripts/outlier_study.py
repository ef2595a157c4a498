"""Gross visual outliers, kernels and gates (jaxvio bench outliers)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

from jaxvio.bench.outliers import main  # noqa: E402

if __name__ == "__main__":
    main()
