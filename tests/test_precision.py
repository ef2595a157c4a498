"""The float32 policy (docs/validation.md): float32 inputs are widened to float64 at the boundary.

So a float32 input gives, bit for bit, the result of its float64 copy, and differs from
the result for the unrounded float64 data only by what the float32 rounding of the
data causes; the bounds asserted here are the documented ones (measured values in the
comments).  With JAX's 64-bit mode switched off the estimation entry points refuse to
run instead of computing in float32.
"""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (x64)
from jaxvio import imu, sim
from jaxvio.lie import so3
from jaxvio.solver import least_squares
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig

F32, F64 = np.float32, np.float64
CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)  # tests/test_window.py's capacity


def widened(a):
    """The float64 copy of ``a`` rounded to float32: what the boundary computes with."""
    return np.asarray(a, F32).astype(F64)


def leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(u), np.asarray(v)) for u, v in zip(la, lb))


def curve_residual(p, x, y):
    return jnp.exp(p[0] * x * x + p[1] * x + p[2]) - y


@pytest.fixture(scope="module")
def curve_data():
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 1.0, 100)
    return x, np.exp(0.3 * x * x - 0.6 * x + 0.2) + 0.01 * rng.normal(size=100)


def test_least_squares_float32_is_widened_and_moves_only_by_the_data_rounding(curve_data):
    x, y = curve_data
    r64 = least_squares(curve_residual, np.zeros(3), args=(x, y))
    r32 = least_squares(curve_residual, np.zeros(3, F32), args=(x.astype(F32), y.astype(F32)))
    rw = least_squares(curve_residual, np.zeros(3), args=(widened(x), widened(y)))
    assert r32.x.dtype == F64 and r32.status == rw.status
    assert np.array_equal(r32.x, rw.x) and float(r32.cost) == float(rw.cost)  # widening is all that happens
    # first-order prediction of the minimizer's shift from the rounded data, δp = −J⁺ δr
    J = np.asarray(jax.jacfwd(curve_residual)(r64.x, x, y))
    dr = np.asarray(curve_residual(r64.x, widened(x), widened(y)) - curve_residual(r64.x, x, y))
    dp_pred = -np.linalg.lstsq(J, dr, rcond=None)[0]
    dp = np.asarray(r32.x - r64.x)
    assert np.linalg.norm(dp - dp_pred) <= 0.1 * np.linalg.norm(dp_pred)  # measured 0.016
    assert np.abs(dp).max() <= 1e-6 * np.abs(np.asarray(r64.x)).max()  # measured 1.1e-7


def imu_segment():
    t = np.linspace(0.0, 0.5, 101)
    b_a, b_g = np.array([0.05, -0.03, 0.02]), np.array([0.01, 0.0, -0.01])
    acc = np.stack([0.5 * np.sin(3 * t), 0.3 * np.cos(2 * t), 9.81 + 0.2 * np.sin(5 * t)], axis=1) + b_a
    gyr = np.stack([0.5 * np.sin(2 * t), -0.3 * np.cos(t), 0.8 + 0.4 * t], axis=1) + b_g
    return t, acc, gyr, b_a, b_g


def test_preintegrate_float32_is_widened_and_accurate():
    data = imu_segment()
    noise = imu.ImuNoise.euroc()
    p64 = imu.preintegrate(*data, noise)
    p32 = imu.preintegrate(*(a.astype(F32) for a in data), noise)
    pw = imu.preintegrate(*(widened(a) for a in data), noise)
    assert p32.alpha.dtype == F64 and p32.covariance.dtype == F64
    assert leaves_equal(p32, pw)

    def rel(a, b):
        return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())

    assert rel(p32.alpha, p64.alpha) <= 1e-7  # measured 3.2e-9
    assert rel(p32.beta, p64.beta) <= 1e-7  # 1.7e-9
    assert float(np.linalg.norm(so3.minus(p32.q, p64.q))) <= 1e-8  # 3.3e-10 rad
    assert rel(p32.jacobian, p64.jacobian) <= 1e-7  # 1.7e-9
    assert rel(p32.covariance, p64.covariance) <= 1e-7  # 1.1e-9


