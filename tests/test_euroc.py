"""Tests of the EuRoC / TUM readers ``jaxvio.datasets.euroc``."""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import numpy as np
import pytest

from jaxvio.datasets import euroc

SLICE = euroc.DATA_DIR / "V1_02_segment"
SENSORS = euroc.DATA_DIR / "sensors"


def _shared_euroc() -> Path | None:
    """The full EuRoC files of the project's shared data, if present (next to the repo)."""
    candidates = []
    if os.environ.get("JAXVIO_SHARED_DATA"):
        candidates.append(Path(os.environ["JAXVIO_SHARED_DATA"]) / "euroc")
    repo = Path(__file__).resolve().parents[1]
    candidates += [repo.parent / "shared" / "data" / "euroc", repo / "shared" / "data" / "euroc"]
    for c in candidates:
        if (c / "V1_01_easy").is_dir():
            return c
    return None


SHARED = _shared_euroc()
needs_shared = pytest.mark.skipif(SHARED is None, reason="shared EuRoC data not found")


def qmat(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# ---------------------------------------------------------------------------
# the shipped slice
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def imu():
    return euroc.read_imu(SLICE / "imu0.csv")


@pytest.fixture(scope="module")
def gt(imu):
    return euroc.read_groundtruth(SLICE / "gt0.csv", t0_ns=imu.t0_ns)


def test_slice_checksums_match_readme():
    readme = (euroc.DATA_DIR / "README.md").read_text()
    for rel in ["V1_02_segment/imu0.csv", "V1_02_segment/gt0.csv", "sensors/imu0_sensor.yaml",
                "sensors/cam0_sensor.yaml", "sensors/body.yaml",
                "sensors/state_groundtruth_estimate0_sensor.yaml", "sensors/V1_02_segment_gt0_sensor.yaml"]:
        digest = hashlib.sha256((euroc.DATA_DIR / rel).read_bytes()).hexdigest()
        assert digest in readme, rel
    total = sum(p.stat().st_size for p in euroc.DATA_DIR.rglob("*") if p.is_file())
    assert total < 1_000_000


def test_read_imu_slice(imu):
    assert len(imu) == 2000
    assert imu.timestamps_ns.dtype == np.int64
    assert imu.t.dtype == np.float64 and imu.gyro.dtype == np.float64
    assert imu.gyro.shape == (2000, 3) and imu.acc.shape == (2000, 3)
    assert imu.timestamps_ns[0] == 1403715523912140000
    assert imu.timestamps_ns[-1] == 1403715533907140000
    assert imu.t0_ns == 1403715523912140000
    np.testing.assert_array_equal(np.diff(imu.timestamps_ns), 5_000_000)  # 200 Hz, no gaps
    assert imu.t[0] == 0.0
    np.testing.assert_allclose(imu.t[-1], 9.995, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(imu.gyro[0], [-0.0006981317, 0.0195476876, 0.0767944871])
    np.testing.assert_array_equal(imu.acc[0], [9.218251, 0.3023717083, -3.1544724167])
    np.testing.assert_array_equal(imu.acc[-1], [9.7739611667, 0.2124774167, -4.1596540417])
    # nearly still for the first second: |a| ≈ g
    assert abs(np.linalg.norm(imu.acc[imu.t < 1.0], axis=1).mean() - 9.80) < 0.02


def test_read_groundtruth_slice(imu, gt):
    assert len(gt) == 360
    assert gt.timestamps_ns.dtype == np.int64
    assert np.all(np.diff(gt.timestamps_ns) > 0)
    np.testing.assert_array_equal(np.diff(gt.timestamps_ns), 25_000_000)  # 40 Hz
    assert gt.timestamps_ns[0] == 1403715524922140000
    assert gt.timestamps_ns[-1] <= imu.timestamps_ns[-1]
    np.testing.assert_allclose(gt.t[0], 1.01, rtol=0, atol=1e-12)  # on the IMU's time base
    np.testing.assert_array_equal(gt.p[0], [0.515292, 1.996597, 0.971028])
    np.testing.assert_array_equal(gt.q[0], [0.161869, 0.790012, -0.205215, 0.554587])  # w, x, y, z
    np.testing.assert_array_equal(gt.v[0], [-0.006748, -0.01478, -0.00455])
    np.testing.assert_array_equal(gt.bias_gyro[0], [-0.002153, 0.020744, 0.075806])  # b_w before b_a
    np.testing.assert_array_equal(gt.bias_acc[0], [-0.013337, 0.103464, 0.093086])
    np.testing.assert_allclose(np.linalg.norm(gt.q, axis=1), 1.0, atol=2e-5)  # 6 decimals in the file
    assert gt.poses.shape == (360, 7)
    np.testing.assert_allclose(np.linalg.norm(gt.poses[:, 3:], axis=1), 1.0, atol=1e-15)
    sb = gt.speed_bias
    np.testing.assert_array_equal(sb[0, 3:6], gt.bias_acc[0])
    np.testing.assert_array_equal(sb[0, 6:9], gt.bias_gyro[0])


def test_slice_gravity_is_world_z(imu, gt):
    # while nearly still, R_RS (a − b_a) ≈ (0, 0, +g): the q order and the bias columns are right
    m = (imu.t >= gt.t[0]) & (imu.t < gt.t[0] + 0.2)
    g = qmat(gt.q[0]) @ (imu.acc[m].mean(axis=0) - gt.bias_acc[0])
    assert abs(g[2] - 9.81) < 0.05
    assert np.hypot(g[0], g[1]) < 0.1


def test_timestamps_keep_nanoseconds():
    # float64 cannot hold 1.4e18 ns exactly; t is computed after an integer subtraction
    imu = euroc.read_imu(SLICE / "imu0.csv", t0_ns=1403715523912140000 - 3)
    assert imu.t[0] == 3e-9
    np.testing.assert_allclose(np.diff(imu.t), 0.005, rtol=0, atol=1e-15)


@needs_shared
def test_slice_is_a_prefix_of_the_shared_files():
    for name in ["imu0.csv", "gt0.csv"]:
        ours = (SLICE / name).read_bytes()
        full = (SHARED / "V1_02_segment" / name).read_bytes()
        assert full.startswith(ours)
    for p in SENSORS.glob("*.yaml"):
        assert p.read_bytes() == (SHARED / "sensors" / p.name).read_bytes()


# ---------------------------------------------------------------------------
# tolerance and errors
# ---------------------------------------------------------------------------

IMU_HEADER = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
ROWS = [
    "1403715523912140000,-0.0006981317,0.0195476876,0.0767944871,9.218251,0.3023717083,-3.1544724167",
    "1403715523917140000,-0.0006981317,0.020943951,0.0726056969,9.3163175,0.2941995,-3.2525389167",
    "1403715523922140000,0.0,0.0,0.0,9.81,0.0,0.0",
]


def _write(tmp_path, text, name="data.csv", newline="\n"):
    p = tmp_path / name
    with open(p, "w", newline=newline) as f:
        f.write(text)
    return p


def test_tolerant_parsing(tmp_path):
    text = "\n".join(["# a comment", IMU_HEADER, "", " " + ROWS[0].replace(",", " , "), "# mid comment", ROWS[1], ROWS[2] + ","]) + "\n"
    d = euroc.read_imu(_write(tmp_path, text, newline="\r\n"))
    assert len(d) == 3 and d.timestamps_ns[2] == 1403715523922140000
    np.testing.assert_array_equal(d.acc[2], [9.81, 0, 0])
    # a header line without '#'
    d2 = euroc.read_imu(_write(tmp_path, "timestamp,wx,wy,wz,ax,ay,az\n" + "\n".join(ROWS) + "\n", "b.csv"))
    np.testing.assert_array_equal(d2.gyro, d.gyro)


@pytest.mark.parametrize(
    "bad_row, message",
    [
        ("1403715523927140000,0.1,0.2,abc,9.8,0.0,0.0", "column 4: cannot parse 'abc' as a number"),
        ("1403715523927140000,0.1,0.2,0.3,9.8,0.0", "expected 7 columns like the rows above, got 6"),
        ("1403715523927140000,0.1,0.2,0.3,9.8,0.0,0.0,7.0", "expected 7 columns like the rows above, got 8"),
        ("1.403715523927e18,0.1,0.2,0.3,9.8,0.0,0.0", "timestamp '1.403715523927e18' is not an integer"),
        ("1403715523927140000,0.1,0.2,nan,9.8,0.0,0.0", "column 4: non-finite value 'nan'"),
        ("1403715523927140000,0.1,0.2,1e400,9.8,0.0,0.0", "column 4: non-finite value '1e400'"),
        ("1403715523927140000,0.1,0.2,1_0,9.8,0.0,0.0", "column 4: cannot parse '1_0' as a number"),
        ("99999999999999999999,0.1,0.2,0.3,9.8,0.0,0.0", "timestamp 99999999999999999999 is out of the int64 range"),
        ("1403715523912140000,0.1,0.2,0.3,9.8,0.0,0.0", "timestamp 1403715523912140000 is not after the previous "
                                                        "one (1403715523922140000)"),
    ],
)
def test_malformed_row_names_file_and_line(tmp_path, bad_row, message):
    text = "\n".join([IMU_HEADER, *ROWS, bad_row, ROWS[2].replace("922", "999")]) + "\n"
    p = _write(tmp_path, text)
    with pytest.raises(ValueError, match=rf"^{re.escape(str(p))}:5: {re.escape(message)}"):  # the bad row: line 5
        euroc.read_imu(p)


def test_damaged_first_row_is_not_taken_for_a_header(tmp_path):
    """A letter in the first data row's numbers once made it a "header" that was skipped, silently dropping
    the row; a header's first field has letters and no digits."""
    bad = ROWS[0].replace("0.0195476876", "0.01954x76876")
    p = _write(tmp_path, "\n".join([IMU_HEADER, bad, *ROWS[1:]]) + "\n")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(p))}:2: column 3: cannot parse '0\.01954x76876'"):
        euroc.read_imu(p)


