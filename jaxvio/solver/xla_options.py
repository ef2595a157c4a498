"""XLA compiler options for the compiled solver loops, and a ``jit`` that applies them.

jaxlib 0.10 on CPU hands small matrix products (the one-hot segment sums of the
assembly, the landmark gram of the Schur complement) to its YNNPACK fusions by default.
For the solver loops these are slower than XLA's own dot kernels, and they compile more
slowly: with ``xla_cpu_experimental_ynn_fusion_type=""`` (no YNNPACK fusions), measured
in one process against the default, the bench window solves 6 % faster, the
demo-capacity window 30 % and BAL's problem-16-22106 15 %, and the window solve
compiled 0.7-1.6 s faster in two comparisons (``README.md``, Performance).

The option exists only in some jaxlib versions, and an unknown option is an error, so
:func:`cpu_options` asks this jaxlib once (compiling a one-op program) and returns
``None`` where the option is not understood.  :func:`jit` is ``jax.jit`` with those
options, built on first call, so importing jaxvio compiles nothing.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["SOLVER_OPTIONS", "cpu_options", "jit"]

#: The options the solver loops are compiled with, where this jaxlib knows them.
SOLVER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.cache
def cpu_options():
    """:data:`SOLVER_OPTIONS` if this jaxlib accepts them, else ``None`` (no options)."""
    try:
        jax.jit(lambda v: v + 1.0, compiler_options=SOLVER_OPTIONS).lower(jnp.zeros(())).compile()
    except Exception:  # noqa: BLE001 (any rejection means: compile without the options)
        return None
    return SOLVER_OPTIONS


def _traced(tree) -> bool:
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


class jit:
    """``jax.jit(fun, compiler_options=cpu_options(), **kwargs)``, created on first use.

    Called inside another transformation (a user's ``jax.jit``, ``vmap``, ``grad``), it
    is a plain ``jax.jit``: compiler options belong to the outermost compiled function
    only (JAX refuses them on a nested one).  Every attribute (``lower``, ``trace``,
    ``clear_cache`` …) goes to the jitted function with the options.
    """

    def __init__(self, fun, **kwargs):
        self._fun, self._kwargs, self._jitted, self._nested = fun, kwargs, None, None
        functools.update_wrapper(self, fun)

    def _get(self):
        if self._jitted is None:
            self._jitted = jax.jit(self._fun, compiler_options=cpu_options(), **self._kwargs)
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
        if name.startswith("__") or name in ("_fun", "_kwargs", "_jitted", "_nested"):
            raise AttributeError(name)
        return getattr(self._get(), name)
