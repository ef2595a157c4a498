"""Accuracy over noise seeds (jaxvio bench seeds)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

from jaxvio.bench.seeds import main  # noqa: E402

if __name__ == "__main__":
    main()