def test_tum_exponent_stamp_is_exact(tmp_path):
    """A stamp in exponent notation is converted exactly (it went through float64: 256 ns steps at 1.4e18)."""
    p = _write(tmp_path, "1.40371552492214e9 0 0 0 0 0 0 1\n1403715524.922140001 0 0 0 0 0 0 1\n", "e.txt")
    np.testing.assert_array_equal(euroc.read_tum(p).timestamps_ns, [1403715524922140000, 1403715524922140001])


def test_malformed_groundtruth_and_empty(tmp_path):
    p = _write(tmp_path, "#t,px\n1,2,3\n")
    with pytest.raises(ValueError, match=r"data\.csv:2: expected 17 or 8 columns"):
        euroc.read_groundtruth(p)
    with pytest.raises(ValueError, match="no data rows"):
        euroc.read_imu(_write(tmp_path, "# nothing\n\n", "empty.csv"))
    # a pose-only file is accepted
    d = euroc.read_groundtruth(_write(tmp_path, "#t,p,q\n10,1,2,3,1,0,0,0\n20,1,2,3,1,0,0,0\n", "pose.csv"))
    assert d.v is None and d.speed_bias is None and d.q.shape == (2, 4)


# ---------------------------------------------------------------------------
# sensor yaml
# ---------------------------------------------------------------------------


