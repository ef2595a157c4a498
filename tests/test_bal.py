"""BAL bundle adjustment: the reader, Snavely's camera factor, the 3×3 Schur system, the solve."""

import bz2

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (float64)
from jaxvio.vio import bal
from jaxvio.solver import robust
from jaxvio.lie import so3
from jaxvio.evaluation.jacobians import check_jacobian
from jaxvio.datasets import bal as ds
from jaxvio.factors import bal as factor
from jaxvio.solver.schur import BlockSparseCross, DenseCross, SchurSystem, landmark_pairs, pair_layout

# Initial costs computed from the files with the BAL model (shared/data/README.md, "bal/");
# problem-16-22106's is also Ceres' published initial cost.
INITIAL_COSTS = {
    "problem-16-22106-pre.txt.bz2": 4.185660e06,
    "problem-21-11315-pre.txt.bz2": 4.413239e06,
    "problem-49-7776-pre.txt.bz2": 8.509125e05,
    "dubrovnik-3-7-pre.txt": 2.764220e03,
    "dubrovnik-1-1-pre.txt": 6.331642e01,
}
# Ceres 2.2.0 simple_bundle_adjuster (LM, DENSE_SCHUR) on problem-16-22106, cost after each step
CERES_16_22106 = ["1.062590e+05", "4.992817e+04", "1.899774e+04", "1.808729e+04", "1.803399e+04", "1.803390e+04"]


# ----------------------------------------------------------------------------- reader

def small_text(C=2, P=3, obs=((0, 0), (1, 0), (0, 1), (1, 2))):
    """A BAL text, one value a line: line 1 header, lines 2…K+1 observations, then 9C camera
    values, then 3P point values."""
    lines = [f"{C} {P} {len(obs)}"]
    lines += [f"{c} {p}     {10.0 * c + p:.6e} {-5.0 + p:.6e}" for c, p in obs]
    lines += [f"{0.01 * (i + 1):.16e}" for i in range(9 * C)]
    lines += [f"{-1.0 - i:.16e}" for i in range(3 * P)]
    return "\n".join(lines) + "\n"


def write(tmp_path, text, name="p.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_small_file(tmp_path):
    d = ds.load(write(tmp_path, small_text()))
    assert (d.n_cameras, d.n_points, d.n_observations) == (2, 3, 4)
    np.testing.assert_array_equal(d.camera_index, [0, 1, 0, 1])
    np.testing.assert_array_equal(d.point_index, [0, 0, 1, 2])
    np.testing.assert_allclose(d.observations[3], [12.0, -3.0])
    np.testing.assert_allclose(d.cameras[1], 0.01 * np.arange(10, 19))
    np.testing.assert_allclose(d.points[2], [-7.0, -8.0, -9.0])
    assert d.cameras.dtype == np.float64 and d.camera_index.dtype == np.int32
    assert not d.cameras.flags.writeable


def test_load_shipped_files():
    d3 = ds.load(ds.shipped("dubrovnik-3-7-pre.txt"))  # blank lines between the blocks
    assert (d3.n_cameras, d3.n_points, d3.n_observations) == (3, 7, 19)
    np.testing.assert_allclose(d3.observations[0], [-3.859900e02, 3.871200e02])
    assert d3.cameras[0, 6] == 1.4300319432711681e03
    d16 = ds.load(ds.shipped("problem-16-22106-pre.txt.bz2"))
    assert (d16.n_cameras, d16.n_points, d16.n_observations) == (16, 22106, 83718)
    # dubrovnik-3-7 is a subset of problem-16-22106: its cameras are cameras 0-2, its point 0 is point 0
    np.testing.assert_array_equal(d3.cameras, d16.cameras[:3])
    np.testing.assert_array_equal(d3.points[0], d16.points[0])
    assert ds.load(ds.shipped("dubrovnik-1-1-pre.txt")).n_observations == 1  # no final newline


@pytest.mark.parametrize("keep, where, line", [
    (3, r"in observation 2 \(0-based\) of 4", 3),                   # cut inside the observation block
    (5 + 10, r"in the parameters of camera 1 \(0-based\) of 2", 15),  # inside camera 1's parameters
    (5 + 18 + 4, r"in the coordinates of point 1 \(0-based\) of 3", 27),  # inside point 1
])
def test_truncated_file(tmp_path, keep, where, line):
    text = "\n".join(small_text().splitlines()[:keep]) + "\n"
    with pytest.raises(ValueError, match=rf"truncated: the file ends at line {line} {where}"):
        ds.load(write(tmp_path, text))


def test_truncated_bz2(tmp_path):
    raw = bz2.compress(small_text().encode())
    path = tmp_path / "p.txt.bz2"
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="cannot be read"):
        ds.load(path)
    path.write_bytes(bz2.compress("\n".join(small_text().splitlines()[:-1]).encode()))
    with pytest.raises(ValueError, match="truncated"):
        ds.load(path)


