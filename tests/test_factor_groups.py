"""Factor groups and the assembly engine: a user-defined factor, the window constructor, bad input."""

import dataclasses
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio.solver import robust
from jaxvio import sim
from jaxvio.vio.problem import WindowProblem
from jaxvio.factors.state_layout import FRAME_DIM
from jaxvio.solver import Status
from jaxvio.solver import factor_group as fg
from jaxvio.vio.estimator import solve_window, window_tolerances
from jaxvio.vio.window_builder import build_window

DOC = Path(__file__).resolve().parents[1] / "docs" / "factor_groups.md"


def doc_example():
    """Run the first python block of docs/factor_groups.md as written; return its namespace."""
    code = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)[0]
    assert len(code.strip().splitlines()) <= 30  # "a new factor type in at most 30 lines"
    ns = {}
    exec(compile(code, str(DOC), "exec"), ns)
    return ns


@pytest.fixture(scope="module")
def raw():
    """Raw measurements of 11 keyframes 0.1 s apart from the simulator, start perturbed."""
    seq = sim.simulate(duration=1.2, n_random_landmarks=40, seed=5)
    kf = list(range(0, 31, 3))
    gt = np.asarray(seq.body_poses)[kf]
    rng = np.random.default_rng(1)
    poses = gt.copy()
    poses[1:, :3] += rng.normal(scale=0.03, size=(len(kf) - 1, 3))
    sbs = np.array([seq.speed_bias(j) for j in kf])
    imu = [seq.imu_segment(seq.t_cam[a], seq.t_cam[b]) for a, b in zip(kf[:-1], kf[1:])]
    L, Fi, U = [], [], []
    for i, j in enumerate(kf):
        ids, uv = seq.frame(j)
        L.append(ids)
        Fi.append(np.full(ids.size, i))
        U.append(uv)
    obs = (np.concatenate(L), np.concatenate(Fi), np.concatenate(U))
    return dict(seq=seq, gt=gt, poses=poses, sbs=sbs, imu=imu, obs=obs,
                kw=dict(T_bc=seq.T_bc, noise=seq.imu_noise_model(), gravity=seq.gravity))


@pytest.fixture(scope="module")
def window(raw):
    return build_window(raw["poses"], raw["sbs"], raw["imu"], raw["obs"], return_info=True, **raw["kw"])


def test_build_window_poses_a_solvable_window(raw, window):
    x, d, info = window
    F, M, K = d.capacity
    assert F == 11 and K == info.observations_used > 300 and int(info.active.sum()) > 30
    res = solve_window(WindowProblem(), x, d, max_iterations=50, tol=window_tolerances(0.0, 1e-14, 1e-14))
    assert Status(int(res.status)).converged
    # 3 cm start errors; measured after convergence: 2.7 cm worst frame (1 px noise, 1 s of data)
    err0 = np.abs(raw["poses"][:, :3] - raw["gt"][:, :3]).max()
    err1 = np.abs(np.asarray(res.x.poses)[:, :3] - raw["gt"][:, :3]).max()
    assert float(res.cost) < 1e-3 * float(res.initial_cost) and err1 < 0.5 * err0, (err0, err1)


def test_build_window_with_given_points(raw, window):
    """Points given by id (shuffled, with an extra id) give the window of points in id order;
    a landmark hosted in the unperturbed first frame gets 1/z of its true point there,
    computed from the simulator's camera pose (not from the constructor's transforms)."""
    _, _, info = window
    ids = info.landmark_ids[info.landmark_ids >= 0]
    world = np.asarray(raw["seq"].landmarks)[ids]
    perm = np.random.default_rng(0).permutation(ids.size)
    x1, d1 = build_window(raw["poses"], raw["sbs"], raw["imu"], raw["obs"], points=world, **raw["kw"])
    x2, d2 = build_window(raw["poses"], raw["sbs"], raw["imu"], raw["obs"],
                          points=np.vstack([world[perm], [[1.0, 2.0, 3.0]]]), point_ids=np.r_[ids[perm], 10**6],
                          **raw["kw"])
    np.testing.assert_array_equal(np.asarray(x1.inv_depth), np.asarray(x2.inv_depth))
    T_wc = np.asarray(raw["seq"].camera_poses)[0]
    from jaxvio.lie import so3
    R_wc = np.asarray(so3.to_matrix(T_wc[3:]))
    host0 = np.flatnonzero((np.asarray(d1.host)[: ids.size] == 0) & np.asarray(d1.lm_mask)[: ids.size])
    assert host0.size > 10
    z = (world[host0] - T_wc[:3]) @ R_wc  # rows: R_wcᵀ (X − p_wc)
    np.testing.assert_allclose(np.asarray(x1.inv_depth)[host0], 1.0 / z[:, 2], rtol=1e-12)


