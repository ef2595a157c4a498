"""Benchmark: jaxvio's IMU preintegration against GTSAM, on simulated and real data.

    OPENBLAS_NUM_THREADS=1 jaxvio bench imu [--repeats 7] [--batches 1,16,256,1024]
        [--segments 1024 --samples 20] [--markdown-out PATH]

Run it on an otherwise idle machine, with ``OPENBLAS_NUM_THREADS=1`` (and
``OMP_NUM_THREADS=1``) set before Python starts: GTSAM and NumPy then do not start BLAS
worker threads, and both libraries are measured on one core (XLA:CPU runs this
computation on one thread anyway).  The benchmark prints the load average before and after
the timed runs; compare numbers only between runs on an idle machine.

(a) Accuracy against the closed form.  The standard simulated trajectory of
    ``jaxvio.sim`` without noise (``imu_noise=False``, zero biases), 200 Hz: the
    preintegrated deltas ``(α, β, q)`` of one second against the true relative motion
    ``α = R_iᵀ(p_j − p_i − v_i Δt + ½ g Δt²)``, ``β = R_iᵀ(v_j − v_i + g Δt)``,
    ``q = q_iᵀ ⊗ q_j``, for the segment [0, 1] s and over all 20 one-second segments of
    the lap.  jaxvio integrates with the midpoint rule (``jaxvio.imu.preintegrate``);
    GTSAM's ``PreintegratedImuMeasurements.integrateMeasurement(acc, gyr, dt)`` holds
    the sample given at the start of each interval (zero-order hold / Euler).  A third
    row feeds GTSAM the interval averages ``½(x_k + x_{k+1})``, to separate the
    integration rule from the library.
(b) Throughput, everything with covariance.  First the headline table: ``--segments``
    segments of ``--samples`` samples each (default 1024 × 20, i.e. 19 intervals per
    segment) through ``jaxvio.imu.preintegrate_batch`` (deltas, the 15×15 bias Jacobian
    and the 15×15 covariance of every segment; per-sample correlated noise) against
    GTSAM's ``PreintegratedCombinedMeasurements`` (15×15 covariance with the bias random
    walk; the same noise densities) driven from a Python loop, one
    ``integrateMeasurement`` per interval.  The two are timed alternately in the same
    run; medians of ``--repeats`` warm runs; jaxvio's compile time (first call minus a
    warm call) is reported apart.  Then single 200-sample segments (jaxvio under
    ``jit``, its ``integrate`` without covariance, the public function called eagerly;
    GTSAM's loop) and many 200-sample segments (``--batches``) with
    ``preintegrate_batch`` and with the GTSAM loop over the segments.
(c) The real EuRoC χ² of the IMU factor between ground-truth states
    (``jaxvio.evaluation.imu``): the shipped 10 s slice, and the full 40 s V1_02 segment and
    V1_01_easy (RPNG's 20 Hz ground truth) from the project's shared data when
    ``--shared-data`` names the folder holding ``euroc/``.

Without GTSAM installed its rows and columns are left out (a line says so).  Part (b)
is :mod:`jaxvio.bench.imu_throughput`.  Timings are on whatever machine runs the
benchmark (CPU unless JAX finds an accelerator).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .. import imu, sim
from ..evaluation import imu as imu_eval
from ..lie import so3

from .common import gtsam_peer
from .imu_throughput import G, batch_table, throughput


# --------------------------------------------------------------------------------------
# (a) accuracy


def _fmt(v, spec):
    """``v`` formatted with ``spec``, or ``-`` for NaN (a peer that did not run)."""
    return "-" if math.isnan(v) else format(v, spec)


def _rot_angle(q):
    q = np.asarray(q, dtype=np.float64)
    return 2.0 * math.atan2(np.linalg.norm(q[1:]), abs(q[0]))


def _quat_mul(a, b):
    return np.asarray(so3.mul(jnp.asarray(a), jnp.asarray(b)))


def _true_deltas(seq, k0, k1):
    dt = seq.t_imu[k1] - seq.t_imu[k0]
    g = np.array([0.0, 0.0, G])
    qi = seq.q[k0]
    Ri = np.asarray(so3.to_matrix(jnp.asarray(qi)))
    alpha = Ri.T @ (seq.p[k1] - seq.p[k0] - seq.v[k0] * dt + 0.5 * g * dt * dt)
    beta = Ri.T @ (seq.v[k1] - seq.v[k0] + g * dt)
    q = _quat_mul(np.asarray(so3.conj(jnp.asarray(qi))), seq.q[k1])
    return alpha, beta, q


def _errors(alpha, beta, q, ref):
    a0, b0, q0 = ref
    dq = _quat_mul(np.asarray(so3.conj(jnp.asarray(q0))), np.asarray(q))
    return np.linalg.norm(np.asarray(alpha) - a0), np.linalg.norm(np.asarray(beta) - b0), _rot_angle(dq)


def accuracy(noise, out, gp=None):
    """Part (a): the deltas of 1 s segments against the closed form, and the convergence
    order as the IMU rate grows; GTSAM's from the module :mod:`jaxvio.bench.gtsam_peer`
    ``gp`` (``-`` when ``None``).  Appends the tables to ``out``; returns the errors."""
    seq = sim.simulate("standard", duration=20.0, imu_rate=200.0, imu_noise=False)
    params = None if gp is None else gp.preintegration_params(noise, G)
    rate = int(round(seq.imu_rate))
    rows = {"jaxvio midpoint": []}
    if gp is not None:
        rows.update({"GTSAM (Euler, start sample)": [], "GTSAM fed interval averages": []})
    for s in range(20):
        k0, k1 = s * rate, (s + 1) * rate
        t, acc, gyr = seq.t_imu[k0 : k1 + 1], seq.acc[k0 : k1 + 1], seq.gyro[k0 : k1 + 1]
        ref = _true_deltas(seq, k0, k1)
        pre = imu.preintegrate(t, acc, gyr, np.zeros(3), np.zeros(3), noise)
        rows["jaxvio midpoint"].append(_errors(pre.alpha, pre.beta, pre.q, ref))
        if gp is not None:
            rows["GTSAM (Euler, start sample)"].append(_errors(*gp.deltas(gp.integrate(params, t, acc, gyr)), ref))
            rows["GTSAM fed interval averages"].append(
                _errors(*gp.deltas(gp.integrate(params, t, acc, gyr, average=True)), ref)
            )
    out.append("## (a) Accuracy against the closed form\n")
    out.append(
        "Standard simulated trajectory (`jaxvio.sim.simulate(imu_noise=False)`), 200 Hz, 1 s segments. "
        "Error of the preintegrated deltas against the true relative motion; first segment [0, 1] s, "
        "and median / max over the 20 one-second segments of the lap.\n"
    )
    out.append("| integrator | ‖δα‖ [m] on [0,1] s | ‖δβ‖ [m/s] | ‖δθ‖ [rad] | ‖δα‖ median / max (20 s) | ‖δβ‖ median / max | ‖δθ‖ median / max |")
    out.append("|---|---|---|---|---|---|---|")
    result = {}
    for name, errs in rows.items():
        e = np.asarray(errs)
        med, mx = np.median(e, axis=0), np.max(e, axis=0)
        result[name] = e
        out.append(
            f"| {name} | {e[0, 0]:.2e} | {e[0, 1]:.2e} | {e[0, 2]:.2e} | {med[0]:.2e} / {mx[0]:.2e} | "
            f"{med[1]:.2e} / {mx[1]:.2e} | {med[2]:.2e} / {mx[2]:.2e} |"
        )
    out.append("")

    # convergence: the same segment [0, 1] s at higher IMU rates
    out.append("Convergence on [0, 1] s as the IMU rate grows (observed order = log2 of the error ratio "
               "between successive rates; 2 for the midpoint rule, 1 for Euler):\n")
    out.append("| IMU rate [Hz] | jaxvio ‖δα‖ | ‖δβ‖ | ‖δθ‖ | GTSAM ‖δα‖ | ‖δβ‖ | ‖δθ‖ |")
    out.append("|---|---|---|---|---|---|---|")
    conv = []
    for rate_hz in (200, 400, 800, 1600):
        s1 = sim.simulate("standard", duration=1.0, imu_rate=float(rate_hz), imu_noise=False, n_random_landmarks=0)
        k1 = s1.t_imu.shape[0] - 1
        ref = _true_deltas(s1, 0, k1)
        pre = imu.preintegrate(s1.t_imu, s1.acc, s1.gyro, np.zeros(3), np.zeros(3), noise)
        ej = _errors(pre.alpha, pre.beta, pre.q, ref)
        eg = ((math.nan,) * 3 if gp is None
              else _errors(*gp.deltas(gp.integrate(params, s1.t_imu, s1.acc, s1.gyro)), ref))
        conv.append((rate_hz, ej, eg))
        out.append(f"| {rate_hz} | " + " | ".join(_fmt(v, ".2e") for v in (*ej, *eg)) + " |")
    e = np.array([[*c[1], *c[2]] for c in conv])
    order = np.log2(e[:-1] / e[1:])
    out.append("| observed order | " + " | ".join(
        _fmt(np.median(order[:, i]), ".2f") for i in range(6)) + " |")
    out.append("")
    out.append(
        "The standard trajectory's vertical motion `z = sin(πt) + 5` has a peak acceleration of π² = 9.87 m/s² "
        "and jerk π³ = 31 m/s³. The trapezoid (midpoint) rule's velocity error over a segment is about "
        "(δt²/12)·(jerk(t_j) − jerk(t_i)) = 2.08e-6 s² × 2π³ = 1.29e-4 m/s on [0, 1] s; Euler's position "
        "error is about (δt/2)·∫(a(t) − a(t_i))dt = 0.0025 s × 2π m/s = 1.57e-2 m.\n"
    )
    result["convergence"] = conv
    return result


# --------------------------------------------------------------------------------------
# (c) real EuRoC chi-square


def _shared_euroc(arg):
    """The ``euroc/`` folder under ``--shared-data`` (``None`` when not given)."""
    if arg is None:
        return None
    d = Path(arg) / "euroc"
    if not (d / "V1_02_segment" / "imu0.csv").exists():
        raise ValueError(f"--shared-data: {d / 'V1_02_segment' / 'imu0.csv'} not found; give the folder that "
                         f"holds euroc/")
    return d


def real_chi2(shared, out):
    """Part (c): the χ² of the IMU factor between EuRoC ground-truth states, on the shipped
    slice and, with ``shared`` (the ``euroc/`` folder of the shared data), the full V1_02
    segment and V1_01_easy.  Appends the tables to ``out``; returns the evaluations."""
    from jaxvio.datasets import euroc

    noise = imu_eval.default_noise()
    out.append("## (c) Real EuRoC: IMU factor between ground-truth states, 10 Hz\n")
    out.append(
        "ADIS16448 densities of `imu0_sensor.yaml` (σ_a = 2.0e-3 m/s²/√Hz, σ_g = 1.6968e-4 rad/s/√Hz, "
        "σ_ba = 3.0e-3, σ_bg = 1.9393e-5); segments preintegrated at the ground-truth biases of state i; "
        "g = 9.81. *inflation* = factor on all four densities that makes the mean (or median) χ² equal its "
        "expected value.\n"
    )
    cases = []
    imu_s, gt_s = imu_eval.load_shipped()
    cases.append(("V1_02 shipped slice (10 s, ASL ground truth)", imu_s, gt_s))
    if shared is not None:
        d = shared / "V1_02_segment"
        im = euroc.read_imu(d / "imu0.csv")
        cases.append(("V1_02 segment, full 40 s (ASL ground truth)", im, euroc.read_groundtruth(d / "gt0.csv", t0_ns=im.t0_ns)))
        d = shared / "V1_01_easy"
        im = euroc.read_imu(d / "imu0.csv")
        cases.append(("V1_01_easy, 145 s (RPNG vicon2gt 20 Hz ground truth)", im,
                      euroc.read_groundtruth(d / "groundtruth_20hz.csv", t0_ns=im.t0_ns)))
    else:
        out.append("(no --shared-data folder given: only the shipped slice)\n")
    results = {}
    for name, im, gt in cases:
        ev = imu_eval.evaluate_segment(im, gt, noise, rate_hz=10.0)
        results[name] = ev
        out.append(imu_eval.format_summary(ev, name))
        still = ev.select(ev.speed <= 0.05)
        moving = ev.select(ev.speed > 0.05)
        parts = []
        for label, e in (("standing (|v| ≤ 0.05 m/s)", still), ("moving", moving)):
            if len(e):
                s = e.summary()
                parts.append(
                    f"{label}: {len(e)} segments, mean χ²₉ {s['chi2_9']['mean']:.4g}, mean χ²_rot "
                    f"{s['chi2_rot']['mean']:.4g}, mean χ²_pv {s['chi2_pv']['mean']:.4g}"
                )
        out.append("\n" + "; ".join(parts) + "\n")

    # VINS-Mono's EuRoC configuration, used as VINS-Mono uses it (discrete values, independent
    # steps), on the longest V1_02 piece available
    label, im, gt = cases[1] if len(cases) > 1 else cases[0]
    vins = imu.ImuNoise.vins(0.08, 0.004, 4e-5, 2e-6)
    ev_v = imu_eval.evaluate_segment(im, gt, vins, rate_hz=10.0)
    results["vins"] = ev_v
    out.append(imu_eval.format_summary(ev_v, f"{label}, VINS-Mono EuRoC config (acc_n 0.08, gyr_n 0.004, "
                                             "acc_w 4e-5, gyr_w 2e-6; VINS propagation)"))
    out.append(
        "\nVINS-Mono applies these per step without δt scaling and counts each midpoint sample twice; "
        "as continuous densities at 200 Hz that is σ_a = acc_n·√(Δt/2) = 4.0e-3 (2.0× sensor.yaml) and "
        "σ_g = 2.0e-4 (1.18×), while its bias walks are acc_w·√Δt = 2.8e-6 and 1.4e-7 (far below "
        "sensor.yaml's), which is why its bias rows add about as much to the 15-dim χ² as the other nine rows.\n"
    )
    return results


# --------------------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench imu", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--batches", default="1,16,256,1024",
                    help="comma-separated numbers of 200-sample segments for preintegrate_batch")
    ap.add_argument("--segments", type=int, default=1024, help="segments in the headline batch table")
    ap.add_argument("--samples", type=int, default=20, help="samples per segment in the headline batch table")
    ap.add_argument("--skip-real", action="store_true", help="skip the EuRoC chi-square part (c)")
    ap.add_argument("--shared-data", default=None,
                    help="folder holding euroc/ (the project's shared data) for the longer sequences of part (c)")
    ap.add_argument("--markdown-out", default=None, help="also write the Markdown report to this file")
    a = ap.parse_args(argv)
    batches = [int(x) for x in a.batches.split(",") if x.strip()]
    shared = None if a.skip_real else _shared_euroc(a.shared_data)

    noise = imu_eval.default_noise()
    gp = gtsam_peer("GTSAM rows")
    out = ["# IMU preintegration benchmark: jaxvio vs GTSAM\n"]
    accuracy(noise, out, gp)
    batch_table(noise, a.segments, a.samples, a.repeats, out, gp)
    throughput(noise, batches, a.repeats, out, gp)
    if not a.skip_real:
        real_chi2(shared, out)
    text = "\n".join(out)
    print(text)
    if a.markdown_out:
        Path(a.markdown_out).write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
