"""Every row of the table in docs/validation.md, triggered: the error (or warning) names the argument.

``CASES`` maps each row ``(entry point, argument, check)`` of the table to a call that
violates the check, the exception (or warning) class the row promises and a pattern
the message must match (it names the argument).  ``test_docs_table_matches_cases``
keeps the table and this file in step: a row without a case, or a case without a
row, fails.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import re
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (x64)
from jaxvio import cli, imu, sim
from jaxvio.evaluation import jacobian_suite
from jaxvio.evaluation import alignment, association
from jaxvio.evaluation import trajectory as ev
from jaxvio.evaluation.jacobians import check_jacobian
from jaxvio.datasets import bal, euroc, nist
from jaxvio.lie.manifold import EUCLIDEAN, POSE, SO3
from jaxvio.solver import least_squares
from jaxvio.validate import QuaternionNormWarning
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig, solve_window

DOC = Path(__file__).resolve().parent.parent / "docs" / "validation.md"
CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)  # the capacity of tests/test_window.py

# ----------------------------------------------------------------------------- inputs


def f_lin(p):
    return p - 1.0


X3 = np.zeros(3)
T = np.linspace(0.0, 0.1, 21)
ACC = np.tile([0.1, 0.2, 9.8], (21, 1))
GYR = np.tile([0.01, -0.02, 0.3], (21, 1))
Z3 = np.zeros(3)
NOISE = imu.ImuNoise.euroc()


def pre(**kw):
    args = dict(t=T, acc=ACC, gyr=GYR, b_a=Z3, b_g=Z3, noise=NOISE)
    opts = {k: kw.pop(k) for k in list(kw) if k not in args}
    args.update(kw)
    return imu.preintegrate(args["t"], args["acc"], args["gyr"], args["b_a"], args["b_g"], args["noise"], **opts)


def with_(a, idx, value):
    out = np.array(a, dtype=float)
    out[idx] = value
    return out


def quat_off(norm):
    """A quaternion of the given norm."""
    q = np.array([0.5, 0.5, -0.5, 0.5])
    return norm * q


def pose_off(norm):
    return np.concatenate([[0.1, 0.2, 0.3], quat_off(norm)])


def rotation_residual(q):  # residual on SO(3): vector part of q_target* ⊗ q
    return q[1:] - jnp.array([0.1, 0.0, 0.0])


@functools.lru_cache(maxsize=None)
def suite_case(name="vision"):
    return jacobian_suite.CASES[name](np.random.default_rng(0))


def check(wrt=None, names=None, manifolds=None, args=None):
    res, jac, a, man, _, nm = suite_case()
    return check_jacobian(res, jac, a if args is None else args, manifolds=man if manifolds is None else manifolds,
                          wrt=wrt, names=nm if names is None else names)


def vision_args_with(k, value):
    a = list(suite_case()[2])
    a[k] = value
    return a


@functools.lru_cache(maxsize=None)
def estimator():
    """Initialized, never solved: every window check fires before the jitted solve."""
    est = SlidingWindowEstimator(NOISE, sim.T_BC, CFG)
    est.initialize(0.0, np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]), np.zeros(9))
    return est


def fresh_estimator():
    return SlidingWindowEstimator(NOISE, sim.T_BC, CFG)


SEG_T = np.linspace(0.0, 0.05, 11)
SEG = (SEG_T, np.tile([0.0, 0.0, 9.81], (11, 1)), np.zeros((11, 3)))
IDS, UV = np.array([3, 7]), np.array([[0.1, 0.2], [-0.1, 0.05]])


def frame(t=0.05, seg=SEG, ids=IDS, uv=UV):
    return estimator().add_frame(t, seg, ids, uv)


def window(x_changes=None, **data_changes):
    est = estimator()
    x, d = est.state(), est.window_data()
    x = dataclasses.replace(x, **(x_changes or {}))
    prior = data_changes.pop("prior", None)
    d = dataclasses.replace(d, **data_changes)
    if prior is not None:
        d = dataclasses.replace(d, prior=dataclasses.replace(d.prior, **prior))
    return solve_window(est.problem, x, d)


def window_landmark(**changes):
    """Landmark slot 0 active and hosted in frame 0 (the only live frame), plus ``changes``."""
    d = estimator().window_data()
    base = dict(lm_mask=jnp.asarray(d.lm_mask).at[0].set(True), host=jnp.asarray(d.host).at[0].set(0))
    base.update(changes)
    x_changes = base.pop("x", None)
    return window(x_changes, **base)


@functools.lru_cache(maxsize=None)
def tmpdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="jaxvio_validation_"))


def write(name, text):
    p = tmpdir() / name
    p.write_text(text)
    return p


IMU_OK = "#t,gx,gy,gz,ax,ay,az\n1000,0,0,0,0,0,9.8\n2000,0,0,0,0,0,9.8\n"
GT_ROW = "{ns},0,0,0,{qw},{qx},0,0,0,0,0,0,0,0,0,0,0\n"
SENSOR_YAML = ("sensor_type: imu\nrate_hz: 200\ngyroscope_noise_density: 1.0e-4\ngyroscope_random_walk: 1.0e-5\n"
               "accelerometer_noise_density: 2.0e-3\n")
T_BS_YAML = "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n  data: [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"
BAL_OK = "1 1 1\n0 0 1.0 2.0\n" + " ".join(["0.1"] * 9) + "\n1 2 3\n"


def square(n=10):
    s = np.linspace(0.0, 1.0, n)
    p = np.stack([np.cos(3 * s), np.sin(2 * s), 0.1 * s], axis=1)
    return np.concatenate([p, np.tile([1.0, 0, 0, 0], (n, 1))], axis=1)


POSES = square()


@contextlib.contextmanager
def x64_off():
    suite_case(), estimator()  # built (and cached) in float64 first
    jax.config.update("jax_enable_x64", False)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", True)


def without_x64(fn, *args):
    def run():
        with x64_off():
            fn(*args)

    return run


# ----------------------------------------------------------------------------- the cases
# (entry point, argument, check) -> (call, exception or warning class, message pattern)

LS, PRE, NOISE_ROW, CJ, SW = "least_squares", "preintegrate", "ImuNoise", "check_jacobian", "solve_window"
INIT, ADD = "SlidingWindowEstimator.initialize", "SlidingWindowEstimator.add_frame"
EST = "SlidingWindowEstimator"
ER = "euroc.read_imu / read_groundtruth / read_tum"
X64 = "JAX 64-bit mode"

CASES = {
    # ---- solver
    (LS, "residual_fn", "callable"): (lambda: least_squares(3.0, X3), TypeError, "residual_fn must be callable"),
    (LS, "method", "one of METHODS"): (lambda: least_squares(f_lin, X3, method="bfgs"), ValueError, "method must be"),
    (LS, "strategy", "a known damping strategy"):
        (lambda: least_squares(f_lin, X3, strategy="fast"), ValueError, "damping strategy 'fast'"),
    (LS, "max_iterations", "int ≥ 1 or None"):
        (lambda: least_squares(f_lin, X3, max_iterations=0), ValueError, "max_iterations must be a positive int"),
    (LS, "linear_solver", "'auto', 'qr' or 'cholesky'"):
        (lambda: least_squares(f_lin, X3, linear_solver="lu"), ValueError, "linear_solver must be one of"),
    (LS, "linear_solver='qr'", "a square-root form: no kernel, or robust_mode='first_order'"):
        (lambda: least_squares(f_lin, X3, loss="cauchy", linear_solver="qr"), ValueError,
         "linear_solver='qr' needs a square-root form"),
    (LS, "gtol, xtol, ftol, cost_tol, radius0, mu_max", "finite, ≥ 0"):
        (lambda: least_squares(f_lin, X3, xtol=-1.0), ValueError, "xtol must be a finite number >= 0"),
    (LS, "tau", "finite, > 0"): (lambda: least_squares(f_lin, X3, tau=0.0), ValueError, "tau must be a finite number > 0"),
    (LS, "args", "a tuple"): (lambda: least_squares(f_lin, X3, args=[1.0]), TypeError, "args must be a tuple"),
    (LS, "x0, args", "real dtype (float32 / int widened to float64)"):
        (lambda: least_squares(f_lin, np.zeros(3, complex)), ValueError, "x0 must hold real numbers"),
    (LS, "x0, args", "finite"):
        (lambda: least_squares(lambda p, y: p - y, X3, args=(with_(X3, 1, np.inf),)), ValueError,
         "args contains non-finite values"),
    (LS, "manifolds", "one Manifold per leaf of x0, of the leaf's size"):
        (lambda: least_squares(f_lin, X3, manifolds=SO3), ValueError, r"^x0 leaf 0 has 3 entries but manifold .* expects 4$"),
    (LS, "x0 (SO3 / POSE leaf)", "quaternion norm within 1e-6 of 1, else normalized with a warning"):
        (lambda: least_squares(rotation_residual, quat_off(1.001), manifolds=SO3), QuaternionNormWarning,
         "x0: 1 quaternion.*normalized"),
    (LS, "x0 (SO3 / POSE leaf)", "quaternion norm within 1e-2 of 1"):
        (lambda: least_squares(lambda T: T[:3], pose_off(0.5), manifolds=POSE), ValueError,
         r"x0 \(pose \[p, q\]\) quaternion.*norm 0.5"),
    (LS, "residual_fn(x0, *args)", "shape (m,) or (K, d)"):
        (lambda: least_squares(lambda p: jnp.zeros((2, 2, 2)), X3), ValueError, "residual_fn must return shape"),
    (LS, "jac", "shape (m, n) or (K, d, n)"):
        (lambda: least_squares(f_lin, X3, jac=lambda p: jnp.eye(2)), ValueError, "jac returned shape"),
    (LS, "sqrt_info", "shape (d, d) or (K, d, d), finite"):
        (lambda: least_squares(f_lin, X3, sqrt_info=np.full((1, 1), np.nan)), ValueError,
         "sqrt_info contains non-finite"),
    (LS, "loss", "a kernel of jaxvio.solver.robust or its name"):
        (lambda: least_squares(f_lin, X3, loss="softl2"), ValueError, "unknown robust kernel 'softl2'"),
    (LS, "robust_mode", "'triggs' or 'first_order'"):
        (lambda: least_squares(f_lin, X3, robust_mode="second"), ValueError, "robust_mode must be one of"),
    (LS, "the residual at x0", "finite cost"):
        (lambda: least_squares(jnp.log, np.array([-1.0, 1.0])), ValueError, "not finite at x0"),
    # ---- IMU preintegration
    (PRE, "t", "1-D, at least 2 samples"): (lambda: pre(t=T[:1], acc=ACC[:1], gyr=GYR[:1]), ValueError,
                                            "t: at least two IMU samples"),
    (PRE, "t", "finite, strictly increasing (no duplicates)"):
        (lambda: pre(t=with_(T, 5, T[4])), ValueError, r"t has duplicate timestamps: t\[4\] == t\[5\]"),
    (PRE, "t", "no interval longer than max_gap (default 5 × median)"):
        (lambda: pre(t=np.r_[T[:10], T[10:] + 1.0]), imu.ImuGapWarning, "t: 1 IMU interval"),
    (PRE, "t", "no interval longer than max_gap, with on_gap='raise'"):
        (lambda: pre(t=np.r_[T[:10], T[10:] + 1.0], on_gap="raise"), ValueError, "t: 1 IMU interval"),
    (PRE, "acc, gyr", "shape (len(t), 3)"): (lambda: pre(gyr=GYR[:-1]), ValueError, r"gyr must have shape \(len\(t\), 3\)"),
    (PRE, "acc, gyr", "real, finite"): (lambda: pre(acc=with_(ACC, (9, 1), np.nan)), ValueError,
                                        r"acc has non-finite samples \(first at row 9\)"),
    (PRE, "b_a, b_g", "shape (3,), real, finite"): (lambda: pre(b_g=np.array([0.0, np.nan, 0.0])), ValueError,
                                                    "b_g must be finite"),
    (PRE, "noise", "an ImuNoise"): (lambda: pre(noise=(1e-3, 1e-4, 1e-3, 1e-5)), TypeError, "noise must be an ImuNoise"),
    (PRE, "jacobian, propagation, on_gap", "one of the listed options"):
        (lambda: pre(propagation="both"), ValueError, "propagation must be one of"),
    (PRE, "max_gap", "> 0"): (lambda: pre(max_gap=-1.0), ValueError, "max_gap must be positive"),
    (PRE, "sample_period", "finite, > 0"): (lambda: pre(sample_period=math.inf), ValueError,
                                            "sample_period must be a positive finite number"),
    (NOISE_ROW, "the four densities", "finite scalars ≥ 0"):
        (lambda: imu.ImuNoise(2e-3, -1e-4, 3e-3, 2e-5), ValueError, "gyro_noise_density must be non-negative"),
    (NOISE_ROW, "mode", "'continuous' or 'vins'"):
        (lambda: imu.ImuNoise(2e-3, 1e-4, 3e-3, 2e-5, mode="kalibr"), ValueError, "ImuNoise.mode must be one of"),
    ("update_bias", "acc_threshold, gyro_threshold", "finite, ≥ 0"):
        (lambda: imu.update_bias(pre(), Z3, Z3, acc_threshold=math.nan), ValueError, "acc_threshold must be a finite"),
    ("update_bias / repropagate", "pre", "holds its samples (keep_samples=True)"):
        (lambda: imu.repropagate(pre(keep_samples=False), Z3, Z3), ValueError, "repropagate needs the raw samples"),
    # ---- Jacobian checks
    (CJ, "manifolds", "one Manifold per argument"):
        (lambda: check(manifolds=(POSE, POSE, POSE, "euclidean")), ValueError, r"manifolds\[3\] must be"),
    (CJ, "wrt", "distinct indices in [0, len(args))"): (lambda: check(wrt=[0, 4]), ValueError, r"wrt must lie in \[0, 4\)"),
    (CJ, "names", "one label per wrt entry"): (lambda: check(names=["a"]), ValueError, "names has 1 labels for 4"),
    (CJ, "differentiated args", "real, finite, of the manifold's size"):
        (lambda: check(args=vision_args_with(2, np.zeros(6))), ValueError, "T_bc has 6 entries but manifold"),
    (CJ, "differentiated args (SO3 / POSE)", "quaternion norm within 1e-6 of 1, else normalized with a warning"):
        (lambda: check(args=vision_args_with(1, pose_off(1.0 + 1e-4))), QuaternionNormWarning,
         "pose_j quaternion: 1 quaternion.*normalized"),
    (CJ, "differentiated args (SO3 / POSE)", "quaternion norm within 1e-2 of 1"):
        (lambda: check(args=vision_args_with(0, pose_off(0.0))), ValueError, "pose_i quaternion.*norm 0"),
    (CJ, "jacobian_fn", "one block per wrt entry, of shape (r.size, tangent_dim)"):
        (lambda: check_jacobian(lambda x: x, lambda x: jnp.eye(2), (X3,), manifolds=(EUCLIDEAN,)), ValueError,
         r"analytic Jacobian has shape \(2, 2\), expected \(3, 3\)"),
    # ---- the window solve
    (SW, "every floating array of x and data", "float64"):
        (lambda: window({"speed_bias": estimator().state().speed_bias.astype(jnp.float32)}), ValueError,
         "window: speed_bias has dtype float32"),
    (SW, "frame_mask, lm_mask, obs_mask, imu_mask / host, obs_landmark, obs_frame", "boolean / integer dtype"):
        (lambda: window(obs_mask=jnp.asarray(estimator().window_data().obs_mask, jnp.int32)), ValueError,
         "window: obs_mask must be a boolean array"),
    (SW, "every array", "shape for F frame and M landmark slots"):
        (lambda: window(gravity=jnp.zeros(4)), ValueError, r"window: gravity has shape \(4,\), expected \(3,\)"),
    (SW, "poses, speed_bias (live frames)", "finite"):
        (lambda: window({"speed_bias": estimator().state().speed_bias.at[0, 4].set(np.nan)}), ValueError,
         "the state of a live frame is not finite"),
    (SW, "poses (live frames)", "unit quaternions (to 1e-6)"):
        (lambda: window({"poses": estimator().state().poses.at[0, 3].mul(1.01)}), ValueError,
         "pose quaternions must have unit norm"),
    (SW, "host", "in [0, F)"): (lambda: window_landmark(host=jnp.asarray(estimator().window_data().host).at[0].set(99)),
                                ValueError, r"host slots must lie in \[0, 7\)"),
    (SW, "host", "a live frame"): (lambda: window_landmark(host=jnp.asarray(estimator().window_data().host).at[0].set(3)),
                                   ValueError, "hosted in empty frame slots"),
    (SW, "obs_mask, obs_frame", "used entries only of live frames"):
        (lambda: window_landmark(obs_mask=jnp.asarray(estimator().window_data().obs_mask).at[0].set(True),
                                 obs_frame=jnp.asarray(estimator().window_data().obs_frame).at[0].set(2)),
         ValueError, r"observation 0 \(landmark 0\) is in frame slot 2, which holds no frame"),
    (SW, "obs_landmark, obs_frame", "slots in [0, M) and [0, F), every entry"):
        (lambda: window(obs_frame=jnp.asarray(estimator().window_data().obs_frame).at[3].set(7)),
         ValueError, r"obs_frame\[3\] = 7 is not a frame slot in \[0, 7\)"),
    (SW, "obs_uv, uv_host (active landmarks)", "finite"):
        (lambda: window_landmark(uv_host=jnp.asarray(estimator().window_data().uv_host).at[0, 1].set(np.inf)),
         ValueError, r"observations \(obs_uv / uv_host\) of active landmarks must be finite"),
    (SW, "inv_depth (active landmarks)", "finite, > 0"):
        (lambda: window_landmark(x={"inv_depth": estimator().state().inv_depth.at[0].set(0.0)}), ValueError,
         "active landmarks need a finite, positive inverse depth"),
    (SW, "imu_sqrt_info (live IMU factors)", "finite"):
        (lambda: window(imu_mask=jnp.asarray(estimator().window_data().imu_mask).at[0].set(True),
                        imu_sqrt_info=np.full((CFG.frames - 1, 15, 15), np.nan)), ValueError,
         "IMU square-root information is not finite"),
    (SW, "prior.J, prior.r", "finite"):
        (lambda: window(prior={"r": jnp.asarray(estimator().window_data().prior.r).at[0].set(np.nan)}), ValueError,
         r"the prior \(J0, r0\) is not finite"),
    (SW, "prior.poses_lin, prior.speed_bias_lin (live frames)", "finite, unit quaternions"):
        (lambda: window(prior={"poses_lin": jnp.asarray(estimator().window_data().prior.poses_lin).at[0, 4].set(1.0)}),
         ValueError, "the prior's linearization point"),
    (SW, "T_bc", "finite, unit quaternion"):
        (lambda: window(T_bc=jnp.asarray(sim.T_BC).at[3].mul(2.0)), ValueError, "window: T_bc must be a finite pose"),
    (SW, "gravity", "finite"): (lambda: window(gravity=jnp.array([0.0, np.nan, 9.81])), ValueError,
                                "window: gravity must be finite"),
    (SW, "vis_sqrt_info", "finite, > 0"): (lambda: window(vis_sqrt_info=jnp.asarray(-1.0)), ValueError,
                                           "window: vis_sqrt_info must be a finite number > 0"),
    # ---- the estimator
    (EST, "noise", "a jaxvio.imu.ImuNoise"):
        (lambda: SlidingWindowEstimator((0.1, 0.01, 1e-3, 1e-4), sim.T_BC, CFG), ValueError, "noise must be"),
    (EST, "T_bc", "shape (7,), real, finite; quaternion norm within 1e-2 of 1 (normalized, with a warning beyond 1e-6)"):
        (lambda: SlidingWindowEstimator(NOISE, np.zeros(7), CFG), ValueError, "T_bc quaternion"),
    (EST, "gravity", "shape (3,), real, finite"):
        (lambda: SlidingWindowEstimator(NOISE, sim.T_BC, CFG, gravity=[0.0, np.nan, 9.8]), ValueError,
         r"^gravity contains non-finite values \(NaN or inf\), the first at index 1$"),
    (EST, "config", "a WindowConfig: integer sizes ≥ their minimum, finite positive tolerances and sigmas, "
                    "max_depth > min_depth, known jacobians / robust_mode"):
        (lambda: SlidingWindowEstimator(NOISE, sim.T_BC, WindowConfig(window_size=1)), ValueError,
         "WindowConfig.window_size"),
    (INIT, "t0", "a finite real scalar"):
        (lambda: fresh_estimator().initialize(np.nan, pose_off(1.0), np.zeros(9)), ValueError,
         "initialize: t0 contains non-finite"),
    (INIT, "pose0, speed_bias0", "shape (7,) / (9,), real, finite"):
        (lambda: fresh_estimator().initialize(0.0, pose_off(1.0), np.zeros(8)), ValueError,
         r"initialize: speed_bias0 must have shape \(9,\)"),
    (INIT, "pose0", "quaternion norm within 1e-6 of 1, else normalized with a warning"):
        (lambda: fresh_estimator().initialize(0.0, pose_off(1.001), np.zeros(9)), QuaternionNormWarning,
         "initialize: pose0 quaternion: 1 quaternion.*normalized"),
    (INIT, "pose0", "quaternion norm within 1e-2 of 1"):
        (lambda: fresh_estimator().initialize(0.0, pose_off(2.0), np.zeros(9)), ValueError,
         "initialize: pose0 quaternion.*norm 2"),
    (ADD, "(call order)", "after initialize"): (lambda: fresh_estimator().add_frame(0.05, SEG, IDS, UV), RuntimeError,
                                                r"call initialize\(\) before add_frame\(\)"),
    (ADD, "t", "a finite real scalar after the previous frame"):
        (lambda: frame(t=0.0), ValueError, "add_frame: frame time 0.0 is not after the previous frame"),
    (ADD, "imu_samples", "a tuple (t, acc, gyr)"): (lambda: frame(seg=SEG[:2]), ValueError,
                                                    r"add_frame: imu_samples must be a tuple \(t, acc, gyr\)"),
    (ADD, "imu_samples t", "at least 2 samples, finite, strictly increasing"):
        (lambda: frame(seg=(SEG_T[::-1], SEG[1], SEG[2])), ValueError, "add_frame: imu_samples t must be strictly increasing"),
    (ADD, "imu_samples acc, gyr", "shape (len(t), 3), real, finite"):
        (lambda: frame(seg=(SEG_T, SEG[1][:, :2], SEG[2])), ValueError, r"add_frame: imu_samples acc must have shape \(11, 3\)"),
    (ADD, "imu_samples t", "spans [previous frame, t] to within one sample interval"):
        (lambda: frame(t=0.05, seg=(SEG_T + 0.02, SEG[1], SEG[2])), ValueError,
         r"add_frame: imu_samples t spans \[0.02, 0.07"),
    (ADD, "landmark_ids", "1-D integers ≥ 0, each once"):
        (lambda: frame(ids=np.array([3, 3])), ValueError, "add_frame: a landmark id appears twice"),
    (ADD, "uv", "shape (n, 2), real, finite"):
        (lambda: frame(uv=with_(UV, (1, 0), np.nan)), ValueError, "add_frame: uv contains non-finite"),
    # ---- readers
    (ER, "path", "an existing file"): (lambda: euroc.read_imu(tmpdir() / "missing.csv"), FileNotFoundError, "missing.csv"),
    (ER, "rows", "the expected number of columns"):
        (lambda: euroc.read_imu(write("cols.csv", IMU_OK + "3000,0,0,0,0,9.8\n")), ValueError,
         r"cols.csv:4: expected 7 columns like the rows above, got 6"),
    (ER, "values", "numbers, finite"):
        (lambda: euroc.read_imu(write("nan.csv", IMU_OK + "3000,0,0,nan,0,0,9.8\n")), ValueError,
         r"nan.csv:4: column 4: non-finite value 'nan'"),
    (ER, "timestamps", "strictly increasing (check_monotonic=True)"):
        (lambda: euroc.read_imu(write("mono.csv", IMU_OK + "2000,0,0,0,0,0,9.8\n")), ValueError,
         r"mono.csv:4: timestamp 2000 is not after the previous one"),
    (ER, "quaternions (ground truth, TUM)", "norm within 1e-3 of 1"):
        (lambda: euroc.read_groundtruth(write("gt.csv", GT_ROW.format(ns=1, qw=1, qx=0) + GT_ROW.format(ns=2, qw=0, qx=0))),
         ValueError, r"gt.csv:2: the quaternion q_RS \[w, x, y, z\] \(columns 5-8\) has norm 0"),
    ("SensorConfig.imu_noise", "the sensor file", "all four noise densities present"):
        (lambda: euroc.read_sensor_yaml(write("imu.yaml", SENSOR_YAML)).imu_noise(), ValueError,
         "accelerometer_random_walk is missing"),
    ("SensorConfig.T_BS_pose", "T_BS", "a rotation block (orthonormal, det +1)"):
        (lambda: euroc.read_sensor_yaml(write("cam.yaml", T_BS_YAML)).T_BS_pose, ValueError,
         "T_BS's upper-left 3x3 block is not a rotation"),
    ("bal.load", "path", "an existing file"): (lambda: bal.load(tmpdir() / "missing.txt"), FileNotFoundError, "missing.txt"),
    ("bal.load", "file", "header, length, numbers, finite values"):
        (lambda: bal.load(write("trail.txt", BAL_OK + "4\n")), ValueError, "trail.txt: line 5: unexpected data"),
    ("bal.load", "observation indices", "in [0, n_cameras) / [0, n_points)"):
        (lambda: bal.load(write("idx.txt", BAL_OK.replace("0 0 1.0", "0 5 1.0"))), ValueError,
         r"idx.txt: line 2: observation 0 has point index 5, outside \[0, 1\)"),
    ("nist.load", "name", "one of nist.names()"): (lambda: nist.load("Misra9"), ValueError, "Misra9"),
    ("nist.rss", "b", "shape (n_params,), real, finite"):
        (lambda: nist.rss("Misra1a", np.ones(3)), ValueError, r"b must have shape \(2,\), got \(3,\)"),
    # ---- trajectory evaluation
    ("eval.ate / eval.rpe", "est_poses, ref_poses", "shape (N, 7), real, finite"):
        (lambda: ev.ate(with_(POSES, (3, 1), np.nan), POSES), ValueError, "est_poses contains non-finite"),
    ("eval.ate / eval.rpe", "est_poses, ref_poses", "quaternion norm within 1e-4 of 1, else normalized with a warning"):
        (lambda: ev.ate(POSES, with_(POSES, (2, 3), 1.0005)), QuaternionNormWarning, "ref_poses: 1 quaternion"),
    ("eval.ate / eval.rpe", "est_poses, ref_poses", "quaternion norm within 1e-3 of 1"):
        (lambda: ev.ate(with_(POSES, (0, 3), 0.0), POSES), ValueError, "est_poses: quaternion at index 0 has norm 0"),
    ("eval.ate / eval.rpe", "ref_poses", "as many rows as est_poses"):
        (lambda: ev.ate(POSES, POSES[:-1]), ValueError, "ref_poses has 9 rows but est_poses has 10"),
    ("eval.ate", "align, n_align", "a known mode; 3 ≤ n_align ≤ N"):
        (lambda: ev.ate(POSES, POSES, n_align=2), ValueError, "n_align must be an integer in"),
    ("eval.rpe", "delta, unit, t", "delta > 0 (integer for frames), a known unit, t for seconds"):
        (lambda: ev.rpe(POSES, POSES, delta=1.5), ValueError, "delta must be a positive integer"),
    ("association.associate", "t_est, t_ref", "finite, strictly increasing"):
        (lambda: association.associate([0.0, 2.0, 1.0], [0.0, 1.0]), ValueError, r"t_est must be strictly increasing: t_est\[2\]"),
    ("association.associate", "max_dt", "finite, ≥ 0"):
        (lambda: association.associate([0.0, 1.0], [0.0, 1.0], max_dt=-1.0), ValueError, "max_dt must be"),
    ("alignment.align_se3 / align_sim3 / align_4dof", "X, Y", "shape (N, 3), finite, N ≥ 3, not degenerate"):
        (lambda: alignment.align_se3(np.zeros((5, 3)), np.zeros((5, 3))), ValueError,
         r"^X/Y: the points are collinear or coincident, so the rotation of the alignment is not determined"),
    ("alignment.apply_transform", "R, t, s", "a rotation, shape (3,), finite s > 0"):
        (lambda: alignment.apply_transform(POSES, 2.0 * np.eye(3), Z3), ValueError, "R must be a rotation matrix"),
    # ---- command line (exit status 2, the message on stderr)
    ("jaxvio demo", "--duration", "> 0"): (lambda: cli.main(["demo", "--duration", "-1"]), "exit status 2",
                                          "jaxvio demo: error: --duration must be positive"),
    ("jaxvio demo / run", "--chi2", "> 0 or off"): (lambda: cli.main(["demo", "--chi2", "-1"]), "exit status 2",
                                                   "--chi2: must be a positive number or 'off'"),
    ("jaxvio", "COMMAND", "a known command"): (lambda: cli.main(["fly"]), "exit status 2", "invalid choice: 'fly'"),
    # ---- 64-bit mode switched off after importing jaxvio
    (LS, X64, "on"): (without_x64(least_squares, f_lin, X3), RuntimeError, "least_squares: JAX 64-bit mode is off"),
    (PRE + " / integrate", X64, "on"): (without_x64(imu.integrate, T, ACC, GYR, Z3, Z3), RuntimeError,
                                        "integrate: JAX 64-bit mode is off"),
    (CJ, X64, "on"): (without_x64(check), RuntimeError, "check_jacobian: JAX 64-bit mode is off"),
    (SW, X64, "on"): (without_x64(window), RuntimeError, "solve_window: JAX 64-bit mode is off"),
    (INIT + " / add_frame", X64, "on"): (without_x64(frame), RuntimeError, "add_frame: JAX 64-bit mode is off"),
}


# ----------------------------------------------------------------------------- tests


def doc_rows():
    """``(entry point, argument, check) -> raises`` for each row of the checks table."""
    text = DOC.read_text(encoding="utf-8")
    table = text.split("<!-- checks:begin -->")[1].split("<!-- checks:end -->")[0]
    rows = {}
    for line in table.splitlines():
        if not line.startswith("|") or set(line) <= set("|-: ") or line.startswith("| entry point"):
            continue
        cells = [c.strip().replace("`", "") for c in line.strip().strip("|").split("|")]
        assert len(cells) == 4, line
        key = tuple(cells[:3])
        assert key not in rows, f"duplicate row {key}"
        rows[key] = cells[3]
    return rows


def test_docs_table_matches_cases():
    rows = doc_rows()
    missing = sorted(set(CASES) - set(rows))
    extra = sorted(set(rows) - set(CASES))
    assert not missing, f"cases without a row in docs/validation.md: {missing}"
    assert not extra, f"rows of docs/validation.md without a test case: {extra}"
    for key, (_, kind, _) in CASES.items():
        name = kind if isinstance(kind, str) else kind.__name__
        assert name in rows[key], f"{key}: docs say {rows[key]!r}, the check gives {name}"


@pytest.mark.parametrize("key", list(CASES), ids=[" | ".join(k) for k in CASES])
def test_check_fires_and_names_the_argument(key, capsys):
    call, kind, pattern = CASES[key]
    if kind == "exit status 2":
        try:
            status = call()
        except SystemExit as e:  # argparse
            status = e.code
        assert status == 2
        assert re.search(pattern, capsys.readouterr().err)
    elif issubclass(kind, Warning):
        with pytest.warns(kind, match=pattern):
            call()
    else:
        with pytest.raises(kind, match=pattern):
            call()


def test_quaternion_bands_normalize_silently_or_with_warning():
    from jaxvio.validate import unit_quaternions

    q = np.array([[1.0, 0, 0, 0], [0, 1.0 + 5e-7, 0, 0], [0, 0, 0.999, 0]])
    q_in = q.copy()
    with pytest.warns(QuaternionNormWarning, match="1 quaternion"):
        out = unit_quaternions(q, "q")
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    assert np.array_equal(q, q_in)  # a copy: the input is untouched
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        unit_quaternions(q[:2], "q")  # 5e-7 off: within atol_warn, normalized silently


def test_rejected_calls_leave_inputs_and_estimator_unchanged():
    est = estimator()
    before = (est.poses.copy(), est.sbs.copy(), est.times.copy(), est.n, est.prior.J.copy())
    seg = tuple(a.copy() for a in SEG)
    uv = with_(UV, (0, 0), np.nan)
    uv_in = uv.copy()
    with pytest.raises(ValueError, match=r"^add_frame: uv contains non-finite observations"):
        est.add_frame(0.05, seg, IDS, uv)
    assert all(np.array_equal(a, b) for a, b in zip(seg, SEG)) and np.array_equal(uv, uv_in, equal_nan=True)
    after = (est.poses, est.sbs, est.times, est.n, est.prior.J)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(before[:3], after[:3]))
    assert before[3] == after[3] and np.array_equal(before[4], after[4])
