"""Session folder: what SessionWriter / write_session write, load_session reads back bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from weldsense.geometry import pose
from weldsense.geometry.camera import CameraModel
from weldsense.session import (
    ElectrodeSpec,
    ImuSensor,
    MarkerSpec,
    Rig,
    SessionWriter,
    load_session,
    write_camera_yaml,
    write_imu_yaml,
    write_session,
)
from weldsense.session.writer import VIDEO_CODECS

T0 = 1_403_636_579_763_555_584  # a EuRoC-sized stamp: needs all 64 bits, breaks float64


def _awkward_floats(rng, shape):
    """Random doubles plus values that break naive formatting (17 digits, tiny, huge, -0)."""
    x = rng.normal(size=shape) * 10.0 ** rng.integers(-12, 12, size=shape)
    flat = x.reshape(-1)
    specials = [
        0.1,
        1 / 3,
        -0.0,
        5e-324,
        2.2250738585072014e-308,
        1.7976931348623157e308,
        1e22,
        123456789.12345679,
    ]
    flat[: len(specials)] = specials
    return x


def _rigid(rng):
    q = rng.normal(size=4)
    return pose.from_quat(q / np.linalg.norm(q), rng.normal(size=3))


@pytest.fixture
def parts():
    rng = np.random.default_rng(7)
    n, m, k = 500, 120, 60
    t_imu = T0 + np.cumsum(rng.integers(900_000, 1_100_000, size=n)).astype(np.int64)
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[3] = np.nan  # truth may carry NaN (reference unavailable)
    cam = CameraModel(
        K=np.array(
            [[612.3456789012345, 0.0, 321.987654321], [0.0, 611.1111111111111, 239.5], [0, 0, 1]]
        ),
        dist=np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0123456789]),
        width=752,
        height=480,
        T_WC=_rigid(rng),
    )
    rig = Rig(
        process="GMAW",
        procedure="gmaw-fillet",
        torch_length_m=0.2345678901234567,
        torch_radius_m=0.0123,
        vision_mode="marker",
        marker=MarkerSpec(dictionary="DICT_5X5_100", id=3, size_m=0.0312345, T_TM=_rigid(rng)),
        welder="A. Welder",
        electrode=ElectrodeSpec(radius_m=0.00045, point_m=0.0, stickout_max_m=0.018),
        body_end_to_tip_m=0.0412345678901234,
        extra={"station": {"booth": 4, "note": "left"}, "torch": {"model": "WP-17", "electrode": {"alloy": "ER70S-6"}}},
    )
    sensor = ImuSensor(
        T_BS=_rigid(rng),
        rate_hz=1000.0,
        gyroscope_noise_density=1.6968e-04,
        gyroscope_random_walk=1.9393e-05,
        accelerometer_noise_density=2.0e-3,
        accelerometer_random_walk=3.0e-3,
        extra={"comment": "test IMU", "temperature_c": 31.5},
    )
    return {
        "rng": rng,
        "t_imu": t_imu,
        "gyr": _awkward_floats(rng, (n, 3)),
        "acc": _awkward_floats(rng, (n, 3)),
        "t_mag": T0 + np.cumsum(rng.integers(3_000_000, 5_000_000, size=m)).astype(np.int64),
        "mag": _awkward_floats(rng, (m, 3)),
        "t_truth": t_imu[::8][:k],
        "p": _awkward_floats(rng, (k, 3)),
        "q": q,
        "v": rng.normal(size=(k, 3)),
        "b_w": rng.normal(size=(k, 3)) * 1e-3,
        "b_a": rng.normal(size=(k, 3)) * 1e-2,
        "movement": rng.random(k) > 0.5,
        "camera": cam,
        "rig": rig,
        "sensor": sensor,
    }


def _write(path, P, frames=None, mode="png", chunks=True):
    with SessionWriter(
        path, rig=P["rig"], imu_sensor=P["sensor"], camera=P["camera"], frames=mode
    ) as w:
        if chunks:  # one call per sample and in blocks must give the same file
            w.add_imu(int(P["t_imu"][0]), P["gyr"][0], P["acc"][0])
            w.add_imu(P["t_imu"][1:200], P["gyr"][1:200], P["acc"][1:200])
            w.add_imu(P["t_imu"][200:], P["gyr"][200:], P["acc"][200:])
        else:
            w.add_imu(P["t_imu"], P["gyr"], P["acc"])
        w.add_mag(P["t_mag"], P["mag"])
        w.add_truth(
            P["t_truth"], P["p"], P["q"], P["v"], P["b_w"], P["b_a"], movement=P["movement"]
        )
        for t, img in frames or []:
            w.add_frame(t, img)
    return path


def _assert_same_session(s, P):
    assert s.t0_ns == int(P["t_imu"][0])
    assert s.imu.t_ns.dtype == np.int64 and np.array_equal(s.imu.t_ns, P["t_imu"])
    assert np.array_equal(s.imu.gyr, P["gyr"]) and np.array_equal(s.imu.acc, P["acc"])
    assert np.array_equal(s.imu.t, (P["t_imu"] - P["t_imu"][0]).astype(float) / 1e9)
    assert np.array_equal(s.imu.t_mag_ns, P["t_mag"]) and np.array_equal(s.imu.mag, P["mag"])
    tr = s.truth
    assert np.array_equal(tr.t_ns, P["t_truth"])
    for key in ("p", "v", "b_w", "b_a"):
        assert np.array_equal(getattr(tr, key), P[key]), key
    assert np.array_equal(tr.q, P["q"], equal_nan=True) and np.isnan(tr.q[3]).all()
    assert np.array_equal(tr.movement, P["movement"])
    cam, ref = s.camera, P["camera"]
    assert np.array_equal(cam.K, ref.K) and np.array_equal(cam.dist, ref.dist)
    assert (cam.width, cam.height) == (ref.width, ref.height)
    assert np.array_equal(cam.T_WC, ref.T_WC)
    si, ri = s.imu_sensor, P["sensor"]
    assert np.array_equal(si.T_BS, ri.T_BS)
    for key in (
        "rate_hz",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
        "accelerometer_noise_density",
        "accelerometer_random_walk",
    ):
        assert getattr(si, key) == getattr(ri, key), key
    assert si.extra == ri.extra
    rig, rr = s.rig, P["rig"]
    for key in (
        "process",
        "procedure",
        "torch_length_m",
        "torch_radius_m",
        "vision_mode",
        "welder",
        "electrode",
        "body_end_to_tip_m",
        "extra",
    ):
        assert getattr(rig, key) == getattr(rr, key), key
    assert (rig.marker.dictionary, rig.marker.id, rig.marker.size_m) == (
        rr.marker.dictionary,
        rr.marker.id,
        rr.marker.size_m,
    )
    assert np.array_equal(rig.marker.T_TM, rr.marker.T_TM)


def _frames(rng, n=6, gray=True):
    imgs = []
    for i in range(n):
        shape = (48, 64) if gray else (48, 64, 3)
        imgs.append(
            (T0 + 5_000_000 + i * 33_333_333, rng.integers(0, 256, size=shape, dtype=np.uint8))
        )
    return imgs


def test_writer_reader_round_trip_bit_for_bit(tmp_path, parts):
    frames = _frames(parts["rng"], gray=True)
    s = load_session(_write(tmp_path / "s", parts, frames))
    _assert_same_session(s, parts)
    assert np.array_equal(s.frame_t_ns, [t for t, _ in frames])
    got = list(s.frames())
    assert len(got) == len(frames)
    for (t, img), (t_ref, ref) in zip(got, frames, strict=True):
        assert t == (t_ref - parts["t_imu"][0]) / 1e9
        assert img.dtype == np.uint8 and img.shape == ref.shape and np.array_equal(img, ref)
    # frames(start, stop) decodes a slice
    sub = list(s.frames(2, 4))
    assert len(sub) == 2 and np.array_equal(sub[0][1], frames[2][1])


def test_per_sample_and_block_writes_give_identical_files(tmp_path, parts):
    a = _write(tmp_path / "a", parts, chunks=True)
    b = _write(tmp_path / "b", parts, chunks=False)
    assert (a / "mav0/imu0/data.csv").read_bytes() == (b / "mav0/imu0/data.csv").read_bytes()


def test_colour_png_frames_round_trip(tmp_path, parts):
    frames = _frames(parts["rng"], gray=False)
    s = load_session(_write(tmp_path / "s", parts, frames))
    for (_, img), (_, ref) in zip(s.frames(), frames, strict=True):
        assert img.shape == (48, 64, 3) and np.array_equal(img, ref)


@pytest.mark.parametrize("gray", [True, False])
def test_video_frames_round_trip(tmp_path, parts, gray):
    frames = _frames(parts["rng"], n=8, gray=gray)
    with SessionWriter(tmp_path / "s", rig=parts["rig"], frames="video", video_fps=30.0) as w:
        w.add_imu(parts["t_imu"], parts["gyr"], parts["acc"])
        for t, img in frames:
            w.add_frame(t, img)
        lossless = w.video_lossless
        video = w.video_path
    assert (
        video.name == VIDEO_CODECS[0][1] and lossless
    )  # FFV1 in .mkv works with opencv-python-headless
    s = load_session(tmp_path / "s")
    assert s.n_frames == len(frames)
    assert np.array_equal(s.frame_t_ns, [t for t, _ in frames])
    got = list(s.frames())
    assert len(got) == len(frames)
    for (t, img), (t_ref, ref) in zip(got, frames, strict=True):
        assert t == (t_ref - parts["t_imu"][0]) / 1e9
        assert img.shape == ref.shape  # grayscale video comes back HxW
        assert np.array_equal(img, ref)  # FFV1 is lossless: bit for bit
    sub = list(s.frames(5, None))
    assert len(sub) == 3 and np.array_equal(sub[0][1], frames[5][1])


def test_mjpg_fallback_is_close(tmp_path, parts, monkeypatch):
    """The lossy fallback codec (MJPG .avi) is checked by PSNR, not bit for bit."""
    import weldsense.session.writer as W

    monkeypatch.setattr(W, "VIDEO_CODECS", (("MJPG", "video.avi", False),))
    yy, xx = np.mgrid[0:96, 0:128]
    frames = [
        (T0 + i * 33_000_000, ((xx + 3 * yy + 7 * i) % 256).astype(np.uint8)) for i in range(5)
    ]
    with SessionWriter(tmp_path / "s", rig=Rig(), frames="video") as w:
        w.add_imu(parts["t_imu"], parts["gyr"], parts["acc"])
        for t, img in frames:
            w.add_frame(t, img)
        assert w.video_path.name == "video.avi" and not w.video_lossless
    got = list(load_session(tmp_path / "s").frames())
    assert len(got) == 5
    for (_, img), (_, ref) in zip(got, frames, strict=True):
        mse = np.mean((img.astype(float) - ref.astype(float)) ** 2)
        assert 10 * np.log10(255**2 / max(mse, 1e-12)) > 30.0


@pytest.mark.parametrize("mode", ["png", "video"])
def test_write_session_round_trip(tmp_path, parts, mode):
    frames = _frames(parts["rng"], gray=False)
    s1 = load_session(_write(tmp_path / "a", parts, frames))
    out = write_session(tmp_path / "b", s1, frames=mode)
    s2 = load_session(out)
    _assert_same_session(s2, parts)
    assert np.array_equal(s2.frame_t_ns, s1.frame_t_ns)
    for (t1, a), (t2, b) in zip(s1.frames(), s2.frames(), strict=True):
        assert t1 == t2 and np.array_equal(a, b)
    with pytest.raises(Exception, match="not empty"):
        write_session(tmp_path / "b", s1)
    write_session(tmp_path / "b", s1, force=True)
    assert load_session(tmp_path / "b").n_frames == len(frames)


def test_yaml_helpers_write_kalibr_keys(tmp_path, parts):
    cam, sensor = parts["camera"], parts["sensor"]
    d = yaml.safe_load(write_camera_yaml(tmp_path / "cam.yaml", cam, rate_hz=20.0).read_text())
    assert d["sensor_type"] == "camera" and d["camera_model"] == "pinhole"
    assert d["distortion_model"] == "radial-tangential"
    assert d["resolution"] == [752, 480] and d["rate_hz"] == 20.0
    assert d["intrinsics"] == [cam.fx, cam.fy, cam.cx, cam.cy]
    assert d["distortion_coefficients"] == list(cam.dist)
    assert d["T_WS"]["rows"] == 4 and np.array_equal(
        np.reshape(d["T_WS"]["data"], (4, 4)), cam.T_WC
    )
    d = yaml.safe_load(write_imu_yaml(tmp_path / "imu.yaml", sensor).read_text())
    assert d["sensor_type"] == "imu" and d["rate_hz"] == 1000.0
    assert np.array_equal(np.reshape(d["T_BS"]["data"], (4, 4)), sensor.T_BS)
    assert d["gyroscope_noise_density"] == 1.6968e-04
    # four coefficients when k3 is zero (EuRoC's own shape)
    cam4 = CameraModel.from_intrinsics(400.0, 400.0, 320.0, 240.0, dist=[0.1, -0.2, 0.001, 0.002])
    d = yaml.safe_load(write_camera_yaml(tmp_path / "cam4.yaml", cam4).read_text())
    assert d["distortion_coefficients"] == [0.1, -0.2, 0.001, 0.002] and "T_WS" not in d


EUROC_IMU_YAML = """%YAML:1.0
---
#Default imu sensor yaml file
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro "white noise" )
gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 2.0000e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel "white noise" )
accelerometer_random_walk: 3.0000e-3    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )
"""

EUROC_CAM_YAML = """%YAML:1.0
---
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def test_reads_euroc_files_as_published(tmp_path):
    """EuRoC's headers with spaces after commas, %YAML:1.0 sensor files, truth with 17 columns."""
    root = tmp_path / "euroc"
    (root / "mav0/imu0").mkdir(parents=True)
    (root / "mav0/cam0/data").mkdir(parents=True)
    (root / "mav0/state_groundtruth_estimate0").mkdir(parents=True)
    (root / "mav0/imu0/data.csv").write_text(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
        "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\r\n"
        "1403636579758555392,-0.099134701513277898,0.14730578886832138,0.02722713633111154,"
        "8.1476917083333333,-0.37592158333333331,-2.4026292499999999\r\n"
        "1403636579763555584, -0.099134701513277898, 0.14032447186034408, 0.029321531433504766, "
        "8.033280791666666, -0.40861041666666664, -2.4026292499999999\r\n"
    )
    (root / "mav0/imu0/sensor.yaml").write_text(EUROC_IMU_YAML)
    (root / "mav0/cam0/sensor.yaml").write_text(EUROC_CAM_YAML)
    (root / "mav0/cam0/data.csv").write_text(
        "#timestamp [ns],filename\n1403636579763555584,1403636579763555584.png\n"
    )
    import cv2

    img = np.arange(48 * 64, dtype=np.uint8).reshape(48, 64)
    cv2.imwrite(str(root / "mav0/cam0/data/1403636579763555584.png"), img)
    (root / "mav0/state_groundtruth_estimate0/data.csv").write_text(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
        "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
        "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n"
        "1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,"
        "-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\n"
    )
    s = load_session(root)
    assert s.imu.t_ns.tolist() == [1403636579758555392, 1403636579763555584]
    assert s.imu.gyr[1, 1] == 0.14032447186034408 and s.imu.acc[0, 2] == -2.4026292499999999
    assert s.imu.t[1] == 0.005000192
    assert s.imu_sensor.rate_hz == 200.0 and s.imu_sensor.gyroscope_noise_density == 1.6968e-04
    assert np.array_equal(s.imu_sensor.T_BS, np.eye(4))
    assert (s.camera.fx, s.camera.fy, s.camera.cx, s.camera.cy) == (
        458.654,
        457.296,
        367.215,
        248.375,
    )
    assert np.array_equal(s.camera.dist, [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0])
    assert s.camera.T_WC is None and (s.camera.width, s.camera.height) == (752, 480)
    assert s.truth.q[0].tolist() == [0.534108, -0.153029, -0.827383, -0.082152]
    assert s.truth.movement is None
    ((t, got),) = list(s.frames())
    assert np.array_equal(got, img) and t == 0.005000192
    assert (
        s.rig.process == "GTAW" and s.rig.marker is None and s.rig.extra == {}
    )  # no weld.yaml: default rig


