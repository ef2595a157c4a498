"""Many windows in one call: ``vmap`` over a batch axis, optionally sharded over devices.

B independent windows of the same capacity (Monte Carlo noise draws, parameter
sweeps, several robots) are stacked along a new leading axis and solved by one
compiled, vmapped LM loop::

    xs, ds = stack([x_1, ..., x_B]), stack([d_1, ..., d_B])
    res = solve_windows(problem, xs, ds)           # res.x.poses: (B, F, 7), res.cost: (B,)

Each window keeps its own damping, iteration count and status; a window that has
converged is frozen while the others go on (``vmap`` of ``lax.while_loop``), so the
results equal those of solving the windows one by one.

Several devices (GPUs, TPUs, or CPU host devices): put the stacked inputs on a
``jax.sharding.Mesh`` along the batch axis and call the same function; XLA runs each
device's share of the batch where its data lives::

    mesh = jax.sharding.Mesh(np.array(jax.devices()), ("batch",))
    xs, ds = shard_batch((xs, ds), mesh)           # B must be a multiple of the device count
    res = solve_windows(problem, xs, ds, mesh=mesh)

On one machine with a single CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=4``
(set before importing jax) simulates four devices; that is how the tests check that
a sharded solve equals the single-device one.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .problem import WindowData, WindowProblem, WindowState, with_prior_gram
from ..solver import Tolerances
from ..solver import lm as _lm
from ..solver import xla_options as _xla_options
from ..solver.damping import get as _strategy
from .estimator import window_tolerances
from ..factors.state_layout import POSE_P
from .window_check import check_window


def stack(trees):
    """Stack a list of pytrees of identical structure and shapes along a new axis 0."""
    return jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a]), *trees)


def unstack(tree, i):
    """Element ``i`` of a stacked pytree."""
    return jax.tree_util.tree_map(lambda a: a[i], tree)


def batch_size(tree) -> int:
    sizes = {np.shape(a)[0] for a in jax.tree_util.tree_leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(f"batch: every leaf needs the same leading (batch) size, got sizes {sorted(sizes)}")
    return sizes.pop()


CHUNK = 4  # windows per vmapped group on CPU (measured best of 4 / 8 / 16 / all at B = 64)


def _vmapped(problem, max_iterations, tol, chunk=None):
    """``(xs, ds) -> Result`` for a stacked batch: one window alone (B = 1), one vmapped
    loop (B <= chunk or chunk None), or ``lax.map`` over groups of ``chunk`` vmapped
    windows (the last group padded with copies of the last window).  Small groups keep
    each vmapped op's working set in cache; a vmapped loop over all of a large batch
    streams B-times larger intermediates through memory at every op and is slower per
    window than a lone solve."""

    def one(x, d):
        return _lm.solve(problem, x, with_prior_gram(d), tol, strategy=_strategy("nielsen"),
                         max_iterations=max_iterations)

    def run(xs, ds):
        B = batch_size((xs, ds))
        if B == 1:
            return jax.tree_util.tree_map(lambda a: a[None], one(unstack(xs, 0), unstack(ds, 0)))
        if chunk is None or B <= chunk:
            return jax.vmap(one)(xs, ds)
        n = -(-B // chunk)

        def group(a):
            a = jnp.concatenate([a, jnp.repeat(a[-1:], n * chunk - B, axis=0)]) if n * chunk > B else a
            return a.reshape((n, chunk) + a.shape[1:])

        out = jax.lax.map(lambda t: jax.vmap(one)(*t), jax.tree_util.tree_map(group, (xs, ds)))
        return jax.tree_util.tree_map(lambda a: a.reshape((n * chunk,) + a.shape[2:])[:B], out)

    return run


def _default_chunk():
    return CHUNK if jax.default_backend() == "cpu" else None


@partial(_xla_options.fast_compile_jit, static_argnames=("problem", "max_iterations", "chunk"))
def _solve_batch(problem: WindowProblem, xs: WindowState, ds: WindowData, max_iterations: int, tol: Tolerances,
                 chunk: int | None = None):
    return _vmapped(problem, max_iterations, tol, chunk)(xs, ds)


@partial(_xla_options.fast_compile_jit,
         static_argnames=("problem", "max_iterations", "mesh", "axis", "per_device", "chunk"))
def _solve_sharded(problem, xs, ds, max_iterations, tol, mesh, axis, per_device, chunk=None):
    # shard_map: every device runs its own loops over its share of the batch, with no
    # cross-device traffic (a plain jit of the vmapped loop would all-reduce the "any
    # window still running" test at every iteration).
    from jax.sharding import PartitionSpec as P

    def local(x, d, t):
        if per_device == "vmap":
            return _vmapped(problem, max_iterations, t, chunk)(x, d)
        return jax.lax.map(lambda xd: _lm.solve(problem, xd[0], with_prior_gram(xd[1]), t,
                                                strategy=_strategy("nielsen"), max_iterations=max_iterations), (x, d))

    f = jax.shard_map(local, mesh=mesh, in_specs=(P(axis), P(axis), P()), out_specs=P(axis), check_vma=False)
    return f(xs, ds, tol)


def solve_windows(problem: WindowProblem, xs: WindowState, ds: WindowData, max_iterations: int = 10,
                  tol: Tolerances | None = None, *, check: bool = True, mesh=None, axis: str = "batch",
                  per_device: str = "map", chunk: int | None | str = "auto"):
    """Solve B stacked windows (leading axis of every leaf) in one compiled call.

    Same loop and options as :func:`jaxvio.vio.estimator.solve_window`; returns a
    :class:`jaxvio.solver.Result` whose leaves carry the batch axis.  ``check``
    validates every window (:func:`jaxvio.vio.window_check.check_window`) first.  Compiled once
    per (problem, capacity, B, max_iterations): new data of the same shapes reuses it.

    ``mesh``: a ``jax.sharding.Mesh`` with axis ``axis``; the batch is split over its
    devices (B must be a multiple of their number) and each device solves its share
    independently.  Inputs already placed with :func:`shard_batch` stay where they are.
    ``per_device``: ``"map"`` (default) solves a device's windows one after the other
    (``lax.map``); ``"vmap"`` batches them (in groups of ``chunk``), which is what a GPU
    wants.  ``chunk``: windows per vmapped group; ``"auto"`` is :data:`CHUNK` on CPU and
    the whole batch elsewhere, ``None`` the whole batch.

    (Before :mod:`jaxvio.solver.batching`, a vmapped loop hung on CPU: jaxlib 0.10.2
    fans a batched LAPACK call out to XLA's intra-op pool and blocks a pool thread
    on it, so two such calls at once, e.g. the always-run Cholesky retry beside the
    first solve's trsm, or one per forced host device, deadlocked.)
    """
    B = batch_size((xs, ds))
    if check:
        hx, hd = jax.tree_util.tree_map(np.asarray, (xs, ds))  # host copies (inputs may be sharded)
        for i in range(B):
            try:
                check_window(unstack(hx, i), unstack(hd, i))
            except ValueError as e:
                raise ValueError(f"batch element {i}: {e}") from None
    tol = window_tolerances() if tol is None else tol
    chunk = _default_chunk() if chunk == "auto" else chunk
    if mesh is None:
        return _solve_batch(problem, xs, ds, max_iterations, tol, chunk)
    if B % mesh.shape[axis]:
        raise ValueError(f"solve_windows: batch size {B} is not a multiple of the {mesh.shape[axis]} devices "
                         f"on mesh axis {axis!r}")
    if per_device not in ("map", "vmap"):
        raise ValueError(f"solve_windows: per_device must be 'map' or 'vmap', got {per_device!r}")
    return _solve_sharded(problem, xs, ds, max_iterations, tol, mesh, axis, per_device, chunk)


def compilation_counts() -> dict[str, int]:
    """Programs compiled so far by :func:`solve_windows`: one per (problem, capacity, B,
    ``max_iterations``, chunk) on one device (``solve_windows``) and per such set and mesh
    when sharded (``solve_windows_sharded``).  A batch of new data of the same shapes
    reuses a program; a growing count is a recompilation."""
    return dict(solve_windows=_solve_batch._cache_size(), solve_windows_sharded=_solve_sharded._cache_size())


def shard_batch(tree, mesh, axis: str = "batch"):
    """Place every leaf of ``tree`` on ``mesh``, split along its leading (batch) axis."""
    from jax.sharding import NamedSharding, PartitionSpec

    n = mesh.shape[axis]
    B = batch_size(tree)
    if B % n:
        raise ValueError(f"shard_batch: batch size {B} is not a multiple of the {n} devices on mesh axis {axis!r}")
    return jax.tree_util.tree_map(
        lambda a: jax.device_put(a, NamedSharding(mesh, PartitionSpec(axis, *([None] * (np.ndim(a) - 1))))), tree)


def perturbed_copies(x: WindowState, d: WindowData, B: int, *, pixel_sigma: float = 1.0 / 460.0,
                     pose_sigma: float = 0.01, seed: int = 0):
    """``B`` variants of one window for Monte Carlo studies and benchmarks: fresh pixel
    noise (``pixel_sigma`` on the normalized plane) on every used observation and a
    perturbed initial position of every live frame (``pose_sigma`` [m]).  Same
    capacity, different data.  Returns stacked ``(xs, ds)``."""
    rng = np.random.default_rng(seed)
    obs, uv_host = np.asarray(d.obs_uv), np.asarray(d.uv_host)
    used = np.asarray(d.obs_mask)[:, None]
    live = np.asarray(d.frame_mask)[:, None]
    xs, ds = [], []
    for _ in range(B):
        uv = obs + np.where(used, rng.normal(scale=pixel_sigma, size=obs.shape), 0.0)
        uvh = uv_host + rng.normal(scale=pixel_sigma, size=uv_host.shape)
        poses = np.array(x.poses)
        poses[:, POSE_P] += np.where(live, rng.normal(scale=pose_sigma, size=(poses.shape[0], 3)), 0.0)
        xs.append(WindowState(poses, np.asarray(x.speed_bias), np.asarray(x.inv_depth)))
        ds.append(dataclasses.replace(d, obs_uv=uv, uv_host=uvh))
    return stack(xs), stack(ds)
