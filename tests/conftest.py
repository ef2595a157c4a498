import numpy as np
import pytest

import jaxvio  # noqa: F401  (enables float64)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_quat(rng, n=None):
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
