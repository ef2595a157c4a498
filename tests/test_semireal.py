"""Sequence folders (``jaxvio.datasets.sequence``) and semi-real VIO (``jaxvio.runs.semireal``)."""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxvio  # noqa: F401  (float64)
from jaxvio.lie import pose, so3
from jaxvio.lie.interpolation import interpolate_poses, interpolate_rows
from jaxvio.runs import vio_run as runs, semireal, semireal_features, semireal_frames
from jaxvio import sim
from jaxvio.datasets import euroc
from jaxvio.datasets import sequence as S

SEGMENT = euroc.DATA_DIR / "V1_02_segment"


@pytest.fixture(scope="module")
def sim_seq():
    return sim.simulate(duration=1.0, seed=3)


@pytest.fixture(scope="module")
def segment():
    return S.load_sequence(SEGMENT)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    for p in dst.rglob("*"):
        os.chmod(p, 0o755 if p.is_dir() else 0o644)
    return dst


# ---------------------------------------------------------------------------
# the on-disk format
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("t0_ns", [0, 1403715273262142976])
def test_write_load_round_trip(tmp_path, sim_seq, t0_ns):
    s = sim_seq
    before = s.obs_uv.copy()
    mav0 = S.write_sequence(tmp_path / "seq", s, t0_ns=t0_ns)
    assert mav0 == tmp_path / "seq" / "mav0"
    for f in ("imu0/data.csv", "imu0/sensor.yaml", "state_groundtruth_estimate0/data.csv", "cam0/sensor.yaml",
              "cam0/data.csv", "features/data.csv", "jaxvio.yaml"):
        assert (mav0 / f).is_file(), f
    q = S.load_sequence(tmp_path / "seq")
    assert q.layout == "asl" and q.t0_ns == t0_ns
    np.testing.assert_array_equal(q.imu.timestamps_ns, t0_ns + np.round(s.t_imu * 1e9).astype(np.int64))
    np.testing.assert_allclose(q.imu.t, s.t_imu, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(q.imu.gyro, s.gyro)  # values are written with repr(): exact round trip
    np.testing.assert_array_equal(q.imu.acc, s.acc)
    g = q.groundtruth
    np.testing.assert_array_equal(g.p, s.p)
    np.testing.assert_array_equal(g.q, s.q)
    np.testing.assert_array_equal(g.v, s.v)
    np.testing.assert_array_equal(g.bias_acc, s.bias_acc)
    np.testing.assert_array_equal(g.bias_gyro, s.bias_gyro)
    np.testing.assert_allclose(q.t_cam, s.t_cam, rtol=0, atol=1e-9)  # 30 Hz stamps rounded to whole ns
    f = q.features
    np.testing.assert_array_equal(f.frame, s.obs_frame)
    np.testing.assert_array_equal(f.landmark, s.obs_landmark)
    np.testing.assert_array_equal(f.uv, s.obs_uv)
    ids, uv = f.frame_observations(7)
    ids_s, uv_s = s.frame(7)
    np.testing.assert_array_equal(ids, ids_s)
    np.testing.assert_array_equal(uv, uv_s)
    np.testing.assert_allclose(np.asarray(pose.to_matrix(q.T_bc)), np.asarray(pose.to_matrix(s.T_bc)), atol=1e-12)
    assert q.noise == s.imu_noise_model()
    np.testing.assert_array_equal(q.gravity, s.gravity)
    assert q.camera_rate == s.camera_rate and tuple(q.camera.resolution) == (s.width, s.height)
    np.testing.assert_array_equal(q.camera.intrinsics, [s.focal, s.focal, s.cx, s.cy])
    assert q.meta["seed"] == 3 and q.meta["scenario"] == "standard"
    np.testing.assert_array_equal(s.obs_uv, before)  # the input is not modified


def test_write_rejects_what_is_not_a_sim_sequence(tmp_path, sim_seq):
    with pytest.raises(ValueError, match="sim_seq must be a jaxvio.sim.SimSequence"):
        S.write_sequence(tmp_path, {"t_imu": []})
    with pytest.raises(ValueError, match="t0_ns"):
        S.write_sequence(tmp_path, sim_seq, t0_ns=-5)


def test_load_flat_euroc_folder_with_shipped_sensors(segment):
    q = segment
    assert q.layout == "flat" and q.cam_timestamps_ns is None and q.features is None
    assert Path(q.groundtruth.path).name == "gt0.csv" and q.groundtruth.v is not None
    cam = euroc.read_sensor_yaml(euroc.shipped("sensors", "cam0_sensor.yaml"))
    np.testing.assert_allclose(np.asarray(pose.to_matrix(q.T_bc)), cam.T_BS, atol=1e-8)
    assert q.noise == euroc.read_sensor_yaml(euroc.shipped("sensors", "imu0_sensor.yaml")).imu_noise()
    assert q.camera_rate == 20.0
    np.testing.assert_array_equal(q.gravity, [0.0, 0.0, 9.81])
    assert q.groundtruth.t0_ns == q.imu.t0_ns and q.groundtruth.t[0] == pytest.approx(1.01)


def test_load_names_what_is_missing(tmp_path, sim_seq):
    with pytest.raises(FileNotFoundError, match=r"nowhere: not found; expected a sequence folder"):
        S.load_sequence(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"empty: no IMU data; expected mav0/imu0/data.csv"):
        S.load_sequence(tmp_path / "empty")
    S.write_sequence(tmp_path / "a", sim_seq)
    (tmp_path / "a" / "mav0" / "state_groundtruth_estimate0" / "data.csv").unlink()
    with pytest.raises(FileNotFoundError, match=r"state_groundtruth_estimate0/data.csv: not found; expected the gr"):
        S.load_sequence(tmp_path / "a")
    flat = tmp_path / "flat"
    flat.mkdir()
    shutil.copy(SEGMENT / "imu0.csv", flat / "imu0.csv")
    with pytest.raises(FileNotFoundError, match=r"no ground truth found; expected gt0.csv"):
        S.load_sequence(flat)
    with pytest.raises(FileNotFoundError, match=r"sensors folder not found"):
        S.load_sequence(SEGMENT, sensors=tmp_path / "nosensors")
    with pytest.raises(FileNotFoundError, match=r"missing.csv: not found; expected a ground-truth file"):
        S.load_sequence(SEGMENT, groundtruth="missing.csv")


def test_load_reports_malformed_files_with_line(tmp_path, sim_seq):
    S.write_sequence(tmp_path / "a", sim_seq)
    mav0 = tmp_path / "a" / "mav0"
    imu_csv = mav0 / "imu0" / "data.csv"
    lines = imu_csv.read_text().splitlines()
    good = list(lines)
    lines[4] = lines[4].replace(",", ",nan,", 1)
    imu_csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"imu0/data.csv:5: expected 7 columns"):
        S.load_sequence(tmp_path / "a")
    imu_csv.write_text("\n".join(good) + "\n")
    feats = mav0 / "features" / "data.csv"
    rows = feats.read_text().splitlines()
    bad = list(rows)
    bad[3] = "12345," + bad[3].split(",", 1)[1]  # not a frame time
    feats.write_text("\n".join(bad) + "\n")
    with pytest.raises(ValueError, match=r"features/data.csv:4: timestamp 12345 is not a frame time"):
        S.load_sequence(tmp_path / "a")
    feats.write_text("\n".join(rows + [rows[2]]) + "\n")  # row 3 again at the end
    with pytest.raises(ValueError, match=r"appears twice"):
        S.load_sequence(tmp_path / "a")
    bad = list(rows)
    bad[2] = ",".join([bad[2].split(",")[0], "2.5"] + bad[2].split(",")[2:])
    feats.write_text("\n".join(bad) + "\n")
    with pytest.raises(ValueError, match=r"features/data.csv:3: landmark_id 2.5 is not a non-negative integer"):
        S.load_sequence(tmp_path / "a")
    feats.write_text("\n".join(rows) + "\n")
    (mav0 / "jaxvio.yaml").write_text("gravity: 9.81\n")
    with pytest.raises(ValueError, match=r"gravity must be a list of three numbers"):
        S.load_sequence(tmp_path / "a")


