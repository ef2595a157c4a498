"""Batched (vmapped) window solves and their sharding over devices."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxvio.vio import batch
from jaxvio import sim
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig, solve_window

ROOT = Path(__file__).resolve().parent.parent
CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)


def window(seed=3, frames=10):
    seq = sim.simulate(duration=1.0, n_random_landmarks=20, seed=seed)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity, keep_inputs=True)
    est.initialize(seq.t_cam[0], np.asarray(seq.body_poses)[0], seq.speed_bias(0))
    for j in range(1, frames):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
    return est.problem, *est.last_solve_input  # the last frame's window, as it was solved


@pytest.fixture(scope="module")
def batch_of_windows():
    prob, x, d = window()
    xs, ds = batch.perturbed_copies(x, d, 4, seed=1)
    return prob, xs, ds


def test_batched_solve_equals_one_by_one(batch_of_windows):
    prob, xs, ds = batch_of_windows
    res = batch.solve_windows(prob, xs, ds, max_iterations=8)
    costs = np.asarray(res.cost)
    assert costs.shape == (4,) and np.all(np.isfinite(costs)) and np.ptp(costs) > 0  # different data
    for i in range(4):
        one = solve_window(prob, batch.unstack(xs, i), batch.unstack(ds, i), max_iterations=8)
        assert int(one.iterations) == int(res.iterations[i]) and int(one.status) == int(res.status[i])
        for a, b in zip(jax.tree_util.tree_leaves(one.x), jax.tree_util.tree_leaves(batch.unstack(res.x, i))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("chunk", [None, 3])
def test_batched_solve_in_groups_equals_one_call(batch_of_windows, chunk):
    prob, xs, ds = batch_of_windows  # B = 4: one vmapped group, or groups of 3 (the last one padded)
    ref = batch.solve_windows(prob, xs, ds, max_iterations=8, chunk=4)
    res = batch.solve_windows(prob, xs, ds, max_iterations=8, chunk=chunk)
    np.testing.assert_array_equal(np.asarray(ref.iterations), np.asarray(res.iterations))
    for a, b in zip(jax.tree_util.tree_leaves(ref.x), jax.tree_util.tree_leaves(res.x)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12)


def test_no_recompilation_when_only_the_data_changes(batch_of_windows):
    prob, xs, ds = batch_of_windows
    batch.solve_windows(prob, xs, ds, max_iterations=8)
    n = batch.compilation_counts()["solve_windows"]
    xs2, ds2 = batch.perturbed_copies(batch.unstack(xs, 0), batch.unstack(ds, 0), 4, seed=7)
    batch.solve_windows(prob, xs2, ds2, max_iterations=8)
    assert batch.compilation_counts()["solve_windows"] == n


def test_bad_batch_element_is_named(batch_of_windows):
    prob, xs, ds = batch_of_windows
    lam = np.array(xs.inv_depth)
    m = int(np.flatnonzero(np.asarray(ds.lm_mask)[2])[0])
    lam[2, m] = -1.0
    import dataclasses

    with pytest.raises(ValueError, match="batch element 2: .*positive inverse depth"):
        batch.solve_windows(prob, dataclasses.replace(xs, inv_depth=lam), ds)
    with pytest.raises(ValueError, match="same leading"):
        batch.solve_windows(prob, batch.unstack(xs, 0), ds)


SHARDED = textwrap.dedent("""
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import numpy as np, jax
    sys.path.insert(0, {tests!r})
    from test_batch import window
    from jaxvio.vio import batch
    assert jax.device_count() == 4, jax.devices()
    prob, x, d = window()
    xs, ds = batch.perturbed_copies(x, d, 8, seed=1)
    ref = batch.solve_windows(prob, xs, ds, max_iterations=8)           # one device
    mesh = jax.sharding.Mesh(np.array(jax.devices()), ("batch",))
    sx, sd = batch.shard_batch((xs, ds), mesh)
    assert len(sx.poses.sharding.device_set) == 4
    for per_device in ("map", "vmap"):  # vmap: 2 windows per device (hung before solver.batching)
        out = batch.solve_windows(prob, sx, sd, max_iterations=8, mesh=mesh, per_device=per_device)
        assert len(out.x.poses.sharding.device_set) == 4, out.x.poses.sharding
        for a, b in zip(jax.tree_util.tree_leaves(ref.x), jax.tree_util.tree_leaves(out.x)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(ref.iterations), np.asarray(out.iterations))
    print("sharded == single-device")
""")


def test_sharded_over_four_host_devices_equals_single_device():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-c", SHARDED.format(tests=str(ROOT / "tests"))], capture_output=True,
                       text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "sharded == single-device" in r.stdout
