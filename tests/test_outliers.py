"""Gross visual outliers: the simulator's ``outlier_fraction`` and what the estimator does with them.

The full study (20 s, 0-30 %, Cauchy / Huber / L2, gates) is ``scripts/outlier_study.py``;
its table and discussion are in docs/reliability.md.  Here a 3 s run with the small
window of tests/test_window.py.
"""

import dataclasses

import jax
import numpy as np
import pytest

from jaxvio.solver import robust
from jaxvio.runs import vio_run as runs
from jaxvio import sim
from jaxvio.vio.estimator import WindowConfig

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)
CHI2_95 = 5.99  # 95 % quantile of chi-square with 2 degrees of freedom


def test_outlier_fraction_replaces_that_share_and_nothing_else():
    clean = sim.simulate(duration=1.0, seed=4)
    dirty = sim.simulate(duration=1.0, seed=4, outlier_fraction=0.25)
    again = sim.simulate(duration=1.0, seed=4, outlier_fraction=0.0)
    for a, b in zip(jax.tree_util.tree_leaves(clean), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(a, b)  # the default is the sequence without outliers
    m = dirty.obs_outlier
    assert m.dtype == bool and m.shape == (dirty.obs_uv.shape[0],) and not clean.obs_outlier.any()
    assert m.sum() == round(0.25 * m.size)
    np.testing.assert_array_equal(dirty.obs_uv[~m], clean.obs_uv[~m])  # the rest is untouched
    np.testing.assert_array_equal(dirty.obs_uv_true, clean.obs_uv_true)
    np.testing.assert_array_equal(dirty.acc, clean.acc)
    px = dirty.obs_uv[m] * dirty.focal + [dirty.cx, dirty.cy]  # uniform over the image
    assert px.min() >= 0.0 and np.all(px.max(axis=0) < [dirty.width, dirty.height])
    err = np.linalg.norm(dirty.obs_uv[m] - dirty.obs_uv_true[m], axis=1) * dirty.focal
    assert np.median(err) > 100.0  # gross: a median of hundreds of pixels
    for bad in (-0.1, 1.5, np.nan):
        with pytest.raises(ValueError, match="outlier_fraction"):
            sim.simulate(duration=1.0, outlier_fraction=bad)


def ate(seq, kernel, **cfg):
    cfg = dataclasses.replace(CFG, kernel=kernel, **cfg)
    r = runs.run_frames(seq, list(range(len(seq.t_cam))), cfg)
    assert np.all(np.isfinite(r["estimate"])) and r["estimator"].solve_summary()["failed"] == 0
    return r["ate_4dof"].rmse, r["estimator"]


@pytest.mark.slow
def test_cauchy_with_chi2_gate_survives_30_percent_outliers_and_l2_does_not():
    clean = sim.simulate(duration=3.0, seed=0, n_random_landmarks=100)
    dirty = sim.simulate(duration=3.0, seed=0, n_random_landmarks=100, outlier_fraction=0.3)
    a0, _ = ate(clean, robust.Cauchy(1.0), outlier_chi2=CHI2_95)
    a30, est = ate(dirty, robust.Cauchy(1.0), outlier_chi2=CHI2_95)
    l30, _ = ate(dirty, robust.L2(), outlier_chi2=CHI2_95)
    # measured: 0.056 m clean, 0.079 m (1.4x) with 30 % outliers; L2 1.7 m (Huber: 0.043 / 0.073 m)
    assert a30 < 2.0 * a0, (a0, a30)
    assert l30 > 10.0 * a30, (l30, a30)
    assert est.diagnostics.observations_rejected > 0