# ---------------------------------------------------------------------------
# interpolation and frame times
# ---------------------------------------------------------------------------


def test_interpolate_poses_is_slerp():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    q0 = np.asarray(so3.exp(np.array([0.3, -0.1, 0.2])))
    q1 = np.asarray(so3.mul(q0, so3.exp(0.8 * axis)))
    P = np.array([np.r_[0.0, 0.0, 0.0, q0], np.r_[2.0, -4.0, 1.0, -q1]])  # -q1: the same rotation, other sign
    out = interpolate_poses([1.0, 3.0], P, [1.0, 1.5, 3.0])
    np.testing.assert_allclose(out[0], P[0], atol=1e-15)
    np.testing.assert_allclose(out[1, :3], [0.5, -1.0, 0.25])
    np.testing.assert_allclose(out[1, 3:], so3.mul(q0, so3.exp(0.2 * axis)), atol=1e-14)  # a quarter of the angle
    rel = so3.mul(so3.conj(q1), out[2, 3:])
    assert abs(abs(float(rel[0])) - 1.0) < 1e-14
    with pytest.raises(ValueError, match="no extrapolation"):
        interpolate_poses([1.0, 3.0], P, [3.5])


def test_frame_times_on_the_shipped_segment(segment):
    stamps, info = semireal_frames.frame_times(segment)
    gt = segment.groundtruth.timestamps_ns
    assert stamps[0] == gt[0] and np.all(np.diff(stamps) == 50_000_000)  # 20 Hz, exact nanoseconds
    assert np.isin(stamps, gt).all()  # 40 Hz ground truth: every second row
    assert stamps[-1] <= min(gt[-1], segment.imu.timestamps_ns[-1])
    assert info["n_gt_gaps"] == 0 and info["in_gt_gaps"] == 0 and info["gt_rate_hz"] == pytest.approx(40.0)
    # a ground-truth gap of 0.5 s: the frames inside it are dropped and counted
    g = segment.groundtruth
    keep = (g.t < 3.0) | (g.t > 3.5)
    cut = dataclasses.replace(g, **{k: getattr(g, k)[keep] for k in
                                    ("timestamps_ns", "t", "p", "q", "v", "bias_gyro", "bias_acc")})
    stamps2, info2 = semireal_frames.frame_times(dataclasses.replace(segment, groundtruth=cut))
    t2 = (stamps2 - segment.t0_ns) / 1e9
    assert info2["n_gt_gaps"] == 1 and info2["in_gt_gaps"] == 10
    assert not np.any((t2 > 3.0) & (t2 < 3.5)) and stamps2.size == stamps.size - 10


