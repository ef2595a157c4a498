"""NIST LREs across instruction sets (jaxvio bench portability)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

from jaxvio.bench.portability import main  # noqa: E402

if __name__ == "__main__":
    main()
