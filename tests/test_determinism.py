"""Determinism and no mutation (docs/validation.md): in one process on one machine, the
same inputs and seed give bitwise identical results, and no entry point modifies what it
is given (copies taken before each call are compared after it).

Every comparison here is between two runs in this process.  Nothing is compared with
values stored in the repository or recorded on another machine: another CPU (its
instruction set: SSE / AVX / FMA, vector width) or BLAS build, and another JAX/XLA
version, may round differently, so results are reproducible bit for bit only on the
same machine and software stack, not across them."""

import copy
import warnings

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (x64)
from jaxvio.evaluation import trajectory as ev
from jaxvio import imu, sim
from jaxvio.evaluation import jacobian_suite
from jaxvio.lie import so3
from jaxvio.evaluation.jacobians import check_jacobian
from jaxvio.lie.manifold import POSE, SO3
from jaxvio.solver import least_squares
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig, solve_window

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)  # tests/test_window.py's capacity


def leaves(tree):
    return [np.asarray(a) for a in jax.tree_util.tree_leaves(tree)]


def assert_bitwise_equal(a, b):
    """Same tree structure, and leaves of the same dtype and shape equal element by element
    (NaN equal to NaN); a failure names the leaf."""
    chex.assert_trees_all_equal(a, b, strict=True)


def snapshot(tree):
    """Deep copies of every array leaf (numpy), to compare after a call."""
    return [np.array(a, copy=True) for a in leaves(tree)]


def unchanged(tree, snap):
    now = leaves(tree)
    return len(now) == len(snap) and all(np.array_equal(u, v, equal_nan=True) for u, v in zip(now, snap))


def curve_residual(p, x, y):
    return jnp.exp(p[0] * x * x + p[1] * x + p[2]) - y


@pytest.mark.parametrize("method", ["lm", "dogleg"])
def test_least_squares_is_bitwise_repeatable_in_one_process_and_leaves_inputs(method):
    rng = np.random.default_rng(1)
    x = np.linspace(0.0, 1.0, 60)
    y = np.exp(0.3 * x * x - 0.6 * x + 0.2) + 0.02 * rng.normal(size=60)
    x0 = np.array([0.1, 0.0, 0.0])
    snap = snapshot((x0, x, y))
    a = least_squares(curve_residual, x0, args=(x, y), method=method)
    b = least_squares(curve_residual, x0, args=(x, y), method=method)
    assert_bitwise_equal(a, b)  # x, cost, status, iterations and the whole trace
    assert unchanged((x0, x, y), snap)


def test_preintegrate_is_bitwise_repeatable_in_one_process_and_leaves_inputs():
    t = np.linspace(0.0, 0.5, 101)
    acc = np.stack([np.sin(3 * t), np.cos(2 * t), 9.81 + 0.2 * t], axis=1)
    gyr = np.stack([0.5 * np.sin(2 * t), -0.3 * np.cos(t), 0.8 + 0.4 * t], axis=1)
    b_a, b_g = np.array([0.05, 0.0, -0.02]), np.array([0.0, 0.01, 0.0])
    snap = snapshot((t, acc, gyr, b_a, b_g))
    a = imu.preintegrate(t, acc, gyr, b_a, b_g, imu.ImuNoise.euroc())
    b = imu.preintegrate(t, acc, gyr, b_a, b_g, imu.ImuNoise.euroc())
    assert_bitwise_equal(a, b)
    assert unchanged((t, acc, gyr, b_a, b_g), snap)
    c = imu.repropagate(a, b_a + 0.01, b_g)
    assert_bitwise_equal(c, imu.repropagate(b, b_a + 0.01, b_g))
    assert_bitwise_equal(a, b)