def test_imu_sensor_yaml():
    c = euroc.read_sensor_yaml(SENSORS / "imu0_sensor.yaml")
    assert c.sensor_type == "imu" and c.comment == "VI-Sensor IMU (ADIS16448)"
    np.testing.assert_array_equal(c.T_BS, np.eye(4))
    assert c.rate_hz == 200.0
    assert c.gyroscope_noise_density == 1.6968e-04
    assert c.gyroscope_random_walk == 1.9393e-05
    assert c.accelerometer_noise_density == 2.0e-3
    assert c.accelerometer_random_walk == 3.0e-3
    np.testing.assert_array_equal(c.T_BS_pose, [0, 0, 0, 1, 0, 0, 0])


def test_cam_sensor_yaml():
    c = euroc.read_sensor_yaml(SENSORS / "cam0_sensor.yaml")
    assert c.sensor_type == "camera" and c.camera_model == "pinhole"
    assert c.rate_hz == 20.0 and c.resolution == (752, 480)
    np.testing.assert_array_equal(c.intrinsics, [458.654, 457.296, 367.215, 248.375])
    assert c.distortion_model == "radial-tangential"
    np.testing.assert_array_equal(c.distortion_coefficients, [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
    T = c.T_BS
    np.testing.assert_array_equal(T[0], [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975])
    np.testing.assert_array_equal(T[2], [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949])
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) > 0
    P = c.T_BS_pose
    np.testing.assert_array_equal(P[:3], T[:3, 3])
    np.testing.assert_allclose(qmat(P[3:]), R, atol=1e-9)
    assert c.gyroscope_noise_density is None


def test_other_sensor_yamls():
    for name in ["state_groundtruth_estimate0_sensor.yaml", "V1_02_segment_gt0_sensor.yaml"]:
        np.testing.assert_array_equal(euroc.read_sensor_yaml(SENSORS / name).T_BS, np.eye(4))
    body = euroc.read_sensor_yaml(SENSORS / "body.yaml")
    assert body.comment == "Asctec Firefly MAV" and body.T_BS is None and body.rate_hz is None
    with pytest.raises(ValueError, match="not an IMU"):
        body.imu_noise()


def test_shipped_yaml_reads_as_plain_pyyaml():
    """jaxvio's number rules and header handling change nothing in the shipped files."""
    import yaml

    for p in SENSORS.glob("*.yaml"):
        text = p.read_text()
        ref = yaml.safe_load(text.split("\n", 1)[1] if text.startswith("%YAML") else text)
        assert euroc.parse_yaml(text, str(p)) == ref, p.name


def test_yaml_numbers_are_decimals():
    """Python's float repr (``1e-05``, as write_sequence writes) is a number; YAML 1.1's
    octal, hex, sexagesimal and underscore forms are strings or decimals, never re-based."""
    d = euroc.parse_yaml("a: 1e-05\nb: -.5\nc: 010\nd: 1_0\ne: 0x10\nf: 1:30\ng: '5'\nh: .inf\ni: 2001-01-01\n"
                         "j: true\nk: ~\nl: !!float 3\nm: [1, 2.5E+3]\n")
    assert d == dict(a=1e-05, b=-0.5, c=10, d="1_0", e="0x10", f="1:30", g="5", h=".inf", i="2001-01-01", j=True,
                     k=None, l=3.0, m=[1, 2500.0])
    assert [type(d[k]) for k in "acgl"] == [float, int, str, float]


def test_opencv_matrix_tag_reads_as_a_mapping(tmp_path):
    text = SENSORS.joinpath("cam0_sensor.yaml").read_text().replace("T_BS:\n", "T_BS: !!opencv-matrix\n  dt: d\n")
    c = euroc.read_sensor_yaml(_write(tmp_path, text, "cam.yaml"))
    np.testing.assert_array_equal(c.T_BS, euroc.read_sensor_yaml(SENSORS / "cam0_sensor.yaml").T_BS)


@pytest.mark.parametrize(
    "text, line, detail",
    [
        ("%YAML:1.0\na: 1\nb [1, 2]\n", 3, "could not find expected ':'"),
        ("a: 1\nm:\n  x: 1\n y: 2\n", 4, "expected <block end>"),
        ("a: 1\nT_BS:\n  data: [1, 2,\n     3\n", 4, "flow sequence, which starts on line 3"),
        ("a: 1\na: 2\n", 2, "duplicate key 'a'"),
        ("a: 1\n\tb: 2\n", 2, "'\\t'"),
        ("a: 1\nb: x\x00y\n", 2, "U+0000 is not allowed"),
        ("a: 1\nb: !!timestamp 2001-01-01\n", 2, "tag:yaml.org,2002:timestamp"),
        ("a: 1\nb: !!int 1.5\n", 2, "'1.5' is not a valid int"),
        ("# a list\n- 1\n- 2\n", 2, "expected 'key: value' entries, got a list"),
    ],
)
def test_yaml_errors_name_the_line(text, line, detail):
    with pytest.raises(ValueError, match=rf"^f\.yaml:{line}: ") as e:
        euroc.parse_yaml(text, "f.yaml")
    assert detail in str(e.value)


def test_sensor_yaml_syntax_error_names_the_file_and_line(tmp_path):
    text = SENSORS.joinpath("imu0_sensor.yaml").read_text().replace("rate_hz: 200", "rate_hz: [200")
    p = _write(tmp_path, text, "imu.yaml")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(p))}:\d+: .*flow sequence, which starts on line "
                                         rf"{text.splitlines().index('rate_hz: [200') + 1}\)"):
        euroc.read_sensor_yaml(p)


