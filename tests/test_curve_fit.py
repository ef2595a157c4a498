import numpy as np

from jaxvio.runs import curve_fit
from jaxvio.factors import curve
from jaxvio.solver import least_squares


def test_every_strategy_equals_minpack():
    x, y = curve.make_data(100, model="exp", seed=0)
    rows, ref = curve_fit.compare_strategies(x, y, "exp")
    assert {r["name"] for r in rows} >= {"lm/nielsen", "lm/marquardt", "lm/gavin1", "lm/gavin2", "lm/gavin3"}
    for r in rows:
        assert r["rel_vs_minpack"] < 3e-8, r["name"]  # README: "< 3e-8" (measured 2.6e-9 to 2.5e-8)
        assert r["linear_solves"] >= r["accepted"]


def test_quadratic_model_matches_linear_least_squares_and_improves_with_n():
    errs, sds = {}, {}
    for n in (100, 1000):
        x, y = curve.make_data(n, model="poly", seed=0)
        r = least_squares(curve.poly_residual, np.zeros(3), args=(x, y), jac=curve.poly_jacobian, method="gn")
        A = np.stack([x**2, x, np.ones_like(x)], axis=1)
        np.testing.assert_allclose(np.asarray(r.x), np.linalg.lstsq(A, y, rcond=None)[0], rtol=1e-9)
        errs[n] = np.abs(np.asarray(r.x) - curve.TRUTH)
        sds[n] = curve_fit.conditioning(n)[1]
    # the standard deviations shrink like 1/sqrt(N), and the errors (seed 0) lie within 3 of them
    np.testing.assert_allclose(sds[100] / sds[1000], np.sqrt(10), rtol=0.02)
    for n in (100, 1000):
        assert np.all(errs[n] < 3 * sds[n]), (n, errs[n], sds[n])
    assert np.linalg.norm(errs[1000]) < np.linalg.norm(errs[100]) / 2
    # with sigma = 1 and N = 100 a and b are uncertain to more than ±1
    assert np.all(sds[100][:2] > 1.0)


def test_make_data_is_reproducible():
    a = curve.make_data(50, seed=3)[1]
    b = curve.make_data(50, seed=3)[1]
    assert np.array_equal(a, b)
