"""Semi-real VIO on EuRoC (jaxvio bench euroc)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

from jaxvio.bench.euroc import main  # noqa: E402

if __name__ == "__main__":
    main()
