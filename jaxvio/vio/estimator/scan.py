"""A whole run of the compiled step (:mod:`jaxvio.vio.estimator.step`): the frames checked and
stacked at the Python boundary (:func:`stack_frames`), then ``lax.scan`` over them in
chunks (:func:`run`), or a batch of runs of the same shape in one compiled call per chunk
(:func:`run_batch`, e.g. Monte Carlo over noise seeds).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ...solver import xla_options as _xla_options
from . import health as _health
from . import inputs as _inputs
from . import step as _step
from .spec import Params, StepSpec


def round_capacity(n: int, to: int = 16) -> int:
    """``n`` rounded up to a multiple of ``to`` (at least ``to``): the default capacity of
    :func:`stack_frames`, so that runs of similar frames share one compiled program."""
    return max(to, -(-int(n) // to) * to)


def stack_frames(t_prev: float, frames, *, imu_samples: int | None = None,
                 observations: int | None = None) -> _step.Frame:
    """The frames ``[(t, (t_imu, acc, gyr), landmark_ids, uv), ...]`` (the arguments of
    :meth:`SlidingWindowEstimator.add_frame`, in order, after a first frame at ``t_prev``)
    as one :class:`~jaxvio.vio.estimator.step.Frame` with a leading frame axis.  Each frame is
    checked as ``add_frame`` checks it (``ValueError`` names the frame and what is wrong).
    ``imu_samples`` and ``observations``: the capacity per frame, by default the largest
    frame's rounded up to a multiple of 16."""
    checked = []
    for i, (t, imu, ids, uv) in enumerate(frames):
        try:
            checked.append(_inputs.frame_input(t, imu, ids, uv, t_prev))
        except ValueError as e:
            raise ValueError(f"frame {i}: {e}") from None
        t_prev = checked[-1][0]
    if not checked:
        raise ValueError("stack_frames: no frames")
    S = round_capacity(max(c[1][0].shape[0] for c in checked)) if imu_samples is None else imu_samples
    P = round_capacity(max(c[2].shape[0] for c in checked)) if observations is None else observations
    return pack(checked, S, P)


def pack(checked, S: int, P: int) -> _step.Frame:
    """Checked frames (:func:`jaxvio.vio.estimator.inputs.frame_input`'s results) as one
    :class:`~jaxvio.vio.estimator.step.Frame` with a leading frame axis, ``S`` IMU samples
    and ``P`` observations per frame (``ValueError`` when one does not fit)."""
    N = len(checked)
    out = dict(t=np.zeros(N), imu_t=np.zeros((N, S)), imu_acc=np.zeros((N, S, 3)), imu_gyr=np.zeros((N, S, 3)),
               imu_count=np.zeros(N, np.int32), ids=np.full((N, P), -1, np.int64), uv=np.zeros((N, P, 2)),
               valid=np.zeros((N, P), bool), real=np.ones(N, bool))
    for i, (t, (ti, acc, gyr), ids, uv) in enumerate(checked):
        if ti.shape[0] > S or ids.shape[0] > P:
            raise ValueError(f"frame {i}: {ti.shape[0]} IMU samples and {ids.shape[0]} observations do not fit the "
                             f"capacity imu_samples={S}, observations={P}; pass larger ones")
        out["t"][i], out["imu_count"][i] = t, ti.shape[0]
        out["imu_t"][i, : ti.shape[0]], out["imu_acc"][i, : ti.shape[0]], out["imu_gyr"][i, : ti.shape[0]] = ti, acc, gyr
        out["ids"][i, : ids.shape[0]], out["uv"][i, : ids.shape[0]], out["valid"][i, : ids.shape[0]] = ids, uv, True
    return _step.Frame(**out)


def _guarded(spec, params, s, fr):
    """:func:`~jaxvio.vio.estimator.step.step` for a real frame; a padding frame leaves ``s`` as it is (and costs
    nothing, except under ``vmap``, where ``cond`` evaluates both branches)."""
    shapes = jax.eval_shape(partial(_step.step, spec), params, s, fr)[1]
    skip = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
    return jax.lax.cond(fr.real, lambda: _step.step(spec, params, s, fr), lambda: (s, skip))


@partial(_xla_options.fast_compile_jit, static_argnames=("spec",))  # the window kernels' compiler options
def run_chunk(spec: StepSpec, params: Params, s: _step.StepState, frames: _step.Frame):
    """``lax.scan`` of :func:`~jaxvio.vio.estimator.step.step` over ``frames`` (a
    :class:`~jaxvio.vio.estimator.step.Frame` with a leading frame axis); returns the state after them and the stacked outputs."""
    return jax.lax.scan(partial(_guarded, spec, params), s, frames)


