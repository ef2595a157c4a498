"""Semi-real VIO: real IMU and real motion, synthetic camera observations.

*Semi-real* (also called *semi-synthetic*) evaluation feeds an estimator the real
inertial measurements of a recorded sequence together with **simulated** visual
measurements of synthetic landmarks, taken from the sequence's own ground-truth
camera poses.  The IMU keeps everything the real sensor has (vibration, bias drift,
timing, the ground truth's own errors); the camera part is controlled: known
calibration, no image processing, a chosen pixel noise, realistic track lengths and
optionally a fraction of outliers.  It measures the back end on real inertial data
without a visual front end.

Pipeline (:func:`prepare`, :func:`run_sequence`), on a
:class:`jaxvio.datasets.sequence.Sequence`:

1. **Frame times.**  The sequence's ``cam0`` stamps if it has them, else a grid at
   cam0's ``rate_hz`` (EuRoC: 20 Hz) from the first ground-truth stamp inside the
   IMU's span, in exact nanoseconds.  Only frames inside both the IMU and the
   ground-truth spans are kept, and none inside a ground-truth gap (two neighbouring
   ground-truth rows more than ``max_gt_gap`` apart, default 2.5 ground-truth
   periods).  ``start`` (seconds, or ``"motion"``: the first frame where the
   ground-truth speed exceeds 0.1 m/s) and ``duration`` pick the frames of the run.
2. **Ground truth at the frames.**  Position linear, orientation by slerp
   (:func:`jaxvio.runs.semireal_frames.interpolate_poses`); velocity and biases
   linear, from the ground-truth file when it has them.  A pose-only file (TUM) gives the velocity by central finite
   differences of its positions and zero biases; ``SemiRealSequence.velocity_source``
   and ``bias_source`` say which was used.
3. **Landmarks and tracks** (:func:`jaxvio.runs.semireal_features.synthesize_features`),
   unless the sequence has a ``features/data.csv``, which is then used as it is.  Camera poses
   ``T_wc = T_wb · T_bc`` with cam0's ``T_BS``; pinhole projection with cam0's
   ``fu, fv, cu, cv`` and resolution (distortion is not simulated: the observations
   are already on the normalized plane, as after undistortion).
4. **Estimator.**  :class:`jaxvio.vio.estimator.SlidingWindowEstimator` with the IMU noise of
   ``imu0/sensor.yaml``, initialized from the ground-truth state of the first frame;
   IMU-only dead reckoning from the same state; ATE (4-DoF and SE(3)) and RPE of the
   online estimate against the interpolated ground truth (:func:`jaxvio.runs.vio_run.run_frames`).

Steps 1 and 2 are :mod:`jaxvio.runs.semireal_frames`; the landmark and tracker model of
step 3, and its random streams, are :mod:`jaxvio.runs.semireal_features`.

Measured (``scripts/run_euroc.py --from-motion --tum``, seed 0, default settings;
ATE RMSE after 4-DoF alignment, online estimate; dead reckoning from the same state):

===========================================  ======  =========  ==========  ===============
run                                          frames  VIO ATE    RPE 1 s     dead reckoning
===========================================  ======  =========  ==========  ===============
V1_02 segment, 40 s, from t = 1.01 s            780  0.093 m    0.099 m     9.0 m
V1_02 segment, from motion (4.6 s)              707  0.070 m    0.051 m     7.2 m
V1_01_easy, RPNG 20 Hz ground truth, whole     2895  0.167 m    0.079 m     615 m
V1_01_easy, RPNG, from motion (5.3 s)          2789  0.143 m    0.033 m     457 m
V1_01_easy, ASL's TUM poses, from motion       2787  0.296 m    0.056 m     23 km
V1_01_easy, ASL's TUM poses, from t = 1.04 s   2872  diverged   (6.7 km)
===========================================  ======  =========  ==========  ===============

Where real IMU and ground truth disagree (same script): standing still, the
ground-truth orientation and accelerometer bias leave a horizontal specific-force
residual of 0.058 m/s² (0.34° of tilt) on V1_02 (|g| = 9.832 m/s² there), 0.038 m/s² on
V1_01 with RPNG's ground truth and 0.48 m/s² (2.8°) with ASL's original V1_01 poses;
the estimator settles on accelerometer biases 0.04-0.06 m/s² (RMS) away from the ground
truth's while it recovers the gyro biases to 0.5-1e-3 rad/s; no time offset between
gyro and ground-truth rotation beyond ±0.25 ms; no gaps in the ground-truth stamps.
With ASL's pose-only V1_01 ground truth the run starts at zero biases (true gyro z
bias 0.077 rad/s against a 0.01 rad/s prior) and a 2.8° tilt error while standing
still without parallax, and diverges; from the motion onset it runs.  Over a few
seconds from a ground-truth start, dead reckoning with the ground-truth biases is
already good: on 5.3 s of V1_02 from motion the VIO is 2.5-3.5 times better (0.017 to
0.023 m over seeds 0-3, against 0.058 m); over the whole runs it is 100 to 3700 times
better, because it stays bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import vio_run as _runs
from . import semireal_frames as _frames
from . import semireal_features as _features
from ..lie import pose
from ..datasets.sequence import Features, Sequence
from ..evaluation.imu_segments import segment_samples
from ..vio.estimator import WindowConfig
from ..vio import initialization as _init

__all__ = [
    "SemiRealSequence",
    "prepare",
    "run_sequence",
    "metrics",
]

# ---------------------------------------------------------------------------
# the prepared run
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SemiRealSequence:
    """A semi-real run's input, with the interface of :class:`jaxvio.sim.SimSequence`
    that :func:`jaxvio.runs.vio_run.run_frames` uses: ``t_cam`` (F,) [s since
    ``source.t0_ns``], ``cam_timestamps_ns`` (F,), ground truth at the frames
    (``body_poses`` (F, 7), ``cam_velocity``, ``cam_bias_acc``, ``cam_bias_gyro``
    (F, 3)), ``camera_poses`` (F, 7), the observations ``features`` (synthetic
    :class:`jaxvio.runs.semireal_features.FeatureTracks` or the file's, re-indexed to
    these frames), ``T_bc``, ``gravity``."""

    source: Sequence
    cam_timestamps_ns: np.ndarray
    t_cam: np.ndarray
    body_poses: np.ndarray
    camera_poses: np.ndarray
    cam_velocity: np.ndarray
    cam_bias_acc: np.ndarray
    cam_bias_gyro: np.ndarray
    features: object
    synthetic: bool
    velocity_source: str
    bias_source: str
    frame_info: dict

    @property
    def T_bc(self) -> np.ndarray:
        return self.source.T_bc

    @property
    def gravity(self) -> np.ndarray:
        return self.source.gravity

    @property
    def n_frames(self) -> int:
        return int(self.t_cam.shape[0])

    def imu_noise_model(self):
        return self.source.noise

    def speed_bias(self, j: int) -> np.ndarray:
        """Ground-truth speed-bias ``[v, b_a, b_g]`` (9,) at frame ``j``."""
        return np.concatenate([self.cam_velocity[j], self.cam_bias_acc[j], self.cam_bias_gyro[j]])

    def frame(self, j: int):
        """``(landmark_ids, uv)`` of frame ``j``."""
        return self.features.frame_observations(j)

    def imu_segment(self, t0: float, t1: float):
        """Real IMU samples over ``[t0, t1]`` with interpolated end samples (an IMU
        sample within 1 µs of an end is used as it is): ``(t, acc, gyr)``."""
        imu = self.source.imu
        t, a, g, _ = segment_samples(imu.t, imu.acc, imu.gyro, t0, t1, "interpolate", 1e-6)
        return t, a, g


def _file_features(seq: Sequence, stamps: np.ndarray) -> Features:
    """The sequence's own features restricted to ``stamps``, frames re-indexed."""
    f = seq.features
    j = np.searchsorted(stamps, f.timestamps_ns)
    keep = (j < stamps.size) & (stamps[np.minimum(j, stamps.size - 1)] == f.timestamps_ns)
    return Features(f.timestamps_ns[keep], j[keep].astype(np.int64), f.landmark[keep], f.uv[keep], f.path)


