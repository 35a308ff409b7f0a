"""Read a session folder (DESIGN.md §4, docs/session-format.md) into a :class:`Session`.

``load_session(path)`` reads every CSV and YAML file strictly — a malformed row, a
wrong type, a missing frame raise :class:`SessionError` naming the file (relative to
the session), the line or key, and what was expected — and leaves the frames on disk:
``Session.frames()`` decodes PNGs or the video lazily, in capture order.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..errors import SessionError
from ..geometry.camera import CameraModel
from . import layout as L
from . import yamlio as Y
from .csvio import read_table
from .model import ElectrodeSpec, GroundTruth, ImuData, ImuSensor, MarkerSpec, Rig, Session

log = logging.getLogger(__name__)

PROCESSES = ("GTAW", "GMAW", "SMAW")
VISION_MODES = ("silhouette", "marker")
DISTORTION_MODELS = {"radial-tangential": 5, "radtan": 5, "plumb_bob": 5, "none": 0}
GRAY_FOURCCS = {"Y800", "GREY", "Y8  ", "Y16 ", "GRAY"}


def load_session(path) -> Session:
    """Load the session folder at ``path``; raises SessionError on anything malformed."""
    root = Path(path)
    if not root.exists():
        raise SessionError(f"{root}: session folder not found")
    if not root.is_dir():
        raise SessionError(
            f"{root}: is not a folder (expected a session folder holding mav0/imu0/data.csv)"
        )
    if not (root / L.IMU_CSV).is_file():
        raise SessionError(f"{L.IMU_CSV}: missing in {root} (every session needs the IMU samples)")

    rig = read_rig(root)
    imu_sensor = read_imu_sensor(root)
    imu_tab = read_table(root, L.IMU_CSV, 7)
    t_ns = imu_tab.t_ns
    t0 = int(t_ns[0])
    imu = ImuData(
        t=_seconds(t_ns, t0),
        gyr=np.ascontiguousarray(imu_tab.values[:, 0:3]),
        acc=np.ascontiguousarray(imu_tab.values[:, 3:6]),
        t_ns=t_ns,
    )
    if imu_sensor.rate_hz is not None and len(t_ns) > 10:
        measured = imu.rate_hz
        if abs(measured - imu_sensor.rate_hz) > 0.1 * imu_sensor.rate_hz:
            log.warning(
                "%s: rate_hz %.6g but the stamps in %s give %.6g Hz",
                L.IMU_YAML,
                imu_sensor.rate_hz,
                L.IMU_CSV,
                measured,
            )

    if (root / L.MAG_CSV).exists():
        mag = read_table(root, L.MAG_CSV, 4, what="4 numbers (timestamp, m_x, m_y, m_z)")
        imu.mag = np.ascontiguousarray(mag.values)
        imu.t_mag_ns = mag.t_ns
        imu.t_mag = _seconds(mag.t_ns, t0)

    truth = read_truth(root, t0)
    camera = read_camera(root)
    session = Session(
        path=root, rig=rig, imu=imu, imu_sensor=imu_sensor, camera=camera, truth=truth, t0_ns=t0
    )
    if (root / L.CAM_CSV).exists():
        session.frame_t_ns, session._frame_reader = read_frames(root, t0, camera)
    return session


def _seconds(t_ns: np.ndarray, t0: int) -> np.ndarray:
    return (t_ns - np.int64(t0)).astype(np.float64) / 1e9  # correctly rounded, unlike * 1e-9


# -- YAML files -----------------------------------------------------------------------------


def read_rig(root: Path) -> Rig:
    """weld.yaml -> Rig (defaults when absent); unknown keys kept in ``Rig.extra``."""
    rel = L.WELD_YAML
    d = Y.load_yaml(root, rel)
    if d is None:
        log.info("%s: absent, using the default rig", rel)
        return Rig()
    d = dict(d)
    base = Rig()
    extra: dict = {}
    process = Y.string(d, "process", rel, default=base.process, choices=PROCESSES)
    procedure = Y.string(d, "procedure", rel, default=base.procedure)
    welder = Y.string(d, "welder", rel, default=None)
    torch = dict(Y.mapping(d, "torch", rel) or {})
    length = Y.number(
        torch, "length_m", rel, prefix="torch.", positive=True, default=base.torch_length_m
    )
    radius = Y.number(
        torch, "radius_m", rel, prefix="torch.", positive=True, default=base.torch_radius_m
    )
    electrode = None
    el = Y.mapping(torch, "electrode", rel, prefix="torch.")
    if el is not None:
        pe = "torch.electrode."
        electrode = ElectrodeSpec(
            radius_m=Y.number(el, "radius_m", rel, prefix=pe, positive=True),
            point_m=Y.number(el, "point_m", rel, prefix=pe),
            stickout_max_m=Y.number(el, "stickout_max_m", rel, prefix=pe, positive=True),
        )
        if electrode.point_m is not None and electrode.point_m < 0:
            raise SessionError(f"{rel}: {pe}point_m: expected a number >= 0 (0 = blunt), got {el['point_m']!r}")
    body_end_to_tip = Y.number(torch, "body_end_to_tip_m", rel, prefix="torch.", positive=True)
    if body_end_to_tip is not None and body_end_to_tip >= length:
        raise SessionError(f"{rel}: torch.body_end_to_tip_m: expected less than torch.length_m ({length} m), "
                           f"got {body_end_to_tip}")
    torch_extra = {k: v for k, v in torch.items() if k not in ("length_m", "radius_m", "electrode", "body_end_to_tip_m")}
    el_extra = {k: v for k, v in (el or {}).items() if k not in ("radius_m", "point_m", "stickout_max_m")}
    if el_extra:
        torch_extra["electrode"] = el_extra
    vision = dict(Y.mapping(d, "vision", rel) or {})
    mode = Y.string(
        vision, "mode", rel, prefix="vision.", default=base.vision_mode, choices=VISION_MODES
    )
    marker = None
    marker_d = Y.mapping(vision, "marker", rel, prefix="vision.")
    vision_extra = {k: v for k, v in vision.items() if k not in ("mode", "marker")}
    if marker_d is not None:
        dm = MarkerSpec()
        p = "vision.marker."
        T_TM = Y.matrix(marker_d, "T_TM", rel, prefix=p)
        marker = MarkerSpec(
            dictionary=Y.string(marker_d, "dictionary", rel, prefix=p, default=dm.dictionary),
            id=Y.integer(marker_d, "id", rel, prefix=p, default=dm.id, minimum=0),
            size_m=Y.number(marker_d, "size_m", rel, prefix=p, positive=True, default=dm.size_m),
            T_TM=T_TM if T_TM is not None else dm.T_TM,
        )
        marker_extra = {
            k: v for k, v in marker_d.items() if k not in ("dictionary", "id", "size_m", "T_TM")
        }
        if marker_extra:
            vision_extra["marker"] = marker_extra
    elif mode == "marker":
        log.warning(
            "%s: vision.mode is marker but vision.marker is absent; using the default marker", rel
        )
        marker = MarkerSpec()
    if torch_extra:
        extra["torch"] = torch_extra
    if vision_extra:
        extra["vision"] = vision_extra
    for k, v in d.items():
        if k not in ("process", "procedure", "welder", "torch", "vision"):
            extra[k] = v
    return Rig(
        process=process,
        procedure=procedure,
        torch_length_m=length,
        torch_radius_m=radius,
        vision_mode=mode,
        marker=marker,
        welder=welder,
        electrode=electrode,
        body_end_to_tip_m=body_end_to_tip,
        extra=extra,
    )


def read_imu_sensor(root: Path) -> ImuSensor:
    """imu0/sensor.yaml -> ImuSensor (all None when absent)."""
    rel = L.IMU_YAML
    d = Y.load_yaml(root, rel)
    if d is None:
        return ImuSensor()
    st = d.get("sensor_type")
    if st is not None and str(st).lower() != "imu":
        raise SessionError(f"{rel}: sensor_type: expected 'imu', got {st!r}")
    known = (
        "sensor_type",
        "T_BS",
        "rate_hz",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
        "accelerometer_noise_density",
        "accelerometer_random_walk",
    )
    return ImuSensor(
        T_BS=Y.matrix(d, "T_BS", rel),
        rate_hz=Y.number(d, "rate_hz", rel, positive=True),
        gyroscope_noise_density=Y.number(d, "gyroscope_noise_density", rel),
        gyroscope_random_walk=Y.number(d, "gyroscope_random_walk", rel),
        accelerometer_noise_density=Y.number(d, "accelerometer_noise_density", rel),
        accelerometer_random_walk=Y.number(d, "accelerometer_random_walk", rel),
        extra={k: v for k, v in d.items() if k not in known},
    )


def read_camera(root: Path) -> CameraModel | None:
    """cam0/sensor.yaml -> CameraModel (None when absent).  T_WS (extension) -> T_WC."""
    rel = L.CAM_YAML
    d = Y.load_yaml(root, rel)
    if d is None:
        return None
    st = d.get("sensor_type")
    if st is not None and str(st).lower() != "camera":
        raise SessionError(f"{rel}: sensor_type: expected 'camera', got {st!r}")
    Y.string(d, "camera_model", rel, default="pinhole", choices=("pinhole",))
    dm = Y.string(
        d, "distortion_model", rel, default="radial-tangential", choices=tuple(DISTORTION_MODELS)
    )
    if "intrinsics" not in d:
        raise SessionError(f"{rel}: intrinsics: missing (expected [fu, fv, cu, cv])")
    fu, fv, cu, cv = Y.numbers(d, "intrinsics", rel, lengths=(4,))
    if fu <= 0 or fv <= 0:
        raise SessionError(
            f"{rel}: intrinsics: expected positive focal lengths fu, fv, got {fu!r}, {fv!r}"
        )
    if "resolution" not in d:
        raise SessionError(f"{rel}: resolution: missing (expected [width, height])")
    res = d["resolution"]
    if not (
        isinstance(res, list)
        and len(res) == 2
        and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in res)
    ):
        raise SessionError(
            f"{rel}: resolution: expected [width, height] as two positive integers, got {res!r}"
        )
    lengths = (0,) if DISTORTION_MODELS[dm] == 0 else (0, 4, 5)
    dist = Y.numbers(d, "distortion_coefficients", rel, lengths=lengths, default=np.zeros(0))
    skew = Y.number(d, "skew", rel, default=0.0)
    K = np.array([[fu, skew, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])
    return CameraModel(K=K, dist=dist, width=res[0], height=res[1], T_WC=Y.matrix(d, "T_WS", rel))


# -- ground truth ---------------------------------------------------------------------------


def read_truth(root: Path, t0: int) -> GroundTruth | None:
    """state_groundtruth_estimate0/data.csv (17 columns; NaN allowed: reference unavailable)."""
    if not (root / L.TRUTH_CSV).exists():
        return None
    tab = read_table(
        root,
        L.TRUTH_CSV,
        17,
        allow_nan=True,
        what="17 numbers (timestamp, p xyz, q wxyz, v xyz, b_w xyz, b_a xyz)",
    )
    v = tab.values
    q = np.ascontiguousarray(v[:, 3:7])
    norm = np.linalg.norm(q, axis=1)
    bad = np.isfinite(norm) & (np.abs(norm - 1.0) > 1e-2)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise SessionError(
            f"{L.TRUTH_CSV} line {tab.line(i)}: expected a unit quaternion q_wxyz, "
            f"got norm {norm[i]:.6g}"
        )
    truth = GroundTruth(
        t=_seconds(tab.t_ns, t0),
        t_ns=tab.t_ns,
        p=np.ascontiguousarray(v[:, 0:3]),
        q=q,
        v=np.ascontiguousarray(v[:, 7:10]),
        b_w=np.ascontiguousarray(v[:, 10:13]),
        b_a=np.ascontiguousarray(v[:, 13:16]),
    )
    if (root / L.MOVEMENT_CSV).exists():
        mv = read_table(root, L.MOVEMENT_CSV, 2, what="2 numbers (timestamp, movement 0|1)")
        flags = mv.values[:, 0]
        if not np.all((flags == 0) | (flags == 1)):
            i = int(np.argmax((flags != 0) & (flags != 1)))
            raise SessionError(
                f"{L.MOVEMENT_CSV} line {mv.line(i)}: expected movement 0 or 1, got {flags[i]!r}"
            )
        if len(mv.t_ns) != len(tab.t_ns) or not np.array_equal(mv.t_ns, tab.t_ns):
            raise SessionError(
                f"{L.MOVEMENT_CSV}: expected the same timestamps as {L.TRUTH_CSV}, row for row"
            )
        truth.movement = flags.astype(bool)
    return truth


# -- frames ---------------------------------------------------------------------------------


def read_frames(root: Path, t0: int, camera: CameraModel | None):
    """cam0/data.csv + PNGs or video -> (stamps int64, frame reader)."""
    tab = read_table(root, L.CAM_CSV, 2, text=True, allow_empty=True)
    names = tab.values
    video = next(
        (root / L.CAM_DIR / n for n in L.VIDEO_NAMES if (root / L.CAM_DIR / n).is_file()), None
    )
    if len(names) == 0:
        return tab.t_ns, None
    if video is not None and all(n.isdigit() for n in names):
        idx = np.array([int(n) for n in names], dtype=np.int64)
        if np.any(np.diff(idx) <= 0):
            i = int(np.argmax(np.diff(idx) <= 0)) + 1
            raise SessionError(
                f"{L.CAM_CSV} line {tab.line(i)}: expected increasing frame indices into "
                f"{video.name}, got {idx[i]} after {idx[i - 1]}"
            )
        reader = VideoFrames(root, video.relative_to(root).as_posix(), tab.t_ns, idx, t0, tab.line)
        reader.check()
        return tab.t_ns, reader
    frame_dir = root / L.CAM_FRAMES
    present = set(os.listdir(frame_dir)) if frame_dir.is_dir() else set()
    for i, n in enumerate(names):
        if n not in present and not (frame_dir / n).is_file():
            where = f"{L.CAM_FRAMES}/{n}"
            hint = "" if frame_dir.is_dir() else f" (and no {L.CAM_DIR}/video.mkv|.avi|.mp4)"
            raise SessionError(
                f"{L.CAM_CSV} line {tab.line(i)}: frame file {where} is missing{hint}"
            )
    return tab.t_ns, PngFrames(root, list(names), tab.t_ns, t0, tab.line)


class PngFrames:
    """Lazy PNG frames: ``reader(start, stop)`` yields (t s, image) — gray HxW or BGR HxWx3 uint8.

    Frames are decoded ahead of the consumer on ``workers`` threads with
    :func:`.png.read_png` (OpenCV's pixels, about a third of its time, without the GIL, so
    decoding overlaps with tracking), at most ``read_ahead`` per worker: memory stays small.
    """

    workers = 2
    read_ahead = 4

    def __init__(self, root: Path, names: list[str], t_ns: np.ndarray, t0: int, line_of):
        self.root, self.names, self.t_ns, self.t0, self.line_of = root, names, t_ns, t0, line_of

    def path(self, i: int) -> Path:
        return self.root / L.CAM_FRAMES / self.names[i]

    def _read(self, i):
        from .png import read_png

        image = read_png(self.path(i))
        if image is None:
            rel = f"{L.CAM_FRAMES}/{self.names[i]}"
            raise SessionError(
                f"{rel} (listed in {L.CAM_CSV} line {self.line_of(i)}): cannot be decoded as an image"
            )
        return image

    def images(self, start: int = 0, stop: int | None = None, workers: int | None = None):
        """(index, image) in order; a bad frame raises its SessionError when its turn comes."""
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        workers = max(1, int(workers or self.workers))
        order = iter(range(*slice(start, stop).indices(len(self.names))))
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="png-read") as pool:
            pending: deque = deque()
            for i in order:
                pending.append((i, pool.submit(self._read, i)))
                if len(pending) >= self.read_ahead * workers:
                    break
            while pending:
                i, fut = pending.popleft()
                image = fut.result()  # re-raises the SessionError of a bad frame, in order
                nxt = next(order, None)
                if nxt is not None:
                    pending.append((nxt, pool.submit(self._read, nxt)))
                yield i, image

    def __call__(self, start: int = 0, stop: int | None = None):
        t = _seconds(self.t_ns, self.t0)
        for i, image in self.images(start, stop):
            yield float(t[i]), image


class VideoFrames:
    """Lazy video frames (cv2.VideoCapture); data.csv names the frame index of each stamp."""

    def __init__(self, root: Path, rel: str, t_ns: np.ndarray, idx: np.ndarray, t0: int, line_of):
        self.root, self.rel, self.t_ns, self.idx, self.t0, self.line_of = (
            root,
            rel,
            t_ns,
            idx,
            t0,
            line_of,
        )
        # video.yaml (written by our SessionWriter) says whether frames are grayscale; without
        # it the decoder's pixel format decides (Y800/GREY -> HxW, anything else -> BGR).
        info = Y.load_yaml(root, L.VIDEO_YAML) or {}
        self.channels = Y.integer(info, "channels", L.VIDEO_YAML, default=None)
        if self.channels not in (None, 1, 3):
            raise SessionError(f"{L.VIDEO_YAML}: channels: expected 1 or 3, got {self.channels}")

    def _open(self):
        import cv2

        cap = cv2.VideoCapture(str(self.root / self.rel))
        if not cap.isOpened():
            raise SessionError(
                f"{self.rel}: cannot open the video (corrupt, or a codec this OpenCV lacks)"
            )
        if self.channels is not None:
            return cap, self.channels == 1
        fourcc = int(cap.get(cv2.CAP_PROP_CODEC_PIXEL_FORMAT))
        fmt = "".join(chr((fourcc >> (8 * k)) & 0xFF) for k in range(4))
        return cap, fmt in GRAY_FOURCCS

    def check(self) -> None:
        """Cheap load-time check: the file opens and holds the last listed frame."""
        import cv2

        cap, _ = self._open()
        try:
            need = int(self.idx[-1]) + 1
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            if count >= need:
                return
            ok = cap.set(cv2.CAP_PROP_POS_FRAMES, need - 1) and cap.read()[0]
            if not ok:
                if count <= 0:
                    ok, _ = cap.read()  # no count and no seeking: at least one frame must decode
                    if ok:
                        return
                raise SessionError(
                    f"{self.rel}: holds {max(count, 0)} frames, but {L.CAM_CSV} line "
                    f"{self.line_of(len(self.idx) - 1)} lists frame index {need - 1}"
                )
        finally:
            cap.release()

    def __call__(self, start: int = 0, stop: int | None = None):
        import cv2

        rng = range(*slice(start, stop).indices(len(self.idx)))
        if len(rng) == 0:
            return
        t = _seconds(self.t_ns, self.t0)
        cap, gray = self._open()
        try:
            pos = 0
            first = int(self.idx[rng.start])
            if first > 0 and cap.set(cv2.CAP_PROP_POS_FRAMES, first):
                pos = int(cap.get(cv2.CAP_PROP_POS_FRAMES))
                if pos != first:  # imprecise seek: start over and decode sequentially
                    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    pos = 0
            for i in rng:
                want = int(self.idx[i])
                image = None
                while pos <= want:
                    ok, image = cap.read()
                    if not ok:
                        raise SessionError(
                            f"{self.rel}: frame {want} (listed in {L.CAM_CSV} line {self.line_of(i)}) "
                            "cannot be decoded (video shorter than listed, or corrupt)"
                        )
                    pos += 1
                if gray and image.ndim == 3:
                    image = np.ascontiguousarray(image[:, :, 0])
                yield float(t[i]), image
        finally:
            cap.release()