def test_build_window_capacity_pads_with_masked_slots(raw, window):
    x, d, _ = window
    F, M, K = d.capacity
    x2, d2 = build_window(raw["poses"], raw["sbs"], raw["imu"], raw["obs"], capacity=(F + 2, M + 7, K + 50),
                          **raw["kw"])
    prob = WindowProblem()
    assert float(prob.cost(x2, d2)) == pytest.approx(float(prob.cost(x, d)), rel=1e-13)
    a, b = (solve_window(prob, *xd, max_iterations=5) for xd in ((x, d), (x2, d2)))
    np.testing.assert_allclose(np.asarray(b.x.poses)[:F], np.asarray(a.x.poses), rtol=0, atol=1e-9)


def test_user_factor_from_the_docs(raw, window):
    ns = doc_example()
    x, d, _ = window
    frames = np.array([0, 5, 10])
    z = raw["gt"][frames, :3] + 0.01
    g = ns["position_group"](frames, z, sigma=0.05)
    # its analytic Jacobian against jax.jacfwd through the pose retraction
    f, (J,), _ = fg.evaluate(g, x)
    _, (J_ad,), _ = fg.evaluate(g, x, autodiff=True)
    np.testing.assert_allclose(np.asarray(J), np.asarray(J_ad), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(f).T, (np.asarray(x.poses)[frames, :3] - z) / 0.05, rtol=1e-14)
    # the window's normal equations with the group equal autodiff of the total cost
    d2 = dataclasses.replace(d, factors=(g,))
    prob = WindowProblem(kernel=robust.L2())
    F, M, _ = d.capacity
    n = FRAME_DIM * F + M
    cost = lambda dx: prob.cost(prob.retract(x, dx), d2)  # noqa: E731
    sys2, c2 = prob.linearize(x, d2)
    sys1, c1 = prob.linearize(x, d)
    np.testing.assert_allclose(np.asarray(sys2.b), -np.asarray(jax.grad(cost)(jnp.zeros(n))), rtol=0,
                               atol=1e-9 * float(jnp.abs(sys2.b).max()))
    dH = np.asarray(sys2.H_pp - sys1.H_pp)
    want = np.zeros_like(dH)
    for k in frames:
        want[FRAME_DIM * k: FRAME_DIM * k + 3, FRAME_DIM * k: FRAME_DIM * k + 3] = np.eye(3) / 0.05**2
    np.testing.assert_allclose(dH, want, rtol=0, atol=1e-6)
    assert float(c2) == pytest.approx(float(c1) + 0.5 * float(jnp.sum(f**2)), rel=1e-12)
    # a strong position factor pulls the solution onto the measurements
    strong = dataclasses.replace(d, factors=(ns["position_group"](frames, z, sigma=1e-4),))
    res = solve_window(WindowProblem(), x, strong, max_iterations=30, tol=window_tolerances(0.0, 1e-14, 1e-14))
    np.testing.assert_allclose(np.asarray(res.x.poses)[frames, :3], z, atol=2e-3)


