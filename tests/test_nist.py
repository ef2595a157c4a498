"""The NIST StRD nonlinear-regression suite (27 problems, 2 starts each).

(a) every model, evaluated at the certified parameters, reproduces the certified
    residual sum of squares — this pins down all 27 model functions;
(b) MINPACK (``scipy.optimize.least_squares(method="lm")`` with the exact JAX
    Jacobian) from both starts, as the reference;
(c) jaxvio's Levenberg-Marquardt from both starts, checked against the recorded
    LRE table ``tests/nist_lre_baseline.json`` (regenerate it with
    ``python scripts/bench_nist.py --write-baseline tests/nist_lre_baseline.json``),
    and required to pass (LRE >= 6) on at least as many runs as MINPACK.

LRE ("log relative error") = number of correct significant digits of the worst
parameter; see :func:`jaxvio.datasets.nist.lre`.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.resources
import json
import pathlib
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
BASELINE_PATH = pathlib.Path(__file__).with_name("nist_lre_baseline.json")
PASS_DIGITS = 6.0

# MINPACK's tolerances for the reference runs (the same as scripts/bench_nist.py);
# max_nfev well above what the slowest run needs (Bennett5 start 1: ~800
# evaluations), so no run stops on the budget; x_scale="jac" = MINPACK's own scaling.
MINPACK_OPTIONS = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000, x_scale="jac")
# Runs where MINPACK (exact Jacobian) is known to stop short of LRE 6: BoxBOD from
# start 1 ends at the b2 -> large plateau (b1*(1-exp(-b2 x)) ~ b1).
MINPACK_KNOWN_FAILURES = {("BoxBOD", 1)}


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
    with pytest.raises(ValueError, match="valid names.*Misra1a.*Bennett5"):
        nist.load("Misra2")
    with pytest.raises(ValueError, match="Thurber"):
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
    with pytest.raises(ValueError):
        nist.lre([1.0], c)


# ----------------------------------------------------------------------------------
# (b) MINPACK reference
# ----------------------------------------------------------------------------------


@functools.cache
def minpack_lre(name, start):
    p = nist.load(name)
    f, jac = compiled(name)
    r = scipy.optimize.least_squares(
        lambda b: np.asarray(f(b)), start_of(p, start), jac=lambda b: np.asarray(jac(b)),
        method="lm", **MINPACK_OPTIONS,
    )
    return nist.lre(r.x, p.certified)


def test_minpack_exact_jacobian():
    """MINPACK with the exact Jacobian: LRE >= 6 on every run but BoxBOD start 1."""
    lres = {run: minpack_lre(*run) for run in RUNS}
    failed = {run for run, v in lres.items() if v < PASS_DIGITS}
    assert failed <= MINPACK_KNOWN_FAILURES, {run: lres[run] for run in failed}
    assert len(RUNS) - len(failed) >= 53


# ----------------------------------------------------------------------------------
# (c) jaxvio's least_squares
# ----------------------------------------------------------------------------------


@functools.cache
def baseline():
    return json.loads(BASELINE_PATH.read_text())


@functools.cache
def ours_lre(name, start):
    from jaxvio.solver import least_squares

    base = baseline()
    p = nist.load(name)
    # f(b, x, y) with the data as arguments: problems sharing a model form and data
    # shape (Gauss1-3, Lanczos1-3) and the two starts reuse one compiled solver.
    f, jac, args = nist.residual_with_args(p)
    res = least_squares(f, start_of(p, start), args=args, jac=jac,
                        method=base["method"], strategy=base["strategy"], **base["options"])
    return nist.lre(np.asarray(res.x), p.certified)


def test_baseline_covers_all_runs():
    table = baseline()["lre"]
    assert set(table) == set(NAMES)
    assert all(len(v) == 2 for v in table.values())


@pytest.mark.parametrize("name,start", RUNS, ids=RUN_IDS)
def test_ours_not_below_baseline(name, start):
    recorded = baseline()["lre"][name][start - 1]
    got = ours_lre(name, start)
    assert got >= recorded - 0.05, f"{name} start {start}: LRE {got:.2f} < recorded {recorded}"


def test_ours_passes_at_least_as_often_as_minpack():
    ours = sum(ours_lre(*run) >= PASS_DIGITS for run in RUNS)
    ref = sum(minpack_lre(*run) >= PASS_DIGITS for run in RUNS)
    assert ours >= ref, (ours, ref)