def test_prepare_selects_frames_and_initial_state(segment):
    sr = semireal.prepare(segment, start="motion", duration=1.0, n_landmarks=500)
    speed = np.linalg.norm(sr.cam_velocity, axis=1)
    assert speed[0] > semireal.MOTION_SPEED and sr.t_cam[-1] - sr.t_cam[0] == pytest.approx(1.0)
    assert sr.n_frames == 21 and sr.velocity_source == "ground truth" and sr.bias_source == "ground truth"
    g = segment.groundtruth
    k = np.searchsorted(g.timestamps_ns, sr.cam_timestamps_ns[0])
    np.testing.assert_allclose(sr.body_poses[0], g.poses[k], atol=1e-15)  # on a ground-truth row
    np.testing.assert_allclose(sr.speed_bias(0), g.speed_bias[k], atol=1e-15)
    t, acc, gyr = sr.imu_segment(sr.t_cam[0], sr.t_cam[1])
    assert t[0] == sr.t_cam[0] and t[-1] == sr.t_cam[1] and len(t) == 11  # 50 ms of 200 Hz samples
    with pytest.raises(ValueError, match="start must be"):
        semireal.prepare(segment, start="later")
    with pytest.raises(ValueError, match="duration must be a positive"):
        semireal.prepare(segment, duration=0.0)
    with pytest.raises(ValueError, match="fewer than two camera frames"):
        semireal.prepare(segment, start=100.0)
    with pytest.raises(ValueError, match="unknown feature option"):
        semireal.prepare(segment, n_points=5)


