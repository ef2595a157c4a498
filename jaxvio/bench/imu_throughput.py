"""Part (b) of ``jaxvio bench imu``: preintegration throughput, jaxvio against GTSAM's
Python loop in the same run (GTSAM's rows are left out when it is not installed)."""

from __future__ import annotations

import math
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxvio import imu, sim

from .common import load_average, timed

G = 9.81

#: a 1-min load average below this counts as idle for this benchmark
IDLE_LOAD_IMU = 0.5


def _median_time(fn, repeats):
    """Median wall time [s] of ``fn()`` over ``repeats`` calls, no warm-up (``fn`` blocks)."""
    return timed(fn, repeats, warm=False, block=False)


def _segments(seq, n_seg, n_samples):
    """``n_seg`` windows of ``n_samples`` consecutive samples of the noisy lap (t from 0)."""
    n_imu = seq.t_imu.shape[0]
    starts = (np.arange(n_seg) * 37) % (n_imu - n_samples)
    idx = starts[:, None] + np.arange(n_samples)[None, :]
    t = seq.t_imu[idx] - seq.t_imu[starts][:, None]
    return t, seq.acc[idx], seq.gyro[idx]



def batch_table(noise, n_seg, n_samples, repeats, out, gp=None):
    """Headline: ``n_seg`` segments of ``n_samples`` samples, jaxvio batched vs GTSAM (the
    module :mod:`jaxvio.bench.gtsam_peer` ``gp``; jaxvio alone when ``None``), same run."""
    seq = sim.simulate("standard", duration=20.0, imu_rate=200.0, imu_noise=True, seed=1)
    t, acc, gyr = _segments(seq, n_seg, n_samples)
    steps = n_seg * (n_samples - 1)
    zeros3 = np.zeros(3)

    def jaxvio_batch():
        p = imu.preintegrate_batch(t, acc, gyr, zeros3, zeros3, noise)
        return jax.block_until_ready((p.alpha, p.beta, p.q, p.jacobian, p.covariance))

    gtsam_loop = None if gp is None else gp.segments_loop(gp.combined_params(noise, G), np.diff(t, axis=1), acc, gyr)
    load_before = load_average(IDLE_LOAD_IMU)
    t0 = time.perf_counter()
    jaxvio_batch()
    first = time.perf_counter() - t0
    if gtsam_loop is not None:
        gtsam_loop()  # warm-up
    tj, tg = [], []
    for _ in range(repeats):  # alternate, so that both see the same machine state
        t0 = time.perf_counter()
        jaxvio_batch()
        tj.append(time.perf_counter() - t0)
        if gtsam_loop is not None:
            t0 = time.perf_counter()
            gtsam_loop()
            tg.append(time.perf_counter() - t0)
    load_after = load_average(IDLE_LOAD_IMU)
    wj = float(np.median(tj))
    wg = float(np.median(tg)) if tg else math.nan

    # agreement with the per-segment function, on a few segments
    p = imu.preintegrate_batch(t, acc, gyr, zeros3, zeros3, noise)
    dev = 0.0
    for s in (0, n_seg // 2, n_seg - 1):
        one = imu.preintegrate(t[s], acc[s], gyr[s], zeros3, zeros3, noise)
        dev = max(dev, float(np.max(np.abs(p.covariance[s] - one.covariance)) / np.max(np.abs(one.covariance))))

    one_b, five_b, cores, idle_b = load_before.one, load_before.five, load_before.cpus, load_before.idle
    one_a, idle_a = load_after.one, load_after.idle
    out.append("## (b) Throughput\n")
    out.append(f"### {n_seg} segments × {n_samples} samples, with covariance (same run)\n")
    out.append(
        f"Device: {jax.devices()[0].platform} ({jax.device_count()} device(s)), "
        f"{platform.processor() or platform.machine()}, {cores} CPU cores; "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}. "
        f"Load average (1 min) {one_b:.2f} before and {one_a:.2f} after the timed runs "
        f"(5 min: {five_b:.2f}): the machine was "
        f"{'idle' if (idle_b and idle_a) else 'NOT idle (another process was running; timings are inflated)'}. "
        f"Medians of {repeats} warm runs{', alternating jaxvio and GTSAM' if gp is not None else ''}. "
        f"samples / s counts integration steps, {n_samples - 1} per segment for both libraries.\n"
    )
    out.append("| implementation | compile [s] | time per call [ms] | samples / s | vs GTSAM |")
    out.append("|---|---|---|---|---|")
    vs = "-" if gp is None else f"{wg / wj:.2f}×"
    out.append(f"| jaxvio `preintegrate_batch` (input checks + jitted core; deltas, 15×15 J, 15×15 Σ) | "
               f"{first - wj:.2f} | {1e3 * wj:.2f} | {steps / wj:.3g} | {vs} |")
    if gp is not None:
        out.append(f"| GTSAM `PreintegratedCombinedMeasurements.integrateMeasurement`, Python loop | - | "
                   f"{1e3 * wg:.2f} | {steps / wg:.3g} | 1.00× |")
    out.append("")
    out.append(
        f"jaxvio `preintegrate_batch` equals `preintegrate` per segment (max relative difference of Σ on three "
        f"segments: {dev:.1e}). GTSAM integrates with the start sample of each interval (Euler), jaxvio with the "
        f"midpoint rule; GTSAM's time includes pybind11's per-call overhead (its C++ core alone is faster).\n"
    )
    return dict(jaxvio=wj, gtsam=wg, compile=first - wj, steps=steps, load=(one_b, one_a), idle=idle_b and idle_a,
                dev=dev)