def test_yaml_bad_matrix(tmp_path):
    p = _write(tmp_path, "T_BS:\n  cols: 4\n  rows: 4\n  data: [1, 0, 0]\n", "s.yaml")
    with pytest.raises(ValueError, match="4x4"):
        euroc.read_sensor_yaml(p)


# ---------------------------------------------------------------------------
# TUM and the shared V1_01_easy files
# ---------------------------------------------------------------------------


def test_tum_roundtrip(tmp_path, gt):
    p = tmp_path / "traj.txt"
    euroc.write_tum(p, gt.timestamps_ns, gt.p, gt.q)
    back = euroc.read_tum(p)
    np.testing.assert_array_equal(back.timestamps_ns, gt.timestamps_ns)
    np.testing.assert_allclose(back.p, gt.p, atol=1e-12)
    np.testing.assert_allclose(back.q, gt.q, atol=1e-12)
    line = p.read_text().splitlines()[1].split()
    assert line[0] == "1403715524.922140000" and float(line[7]) == pytest.approx(gt.q[0, 0])  # qw last
    # float seconds
    euroc.write_tum(p, gt.t, gt.p, gt.q, header=False)
    back = euroc.read_tum(p)
    np.testing.assert_allclose(back.t, gt.t - gt.t[0], atol=1e-9)
    with pytest.raises(ValueError, match=r"write_tum: need timestamps \(N,\), p \(N, 3\), q \(N, 4\); "
                                         r"got \(3,\), \(360, 3\), \(360, 4\)"):
        euroc.write_tum(p, gt.t[:3], gt.p, gt.q)