def test_session_without_optional_files(tmp_path, parts):
    with SessionWriter(tmp_path / "s", rig=Rig()) as w:
        w.add_imu(parts["t_imu"], parts["gyr"], parts["acc"])
    for name in ("weld.yaml", "mav0/imu0/sensor.yaml"):
        (tmp_path / "s" / name).unlink()
    s = load_session(tmp_path / "s")
    assert s.camera is None and s.truth is None and s.imu.mag is None
    assert s.n_frames == 0 and list(s.frames()) == [] and s.frame_t.size == 0
    assert s.imu_sensor.T_BS is None and s.rig.process == "GTAW"


def test_frames_from_source_pngs_are_linked_and_a_vanished_source_is_encoded(tmp_path, parts):
    """A replayed PNG is linked as it is; one whose file is already gone is encoded from the image."""
    frames = _frames(parts["rng"], gray=True)[:3]
    first = _write(tmp_path / "first", parts, frames)
    src = sorted((first / "mav0/cam0/data").glob("*.png"))
    src[1].unlink()
    with SessionWriter(tmp_path / "again", rig=parts["rig"], imu_sensor=parts["sensor"],
                       camera=parts["camera"]) as w:
        w.add_imu(parts["t_imu"], parts["gyr"], parts["acc"])
        for (t, img), path in zip(frames, src, strict=True):
            w.add_frame(t, img, source=path)
    out = sorted((tmp_path / "again/mav0/cam0/data").glob("*.png"))
    assert [p.name for p in out] == [p.name for p in src]
    assert out[0].read_bytes() == src[0].read_bytes()
    for (_, img), (_, ref) in zip(load_session(tmp_path / "again").frames(), frames, strict=True):
        assert np.array_equal(img, ref)