@partial(_xla_options.fast_compile_jit, static_argnames=("spec",))
def run_chunk_batch(spec: StepSpec, params: Params, s: _step.StepState, frames: _step.Frame):
    """:func:`run_chunk` over a batch of runs (a leading batch axis on ``params``, ``s`` and
    ``frames``) in one compiled call: ``lax.map``, one run after the other, each taking
    only its own branches.  (``vmap``, the runs in lockstep, evaluates every branch of the
    step for every run, both slides included: 0.56× the throughput of one run at a time
    for 16 seeds on this project's 2-core CPU, and with later versions of the step it
    stalled there; so it is not offered.)"""
    return jax.lax.map(lambda a: run_chunk(spec, *a), (params, s, frames))


def start(spec: StepSpec, noise, T_bc, gravity, t0, pose0, speed_bias0):
    """``(params, state)`` of a run from a known first state, checked as the estimator checks
    its sensors and :meth:`SlidingWindowEstimator.initialize` its start (``gravity=None``:
    :data:`jaxvio.imu.G_W`)."""
    noise, T_bc, gravity = _inputs.sensors(noise, T_bc, gravity)
    t0, pose0, sb0 = _inputs.initial_state(t0, pose0, speed_bias0)
    return _step.initial(spec, noise, T_bc, gravity, t0, pose0, sb0)


def _check_run(spec: StepSpec, frames: _step.Frame, chunk: int) -> None:
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be a positive integer, got {chunk!r}")
    S_in = frames.imu_t.shape[-1]
    if S_in > spec.interval_samples:
        raise ValueError(f"frames hold up to {S_in} IMU samples per frame, more than one interval's buffer "
                         f"(StepSpec.interval_samples = {spec.interval_samples}); create the spec with a larger one")


def _chunks(frames: _step.Frame, chunk: int, axis: int):
    """``frames`` cut into chunks of ``chunk`` frames along ``axis``, the last padded with
    copies of the last frame marked not ``real``."""
    N = frames.t.shape[axis]
    pad = -N % chunk

    def padded(a, name):
        if pad == 0:
            return a
        last = np.take(a, [-1] * pad, axis=axis)
        if name == "real":
            last = np.zeros_like(last)
        return np.concatenate([a, last], axis=axis)

    full = {k: padded(np.asarray(getattr(frames, k)), k) for k in frames.__dataclass_fields__}
    for s in range(0, N + pad, chunk):
        yield _step.Frame(**{k: np.take(v, np.arange(s, s + chunk), axis=axis) for k, v in full.items()})


def _collect(outs, N: int, axis: int):
    cat = jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a], axis=axis), *outs)
    return jax.tree_util.tree_map(lambda a: np.take(a, np.arange(N), axis=axis), cat)


def _run_chunks(kernel, spec, params, state, frames: _step.Frame, chunk: int, axis: int, progress):
    """``kernel(spec, params, state, chunk of frames)`` over the chunks of ``frames`` (the
    frame axis ``axis``), the state carried; the outputs gathered, padding trimmed."""
    _check_run(spec, frames, chunk)
    N, outs = int(frames.t.shape[axis]), []
    for i, fr in enumerate(_chunks(frames, chunk, axis)):
        state, out = kernel(spec, params, state, fr)
        outs.append(jax.device_get(out))
        if progress is not None:
            progress(min((i + 1) * chunk, N), N)
    return state, _collect(outs, N, axis)


def run(spec: StepSpec, params, state, frames: _step.Frame, *, chunk: int = 50, progress=None):
    """Run the compiled step over ``frames`` (from :func:`stack_frames`), ``chunk`` frames
    per compiled ``lax.scan`` call (one compilation for the run); ``progress(done, total)``
    is called after each chunk.  Returns the final state and the per-frame outputs of
    :func:`~jaxvio.vio.estimator.step.step` as numpy arrays, one row per frame."""
    return _run_chunks(run_chunk, spec, params, state, frames, chunk, 0, progress)


def run_batch(spec: StepSpec, params, states, frames: _step.Frame, *, chunk: int = 50, progress=None):
    """:func:`run` of B runs in one compiled call per chunk
    (:func:`run_chunk_batch`): ``params``, ``states`` and ``frames``
    carry a leading batch axis (stack single runs' with :func:`stack_runs`); the outputs
    have shape ``(B, N, ...)``."""
    return _run_chunks(run_chunk_batch, spec, params, states, frames, chunk, 1, progress)


def health_summary(state, out) -> dict:
    """The health of a :func:`run` (:func:`jaxvio.vio.estimator.health.summarize`) from its
    final ``state`` and per-frame outputs ``out``: the same dict as
    ``SlidingWindowEstimator.solve_summary()["health"]``."""
    return _health.summarize(out["health"], out["t"], float(state.health.t0))


def stack_runs(trees):
    """Stack the ``params``, states or frames of several runs of the same shape along a new
    leading batch axis, for :func:`run_batch`."""
    return jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(x) for x in a]), *trees)