def test_float32_absolute_timestamps_are_refused_not_integrated():
    # float32 resolves 128 s at 1.4e9 s: the rounded stamps collide, and preintegration says so
    t, acc, gyr, b_a, b_g = imu_segment()
    with pytest.raises(ValueError, match="t has duplicate timestamps"):
        imu.preintegrate((t + 1.4e9).astype(F32), acc, gyr, b_a, b_g, imu.ImuNoise.euroc())


@pytest.fixture(scope="module")
def seq():
    return sim.simulate(duration=1.2, n_random_landmarks=20, seed=3)


def run_estimator(seq, cast, n_frames=6):
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(cast(seq.t_cam[0]), cast(gt[0]), cast(seq.speed_bias(0)))
    for j in range(1, n_frames):
        seg = seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j])
        ids, uv = seq.frame(j)
        est.add_frame(cast(seq.t_cam[j]), tuple(cast(a) for a in seg), ids, cast(uv))
    poses = np.array([o.pose for o in est.online])
    sbs = np.array([o.speed_bias for o in est.online])
    return poses, sbs


@pytest.mark.slow
def test_estimator_float32_inputs_are_widened_and_accurate(seq):
    p64, s64 = run_estimator(seq, lambda a: np.asarray(a, F64))
    p32, s32 = run_estimator(seq, lambda a: np.asarray(a, F32))
    pw, sw = run_estimator(seq, widened)
    assert p32.dtype == F64 and np.array_equal(p32, pw) and np.array_equal(s32, sw)
    assert np.abs(p32[:, :3] - p64[:, :3]).max() <= 1e-6  # m; measured 6.7e-8 (estimation error 1.5e-3)
    assert np.abs(s32[:, :3] - s64[:, :3]).max() <= 2e-6  # m/s; measured 1.8e-7


X64_OFF_SCRIPT = textwrap.dedent(
    """
    import jax, numpy as np, jaxvio
    from jaxvio import imu, sim
    from jaxvio.evaluation.jacobians import check_jacobian
    from jaxvio.solver import least_squares
    from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig, solve_window

    t = np.linspace(0.0, 0.1, 21)
    acc, gyr, z = np.tile([0.0, 0.0, 9.81], (21, 1)), np.zeros((21, 3)), np.zeros(3)
    noise = imu.ImuNoise.euroc()
    est = SlidingWindowEstimator(noise, sim.T_BC, WindowConfig(window_size=2, max_landmarks=4))
    est.initialize(0.0, np.array([0, 0, 0, 1.0, 0, 0, 0]), np.zeros(9))
    x, d = est.state(), est.window_data()
    jax.config.update("jax_enable_x64", False)
    calls = {
        "least_squares": lambda: least_squares(lambda p: p - 1.0, np.zeros(3)),
        "preintegrate": lambda: imu.preintegrate(t, acc, gyr, z, z, noise),
        "integrate": lambda: imu.integrate(t, acc, gyr, z, z),
        "check_jacobian": lambda: check_jacobian(lambda v: v, lambda v: np.eye(3), (z,)),
        "solve_window": lambda: solve_window(est.problem, x, d),
        "SlidingWindowEstimator": lambda: SlidingWindowEstimator(noise, sim.T_BC),
        "initialize": lambda: est.initialize(0.0, np.array([0, 0, 0, 1.0, 0, 0, 0]), np.zeros(9)),
        "add_frame": lambda: est.add_frame(0.1, (t, acc, gyr), np.zeros(0, int), np.zeros((0, 2))),
    }
    for name, call in calls.items():
        try:
            out = call()
            print(name, "RAN", jax.tree_util.tree_leaves(out)[0].dtype if out is not None else None)
        except RuntimeError as e:
            print(name, "REFUSED", "jax_enable_x64" in str(e))
    """
)


def test_x64_disabled_entry_points_refuse_to_run():
    out = subprocess.run([sys.executable, "-c", X64_OFF_SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.strip().splitlines())
    expected = ["least_squares", "preintegrate", "integrate", "check_jacobian", "solve_window",
                "SlidingWindowEstimator", "initialize", "add_frame"]
    assert sorted(lines) == sorted(expected)
    for name in expected:
        assert lines[name] == "REFUSED True", (name, lines[name])