def test_pose_only_ground_truth_uses_finite_differences_and_zero_biases(tmp_path, segment):
    g = segment.groundtruth
    path = tmp_path / "gt_tum.txt"
    euroc.write_tum(path, g.timestamps_ns, g.p, g.q)
    q = S.load_sequence(SEGMENT, groundtruth=path)
    assert q.groundtruth.v is None
    sr = semireal.prepare(q, start="motion", duration=1.0, n_landmarks=200)
    ref = semireal.prepare(segment, start="motion", duration=1.0, n_landmarks=200)
    assert sr.bias_source.startswith("zero") and sr.velocity_source.startswith("central finite differences")
    np.testing.assert_array_equal(sr.cam_bias_acc, 0.0)
    np.testing.assert_allclose(sr.body_poses, ref.body_poses, atol=1e-8)
    assert np.abs(sr.cam_velocity - ref.cam_velocity).max() < 0.05  # [m/s]: 40 Hz differences vs ASL's v


# ---------------------------------------------------------------------------
# synthetic features
# ---------------------------------------------------------------------------


def _static_cameras(n):
    return np.tile(np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (n, 1))


INTR = np.array([458.654, 457.296, 367.215, 248.375])
RES = (752, 480)


def test_observations_reproject_from_the_ground_truth_poses(segment):
    sr = semireal.prepare(segment, duration=2.0, start="motion", pixel_noise_px=0.0, n_landmarks=1500)
    cams = sr.camera_poses
    T_wc = jax.vmap(pose.compose, in_axes=(0, None))(sr.body_poses, segment.T_bc)
    np.testing.assert_allclose(cams, np.asarray(T_wc), atol=1e-14)
    f = sr.features
    Xc = np.asarray(jax.vmap(lambda T, X: pose.act(pose.inverse(T), X))(cams[f.frame], f.points[f.point]))
    np.testing.assert_allclose(f.uv, Xc[:, :2] / Xc[:, 2:3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(f.uv, f.uv_true)
    o = f.settings
    assert np.all((Xc[:, 2] > o["min_depth"]) & (Xc[:, 2] < o["max_depth"]))
    px = f.uv * INTR[:2] + INTR[2:]
    assert np.all((px >= 0) & (px < RES))
    per_frame = np.bincount(f.frame, minlength=sr.n_frames)
    assert per_frame.max() <= o["max_features"] and per_frame.min() >= 100
    assert np.unique(np.stack([f.frame, f.track], 1), axis=0).shape[0] == len(f)  # one observation per track and frame
    ids, uv = sr.frame(3)
    np.testing.assert_array_equal(ids, f.track[f.frame == 3])


def test_track_lengths_are_geometric_and_end_with_visibility():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-2, 2, 400), rng.uniform(-1.2, 1.2, 400), rng.uniform(3, 6, 400)])
    F, L = 300, 8.0
    f = semireal_features.synthesize_features(_static_cameras(F), INTR, RES, seed=1, points=pts, mean_track_length=L,
                                     max_features=100)
    assert np.all(np.bincount(f.frame) == 100)  # enough visible points: the tracker keeps 100 tracks
    for tid in np.unique(f.track)[:500]:  # a track lives in consecutive frames
        fr = f.frame[f.track == tid]
        assert np.all(np.diff(fr) == 1)
    last = np.zeros(f.track.max() + 1, np.int64)
    np.maximum.at(last, f.track, f.frame)
    lengths = f.track_lengths()
    done = lengths[last < F - 1]  # tracks that broke (every point stays visible)
    assert done.size > 3000
    assert abs(done.mean() - L) < 0.4  # geometric with mean L (std of the mean ~0.13)
    assert abs(np.mean(done == 1) - 1 / L) < 0.02
    # a camera sliding sideways: points leave the view and their tracks end
    moving = _static_cameras(60)
    moving[:, 0] = np.linspace(0.0, 6.0, 60)
    g = semireal_features.synthesize_features(moving, INTR, RES, seed=2, points=pts, mean_track_length=1e9)
    Xc = pts[g.point] - moving[g.frame, :3]
    assert np.all(Xc[:, 2] > 0) and np.abs(g.uv - Xc[:, :2] / Xc[:, 2:3]).max() < 5 / INTR[0]  # noisy, in view
    assert g.n_visible[-1] < g.n_visible[0]