def test_simulation_and_jacobian_suite_repeat_for_a_seed_in_one_process():
    a = sim.simulate(duration=0.3, n_random_landmarks=10, seed=5)
    b = sim.simulate(duration=0.3, n_random_landmarks=10, seed=5)
    c = sim.simulate(duration=0.3, n_random_landmarks=10, seed=6)
    assert_bitwise_equal(a, b)
    with pytest.raises(AssertionError, match="differ in leaves"):  # the arrays, not only the seed field
        assert_bitwise_equal(leaves(a), leaves(c))
    for build in jacobian_suite.CASES.values():
        args_a = build(np.random.default_rng(7))[2]
        args_b = build(np.random.default_rng(7))[2]
        assert_bitwise_equal(list(args_a), list(args_b))


def test_normalizing_entry_points_work_on_copies():
    """Entry points that normalize quaternions (or widen dtypes) never write back."""
    q = np.array([0.5, 0.5, -0.5, 0.5]) * 1.001
    pose_off = np.concatenate([[0.1, 0.2, 0.3], q])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        q_in = q.copy()
        least_squares(lambda r: r[1:] - jnp.array([0.1, 0.0, 0.0]), q, manifolds=SO3)
        assert np.array_equal(q, q_in)

        v = np.array([1.0, -2.0, 0.5])  # r(T) = p + R v, dr/d[δp, δθ] = [I, −R [v]×]
        args = [pose_off.copy()]
        snap = snapshot(args)
        rep = check_jacobian(lambda T: T[:3] + so3.rotate(T[3:], v),
                             lambda T: jnp.concatenate([jnp.eye(3), -so3.to_matrix(T[3:]) @ so3.hat(v)], axis=1),
                             args, manifolds=(POSE,))
        assert unchanged(args, snap) and rep.ok()

        est = SlidingWindowEstimator(imu.ImuNoise.euroc(), sim.T_BC, CFG)
        p_in, sb = pose_off.copy(), np.zeros(9)
        est.initialize(0.0, p_in, sb)
        assert np.array_equal(p_in, pose_off) and not np.shares_memory(est.poses, p_in)

        traj = np.tile(pose_off, (12, 1))
        traj[:, :3] = np.random.default_rng(2).normal(size=(12, 3))
        traj[:, 3:] /= 1.0007  # within eval's warning band
        traj_in = traj.copy()
        ev.ate(traj, traj)
        ev.rpe(traj, traj, delta=2)
        assert np.array_equal(traj, traj_in)


@pytest.fixture(scope="module")
def seq():
    return sim.simulate(duration=1.2, n_random_landmarks=20, seed=3)


def run(seq, n_frames=6):
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    passed = []
    for j in range(1, n_frames):
        seg = seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j])
        ids, uv = seq.frame(j)
        passed.append((seg, ids, uv, snapshot((seg, ids, uv))))
        est.add_frame(seq.t_cam[j], seg, ids, uv)
    assert all(unchanged((s, i, u), snap) for s, i, u, snap in passed)  # add_frame leaves its inputs
    return est


@pytest.mark.slow
def test_estimator_and_window_solve_are_bitwise_repeatable_in_one_process(seq):
    seq_snap = snapshot(seq)
    a, b = run(seq), run(seq)
    assert unchanged(seq, seq_snap)
    for name in ("poses", "sbs"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("inv_depth", "active", "host", "seen"):
        assert np.array_equal(getattr(a.landmarks, name), getattr(b.landmarks, name)), name
    da, db = a.diagnostics, b.diagnostics
    assert da.status == db.status and da.iterations == db.iterations and da.costs == db.costs
    assert_bitwise_equal([o.pose for o in a.online], [o.pose for o in b.online])

    x, d = a.state(), a.window_data()
    x_snap, d_snap = snapshot(x), snapshot(copy.deepcopy(d))
    r1 = solve_window(a.problem, x, d, max_iterations=CFG.max_iterations)
    r2 = solve_window(a.problem, x, d, max_iterations=CFG.max_iterations)
    assert_bitwise_equal(r1, r2)
    assert unchanged(x, x_snap) and unchanged(d, d_snap)
