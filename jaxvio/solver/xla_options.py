"""XLA compiler options for the compiled solver loops, and a ``jit`` that applies them.

jaxlib 0.10 on CPU hands small matrix products (the one-hot segment sums of the
assembly, the landmark gram of the Schur complement) to its YNNPACK fusions by default.
For the solver loops these are slower than XLA's own dot kernels, and they compile more
slowly: with ``xla_cpu_experimental_ynn_fusion_type=""`` (no YNNPACK fusions), measured
in one process against the default, the bench window solves 6 % faster, the
demo-capacity window 30 % and BAL's problem-16-22106 15 %, and the window solve
compiled 0.7-1.6 s faster in two comparisons (``README.md``, Performance).

``xla_cpu_use_fusion_emitters=False`` compiles the fusions with XLA's older loop
emitters instead of its MLIR fusion emitters (:data:`FAST_COMPILE_OPTIONS`, the
sliding-window kernels).  Measured in fresh processes, one per variant (2026-12-25, load
average 1.0-1.4, not idle): the bench window's solve compiled in 2.61 s against 4.90 s,
the demo-capacity window's in 2.89 s against 4.36 s, and the compiled estimator step
(a 50-frame ``lax.scan`` chunk) in 15.1 s against 23.3 s, with the same run times (11.58
against 11.65 ms per bench solve; 3.64 against 3.68 s for 180 frames of the step) and the
same estimates to rounding.  BAL's problem-16-22106 compiled in 2.4 s against 2.9 s but
ran slower (medians 1.14 and 1.04 s against 0.91 and 0.84 s), so BAL keeps
:data:`SOLVER_OPTIONS`.

Each option exists only in some jaxlib versions, and an unknown option is an error, so
:func:`cpu_options` asks this jaxlib once per option (compiling a one-op program) and
keeps the options it understands (``None`` where it understands none).

XLA's CPU LAPACK calls (``eigh``, ``svd``, ``cholesky`` …: the marginalization's
eigendecomposition, the window solve's and the covariance's Cholesky) run in SciPy's OpenBLAS, which starts its own threads
beside XLA's.  On a busy machine the two pools fight: measured on this 2-core CPU with
the test suite running beside it, one 90 × 90 ``jnp.linalg.eigh`` took 119 ms with
OpenBLAS's default 2 threads and 0.9 ms with one.  :func:`single_threaded_blas` caps it
(the ``jaxvio`` command does so at start; the test suite sets ``OPENBLAS_NUM_THREADS=1``)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["FAST_COMPILE_OPTIONS", "SOLVER_OPTIONS", "cpu_options", "fast_compile_jit", "jit", "single_threaded_blas"]

#: The options the solver loops are compiled with, where this jaxlib knows them.
SOLVER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}
#: :data:`SOLVER_OPTIONS` and XLA's loop emitters: the sliding-window kernels (window solve,
#: marginalization, estimator step, batches of windows) compile ~40 % faster, run as fast.
FAST_COMPILE_OPTIONS = {**SOLVER_OPTIONS, "xla_cpu_use_fusion_emitters": False}


def _accepted(name, value) -> bool:
    try:
        jax.jit(lambda v: v + 1.0, compiler_options={name: value}).lower(jnp.zeros(())).compile()
    except Exception:  # noqa: BLE001 (any rejection means: compile without this option)
        return False
    return True


@functools.cache
def cpu_options(options: tuple | None = None):
    """The options among ``options`` (``(name, value)`` pairs; default
    :data:`SOLVER_OPTIONS`) that this jaxlib accepts, as a dict, or ``None`` when it
    accepts none of them (no options)."""
    items = SOLVER_OPTIONS.items() if options is None else options
    known = {k: v for k, v in items if _accepted(k, v)}
    return known or None


def _traced(tree) -> bool:
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


class jit:
    """``jax.jit(fun, compiler_options=cpu_options(options), **kwargs)``, created on first
    use (``options``: a dict, default :data:`SOLVER_OPTIONS`).

    Called inside another transformation (a user's ``jax.jit``, ``vmap``, ``grad``), it
    is a plain ``jax.jit``: compiler options belong to the outermost compiled function
    only (JAX refuses them on a nested one).  Every attribute (``lower``, ``trace``,
    ``clear_cache`` …) goes to the jitted function with the options.
    """

    def __init__(self, fun, options: dict | None = None, **kwargs):
        self._fun, self._kwargs, self._jitted, self._nested = fun, kwargs, None, None
        self._options = None if options is None else tuple(options.items())
        functools.update_wrapper(self, fun)

    def _get(self):
        if self._jitted is None:
            self._jitted = jax.jit(self._fun, compiler_options=cpu_options(self._options), **self._kwargs)
        return self._jitted

    def _plain(self):
        if self._nested is None:
            self._nested = jax.jit(self._fun, **self._kwargs)
        return self._nested

    def __call__(self, *args, **kwargs):
        if _traced((args, kwargs)):
            return self._plain()(*args, **kwargs)
        try:
            return self._get()(*args, **kwargs)
        except ValueError as e:  # under a trace that passes no traced argument
            if "compiler_options" not in str(e):
                raise
            return self._plain()(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_fun", "_kwargs", "_jitted", "_nested", "_options"):
            raise AttributeError(name)
        return getattr(self._get(), name)


#: :class:`jit` with :data:`FAST_COMPILE_OPTIONS`.
fast_compile_jit = functools.partial(jit, options=FAST_COMPILE_OPTIONS)


def single_threaded_blas():
    """Limit the BLAS libraries of this process to one thread each (``threadpoolctl``),
    SciPy's OpenBLAS included, which XLA's CPU LAPACK calls use (loaded here first, as
    JAX would on its first LAPACK call).  Returns the ``threadpool_limits`` object; its
    ``restore_original_limits()`` undoes it.  Small dense factorizations gain nothing from
    threads, and on a loaded machine OpenBLAS's threads slow them a hundredfold (see the
    module docstring)."""
    from threadpoolctl import threadpool_limits

    try:
        import scipy.linalg  # noqa: F401  (SciPy's OpenBLAS, the one jaxlib's LAPACK kernels call)
    except ImportError:  # no SciPy: nothing of it to limit
        pass

    return threadpool_limits(limits=1, user_api="blas")