def test_tum_malformed(tmp_path):
    p = _write(tmp_path, "# timestamp tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", "t.txt")
    with pytest.raises(ValueError, match=r"t\.txt:3: expected 8 columns"):
        euroc.read_tum(p)


@needs_shared
def test_shared_v1_01_easy():
    imu = euroc.read_imu(SHARED / "V1_01_easy" / "imu0.csv")
    assert len(imu) == 29120 and imu.timestamps_ns[0] == 1403715273262142976
    gt20 = euroc.read_groundtruth(SHARED / "V1_01_easy" / "groundtruth_20hz.csv", t0_ns=imu.t0_ns)
    assert len(gt20) == 2895 and gt20.timestamps_ns[0] == imu.timestamps_ns[0]
    np.testing.assert_array_equal(gt20.q[0], [0.069433, -0.824237, -0.106942, -0.551702])
    np.testing.assert_array_equal(gt20.bias_gyro[0], [-0.00224703, 0.0215352, 0.0770299])
    np.testing.assert_array_equal(gt20.bias_acc[0], [-0.0180115, 0.0659796, 0.0309774])
    g = qmat(gt20.q[0]) @ (imu.acc[imu.t < 0.2].mean(axis=0) - gt20.bias_acc[0])
    assert abs(g[2] - 9.82) < 0.05 and np.hypot(g[0], g[1]) < 0.1

    tum = euroc.read_tum(SHARED / "V1_01_easy" / "groundtruth_tum.txt")
    assert len(tum) == 28712
    assert tum.timestamps_ns[0] == 1403715274302140000 and tum.timestamps_ns.dtype == np.int64
    np.testing.assert_array_equal(tum.p[0], [0.878612, 2.142470, 0.947262])
    np.testing.assert_array_equal(tum.q[0], [0.060514, -0.828459, -0.058956, -0.553641])  # from x y z w
    # the two ground truths agree to a few degrees / centimetres at matching stamps
    i = np.clip(np.searchsorted(tum.timestamps_ns, gt20.timestamps_ns), 1, len(tum) - 1)
    i = np.where(np.abs(tum.timestamps_ns[i - 1] - gt20.timestamps_ns) < np.abs(tum.timestamps_ns[i] - gt20.timestamps_ns), i - 1, i)
    ok = np.abs(tum.timestamps_ns[i] - gt20.timestamps_ns) < 50_000
    assert ok.sum() > 2800
    ang = []
    for a, b in zip(gt20.q[ok][::10], tum.q[i[ok]][::10]):
        D = qmat(a).T @ qmat(b)
        ang.append(np.degrees(np.arccos(np.clip((np.trace(D) - 1) / 2, -1, 1))))
    assert 4.0 < np.median(ang) < 7.0 and max(ang) < 8.0
    assert np.median(np.linalg.norm(gt20.p[ok] - tum.p[i[ok]], axis=1)) < 0.1