def throughput(noise, batches, repeats, out, gp=None):
    """200-interval segments: one segment (jaxvio jitted, deltas only, eager; GTSAM's loops)
    and ``batches`` segments at once (``preintegrate_batch``; GTSAM's loop over them).
    GTSAM's rows come from the module :mod:`jaxvio.bench.gtsam_peer` ``gp`` (none when
    ``None``).  Appends the table to ``out``; returns its rows."""
    seq = sim.simulate("standard", duration=20.0, imu_rate=200.0, imu_noise=True, seed=1)
    n_int = 200  # intervals per segment (201 samples)
    zeros3 = jnp.zeros(3)

    def one(t, a, g):
        p = imu.preintegrate(t, a, g, zeros3, zeros3, noise, keep_samples=False, max_gap=math.inf)
        return p.alpha, p.beta, p.q, p.jacobian, p.covariance

    def deltas_only(t, a, g):
        return imu.integrate(t, a, g, zeros3, zeros3)

    f_one = jax.jit(one)
    f_deltas = jax.jit(deltas_only)

    tb_all, ab_all, gb_all = _segments(seq, max(batches), n_int + 1)
    t1, a1, g1 = (jnp.asarray(x[0]) for x in (tb_all, ab_all, gb_all))
    out.append(f"### Segments of {n_int} intervals ({n_int + 1} samples, 1 s at 200 Hz)\n")
    out.append(f"Medians of {repeats} warm runs; compile time = first call minus a warm call.\n")
    rows = []

    def timed_jax(fn, *args):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        first = time.perf_counter() - t0
        warm = _median_time(lambda: jax.block_until_ready(fn(*args)), repeats)
        return first - warm, warm

    c, w = timed_jax(f_one, t1, a1, g1)
    rows.append(("jaxvio `preintegrate` (jit; deltas + J + Σ)", 1, c, w))
    c, w = timed_jax(f_deltas, t1, a1, g1)
    rows.append(("jaxvio `integrate` (jit; deltas only)", 1, c, w))
    # the public function called eagerly, with its Python-side input checks
    eager = lambda: jax.block_until_ready(  # noqa: E731
        imu.preintegrate(t1, a1, g1, zeros3, zeros3, noise, keep_samples=False).covariance
    )
    eager()
    rows.append(("jaxvio `preintegrate` called eagerly (input checks + jitted core)", 1, math.nan,
                 _median_time(eager, repeats)))

    dts_all = np.diff(tb_all, axis=1)
    if gp is not None:
        tn, an, gn = (np.asarray(x) for x in (t1, a1, g1))
        pim_params = gp.preintegration_params(noise, G)
        rows.append(("GTSAM `integrateMeasurement` Python loop (`PreintegratedImuMeasurements`, 9×9 Σ)", 1,
                     math.nan, _median_time(lambda: gp.integrate(pim_params, tn, an, gn), repeats)))
        params = gp.combined_params(noise, G)
        rows.append(("GTSAM `PreintegratedCombinedMeasurements` Python loop (15×15 Σ)", 1, math.nan,
                     _median_time(gp.segments_loop(params, dts_all[:1], ab_all[:1], gb_all[:1]), repeats)))

    for n in batches:
        tb, ab, gb = tb_all[:n], ab_all[:n], gb_all[:n]

        def batch(tb=tb, ab=ab, gb=gb):
            p = imu.preintegrate_batch(tb, ab, gb, np.zeros(3), np.zeros(3), noise)
            return jax.block_until_ready((p.alpha, p.beta, p.q, p.jacobian, p.covariance))

        t0 = time.perf_counter()
        batch()
        first = time.perf_counter() - t0
        warm = _median_time(batch, repeats)
        rows.append(("jaxvio `preintegrate_batch`", n, first - warm, warm))
    for n in batches if gp is not None else ():
        reps = repeats if n <= 256 else max(1, min(3, repeats))
        loop = gp.segments_loop(params, dts_all[:n], ab_all[:n], gb_all[:n])
        rows.append(("GTSAM Python loop over segments", n, math.nan, _median_time(loop, reps)))

    out.append("| implementation | segments | compile [s] | time per call [ms] | samples / s |")
    out.append("|---|---|---|---|---|")
    for name, n, c, w in rows:
        comp = "-" if math.isnan(c) else f"{c:.2f}"
        out.append(f"| {name} | {n} | {comp} | {1e3 * w:.3f} | {n * n_int / w:.3g} |")
    out.append("")
    out.append(
        "samples / s counts integration steps (intervals). GTSAM's per-call cost includes pybind11 "
        "overhead of each `integrateMeasurement` call; its C++ core is faster than the loop suggests.\n"
    )
    return rows


