"""Shared fixtures, and one persistent XLA compilation cache for the whole test session.

The CLI tests, the notebooks and the semi-real runs each start a fresh Python process
that compiles the same window solve, marginalization and preintegration programs
(about 30 s per process).  The session's cache, a temporary folder that the pytest
process creates, the xdist workers and every subprocess inherit through
``JAX_COMPILATION_CACHE_DIR`` and that is removed at the end, compiles each of them
once.  A cache the caller has set already is used as it is and kept.  The long tests
are collected first (:func:`pytest_collection_modifyitems`).

BLAS runs single-threaded: ``OPENBLAS_NUM_THREADS=1`` for the xdist workers and every
subprocess, which inherit it (set before they start), and ``threadpoolctl`` for this
process, which may have loaded OpenBLAS already.  With two workers on two cores,
OpenBLAS's own threads made each small ``eigh`` in an XLA program ~100× slower
(:mod:`jaxvio.solver.xla_options`).
"""

import os
import shutil
import tempfile

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax
import numpy as np
import pytest

import jaxvio  # noqa: F401  (enables float64)
from jaxvio.solver.xla_options import single_threaded_blas

single_threaded_blas()

_CACHE_ENV = "JAX_COMPILATION_CACHE_DIR"
_OWN_CACHE = None
if not os.environ.get(_CACHE_ENV):  # the first pytest process of the session (not an xdist worker)
    _OWN_CACHE = tempfile.mkdtemp(prefix="jaxvio-test-xla-cache-")
    os.environ[_CACHE_ENV] = _OWN_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ.get("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")))


def pytest_collection_modifyitems(config, items):
    """The long tests first (``slow``, then the notebooks): the two xdist workers then
    start on them at once, and the short ones fill in, instead of one long test ending
    the run alone."""
    items.sort(key=lambda item: (item.get_closest_marker("slow") is None, "test_notebooks" not in item.nodeid))


def pytest_unconfigure(config):
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_quat(rng, n=None):
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
