"""The GTSAM side of the benchmarks: the jaxvio window as a factor graph, GTSAM's IMU
preintegration, and BAL bundle adjustment.  It imports ``gtsam``: the benchmarks import
it through :func:`jaxvio.bench.common.gtsam_peer`, only when GTSAM is installed.

The window (:func:`build_graph`, the peer of ``jaxvio bench window``).

Variables per live keyframe slot ``k``: ``X(k)`` Pose3 (= T_wb), ``V(k)`` Vector3 (world
velocity), ``B(k)`` imuBias.ConstantBias ``[b_a, b_g]``; per active landmark ``L(m)`` a
Point3 in the world.  Initial values: the window's initial state (the state that entered
jaxvio's last solve), landmarks placed on their host ray at the window's inverse depth.

Factors:

* ``CombinedImuFactor`` between consecutive live slots, preintegrated from the same raw
  samples (midpoint of consecutive samples, GTSAM integrates one constant sample per
  step) at the same linearization bias as jaxvio's ``imu_pre``, with the same
  continuous-time noise densities (``PreintegrationCombinedParams``, ``n_gravity = −g_w``:
  GTSAM's accelerometer measures ``Rᵀ(a − n_gravity)``, jaxvio's ``Rᵀ(a + g_w)``);
* ``GenericProjectionFactorCal3_S2`` per active visual observation (the same ones jaxvio
  uses, host ≠ target), on the *normalized* image plane (Cal3_S2 with f = 1, principal
  point 0; the measurement is jaxvio's ``obs_uv``), ``body_P_sensor = T_bc``, sigma
  ``1.5/460``, Cauchy(1) robust model (the same kernel: ½ log(1 + s) on the whitened
  squared error).  A 3-D point has two more degrees of freedom than an inverse depth on a
  fixed host ray, so by default each landmark also gets its host observation
  (``uv_host``) as a projection factor (``host_factors=True``);
* ``prior="gauge"``: PriorFactorPose3 on the first pose (σ 1e-3 m, 1e-3 rad),
  PriorFactorVector on its velocity (1e-2 m/s), PriorFactorConstantBias on its biases
  (0.1 m/s², 0.01 rad/s), as ``SlidingWindowEstimator.initialize`` sets them; this is
  *not* the information of jaxvio's marginalization prior, only a gauge fix.
  ``prior="dense"``: jaxvio's marginalization prior ``r₀ + J₀ (x ⊟ x_lin)`` itself, mapped
  to GTSAM's tangents at ``x_lin`` (Pose3 tangent ``[ω, ν_body]``: ``δp = R ν``) and added
  as one dense ``HessianFactor`` over all frame variables inside a
  ``LinearContainerFactor`` (first-order equal to jaxvio's prior; it couples all frames
  densely, as in jaxvio's reduced system).
"""

from __future__ import annotations

import bz2
import time
from pathlib import Path

import gtsam
import jax.numpy as jnp
import numpy as np

from ..lie import so3

X = lambda k: gtsam.symbol("x", k)  # noqa: E731
V = lambda k: gtsam.symbol("v", k)  # noqa: E731
B = lambda k: gtsam.symbol("b", k)  # noqa: E731
L = lambda m: gtsam.symbol("l", m)  # noqa: E731


def _pose3(T):
    T = np.asarray(T, np.float64)
    return gtsam.Pose3(gtsam.Rot3.Quaternion(*T[3:]), gtsam.Point3(*T[:3]))