def test_outlier_fraction_and_pixel_noise():
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-2, 2, 300), rng.uniform(-1.2, 1.2, 300), rng.uniform(3, 6, 300)])
    f = semireal_features.synthesize_features(_static_cameras(50), INTR, RES, seed=4, points=pts, pixel_noise_px=0.0,
                                     outlier_fraction=0.1)
    assert f.outlier.sum() == round(0.1 * len(f))
    np.testing.assert_array_equal(f.uv[~f.outlier], f.uv_true[~f.outlier])
    err_px = np.linalg.norm((f.uv - f.uv_true) * INTR[:2], axis=1)
    assert np.median(err_px[f.outlier]) > 50  # random pixels, far from the true ones
    px = f.uv[f.outlier] * INTR[:2] + INTR[2:]
    assert np.all((px >= 0) & (px < RES))
    g = semireal_features.synthesize_features(_static_cameras(50), INTR, RES, seed=4, points=pts, pixel_noise_px=1.0)
    d = (g.uv - g.uv_true) * INTR[:2]
    np.testing.assert_allclose(d.std(axis=0), 1.0, rtol=0.03)
    assert abs(d.mean()) < 0.02
    with pytest.raises(ValueError, match="outlier_fraction"):
        semireal_features.synthesize_features(_static_cameras(5), INTR, RES, outlier_fraction=1.5)
    with pytest.raises(ValueError, match="mean_track_length"):
        semireal_features.synthesize_features(_static_cameras(5), INTR, RES, mean_track_length=0.5)


def test_room_points_keep_clear_of_the_path():
    cams = _static_cameras(20)
    cams[:, 0] = np.linspace(-1.0, 1.0, 20)
    f = semireal_features.synthesize_features(cams, INTR, RES, seed=0, n_landmarks=800, margin=2.0, clearance=0.5)
    P = f.points
    assert P.shape == (800, 3)
    assert np.all(P >= cams[:, :3].min(0) - 2.0 - 1e-12) and np.all(P <= cams[:, :3].max(0) + 2.0 + 1e-12)
    on_wall = np.any(np.isclose(P, cams[:, :3].min(0) - 2.0) | np.isclose(P, cams[:, :3].max(0) + 2.0), axis=1)
    assert on_wall.sum() == 400
    d = np.linalg.norm(P[~on_wall, None, :] - cams[None, :, :3], axis=2).min(axis=1)
    assert d.min() >= 0.5


# ---------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_sim_folder_run_equals_the_demo(tmp_path):
    """write_sequence -> load_sequence -> run_sequence reproduces runs.run_simulated: the
    folder carries everything the estimator uses (samples, stamps to 1 ns, features, noise)."""
    S.write_sequence(tmp_path / "sim", sim.simulate(duration=0.5, seed=0))
    r = semireal.run_sequence(S.load_sequence(tmp_path / "sim"))
    ref = runs.run_simulated(duration=0.5, seed=0)
    assert not r["seq"].synthetic and len(r["frames"]) == len(ref["frames"]) == 16
    np.testing.assert_allclose(r["estimate"], ref["estimate"], atol=1e-6)
    # the reference is the 200 Hz ground truth interpolated to the 30 Hz frames (linear in position: error
    # up to |a| dt^2 / 8 = 3e-5 m for the standard sequence's 9.9 m/s^2 vertical acceleration) vs analytic
    np.testing.assert_allclose(r["reference"], ref["reference"], atol=5e-5)
    assert r["ate_4dof"].rmse == pytest.approx(ref["ate_4dof"].rmse, abs=5e-5)


