"""The solver loops' XLA compiler options: used where this jaxlib knows them, dropped where not."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxvio.solver import xla_options


def test_options_are_used_when_known_and_dropped_when_unknown(monkeypatch):
    opts = xla_options.cpu_options()
    assert opts is None or opts.items() <= xla_options.SOLVER_OPTIONS.items()
    if opts is not None:  # an unknown option beside known ones: the known ones are kept
        monkeypatch.setattr(xla_options, "SOLVER_OPTIONS", {**opts, "xla_cpu_no_such_option_for_jaxvio": True})
        xla_options.cpu_options.cache_clear()
        assert xla_options.cpu_options() == opts
    # an option this jaxlib does not know: compile without options instead of failing
    monkeypatch.setattr(xla_options, "SOLVER_OPTIONS", {"xla_cpu_no_such_option_for_jaxvio": True})
    xla_options.cpu_options.cache_clear()
    try:
        assert xla_options.cpu_options() is None
        f = xla_options.jit(lambda a, n: a * n, static_argnames=("n",))
        np.testing.assert_array_equal(np.asarray(f(jnp.arange(3.0), n=2)), [0.0, 2.0, 4.0])
        # the call went through the optionless jit of `_get`, not the nested fallback.  (Not
        # `f._cache_size() == 1`: JAX's C++ dispatch cache records a call only on its fast
        # path, and in one CI worker of the full suite it recorded none, 2026-12-21.)
        assert f._jitted is not None and f._nested is None and f.__name__ == "<lambda>"
        assert f.lower(jnp.arange(3.0), n=2).compile() is not None
    finally:
        monkeypatch.undo()
        xla_options.cpu_options.cache_clear()
    assert xla_options.cpu_options() == opts


def test_jit_compiles_with_the_options():
    # a one-hot segment sum of the assembly: jaxlib 0.10 gives it to a YNNPACK fusion by default
    seg = lambda E, Y: jnp.einsum("nk,wk->nw", E, Y)  # noqa: E731
    E = (jnp.arange(1311)[None, :] % 11 == jnp.arange(11)[:, None]).astype(float)
    Y = jnp.cos(jnp.arange(21 * 1311.0)).reshape(21, 1311)
    f = xla_options.jit(seg)
    np.testing.assert_allclose(np.asarray(f(E, Y)), np.asarray(E) @ np.asarray(Y).T, rtol=1e-12, atol=1e-12)
    ours = f.lower(E, Y).compile().as_text()
    default = jax.jit(seg).lower(E, Y).compile().as_text()
    if xla_options.cpu_options() is None or "__ynn_fusion" not in default:
        return  # this jaxlib has no such fusions (or no such option): nothing to turn off
    assert "__ynn_fusion" not in ours


def test_nested_in_a_users_jit_vmap_and_grad():
    # compiler options belong to the outermost jit: nested, the function is a plain jit
    f = xla_options.jit(lambda a, n: jnp.sin(a) * n, static_argnames=("n",))
    a = jnp.linspace(0.0, 1.0, 5)
    want = np.sin(np.asarray(a)) * 3.0
    np.testing.assert_allclose(np.asarray(jax.jit(lambda a: f(a, n=3))(a)), want, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda a: f(a, n=3))(a[:, None]))[:, 0], want, rtol=1e-15)
    np.testing.assert_allclose(float(jax.grad(lambda a: f(a, n=3).sum())(a)[0]), 3.0, rtol=1e-15)
    # a nested call whose arguments are all concrete (closed over by the outer trace)
    np.testing.assert_allclose(np.asarray(jax.jit(lambda b: f(a, n=3) + b)(0.0)), want, rtol=1e-15)


def test_fast_compile_options_extend_the_solver_options():
    fast = xla_options.cpu_options(tuple(xla_options.FAST_COMPILE_OPTIONS.items()))
    assert xla_options.SOLVER_OPTIONS.items() <= xla_options.FAST_COMPILE_OPTIONS.items()
    assert fast is None or fast.items() <= xla_options.FAST_COMPILE_OPTIONS.items()
    f = xla_options.fast_compile_jit(lambda a: jnp.cos(a) * 2.0)
    np.testing.assert_allclose(np.asarray(f(jnp.arange(4.0))), 2.0 * np.cos(np.arange(4.0)), rtol=1e-15)


def test_single_threaded_blas_caps_scipys_openblas_which_xlas_lapack_calls_use():
    from threadpoolctl import threadpool_info, threadpool_limits

    jnp.linalg.eigh(jnp.eye(3)).eigenvalues.block_until_ready()  # jaxlib's LAPACK kernels loaded
    with threadpool_limits(limits=2, user_api="blas"):  # two threads (the suite runs with one)
        limits = xla_options.single_threaded_blas()
        try:
            blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
            assert blas  # (pip wheels: NumPy's and SciPy's OpenBLAS; SciPy's is jaxlib's LAPACK)
            assert all(i["num_threads"] == 1 for i in blas), blas
        finally:
            limits.restore_original_limits()