def _quat_matrix(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def imu_params(noise, gravity):
    """``PreintegrationCombinedParams`` from a ``jaxvio.imu.ImuNoise`` (continuous densities)."""
    if getattr(noise, "mode", "continuous") != "continuous":
        raise ValueError("gtsam_peer.imu_params: only continuous-time ImuNoise densities are mapped")
    p = gtsam.PreintegrationCombinedParams(-np.asarray(gravity, np.float64))
    I3 = np.eye(3)
    p.setAccelerometerCovariance(float(noise.acc_noise_density) ** 2 * I3)
    p.setGyroscopeCovariance(float(noise.gyro_noise_density) ** 2 * I3)
    p.setBiasAccCovariance(float(noise.acc_random_walk) ** 2 * I3)
    p.setBiasOmegaCovariance(float(noise.gyro_random_walk) ** 2 * I3)
    p.setIntegrationCovariance(1e-10 * I3)
    return p


def preintegrate(params, segment, b_a, b_g):
    """GTSAM preintegration of one raw segment ``(t, acc, gyr)`` at bias ``(b_a, b_g)``."""
    t, acc, gyr = (np.asarray(a, np.float64) for a in segment)
    pim = gtsam.PreintegratedCombinedMeasurements(params, gtsam.imuBias.ConstantBias(np.asarray(b_a), np.asarray(b_g)))
    dts = np.diff(t)
    am, gm = 0.5 * (acc[1:] + acc[:-1]), 0.5 * (gyr[1:] + gyr[:-1])
    for a, g, dt in zip(am, gm, dts):
        if dt > 0:
            pim.integrateMeasurement(a, g, float(dt))
    return pim


def _dense_prior(prior, live):
    """jaxvio's marginalization prior as a LinearContainerFactor (None if it is empty)."""
    J0, r0 = np.asarray(prior.J), np.asarray(prior.r)
    P, SB = np.asarray(prior.poses_lin), np.asarray(prior.speed_bias_lin)
    blocks, lin = [], gtsam.Values()
    for k in np.flatnonzero(live):
        c = J0[:, 15 * k: 15 * k + 15]
        if not np.any(c):
            continue
        R = _quat_matrix(P[k, 3:])
        blocks += [(X(k), np.concatenate([c[:, 3:6], c[:, 0:3] @ R], axis=1)), (V(k), c[:, 6:9]), (B(k), c[:, 9:15])]
        lin.insert(X(k), _pose3(P[k]))
        lin.insert(V(k), SB[k, 0:3])
        lin.insert(B(k), gtsam.imuBias.ConstantBias(SB[k, 3:6], SB[k, 6:9]))
    if not blocks:
        return None
    g = gtsam.GaussianFactorGraph()
    for i, (ki, Ji) in enumerate(blocks):
        g.push_back(gtsam.HessianFactor(ki, Ji.T @ Ji, -Ji.T @ r0, float(r0 @ r0) if i == 0 else 0.0))
        for kj, Jj in blocks[i + 1:]:
            d_i, d_j = Ji.shape[1], Jj.shape[1]
            g.push_back(gtsam.HessianFactor(ki, kj, np.zeros((d_i, d_i)), Ji.T @ Jj, np.zeros(d_i),
                                            np.zeros((d_j, d_j)), np.zeros(d_j), 0.0))
    return gtsam.LinearContainerFactor(gtsam.HessianFactor(g), lin)


def build_graph(state, data, active, segments, noise, *, prior="gauge", host_factors=True, vis_sigma=1.5 / 460.0,
                gauge_sigmas=(1e-3, 1e-3, 1e-2, 0.1, 0.01)):
    """``(graph, values, counts)`` of the window; ``active (K,)`` the observation entries jaxvio
    uses (its visual factors), ``segments[k]`` the raw IMU samples between slots k and k+1."""
    poses, sbs, lam = (np.asarray(a, np.float64) for a in (state.poses, state.speed_bias, state.inv_depth))
    fm, lm = np.asarray(data.frame_mask, bool), np.asarray(data.lm_mask, bool)
    imu_mask = np.asarray(data.imu_mask, bool)
    host, uv_host = np.asarray(data.host), np.asarray(data.uv_host)
    o_lm, o_fr, o_uv = np.asarray(data.obs_landmark), np.asarray(data.obs_frame), np.asarray(data.obs_uv)
    active = np.asarray(active, bool)
    T_bc = np.asarray(data.T_bc, np.float64)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    counts = dict(imu=0, projection=0, prior=0)
    for k in np.flatnonzero(fm):
        values.insert(X(k), _pose3(poses[k]))
        values.insert(V(k), sbs[k, 0:3])
        values.insert(B(k), gtsam.imuBias.ConstantBias(sbs[k, 3:6], sbs[k, 6:9]))

    params = imu_params(noise, data.gravity)
    ba_lin, bg_lin = np.asarray(data.imu_pre.b_a), np.asarray(data.imu_pre.b_g)
    for k in np.flatnonzero(imu_mask):
        pim = preintegrate(params, segments[k], ba_lin[k], bg_lin[k])
        graph.add(gtsam.CombinedImuFactor(X(k), V(k), X(k + 1), V(k + 1), B(k), B(k + 1), pim))
        counts["imu"] += 1

    K = gtsam.Cal3_S2(1.0, 1.0, 0.0, 0.0, 0.0)
    body_P_cam = _pose3(T_bc)
    base = gtsam.noiseModel.Isotropic.Sigma(2, vis_sigma)
    model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), base)
    R_bc = _quat_matrix(T_bc[3:])
    for m in np.flatnonzero(lm):
        views = np.flatnonzero(active & (o_lm == m))
        if views.size == 0:
            continue
        h = int(host[m])
        f_ci = np.array([uv_host[m, 0], uv_host[m, 1], 1.0]) / lam[m]
        f_w = _quat_matrix(poses[h, 3:]) @ (R_bc @ f_ci + T_bc[:3]) + poses[h, :3]
        values.insert(L(m), gtsam.Point3(*f_w))
        obs = [(h, uv_host[m])] if host_factors else []
        obs += [(int(o_fr[k]), o_uv[k]) for k in views]
        for j, uv in obs:
            graph.add(gtsam.GenericProjectionFactorCal3_S2(np.asarray(uv, np.float64), model, X(j), L(m), K,
                                                           body_P_cam))
            counts["projection"] += 1

    k0 = int(np.flatnonzero(fm)[0])
    if prior == "gauge":
        sp, sr, sv, sa, sg = gauge_sigmas
        graph.add(gtsam.PriorFactorPose3(X(k0), values.atPose3(X(k0)),
                                         gtsam.noiseModel.Diagonal.Sigmas(np.r_[[sr] * 3, [sp] * 3])))
        graph.add(gtsam.PriorFactorVector(V(k0), values.atVector(V(k0)), gtsam.noiseModel.Isotropic.Sigma(3, sv)))
        graph.add(gtsam.PriorFactorConstantBias(B(k0), values.atConstantBias(B(k0)),
                                                gtsam.noiseModel.Diagonal.Sigmas(np.r_[[sa] * 3, [sg] * 3])))
        counts["prior"] = 3
    elif prior == "dense":
        f = _dense_prior(data.prior, fm)
        if f is not None:
            graph.add(f)
            counts["prior"] = 1
    else:
        raise ValueError(f"prior must be 'gauge' or 'dense', got {prior!r}")
    counts["landmarks"] = int(np.unique(o_lm[active]).size)
    counts["frames"] = int(fm.sum())
    return graph, values, counts