@pytest.mark.parametrize("obs, msg", [
    (((0, 0), (2, 0), (0, 1), (1, 2)), r"line 3: observation 1 has camera index 2, outside \[0, 2\)"),
    (((0, 0), (1, 0), (0, -1), (1, 2)), r"line 4: observation 2 has point index -1, outside \[0, 3\)"),
    (((0, 0), (1, 0), (0, 1), (1, 3)), r"line 5: observation 3 has point index 3, outside \[0, 3\)"),
])
def test_bad_index(tmp_path, obs, msg):
    with pytest.raises(ValueError, match=msg):
        ds.load(write(tmp_path, small_text(obs=obs)))


def test_malformed_values(tmp_path):
    lines = small_text().splitlines()
    bad = list(lines)
    bad[6] = "nan"  # line 7: camera 0, parameter 1 (line 6 holds its parameter 0)
    with pytest.raises(ValueError, match=r"line 7: camera parameter 1 of camera 0 is not finite"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad = list(lines)
    bad[2] = "1 0 inf 3.0"
    with pytest.raises(ValueError, match=r"line 3: observation 1 is not finite"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad = list(lines)
    bad[30] = "1.0e+0x"
    with pytest.raises(ValueError, match=r"line 31: point coordinate: '1.0e\+0x' is not a number"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad = list(lines)
    bad[1] = "0.5 0 1.0 2.0"
    with pytest.raises(ValueError, match=r"line 2: observation index: '0.5' is not an integer"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad[1] = "99999999999999999999 0 1.0 2.0"  # beyond int64 (was an OverflowError)
    with pytest.raises(ValueError, match=r"line 2: observation index: 99999999999999999999 is out of range"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad = list(lines)
    bad[30] = "1_0"  # numpy and Python read 10.0
    with pytest.raises(ValueError, match=r"line 31: point coordinate: '1_0' is not a number"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad = list(lines)
    bad[29] = "1e400"  # overflows to inf
    with pytest.raises(ValueError, match=r"line 30: point coordinate 0 of point 2 is not finite \('1e400'\)"):
        ds.load(write(tmp_path, "\n".join(bad)))
    bad[29] = "1e300"  # a valid double
    assert ds.load(write(tmp_path, "\n".join(bad))).points[2, 0] == 1e300
    bad = list(lines)
    bad[1] = "\x0c" + bad[1]  # a form feed is whitespace, not a line break: line numbers stay right
    bad[30] = "x"
    with pytest.raises(ValueError, match=r"line 31: point coordinate: 'x' is not a number"):
        ds.load(write(tmp_path, "\n".join(bad)))
    with pytest.raises(ValueError, match=r"line 33: unexpected data after the last point"):
        ds.load(write(tmp_path, "\n".join(lines + ["1.0"])))
    with pytest.raises(ValueError, match="line 1: the header"):
        ds.load(write(tmp_path, "2 3\n"))
    with pytest.raises(ValueError, match="at least 1"):
        ds.load(write(tmp_path, "0 3 4\n"))
    with pytest.raises(FileNotFoundError):
        ds.load(tmp_path / "missing.txt")


# ----------------------------------------------------------------------------- factor

def random_camera_point(rng, omega=None):
    """A Snavely camera (f ~ 500, mild distortion) and a point in front of it (P_z < 0)."""
    omega = rng.normal(scale=1.0, size=3) if omega is None else np.asarray(omega, float)
    cam = np.concatenate([omega, rng.normal(size=3), [rng.uniform(300, 1500)], [rng.normal(scale=0.1)],
                          [rng.normal(scale=0.01)]])
    P_c = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), -rng.uniform(3, 10)])  # in the camera
    R = np.asarray(factor.rotation(omega))
    X = R.T @ (P_c - cam[3:6])
    return cam, X, rng.normal(scale=100, size=2)


def test_jacobians_match_autodiff(rng):
    cases = [random_camera_point(rng) for _ in range(10)]
    cases += [random_camera_point(rng, omega=np.zeros(3)), random_camera_point(rng, omega=[1e-9, -2e-9, 0.0]),
              random_camera_point(rng, omega=[0.0, 0.0, 3.0])]
    d = ds.load(ds.shipped("dubrovnik-3-7-pre.txt"))  # real cameras: f ~ 1e3, k2 ~ 1e-14
    cases += [(d.cameras[c], d.points[p], d.observations[k])
              for k, (c, p) in enumerate(zip(d.camera_index[:5], d.point_index[:5]))]
    res, jac = jax.jit(factor.residual), jax.jit(factor.jacobians)
    for args in cases:
        rep = check_jacobian(res, jac, args, wrt=[0, 1], names=["camera", "point"])
        rep.assert_ok(rtol=1e-6)
        assert np.all(np.isfinite(np.asarray(jac(*args)[0])))


def test_rotation_is_rodrigues(rng):
    for _ in range(5):
        w = rng.normal(size=3)
        np.testing.assert_allclose(factor.rotation(w), so3.exp_matrix(w), atol=1e-14)
    np.testing.assert_array_equal(factor.rotation(np.zeros(3)), np.eye(3))
    # across the small-angle threshold (θ² = 1e-8) both branches agree
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    a, b = factor.rotation(0.99999e-4 * u), factor.rotation(1.00001e-4 * u)
    np.testing.assert_allclose(a, b, atol=3e-9)
    J0 = jax.jacfwd(lambda w: factor.rotation(w) @ jnp.array([1.0, 2.0, 3.0]))(jnp.zeros(3))
    np.testing.assert_allclose(J0, -so3.hat(np.array([1.0, 2.0, 3.0])), atol=1e-15)  # ∂(R X)/∂ω at 0 = −[X]×


def test_residual_is_the_bal_equation(rng):
    cam, X, obs = random_camera_point(rng)
    P = np.asarray(so3.exp_matrix(cam[:3])) @ X + cam[3:6]
    p = -P[:2] / P[2]
    n = p @ p
    want = cam[6] * (1 + cam[7] * n + cam[8] * n * n) * p - obs
    np.testing.assert_allclose(factor.residual(cam, X, obs), want, rtol=1e-13)


@pytest.mark.parametrize("name", list(INITIAL_COSTS))
def test_initial_costs(name):
    d = ds.load(ds.shipped(name))
    assert bal.initial_cost(d) == pytest.approx(INITIAL_COSTS[name], rel=1e-6)


# ----------------------------------------------------------------------------- Schur system

def _full_jacobian(problem, x, obs):
    n = x.cameras.size + x.points.size
    f = lambda dx: problem.residuals(problem.retract(x, dx), obs).ravel()  # noqa: E731
    return np.asarray(jax.jit(jax.jacfwd(f))(jnp.zeros(n)))


@pytest.mark.parametrize("kernel, mode", [(robust.L2(), "first_order"), (robust.Huber(20.0), "first_order"),
                                          (robust.Cauchy(10.0), "triggs")])
def test_linearize_matches_dense(kernel, mode):
    d = ds.load(ds.shipped("dubrovnik-3-7-pre.txt"))
    x, obs = bal.make_inputs(d)
    problem = bal.BALProblem(kernel, mode)
    system, cost = jax.jit(problem.linearize)(x, obs)
    assert isinstance(system, SchurSystem) and system.block_size == 3
    assert float(cost) == pytest.approx(float(jax.jit(problem.cost)(x, obs)), rel=1e-14)
    # b is minus the gradient of the cost
    n = x.cameras.size + x.points.size
    g = jax.jit(jax.grad(lambda dx: problem.cost(problem.retract(x, dx), obs)))(jnp.zeros(n))
    np.testing.assert_allclose(system.b, -g, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(g))))
    H = np.asarray(jax.jit(lambda s: s.dense())(system))
    if isinstance(kernel, robust.L2):
        J = _full_jacobian(problem, x, obs)
        np.testing.assert_allclose(H, J.T @ J, atol=1e-12 * np.abs(H).max())
    # damped Schur solve and matvec against the dense system
    D = 1e-3 * np.asarray(system.diag()) + 1e-6
    dx, ok = jax.jit(lambda s, d: s.solve(d))(system, jnp.asarray(D))
    want = np.linalg.solve(H + np.diag(D), np.asarray(system.b))
    assert bool(ok)
    np.testing.assert_allclose(dx, want, atol=1e-8 * np.abs(want).max())
    v = np.random.default_rng(0).normal(size=n)
    np.testing.assert_allclose(jax.jit(lambda s, v: s.matvec(v))(system, jnp.asarray(v)), H @ v,
                               atol=1e-12 * np.abs(H @ v).max())
    np.testing.assert_array_equal(system.diag(), np.diag(H))


def _random_block_system(rng, n_rows=4, r=5, M=7, b=3, per_landmark=(1, 4)):
    """A random SPD system with block-sparse coupling: landmark m seen from a few row blocks."""
    row, col = [], []
    for m in range(M):
        k = rng.integers(per_landmark[0], per_landmark[1] + 1)
        row += list(rng.choice(n_rows, size=k, replace=False))
        col += [m] * k
    row, col = np.array(row), np.array(col)
    K = row.size
    J_p, J_l = rng.normal(size=(K, 2, r)), rng.normal(size=(K, 2, b))
    n_p = n_rows * r
    H_pp = np.zeros((n_p, n_p))
    for k in range(K):
        s = slice(r * row[k], r * row[k] + r)
        H_pp[s, s] += J_p[k].T @ J_p[k]
    H_pp += 0.1 * np.eye(n_p)
    H_ll = np.zeros((M, b, b))
    np.add.at(H_ll, col, np.einsum("kri,krj->kij", J_l, J_l))
    blocks = np.einsum("kri,krj->kij", J_p, J_l)
    rhs = rng.normal(size=n_p + M * b)
    return H_pp, blocks, row, col, H_ll, rhs


def test_schur_3x3_blocks_sparse_dense_and_direct(rng):
    H_pp, blocks, row, col, H_ll, rhs = _random_block_system(rng)
    n_p, M = H_pp.shape[0], H_ll.shape[0]
    sparse = SchurSystem(jnp.asarray(H_pp), BlockSparseCross.build(blocks, row, col, n_rows=4, chunk=3),
                         jnp.asarray(H_ll), jnp.asarray(rhs))
    H_pl = np.asarray(sparse.H_pl.dense(n_p, M))
    dense = SchurSystem(jnp.asarray(H_pp), DenseCross(jnp.asarray(H_pl)), jnp.asarray(H_ll), jnp.asarray(rhs))
    raw = SchurSystem(jnp.asarray(H_pp), jnp.asarray(H_pl), jnp.asarray(H_ll), jnp.asarray(rhs))
    H = np.asarray(sparse.dense())
    D = rng.uniform(0.01, 0.1, size=H.shape[0])
    want = np.linalg.solve(H + np.diag(D), rhs)
    for system in (sparse, dense, raw):
        dx, ok = jax.jit(lambda s, d: s.solve(d))(system, jnp.asarray(D))
        assert bool(ok)
        np.testing.assert_allclose(dx, want, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(system.dense(), H, atol=1e-13)
    S_sparse = np.asarray(sparse.reduced(jnp.asarray(D))[0])
    S_dense = np.asarray(dense.reduced(jnp.asarray(D))[0])
    np.testing.assert_allclose(S_sparse, S_dense, atol=1e-12 * np.abs(S_dense).max())


def test_schur_1x1_blocks_as_before(rng):
    """b = 1 (the window's inverse depths): H_ll is (M,), H_pl dense; same step as a dense solve."""
    n_p, M = 12, 9
    # each residual row sees some pose entries and one landmark: H_ll is diagonal
    A = np.concatenate([rng.normal(size=(30, n_p)), np.eye(M)[rng.integers(0, M, 30)] * rng.normal(size=(30, 1))], 1)
    H = A.T @ A
    rhs = rng.normal(size=n_p + M)
    h_ll = np.diag(H)[n_p:].copy()
    assert np.allclose(H[n_p:, n_p:], np.diag(h_ll))
    system = SchurSystem(jnp.asarray(H[:n_p, :n_p]), jnp.asarray(H[:n_p, n_p:]), jnp.asarray(h_ll), jnp.asarray(rhs))
    assert system.block_size == 1 and system.h_ll is system.H_ll
    D = 1e-2 * np.ones(n_p + M)
    dx, ok = system.solve(jnp.asarray(D))
    assert bool(ok)
    np.testing.assert_allclose(dx, np.linalg.solve(H + np.diag(D), rhs), rtol=1e-9)
    S, r, cinv = system.reduced(jnp.asarray(D))
    np.testing.assert_allclose(cinv, 1.0 / (h_ll + 1e-2), rtol=1e-15)
    from jaxvio.vio import problem
    assert not hasattr(problem, "SchurSystem")  # one import path: jaxvio.solver.schur


def test_pair_layout(rng):
    col = rng.integers(0, 50, size=300)
    row = rng.integers(0, 6, size=300)
    a, c = landmark_pairs(col)
    n = np.bincount(col)
    assert a.size == int(np.sum(n * (n - 1) // 2))
    assert np.all(col[a] == col[c]) and np.all(a != c)
    assert len({(min(i, j), max(i, j)) for i, j in zip(a, c)}) == a.size  # each unordered pair once
    pa, pc, blk = pair_layout(row, col, 6, chunk=8)
    assert pa.size == 8 * blk.size
    real = pa < 300
    assert np.sort(pa[real] * 1000 + pc[real]).tolist() == np.sort(a * 1000 + c).tolist()
    chunk_of = np.repeat(blk, 8)
    assert np.all(chunk_of[real] == row[pa[real]] * 6 + row[pc[real]])
    assert np.all(pc[~real] == 300)


# ----------------------------------------------------------------------------- solve

def test_check_bal_rejects_bad_input():
    d = ds.load(ds.shipped("dubrovnik-3-7-pre.txt"))
    args = [np.array(d.cameras), np.array(d.points), np.array(d.camera_index), np.array(d.point_index),
            np.array(d.observations)]
    bal.check_bal(*args)
    bad = list(args)
    bad[2] = bad[2].copy()
    bad[2][4] = 3
    with pytest.raises(ValueError, match=r"camera_index\[4\] = 3 is outside \[0, 3\)"):
        bal.check_bal(*bad)
    bad = list(args)
    bad[1] = bad[1].copy()
    bad[1][2, 1] = np.nan
    with pytest.raises(ValueError, match="points contain non-finite"):
        bal.check_bal(*bad)
    with pytest.raises(ValueError, match=r"cameras must have shape \(C, 9\)"):
        bal.check_bal(args[0][:, :6], *args[1:])
    with pytest.raises(ValueError, match="max_iterations"):
        bal.solve_bal(d, max_iterations=0)
    with pytest.raises(ValueError, match="robust mode"):
        bal.solve_bal(d, robust_mode="second")


def test_solve_small_problem():
    d = ds.load(ds.shipped("dubrovnik-3-7-pre.txt"))
    sol = bal.solve_bal(d, max_iterations=20)
    assert sol.initial_cost == pytest.approx(INITIAL_COSTS["dubrovnik-3-7-pre.txt"], rel=1e-6)
    assert sol.final_cost < 0.1 < sol.initial_cost  # 2764 → about 0.02 (the minimum is not unique here)
    assert sol.iterations == 20 and sol.compile_s > 0 and sol.run_s > 0
    cost = np.asarray(sol.result.trace.trimmed()["cost"])
    assert np.all(np.diff(cost) <= 0)
    x = sol.result.x
    assert float(bal.BALProblem().cost(x, bal.make_inputs(d)[1])) == pytest.approx(sol.final_cost, rel=1e-12)
    # a robust kernel and another damping strategy run through the same loop
    sol_h = bal.solve_bal(d, max_iterations=10, kernel="huber", strategy="nielsen")
    assert np.isfinite(sol_h.final_cost) and sol_h.final_cost < sol_h.initial_cost


def test_problem_16_22106_matches_ceres():
    """Ceres (LM, DENSE_SCHUR): 4.185660e+06 → 1.803390e+04 in 6 steps."""
    d = ds.load(ds.shipped("problem-16-22106-pre.txt.bz2"))
    sol = bal.solve_bal(d, max_iterations=50)
    assert sol.initial_cost == pytest.approx(4.185660e06, rel=1e-6)
    assert sol.final_cost <= 1.8052e04
    assert sol.status.converged
    # every step agrees with Ceres' printed cost to all 7 printed digits
    cost = sol.result.trace.trimmed()["cost"]
    assert len(cost) >= len(CERES_16_22106)
    for mine, ceres in zip(cost, CERES_16_22106):
        half_unit = 0.5 * 10.0 ** (int(ceres.split("e")[1]) - 6)
        assert abs(mine - float(ceres)) <= half_unit * (1 + 1e-6), (mine, ceres)