def _is_number(x) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating))


def _select(stamps, t, speed, start, duration, path):
    """Indices of the frames from ``start`` for ``duration`` seconds (see :func:`prepare`)."""
    if isinstance(start, str):
        if start != "motion":
            raise ValueError(f"start must be a number of seconds or 'motion', got {start!r}")
        moving = np.flatnonzero(speed > MOTION_SPEED)
        if moving.size == 0:
            raise ValueError(f"{path}: start='motion' but the ground-truth speed never exceeds {MOTION_SPEED} m/s")
        first = int(moving[0])
    else:
        if not _is_number(start) or not (math.isfinite(start) and start >= 0):
            raise ValueError(f"start must be a non-negative number of seconds or 'motion', got {start!r}")
        first = int(np.searchsorted(t, t[0] + start - 1e-9))
    last = t.size
    if duration is not None:
        if not _is_number(duration) or not (duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        last = int(np.searchsorted(stamps, stamps[min(first, t.size - 1)] + int(round(duration * 1e9)), side="right"))
    if last - first < 2:
        raise ValueError(f"{path}: fewer than two camera frames between start={start!r} and duration={duration!r} "
                         f"(frames span {t[0]:.3f} to {t[-1]:.3f} s)")
    return np.arange(first, last)


#: Ground-truth speed [m/s] above which ``start="motion"`` considers the body moving.
MOTION_SPEED = 0.1


def prepare(seq: Sequence, *, seed: int = 0, duration: float | None = None, start: float | str = 0.0,
            rate_hz: float | None = None, max_gt_gap: float | None = None, **feature_options) -> SemiRealSequence:
    """Frame times, ground truth at the frames and observations for a semi-real run
    (module docstring, steps 1-3).

    ``start``: seconds after the first usable frame at which the run begins, or
    ``"motion"``: the first frame where the ground-truth speed exceeds
    :data:`MOTION_SPEED` (EuRoC sequences begin standing still for several seconds;
    the estimator has no zero-velocity detection and cannot triangulate without
    translation, so it is IMU-only until the camera moves).  ``duration``: seconds
    from the first frame of the run.  ``feature_options`` go to
    :func:`jaxvio.runs.semireal_features.synthesize_features` (``ValueError`` if the
    sequence has its own features).
    """
    if not isinstance(seq, Sequence):
        raise ValueError(f"seq must be a jaxvio.datasets.sequence.Sequence (load_sequence), got {type(seq).__name__}")
    if seq.features is not None and feature_options:
        raise ValueError(f"{seq.path} has its own features (features/data.csv); feature options "
                         f"{sorted(feature_options)} do not apply")
    all_stamps, info = _frames.frame_times(seq, rate_hz=rate_hz, max_gt_gap=max_gt_gap)
    t_all = (all_stamps - np.int64(seq.t0_ns)).astype(np.float64) / 1e9
    poses, v, ba, bg, v_src, b_src = _frames.ground_truth_at(seq, t_all)
    keep = _select(all_stamps, t_all, np.linalg.norm(v, axis=1), start, duration, seq.path)
    stamps, t, poses, v, ba, bg = (a[keep] for a in (all_stamps, t_all, poses, v, ba, bg))
    info = {**info, "start": start if isinstance(start, str) else float(start), "t_first": float(t[0]),
            "t_last": float(t[-1]), "duration": None if duration is None else float(duration)}
    cams = pose.camera_from_body(poses, seq.T_bc)  # T_wc = T_wb · T_bc
    if seq.features is not None:
        feats, synthetic = _file_features(seq, stamps), False
    else:
        c = seq.camera
        feats = _features.synthesize_features(cams, c.intrinsics, c.resolution, seed=seed, **feature_options)
        synthetic = True
    return SemiRealSequence(seq, stamps, t, poses, cams, v, ba, bg, feats, synthetic, v_src, b_src, info)


def _bias_comparison(result) -> dict:
    """Online bias estimates against the ground-truth biases at the same frames."""
    sr = result["seq"]
    est = np.array([f.speed_bias for f in result["estimator"].online])
    frames = result["frames"]
    ba_gt, bg_gt = sr.cam_bias_acc[frames], sr.cam_bias_gyro[frames]
    half = len(frames) // 2
    return dict(
        source=sr.bias_source,
        acc_gt_final=ba_gt[-1].tolist(), acc_est_final=est[-1, 3:6].tolist(),
        gyro_gt_final=bg_gt[-1].tolist(), gyro_est_final=est[-1, 6:9].tolist(),
        acc_rmse_second_half=float(np.sqrt(np.mean(np.sum((est[half:, 3:6] - ba_gt[half:]) ** 2, axis=1)))),
        gyro_rmse_second_half=float(np.sqrt(np.mean(np.sum((est[half:, 6:9] - bg_gt[half:]) ** 2, axis=1)))),
    )


#: Seconds of IMU at rest that ``init="static"`` uses (those before the first frame where
#: the file has them, else those after it).
STATIC_SECONDS = 1.0
INITS = ("groundtruth", "static", "auto")


def static_start(sr: SemiRealSequence, seconds: float = STATIC_SECONDS):
    """``(StaticInit, description)`` of the first frame of ``sr`` from ``seconds`` of IMU
    at rest (:func:`jaxvio.vio.initialization.static_initialize`), the samples up to the first
    frame where the file has them, else those from it on; ``ValueError`` (what failed) if
    the body does not rest there."""
    t_first, imu_t = float(sr.t_cam[0]), sr.source.imu.t
    a = max(t_first - seconds, float(imu_t[0]))
    if t_first - a < 0.5 * seconds:
        a = t_first
    t, acc, gyr = sr.imu_segment(a, a + seconds)
    try:
        s = _init.static_initialize(t, acc, gyr, noise=sr.imu_noise_model(), gravity=sr.gravity, duration=seconds)
    except ValueError as e:
        raise ValueError(f"{sr.source.path}: init='static' at the first frame (t = {t_first:.2f} s): {e}") from None
    where = "before" if a < t_first else "after"
    return s, (f"static, from {s.samples} IMU samples at rest {where} the first frame: tilt from gravity "
               f"(standard error {np.degrees(s.tilt_sigma):.2f}°), yaw 0, p = v = 0, "
               f"b_g = {np.round(s.speed_bias[6:], 4)}, "
               f"b_a along gravity {s.acc_norm - np.linalg.norm(sr.gravity):+.3f} m/s²")


def run_sequence(seq: Sequence, config: WindowConfig = WindowConfig(), seed: int = 0, duration: float | None = None,
                 progress=None, *, start: float | str = 0.0, init: str = "groundtruth", **options) -> dict:
    """Semi-real VIO on a loaded sequence (module docstring): returns the dict of
    :func:`jaxvio.runs.vio_run.run_frames` (so ``runs.report`` and ``runs.plot`` apply) plus
    ``description``, ``initialization``, ``features`` (summary), ``bias`` (online
    estimate vs ground-truth biases), ``frame_info`` and ``health`` (the estimator's health
    monitor, :func:`jaxvio.vio.estimator.health.summarize`: ``ok`` false when a check fired).  A sequence with a
    ``features/data.csv`` uses those features; otherwise they are synthesized with
    ``seed`` and ``options``; ``start`` and ``duration`` pick the frames (:func:`prepare`).
    ``init``: ``"groundtruth"`` (the ground-truth state of the first frame),
    ``"static"`` (:func:`static_start`: no ground truth; the body must rest there) or
    ``"auto"`` (static where the body rests at the first frame, else the ground truth's,
    the reason in ``initialization``: a dynamic initialization is not built yet)."""
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    sr = prepare(seq, seed=seed, duration=duration, start=start, **options)
    initial, how = None, None
    if init in ("static", "auto"):
        try:
            s, how = static_start(sr)
            initial = (s.pose, s.speed_bias)
        except ValueError as e:
            if init == "static":
                raise
            why = str(e).split("static initialization: ")[-1].split(";")[0]
            how = (f"ground-truth state of the first frame (init='auto': not at rest there, {why}; a dynamic "
                   "initialization is not built yet)")
    result = _runs.run_frames(sr, list(range(sr.n_frames)), config, progress, initial=initial)
    kind = "synthetic features" if sr.synthetic else f"features from {sr.features.path}"
    if sr.synthetic:
        fs = sr.features.summary()
        kind += (f" ({fs['points']} points, {fs['features_per_frame_median']:.0f} tracked per frame, mean track "
                 f"{fs['mean_track_length']:.1f} frames, {sr.features.settings['pixel_noise_px']:g} px noise, "
                 f"{fs['outliers']} outliers)")
    else:
        per = np.bincount(sr.features.frame, minlength=sr.n_frames)
        fs = dict(observations=len(sr.features), features_per_frame_median=float(np.median(per)),
                  tracks=int(np.unique(sr.features.landmark).size))
    result.update(
        description=(f"{result['span']:.1f} s of {seq.name} from t = {sr.t_cam[0]:.2f} s (real IMU, {sr.n_frames} "
                     f"frames; {kind})"),
        initialization=how or (f"ground-truth state of the first frame: pose (interpolated), velocity from "
                               f"{sr.velocity_source}, biases from {sr.bias_source}"),
        features=fs, frame_info=sr.frame_info,
    )
    result["bias"] = _bias_comparison(result)
    result["health"] = result["estimator"].diagnostics.health_summary()
    return result


# ---------------------------------------------------------------------------
# reporting
# ---------------------------------------------------------------------------


def _ate_dict(a) -> dict:
    return {"trans_m": a.trans.as_dict(), "rot_deg": a.rot.as_dict()}


def _rpe_dict(r) -> dict:
    return {"delta_s": float(r.delta), "trans_m": r.trans.as_dict(), "rot_deg": r.rot.as_dict()}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if x is None or isinstance(x, (str, int, bool)):
        return x
    return repr(x)


def metrics(result, **settings) -> dict:
    """The JSON-ready summary of a :func:`run_sequence` result: ATE / RPE of the
    estimate and of dead reckoning, biases, features, timings (:func:`jaxvio.runs.vio_run.timings`),
    the estimator's counters and health (``estimator.health``,
    :func:`jaxvio.vio.estimator.health.summarize`) and ``settings`` (with the window
    configuration)."""
    import dataclasses

    sr, est = result["seq"], result["estimator"]
    src = sr.source
    log = est.diagnostics
    status = np.bincount(np.asarray(log.status, dtype=np.int64)) if log.status else np.zeros(0, np.int64)
    cfg = {f.name: getattr(est.cfg, f.name) for f in dataclasses.fields(est.cfg)}
    cfg["health"] = dataclasses.asdict(est.cfg.health)
    return _jsonable(dict(
        sequence=dict(path=src.path, layout=src.layout, groundtruth=src.groundtruth.path, t0_ns=int(src.t0_ns),
                      frames=len(result["frames"]), span_s=result["span"], synthetic_features=sr.synthetic,
                      frame_selection=sr.frame_info, features=result["features"],
                      feature_settings=sr.features.settings if sr.synthetic else None),
        initialization=result["initialization"],
        vio=dict(ate_4dof=_ate_dict(result["ate_4dof"]), ate_se3=_ate_dict(result["ate_se3"]),
                 rpe=_rpe_dict(result["rpe"])),
        dead_reckoning=dict(ate_4dof=_ate_dict(result["dr_ate_4dof"]), ate_se3=_ate_dict(result["dr_ate_se3"]),
                            rpe=_rpe_dict(result["dr_rpe"])),
        bias=result["bias"],
        timings_s=_runs.timings(result),
        estimator=dict(non_keyframes_dropped=log.dropped, landmarks_removed_by_gate=log.landmarks_removed,
                       solve_status_counts={int(k): int(v) for k, v in enumerate(status) if v},
                       health=log.health_summary()),
        settings={**settings, "window": cfg},
    ))