def lm_params(max_iterations=10, zero_tolerances=False):
    """``LevenbergMarquardtParams`` capped at ``max_iterations``; with ``zero_tolerances`` the
    relative, absolute and total error tolerances are 0, so LM runs every iteration."""
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(max_iterations)
    if zero_tolerances:
        p.setRelativeErrorTol(0.0)
        p.setAbsoluteErrorTol(0.0)
        p.setErrorTol(0.0)
    return p


def optimize(graph, values, params):
    """``(result, iterations, final_error)`` of one LM run."""
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    return result, opt.iterations(), opt.error()


# --------------------------------------------------------------------------------------
# IMU preintegration (the peer of ``jaxvio bench imu``)


def _white_noise(p, noise):
    """Set the accelerometer, gyroscope and integration covariances of GTSAM params ``p``."""
    p.setAccelerometerCovariance(noise.acc_noise_density**2 * np.eye(3))
    p.setGyroscopeCovariance(noise.gyro_noise_density**2 * np.eye(3))
    p.setIntegrationCovariance(1e-8 * np.eye(3))
    return p


def preintegration_params(noise, g):
    """``PreintegrationParams`` (gravity ``g`` along −z, no bias random walk) with the
    continuous densities of a ``jaxvio.imu.ImuNoise``."""
    return _white_noise(gtsam.PreintegrationParams.MakeSharedU(g), noise)


def combined_params(noise, g):
    """``PreintegrationCombinedParams`` (gravity ``g`` along −z) with the densities and bias
    random walks of a ``jaxvio.imu.ImuNoise``."""
    p = _white_noise(gtsam.PreintegrationCombinedParams.MakeSharedU(g), noise)
    p.setBiasAccCovariance(noise.acc_random_walk**2 * np.eye(3))
    p.setBiasOmegaCovariance(noise.gyro_random_walk**2 * np.eye(3))
    return p


def integrate(params, t, acc, gyr, average=False):
    """``PreintegratedImuMeasurements`` of the samples at zero bias: one
    ``integrateMeasurement`` per interval with the interval's start sample (GTSAM's
    zero-order hold), or with ``average`` the interval's mean ``½(x_k + x_{k+1})``."""
    pim = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())
    dts = np.diff(t)
    if average:
        acc = 0.5 * (acc[:-1] + acc[1:])
        gyr = 0.5 * (gyr[:-1] + gyr[1:])
    for k in range(dts.shape[0]):
        pim.integrateMeasurement(acc[k], gyr[k], float(dts[k]))
    return pim


def deltas(pim):
    """``(α, β, q)`` of a GTSAM preintegration: ``deltaPij``, ``deltaVij`` and ``deltaRij``
    as a quaternion ``[w, x, y, z]``."""
    R = pim.deltaRij().matrix()
    return np.asarray(pim.deltaPij()), np.asarray(pim.deltaVij()), np.asarray(so3.from_matrix(jnp.asarray(R)))