def test_user_factor_with_autodiff_jacobian_and_a_robust_kernel(window):
    """jacobian=None uses jax.jacfwd; a robust kernel on a user factor enters the gradient."""
    ns = doc_example()
    x, d, _ = window
    fac = dataclasses.replace(ns["POSITION"], jacobian=None, kernel=robust.Huber(1.0))
    frames = np.array([2, 3])
    z = np.asarray(x.poses)[frames, :3] + np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.002]])
    g = dataclasses.replace(ns["position_group"](frames, z, sigma=0.01), factor=fac)
    d2 = dataclasses.replace(d, factors=(g,))
    prob = WindowProblem()
    F, M, _ = d.capacity
    n = FRAME_DIM * F + M
    sys_, _ = prob.linearize(x, d2)
    grad = jax.grad(lambda dx: prob.cost(prob.retract(x, dx), d2))(jnp.zeros(n))
    np.testing.assert_allclose(np.asarray(sys_.b), -np.asarray(grad), rtol=0, atol=1e-9 * float(jnp.abs(grad).max()))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_jacobian_entry_makes_the_linearization_non_finite(window, bad):
    """The loop tests a Schur system's finiteness from diag(H) and b alone (H is a Gram
    matrix): a NaN or ∞ in one entry of one factor's Jacobian, with a finite residual and
    cost, must still be caught, and the solve must stop at x0 as NON_FINITE."""
    ns = doc_example()
    x, d, _ = window

    def jacobian(values, measurement, constants):
        J, = ns["position_jacobian"](values, measurement, constants)
        return (J.at[1, 4].set(jnp.where(measurement[0][0] > 1e8, bad, J[1, 4])),)  # ∂r_y/∂δθ_y

    fac = dataclasses.replace(ns["POSITION"], jacobian=jacobian)
    frames = np.array([3, 7])
    z = np.asarray(x.poses)[frames, :3] + 0.01
    z[1, 0] = 2e8  # the second factor's Jacobian gets the bad entry
    g = dataclasses.replace(ns["position_group"](frames, z, sigma=1e9), factor=fac)
    d2 = dataclasses.replace(d, factors=(g,))
    sys_, cost = WindowProblem().linearize(x, d2)
    assert np.isfinite(float(cost)) and not bool(sys_.finite())
    assert bool(WindowProblem().linearize(x, d)[0].finite())
    res = solve_window(WindowProblem(), x, d2, max_iterations=5)
    assert int(res.status) == Status.NON_FINITE and int(res.iterations) == 0
    np.testing.assert_array_equal(np.asarray(res.x.poses), np.asarray(x.poses))


@pytest.mark.parametrize("change, match", [
    (dict(obs=lambda o: (o[0], np.where(np.arange(o[1].size) == 7, 11, o[1]), o[2])),
     r"frame_index\[7\] = 11 is not a frame in \[0, 11\)"),
    (dict(obs=lambda o: (o[0], o[1], np.where(np.arange(o[2].shape[0])[:, None] == 3, np.nan, o[2]))),
     "observations uv: 1 entries are not finite"),
    (dict(obs=lambda o: (o[0].astype(float), o[1], o[2])), "landmark_id must be a 1-D integer array"),
    (dict(obs=lambda o: (np.r_[o[0], o[0][:1]], np.r_[o[1], o[1][:1]], np.r_[o[2], o[2][:1]])),
     "observed twice in the same frame"),
    (dict(capacity=lambda d: (d[0], d[1], d[2] - 1)), "capacity observations K .* below"),
    (dict(capacity=lambda d: (d[0] - 1, d[1], d[2])), "capacity frames F .* below"),
    (dict(points=lambda L: np.zeros((L - 1, 3))), r"points must have one row per distinct landmark id"),
    (dict(point_ids=lambda ids: ids[1:]), r"observations landmark_id \d+ has no row in points/point_ids"),
    (dict(poses=lambda p: np.where(np.arange(p.shape[0])[:, None] == 2, np.inf, p)), "poses"),
    (dict(imu=lambda i: i[:-1]), "imu needs n - 1 = 10 items"),
    (dict(noise=None), "pass noise="),
    (dict(prior_sigmas={"yaw": -1.0}), r"prior_sigmas\['yaw'\] must be a finite number > 0"),
    (dict(vis_sqrt_info=np.nan), "vis_sqrt_info must be a finite number > 0"),
])
def test_build_window_rejects_bad_input_naming_the_argument(raw, window, change, match):
    _, d, info = window
    args = dict(poses=raw["poses"].copy(), sbs=raw["sbs"].copy(), imu=list(raw["imu"]), obs=raw["obs"])
    kw = dict(raw["kw"])
    before = {k: np.copy(v) for k, v in args.items() if isinstance(v, np.ndarray)}
    for k, f in change.items():
        if k in args:
            args[k] = f(args[k])
        elif k == "capacity":
            kw["capacity"] = f(d.capacity)
        elif k == "points":
            kw["points"] = f(int(info.landmark_ids.size))
        elif k == "point_ids":
            ids = np.unique(raw["obs"][0])
            kw["point_ids"], kw["points"] = f(ids), np.zeros((ids.size - 1, 3))
        else:
            kw[k] = f
    with pytest.raises(ValueError, match=match):
        build_window(args["poses"], args["sbs"], args["imu"], args["obs"], **kw)
    for k, v in before.items():
        if k not in change:
            np.testing.assert_array_equal(args[k], v)  # inputs are never mutated
