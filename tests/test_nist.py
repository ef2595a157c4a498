"""The NIST StRD nonlinear-regression suite (27 problems, 2 starts each).

(a) every model, evaluated at the certified parameters, reproduces the certified
    residual sum of squares — this pins down all 27 model functions;
(b) MINPACK (``scipy.optimize.least_squares(method="lm")`` with the exact JAX
    Jacobian) from both starts, as the reference, computed in the same test run;
(c) jaxvio's Levenberg-Marquardt from both starts, with tight tolerances:
    LRE >= 6 on every run where MINPACK reaches 6, at least as many passes as
    MINPACK, and on every run at least the problem's float64 noise floor
    (:func:`jaxvio.datasets.nist.noise_floor_lre`) less half a digit;
(d) both at their default settings: jaxvio passes at least as often as MINPACK.

Nothing here compares with digits recorded on another machine.  Past the noise
floor the last digits are rounding noise, and they move by up to ~4 digits
between CPUs (FMA, vector width and the vectorized ``exp`` change how the final
steps are accepted); see docs/nist_portability.md.  Every floor below is computed from the
problem in the same run.

LRE ("log relative error") = number of correct significant digits of the worst
parameter; see :func:`jaxvio.datasets.nist.lre`.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.resources
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import jaxvio  # noqa: F401  (enables float64)
from jaxvio.datasets import nist

NAMES = nist.names()
RUNS = [(name, start) for name in NAMES for start in (1, 2)]
RUN_IDS = [f"{name}-start{start}" for name, start in RUNS]
PASS_DIGITS = 6.0
# Allowance below the estimated noise floor: half a digit is a cost noise ten times
# the estimate of noise_floor_lre (whose N counts one rounding per residual).
FLOOR_ALLOWANCE = 0.5
# jaxvio's tight settings, as in scripts/bench_nist.py: stop at rounding level only.
TIGHT_OPTIONS = dict(max_iterations=10000, gtol=0.0, xtol=1e-15, ftol=1e-15)

# MINPACK's tolerances for the reference runs (the same as scripts/bench_nist.py);
# max_nfev well above what the slowest run needs (Bennett5 start 1: ~800
# evaluations), so no run stops on the budget; x_scale="jac" = MINPACK's own scaling.
MINPACK_OPTIONS = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000, x_scale="jac")
# Runs where MINPACK (exact Jacobian) is known to stop short of LRE 6: BoxBOD from
# start 1 ends at the b2 -> large plateau (b1*(1-exp(-b2 x)) ~ b1).
MINPACK_KNOWN_FAILURES = {("BoxBOD", 1)}
# Runs MINPACK solves at its defaults and jaxvio does not at its own: MGH10 from
# start 1 needs ~5200 LM iterations with the seed's unscaled μI damping
# (MINPACK's column scaling takes 291 evaluations), over the default 100·(n+1) = 400.
DEFAULTS_KNOWN_GAPS = {("MGH10", 1)}


# ----------------------------------------------------------------------------------
# compiled residual / Jacobian, shared by all tests (one compile per problem)
# ----------------------------------------------------------------------------------


@functools.cache
def compiled(name):
    p = nist.load(name)
    f = nist.residual(p)
    return jax.jit(f), jax.jit(jax.jacfwd(f))


def start_of(p, start):
    return np.array(p.start1 if start == 1 else p.start2)


# ----------------------------------------------------------------------------------
# loader
# ----------------------------------------------------------------------------------


def test_names():
    assert len(NAMES) == 27
    assert len(set(NAMES)) == 27
    files = {r.name[:-4] for r in importlib.resources.files("jaxvio").joinpath("data", "nist").iterdir()
             if r.name.endswith(".dat")}
    assert files == set(NAMES)


def test_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match=r"^unknown NIST StRD problem 'Misra2'; valid names are: .*Misra1a.*Bennett5"):
        nist.load("Misra2")
    with pytest.raises(ValueError, match=r"^unknown NIST StRD problem 'nope'; valid names are: .*Thurber"):
        nist.model("nope")


def test_name_is_case_insensitive():
    assert nist.load("misra1a") is nist.load("Misra1a")


def test_packaged_files_are_byte_exact():
    """sha256 of every packaged file matches the table in data/nist/README.md (CRLF kept)."""
    root = importlib.resources.files("jaxvio").joinpath("data", "nist")
    readme = root.joinpath("README.md").read_text(encoding="utf-8")
    table = dict(re.findall(r"`(\w+)\.dat` \| \d+ \| `([0-9a-f]{64})`", readme))
    assert set(table) == set(NAMES)
    for name in NAMES:
        raw = root.joinpath(f"{name}.dat").read_bytes()
        assert b"\r\n" in raw, name
        assert hashlib.sha256(raw).hexdigest() == table[name], name


@pytest.mark.parametrize("name", NAMES)
def test_problem_fields(name):
    p = nist.load(name)
    k = p.n_params
    for a in (p.start1, p.start2, p.certified, p.certified_sd):
        assert a.shape == (k,) and a.dtype == np.float64
    assert p.y.shape == (p.n_obs,)
    assert p.x.shape == ((p.n_obs, 2) if name == "Nelson" else (p.n_obs,))
    assert p.difficulty in ("Lower", "Average", "Higher")
    assert p.data_kind in ("Observed", "Generated")
    assert p.certified_rss > 0 and np.all(p.certified_sd > 0)
    assert not p.certified.flags.writeable
    # residual standard deviation = sqrt(RSS / (n - p))  (Rat43's printed dof is 9,
    # but its residual sd corresponds to n - p = 11)
    np.testing.assert_allclose(p.certified_residual_sd, np.sqrt(p.certified_rss / (p.n_obs - k)), rtol=1e-9)
    if name == "Nelson":
        np.testing.assert_array_equal(p.y, np.log(p.y_data))
    else:
        np.testing.assert_array_equal(p.y, p.y_data)


def test_known_values():
    p = nist.load("BoxBOD")
    np.testing.assert_array_equal(p.start1, [1.0, 1.0])
    np.testing.assert_array_equal(p.start2, [100.0, 0.75])
    np.testing.assert_array_equal(p.certified, [2.1380940889e02, 5.4723748542e-01])
    np.testing.assert_array_equal(p.x, [1, 2, 3, 5, 7, 10])
    np.testing.assert_array_equal(p.y, [109, 149, 149, 191, 213, 224])
    assert p.certified_rss == 1.1680088766e03
    assert p.difficulty == "Higher" and p.n_obs == 6
    q = nist.load("Nelson")
    assert q.n_obs == 128 and q.x.shape == (128, 2)


# ----------------------------------------------------------------------------------
# (a) certified RSS
# ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n in NAMES if n != "Lanczos1"])
def test_certified_rss(name):
    """sum (model(b_cert, x) - y)^2 equals the certified RSS (printed to 11 digits)."""
    p = nist.load(name)
    f, _ = compiled(name)
    rss = float(jnp.sum(f(p.certified) ** 2))
    assert rss == pytest.approx(p.certified_rss, rel=1e-9), (rss, p.certified_rss)


def test_certified_rss_lanczos1():
    """Lanczos1's certified RSS (1.43e-25) is below what 11-digit parameters give.

    At the printed certified values the residuals are ~1e-11 (RSS ~ 4e-21, an
    absolute check); a few Gauss-Newton steps from there reach the certified RSS,
    which confirms the model, while the parameters stay at LRE > 10.
    """
    p = nist.load("Lanczos1")
    f, jac = compiled("Lanczos1")
    b = np.array(p.certified)
    assert float(jnp.sum(f(b) ** 2)) < 1e-20
    for _ in range(3):
        b = b + np.linalg.lstsq(np.asarray(jac(b)), -np.asarray(f(b)), rcond=None)[0]
    rss = float(jnp.sum(f(b) ** 2))
    assert rss == pytest.approx(p.certified_rss, rel=0.02), rss
    assert nist.lre(b, p.certified) > 10


@pytest.mark.parametrize("name", NAMES)
def test_model_matches_residual(name):
    p = nist.load(name)
    b = p.certified
    f, _ = compiled(name)
    yhat = jax.jit(nist.model(name))(jnp.asarray(b), jnp.asarray(p.x))
    np.testing.assert_allclose(np.asarray(f(b)), np.asarray(yhat) - p.y, rtol=1e-14, atol=1e-14 * np.abs(p.y).max())


def test_residual_with_args_shares_functions():
    f1, j1, (x1, y1) = nist.residual_with_args("Gauss1")
    f3, j3, _ = nist.residual_with_args("Gauss3")
    assert f1 is f3 and j1 is j3  # one compiled solver for Gauss1-3
    assert nist.residual_with_args("Misra1a")[0] is nist.residual_with_args("BoxBOD")[0]
    p = nist.load("Gauss1")
    f, jac = compiled("Gauss1")
    np.testing.assert_array_equal(np.asarray(jax.jit(f1)(p.certified, x1, y1)), np.asarray(f(p.certified)))
    np.testing.assert_allclose(np.asarray(j1(p.certified, x1, y1)), np.asarray(jac(p.certified)), rtol=1e-13, atol=0)


def test_roszman1_uses_atan2_branch():
    """The one-argument arctan misses the data by exactly 1 (a shift of pi/pi)."""
    p = nist.load("Roszman1")
    b, x = p.certified, p.x
    one_arg = b[0] - b[1] * x - np.arctan(b[2] / (x - b[3])) / np.pi
    assert np.all(x - b[3] < 0)
    np.testing.assert_allclose(one_arg - np.asarray(p.model(jnp.asarray(b), jnp.asarray(x))), 1.0, rtol=1e-12)


# ----------------------------------------------------------------------------------
# LRE
# ----------------------------------------------------------------------------------


def test_lre():
    c = np.array([1.2345678901e2, -5.0e-3])
    assert nist.lre(c, c) == nist.LRE_MAX_DIGITS == 15.0
    assert nist.lre(c * (1 + 1e-7), c) == pytest.approx(7.0)
    per = nist.lre_per_parameter([c[0] * (1 + 1e-4), c[1] * (1 + 1e-9)], c)
    np.testing.assert_allclose(per, [4.0, 9.0])
    assert nist.lre([np.nan, c[1]], c) == 0.0
    assert nist.lre(-c, c) == 0.0  # 200 % error -> clipped at 0
    assert nist.lre([0.0, 1e-8], [0.0, 0.0]) == pytest.approx(8.0)  # zero certified: absolute
    with pytest.raises(ValueError, match=r"^estimate and certified must have the same shape .*got estimate \(1,\) and certified \(2,\)$"):
        nist.lre([1.0], c)
    with pytest.raises(ValueError, match=r"^estimate and certified must have the same shape .*got estimate \(3,\) and certified \(2,\)$"):
        nist.lre_per_parameter([1.0, 2.0, 3.0], c)


# ----------------------------------------------------------------------------------
# (b) MINPACK reference
# ----------------------------------------------------------------------------------


@functools.cache
def minpack_lre(name, start, defaults=False):
    """MINPACK's LRE from ``start``: tight options, or scipy's defaults for ``method="lm"``."""
    p = nist.load(name)
    f, jac = compiled(name)
    r = scipy.optimize.least_squares(
        lambda b: np.asarray(f(b)), start_of(p, start), jac=lambda b: np.asarray(jac(b)),
        method="lm", **({} if defaults else MINPACK_OPTIONS),
    )
    return nist.lre(r.x, p.certified)


def test_minpack_exact_jacobian():
    """MINPACK with the exact Jacobian: LRE >= 6 on every run but BoxBOD start 1."""
    lres = {run: minpack_lre(*run) for run in RUNS}
    failed = {run for run, v in lres.items() if v < PASS_DIGITS}
    assert failed <= MINPACK_KNOWN_FAILURES, {run: lres[run] for run in failed}
    assert len(RUNS) - len(failed) >= 53


# ----------------------------------------------------------------------------------
# (c) jaxvio's least_squares, tight settings
# ----------------------------------------------------------------------------------


@functools.cache
def ours_lre(name, start, defaults=False):
    from jaxvio.solver import least_squares

    p = nist.load(name)
    # f(b, x, y) with the data as arguments: problems sharing a model form and data
    # shape (Gauss1-3, Lanczos1-3) and the two starts reuse one compiled solver.
    f, jac, args = nist.residual_with_args(p)
    options = {} if defaults else dict(method="lm", strategy="nielsen", **TIGHT_OPTIONS)
    res = least_squares(f, start_of(p, start), args=args, jac=jac, **options)
    return nist.lre(np.asarray(res.x), p.certified)


@functools.cache
def noise_floor(name):
    return nist.noise_floor_lre(name)


@pytest.mark.parametrize("name,start", RUNS, ids=RUN_IDS)
def test_ours_passes_where_minpack_passes(name, start):
    ref = minpack_lre(name, start)
    got = ours_lre(name, start)
    if ref >= PASS_DIGITS:
        assert got >= PASS_DIGITS, f"{name} start {start}: LRE {got:.2f} < 6, MINPACK reaches {ref:.2f}"


@pytest.mark.parametrize("name,start", RUNS, ids=RUN_IDS)
def test_ours_reaches_the_noise_floor(name, start):
    """No run stops short of the digits float64 cost comparisons can resolve on it."""
    floor = noise_floor(name) - FLOOR_ALLOWANCE
    got = ours_lre(name, start)
    assert got >= floor, f"{name} start {start}: LRE {got:.2f} < noise floor {noise_floor(name):.2f} - 0.5"


def test_noise_floor_estimate():
    """The floor is a real constraint: above 6 on most problems, below MINPACK's digits.

    MINPACK (QR, its own stopping rules) is an independent method under the same
    float64 noise; were the estimate too high, it would show here first.
    """
    floors = {name: noise_floor(name) for name in NAMES}
    assert sum(v - FLOOR_ALLOWANCE > PASS_DIGITS for v in floors.values()) >= 15, floors
    for run in RUNS:
        if run not in MINPACK_KNOWN_FAILURES:
            assert minpack_lre(*run) >= floors[run[0]] - FLOOR_ALLOWANCE, (run, minpack_lre(*run), floors[run[0]])


def test_ours_passes_at_least_as_often_as_minpack():
    ours = sum(ours_lre(*run) >= PASS_DIGITS for run in RUNS)
    ref = sum(minpack_lre(*run) >= PASS_DIGITS for run in RUNS)
    assert ours >= ref, (ours, ref)


# ----------------------------------------------------------------------------------
# (d) default settings, both sides
# ----------------------------------------------------------------------------------


def test_defaults_pass_at_least_as_often_as_minpack_defaults():
    """``least_squares(f, b0)`` as a user calls it, against scipy's MINPACK defaults."""
    ours = {run: ours_lre(*run, defaults=True) for run in RUNS}
    ref = {run: minpack_lre(*run, defaults=True) for run in RUNS}
    n_ours = sum(v >= PASS_DIGITS for v in ours.values())
    n_ref = sum(v >= PASS_DIGITS for v in ref.values())
    assert n_ours >= n_ref, (n_ours, n_ref)
    # every run MINPACK's defaults solve, ours do too (but the known gap)
    missed = {run: (ours[run], ref[run]) for run in RUNS if ref[run] >= PASS_DIGITS and ours[run] < PASS_DIGITS}
    assert set(missed) <= DEFAULTS_KNOWN_GAPS, missed