def segments_loop(params, dts, acc, gyr):
    """A function that integrates every segment: one ``PreintegratedCombinedMeasurements``
    per segment, one ``integrateMeasurement`` per interval.  The measurements are split
    into 3-vectors beforehand, so that timing the loop times GTSAM's calls, not NumPy
    slicing."""
    bias = gtsam.imuBias.ConstantBias()
    acc_l = [[np.ascontiguousarray(a) for a in seg] for seg in acc]
    gyr_l = [[np.ascontiguousarray(g) for g in seg] for seg in gyr]
    dt_l = [[float(d) for d in seg] for seg in dts]

    def loop():
        pims = []
        for a_s, g_s, d_s in zip(acc_l, gyr_l, dt_l):
            pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
            for k in range(len(d_s)):
                pim.integrateMeasurement(a_s[k], g_s[k], d_s[k])
            pims.append(pim)
        return pims

    return loop


# --------------------------------------------------------------------------------------
# BAL bundle adjustment (the peer of ``jaxvio bench bal``)


def _plain_text_path(path: Path, tmpdir: str) -> str:
    """GTSAM reads plain text only: decompress a ``.bz2`` file into ``tmpdir``."""
    if path.suffix != ".bz2":
        return str(path)
    out = Path(tmpdir) / path.stem
    with bz2.open(path, "rb") as src, open(out, "wb") as dst:
        dst.write(src.read())
    return str(out)


def bal_run(path: Path, max_iterations: int, repeats: int, params_kind: str, tmpdir: str) -> dict:
    """GTSAM's LM on the BAL file ``path``: ``SfmData.FromBalFile``, one
    ``GeneralSFMFactorCal3Bundler`` (unit noise) per observation, no priors,
    ``LevenbergMarquardtParams.CeresDefaults()`` (``params_kind="ceres"``) or GTSAM's
    defaults, capped at ``max_iterations``.  Returns the initial and final ``graph.error``,
    GTSAM's iteration count, the median and all of ``repeats`` ``optimize()`` times (graph
    building not timed), and the solution as BAL arrays (:func:`to_bal`)."""
    from gtsam.symbol_shorthand import P

    sfm = gtsam.SfmData.FromBalFile(_plain_text_path(path, tmpdir))
    graph = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    for j in range(sfm.numberTracks()):
        track = sfm.track(j)
        for m in range(track.numberMeasurements()):
            i, uv = track.measurement(m)
            graph.add(gtsam.GeneralSFMFactorCal3Bundler(uv, noise, i, P(j)))
    initial = gtsam.Values()
    for i in range(sfm.numberCameras()):
        initial.insert(i, sfm.camera(i))
    for j in range(sfm.numberTracks()):
        initial.insert(P(j), sfm.track(j).point3())

    def params():
        p = (gtsam.LevenbergMarquardtParams.CeresDefaults() if params_kind == "ceres"
             else gtsam.LevenbergMarquardtParams())
        p.setMaxIterations(max_iterations)
        return p

    times, final, iters = [], None, None
    for _ in range(repeats):
        opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params())
        t0 = time.perf_counter()
        result = opt.optimize()
        times.append(time.perf_counter() - t0)
        final, iters = graph.error(result), opt.iterations()
    cameras, points = to_bal(result, sfm.numberCameras(), sfm.numberTracks())
    return dict(initial=graph.error(initial), final=final, iterations=iters, run_s=float(np.median(times)),
                run_times=times, cameras=cameras, points=points)


def to_bal(values, n_cameras: int, n_points: int):
    """GTSAM ``PinholeCamera<Cal3Bundler>`` / ``Point3`` values → BAL ``(C, 9)``, ``(P, 3)``.

    Inverts ``SfmData.FromBalFile``'s conversion: GTSAM's camera-to-world rotation is
    ``wRc = R_balᵀ · diag(1, −1, −1)`` and its translation the camera centre
    ``c = −R_balᵀ t_bal``, so ``R_bal = diag(1, −1, −1) · wRcᵀ``, ``t_bal = −R_bal c``.
    """
    from gtsam.symbol_shorthand import P

    flip = np.diag([1.0, -1.0, -1.0])
    cams = np.zeros((n_cameras, 9))
    for i in range(n_cameras):
        cam = values.atPinholeCameraCal3Bundler(i)
        pose, K = cam.pose(), cam.calibration()
        R = flip @ pose.rotation().matrix().T
        cams[i, :3] = gtsam.Rot3.Logmap(gtsam.Rot3(R))
        cams[i, 3:6] = -R @ np.asarray(pose.translation())
        cams[i, 6:] = K.fx(), K.k1(), K.k2()
    pts = np.array([values.atPoint3(P(j)) for j in range(n_points)])
    return cams, pts
