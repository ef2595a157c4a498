"""NEES (jaxvio.evaluation.consistency) against Monte Carlo draws from the covariance it is
given, and its chi-square band against scipy."""

import numpy as np
import pytest
from scipy.stats import chi2
from scipy.spatial.transform import Rotation

from jaxvio.evaluation import consistency


def _random_covariances(rng, n):
    A = rng.normal(size=(n, 15, 15)) * np.geomspace(1e-3, 1e-1, 15)
    return A @ A.transpose(0, 2, 1) + 1e-8 * np.eye(15)


def _as_wxyz(R):
    q = R.as_quat()  # scipy: [x, y, z, w]
    return np.concatenate([q[:, 3:], q[:, :3]], axis=1)


def test_nees_of_draws_from_the_covariance_is_chi_square():
    """Truth = estimate ⊞ δ with δ drawn from Σ (rotation applied by scipy on the right,
    so the oracle does not share jaxvio's pose code): the NEES means are their degrees
    of freedom and each sample mean sits in its 99.9 % band."""
    rng = np.random.default_rng(0)
    n = 4000
    C = _random_covariances(rng, n)
    d = np.einsum("nij,nj->ni", np.linalg.cholesky(C), rng.normal(size=(n, 15)))
    R_est = Rotation.random(n, random_state=1)
    p_est = rng.normal(size=(n, 3))
    est = np.concatenate([p_est, _as_wxyz(R_est)], axis=1)
    truth = np.concatenate([p_est + d[:, 0:3], _as_wxyz(R_est * Rotation.from_rotvec(d[:, 3:6]))], axis=1)
    e = consistency.nees(est, truth, C)
    for key, dof in (("position", 3), ("orientation", 3), ("pose", 6)):
        lo, hi = chi2.ppf([0.0005, 0.9995], n * dof) / n
        assert lo < e[key].mean() < hi, (key, e[key].mean(), dof)
    # a covariance 4x too small (over-confident) is far above the band
    assert consistency.nees(est, truth, C / 4)["pose"].mean() > 20


def test_nees_rejects_mismatched_shapes_and_flags_non_finite_covariances():
    P = np.tile([0, 0, 0, 1, 0, 0, 0.0], (3, 1))
    with pytest.raises(ValueError, match="covariances"):
        consistency.nees(P, P, np.eye(15)[None])
    with pytest.raises(ValueError, match="estimates and truth"):
        consistency.nees(P, P[:2], np.tile(np.eye(15), (3, 1, 1)))
    C = np.tile(np.eye(15), (3, 1, 1))
    C[1, 0, 0] = np.nan
    e = consistency.nees(P, P, C)["position"]
    assert np.isnan(e[1]) and e[0] == 0.0 and e[2] == 0.0


@pytest.mark.parametrize("dof", [30, 60, 180, 600])
@pytest.mark.parametrize("p", [0.025, 0.5, 0.975])
def test_chi2_quantile_matches_scipy(p, dof):
    assert consistency.chi2_quantile(p, dof) == pytest.approx(chi2.ppf(p, dof), rel=1e-3)


def test_average_nees_interval_and_its_domain():
    lo, hi = consistency.average_nees_interval(3, 20)
    assert (lo, hi) == pytest.approx(tuple(chi2.ppf([0.025, 0.975], 60) / 20), rel=1e-3)
    with pytest.raises(ValueError, match="dof >= 30"):
        consistency.average_nees_interval(3, 2)