@pytest.mark.slow
def test_semireal_vio_on_the_shipped_segment(segment):
    """Real EuRoC IMU (V1_02, 5.3 s from take-off), synthetic features from ground truth.

    Measured (seed 0): VIO ATE 4-DoF 0.018 m, SE(3) 0.018 m, RPE 1 s 0.025 m; dead
    reckoning from the same ground-truth state 0.058 m.  From the first frame instead
    (t = 1.01 s, 3.6 s standing still, no parallax) both drift together while standing:
    0.11 m vs 0.41 m.
    """
    r = semireal.run_sequence(segment, start="motion")
    assert r["seq"].synthetic and len(r["frames"]) == 107
    vio, dr = r["ate_4dof"].rmse, r["dr_ate_4dof"].rmse
    assert vio <= 0.03, vio
    assert dr >= 2.0 * vio, (vio, dr)
    assert r["ate_se3"].rmse <= 0.03 and r["rpe"].trans.rmse <= 0.04
    assert r["rpe"].rot.rmse < 0.5  # deg
    b = r["bias"]  # gyro bias of ASL's ground truth, recovered to ~1e-3 rad/s
    assert b["gyro_rmse_second_half"] < 3e-3
    m = semireal.metrics(r, seed=0)
    assert m["vio"]["ate_4dof"]["trans_m"]["rmse"] == pytest.approx(vio)
    assert m["sequence"]["frames"] == 107 and m["timings_s"]["solve_median"] > 0


def test_static_initialization_runs_the_segment_from_its_first_frame_without_ground_truth(segment):
    """No ground truth at the start: the first frame's state (t = 1.01 s) from the second
    of IMU at rest before it (:func:`jaxvio.runs.semireal.static_start`), then the whole
    segment, 3.6 s of it standing still.  Measured (seed 0): ATE 4-DoF 0.042 m, where the
    ground-truth start gives 0.11 m (test above: standing still, both drift; ASL's first
    state is a batch estimate's); issue 15 asks ≤ 0.10 m.  The gyro bias ends within
    1 mrad/s of ASL's."""
    r = semireal.run_sequence(segment, init="static")
    assert r["initialization"].startswith("static, from 201 IMU samples at rest before the first frame")
    assert len(r["frames"]) == 180 and r["estimator"].solve_summary()["failed"] == 0
    assert r["ate_4dof"].rmse <= 0.10, r["ate_4dof"].rmse
    b = r["bias"]
    np.testing.assert_allclose(b["gyro_est_final"], b["gyro_gt_final"], atol=2e-3)


def test_static_initialization_refuses_a_first_frame_in_motion(segment):
    with pytest.raises(ValueError, match=r"init='static' at the first frame \(t = .* s\): static initialization: "
                                         r"the IMU is not at rest"):
        semireal.run_sequence(segment, init="static", start="motion")
    with pytest.raises(ValueError, match=r"init must be one of \('groundtruth', 'static', 'auto'\)"):
        semireal.run_sequence(segment, init="imu")


def test_interpolate_rows_is_linear_between_samples_and_refuses_to_extrapolate():
    t_src = np.array([0.0, 1.0, 3.0])
    x = np.array([[0.0, 10.0], [2.0, 10.0], [6.0, -10.0]])
    out = interpolate_rows(t_src, x, [0.0, 0.5, 2.0, 3.0])
    np.testing.assert_allclose(out, [[0.0, 10.0], [1.0, 10.0], [4.0, 0.0], [6.0, -10.0]], atol=1e-15)
    for bad in ([3.5], [-0.1], [np.nan]):
        with pytest.raises(ValueError, match="no extrapolation"):
            interpolate_rows(t_src, x, bad)
    with pytest.raises(ValueError, match="strictly increasing"):
        interpolate_rows([0.0, 0.0, 1.0], x, [0.5])
    with pytest.raises(ValueError, match="samples must be"):
        interpolate_rows(t_src, x[:2], [0.5])
