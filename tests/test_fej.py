"""First-estimate Jacobians keep the window's four unobservable directions.

A visual-inertial window cannot observe a global translation (x, y, z) or a rotation
about gravity (yaw).  Its linearized system ``H`` (prior, IMU and visual factors) must
then have those four directions in its null space.  The marginalization prior was
formed at the frames' estimates of that time; when the other factors of those frames
are later re-linearized at newer estimates, the prior's null space and theirs no longer
agree along yaw, and the window gains information on yaw that no measurement gave it.
With first-estimate Jacobians every factor is linearized where the prior was.

The test runs the estimator over 100 frames with the gauge prior made weak (σ = 100 m
and 100 rad, no velocity prior), so that it adds no measurable information, and
measures the curvature ``nᵀ S n`` of the landmark-reduced information ``S`` along
each direction ``n``.  The directions are written here from their definition (a global
translation; a global rotation about z: ``δp = e_z × p``, ``δθ = Rᵀe_z``, ``δv = e_z × v``)
with scipy's rotations, at the point where each run linearized (the Jacobian point with
FEJ, the estimate without).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxvio import sim
from jaxvio.factors.state_layout import FRAME_DIM
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig

FRAMES = 100
WEAK_GAUGE = dict(prior_position_sigma=1e2, prior_yaw_sigma=1e2, prior_velocity_sigma=None)


def _linearized_window(fej: bool):
    seq = sim.simulate(duration=3.6, n_random_landmarks=20, seed=3)
    cfg = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8, fej=fej, **WEAK_GAUGE)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, cfg, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    for j in range(1, FRAMES + 1):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
    x, d = est.state(), est.window_data()
    assert est.diagnostics.slides.count("M") >= 10  # the prior has been re-formed many times
    sys_, _ = est.problem.linearize(x, d)
    S = np.asarray(sys_.reduced(np.zeros(sys_.b.shape[0]))[0])
    at = est.problem.jacobian_point(x, d)
    live = np.repeat(np.arange(est.F) < est.n, FRAME_DIM)
    return S[np.ix_(live, live)], np.asarray(at.poses)[: est.n], np.asarray(at.speed_bias)[: est.n]


def _directions(poses, sbs):
    """``{name: n}`` over the live frames' tangents: translations along x, y, z; rotations
    about z (yaw, unobservable) and about x (roll, observable through gravity)."""
    out = {}
    for name, axis in (("x", [1, 0, 0]), ("y", [0, 1, 0]), ("z", [0, 0, 1])):
        n = np.zeros((len(poses), FRAME_DIM))
        n[:, 0:3] = axis
        out[name] = n.reshape(-1)
    for name, axis in (("yaw", np.array([0.0, 0.0, 1.0])), ("roll", np.array([1.0, 0.0, 0.0]))):
        n = np.zeros((len(poses), FRAME_DIM))
        R = Rotation.from_quat(poses[:, [4, 5, 6, 3]]).as_matrix()  # jaxvio stores [w, x, y, z]
        n[:, 0:3] = np.cross(axis, poses[:, 0:3])
        n[:, 3:6] = np.einsum("kji,j->ki", R, axis)  # Rᵀ axis
        n[:, 6:9] = np.cross(axis, sbs[:, 0:3])
        out[name] = n.reshape(-1)
    return out


@pytest.fixture(scope="module")
def windows():
    return {fej: _linearized_window(fej) for fej in (True, False)}


def _curvatures(S, poses, sbs):
    return {k: float(n @ S @ n) for k, n in _directions(poses, sbs).items()}


def test_fej_keeps_the_four_dimensional_null_space(windows):
    """With FEJ, after 100 frames: four eigenvalues of ``S`` at round-off (≤ 1e-15 of the
    largest), the next far above, and the four directions among them (curvature at
    round-off), while roll, observable through gravity, is strongly determined."""
    S, poses, sbs = windows[True]
    ev = np.linalg.eigvalsh(0.5 * (S + S.T))
    top = ev.max()
    curv = _curvatures(S, poses, sbs)
    print(f"\nFEJ: smallest eigenvalues / largest {ev[:6] / top}; curvature {curv}")
    assert np.sum(np.abs(ev) <= 1e-15 * top) == 4, ev[:8]
    assert ev[4] > 1e-12 * top
    for k in ("x", "y", "z", "yaw"):
        assert abs(curv[k]) <= 1e-15 * top, (k, curv[k])
    assert curv["roll"] > 1e-8 * top


def test_without_fej_the_window_gains_information_on_yaw(windows):
    """The same run re-linearized at the estimate: the translations stay unobservable (the
    prior's Jacobian changes only its rotation columns, which a translation does not touch),
    but yaw becomes observable: its curvature, 464 rad⁻² here (a claimed yaw σ of 2.7°), is
    more than 10⁵ times the FEJ run's, and only three eigenvalues stay at round-off."""
    S, poses, sbs = windows[False]
    S_fej, poses_fej, sbs_fej = windows[True]
    ev = np.linalg.eigvalsh(0.5 * (S + S.T))
    top = ev.max()
    curv, curv_fej = _curvatures(S, poses, sbs), _curvatures(S_fej, poses_fej, sbs_fej)
    print(f"\nwithout FEJ: smallest eigenvalues / largest {ev[:6] / top}; curvature {curv}")
    assert np.sum(np.abs(ev) <= 1e-15 * top) == 3, ev[:8]
    for k in ("x", "y", "z"):
        assert abs(curv[k]) <= 1e-15 * top, (k, curv[k])
    assert curv["yaw"] > 1.0  # a yaw σ below 1 rad that no measurement supports
    assert curv["yaw"] > 1e5 * max(abs(curv_fej["yaw"]), 1e-12)
