"""Write a session folder (DESIGN.md §4): incrementally (simulator, live recorder) or at once.

Crash safety: rows are kept as whole lines in memory and handed to the OS in one
``os.write`` per batch — at least every ``FLUSH_INTERVAL_S`` seconds or ``FLUSH_BYTES``
bytes, whichever comes first — so a process killed at any instant leaves complete lines
on disk (the OS keeps what was written even when the process dies).  ``flush()`` also
``fsync``s, which makes everything so far durable against a power cut.  A PNG frame is
written completely before its row is appended to ``cam0/data.csv``.

Numbers are written so that the reader gets back exactly what was written: int64
nanosecond stamps as integers and floats as Python's shortest repr, which round-trips
bit for bit.  Video (``frames="video"``) uses FFV1 (lossless) in ``video.mkv``; when this
OpenCV build cannot write it, FFV1 in ``video.avi``, then MJPG in ``video.avi`` (lossy,
a warning is logged); ``mav0/cam0/video.yaml`` records codec, fps and channels (1 =
grayscale, given back as HxW).  A video is only finalised on ``close()``: for live
recording that must survive a crash use PNG frames.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np
import yaml

from ..errors import SessionError
from . import layout as L
from .model import CameraModel, ImuSensor, Rig, Session

log = logging.getLogger(__name__)

FLUSH_INTERVAL_S = 0.2  # hand rows to the OS at least this often (when rows keep coming)
FLUSH_BYTES = 1 << 18  # ... or when this many bytes are pending

# (fourcc, file name, lossless) in order of preference
VIDEO_CODECS = (
    ("FFV1", "video.mkv", True),
    ("FFV1", "video.avi", True),
    ("MJPG", "video.avi", False),
)


# -- YAML helpers ---------------------------------------------------------------------------


def _dump_yaml(path: Path, data: dict) -> None:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=1000)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def camera_yaml_dict(camera: CameraModel, rate_hz: float | None = None, comment: str = "") -> dict:
    """cam0/sensor.yaml as EuRoC/Kalibr write it, plus the extension ``T_WS`` (= T_WC)."""
    d: dict = {"sensor_type": "camera", "comment": comment or "weldsense camera"}
    if rate_hz is not None:
        d["rate_hz"] = float(rate_hz)
    d["resolution"] = [int(camera.width), int(camera.height)]
    d["camera_model"] = "pinhole"
    d["intrinsics"] = L.floats([camera.fx, camera.fy, camera.cx, camera.cy])
    skew = float(camera.K[0, 1])
    if skew != 0.0:
        d["skew"] = skew  # extension: K[0,1]; EuRoC intrinsics have no skew
    dist = np.asarray(camera.dist, dtype=float)
    d["distortion_model"] = "radial-tangential"
    d["distortion_coefficients"] = L.floats(dist if dist[4] != 0.0 else dist[:4])
    if camera.T_WC is not None:
        d["T_WS"] = L.matrix_to_yaml(camera.T_WC)
    return d


def imu_yaml_dict(imu_sensor: ImuSensor) -> dict:
    """imu0/sensor.yaml as EuRoC/Kalibr write it (T_BS = T_TS, the mounting, when known)."""
    extra = dict(imu_sensor.extra)
    d: dict = {"sensor_type": "imu", "comment": extra.pop("comment", "weldsense IMU")}
    extra.pop("sensor_type", None)
    if imu_sensor.T_BS is not None:
        d["T_BS"] = L.matrix_to_yaml(imu_sensor.T_BS)
    for key in (
        "rate_hz",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
        "accelerometer_noise_density",
        "accelerometer_random_walk",
    ):
        value = getattr(imu_sensor, key)
        if value is not None:
            d[key] = float(value)
    d.update(_plain(extra))
    return d


def rig_yaml_dict(rig: Rig) -> dict:
    """weld.yaml (DESIGN.md §4); unknown keys of ``rig.extra`` are written back where they came from."""
    extra = _plain(dict(rig.extra))
    torch = {"length_m": float(rig.torch_length_m), "radius_m": float(rig.torch_radius_m)}
    torch_extra = dict(extra.pop("torch", None) or {})
    el_extra = dict(torch_extra.pop("electrode", None) or {})
    torch.update(torch_extra)
    if getattr(rig, "body_end_to_tip_m", None) is not None:
        torch["body_end_to_tip_m"] = float(rig.body_end_to_tip_m)
    el = getattr(rig, "electrode", None)
    if el is not None:
        el_extra.update({k: float(v) for k, v in (("radius_m", el.radius_m), ("point_m", el.point_m),
                                                   ("stickout_max_m", el.stickout_max_m)) if v is not None})
    if el_extra:
        torch["electrode"] = el_extra
    vision: dict = {"mode": str(rig.vision_mode)}
    vision_extra = dict(extra.pop("vision", None) or {})
    marker_extra = dict(vision_extra.pop("marker", None) or {})
    if rig.marker is not None:
        m = rig.marker
        marker = {
            "dictionary": str(m.dictionary),
            "id": int(m.id),
            "size_m": float(m.size_m),
            "T_TM": L.matrix_to_yaml(m.T_TM),
        }
        marker.update(marker_extra)
        vision["marker"] = marker
    vision.update(vision_extra)
    d: dict = {
        "process": str(rig.process),
        "procedure": str(rig.procedure),
        "torch": torch,
        "vision": vision,
    }
    if rig.welder is not None:
        d["welder"] = str(rig.welder)
    d.update(extra)
    return d


def _plain(obj):
    """numpy scalars/arrays -> plain Python so safe_dump accepts them."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_camera_yaml(path, camera: CameraModel, rate_hz=None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _dump_yaml(path, camera_yaml_dict(camera, rate_hz))
    return path


def write_imu_yaml(path, imu_sensor: ImuSensor) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _dump_yaml(path, imu_yaml_dict(imu_sensor))
    return path


def write_rig_yaml(path, rig: Rig) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _dump_yaml(path, rig_yaml_dict(rig))
    return path


# -- CSV appender ---------------------------------------------------------------------------


class _CsvAppender:
    """Whole lines, batched, one os.write per batch; fsync on flush()."""

    def __init__(self, path: Path, header: list[str]):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self.pending: list[str] = []
        self.pending_bytes = 0
        self.last_write = time.monotonic()
        self.last_t: int | None = None
        self.rows = 0
        self._write_all((",".join(header) + "\n").encode())

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]

    def append(self, text: str, n_rows: int) -> None:
        self.pending.append(text)
        self.pending_bytes += len(text)
        self.rows += n_rows
        if (
            self.pending_bytes >= FLUSH_BYTES
            or time.monotonic() - self.last_write >= FLUSH_INTERVAL_S
        ):
            self.write_pending()

    def write_pending(self) -> None:
        if self.pending:
            self._write_all("".join(self.pending).encode())
            self.pending.clear()
            self.pending_bytes = 0
        self.last_write = time.monotonic()

    def flush(self) -> None:
        self.write_pending()
        os.fsync(self.fd)

    def close(self) -> None:
        if self.fd is not None:
            self.flush()
            os.close(self.fd)
            self.fd = None

    def check_stamps(self, t: np.ndarray, what: str) -> None:
        """Stamps must increase strictly, across calls too (the reader insists on it)."""
        if t.size == 0:
            return
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise SessionError(
                f"{what}: timestamps must increase strictly, got {t[i]} then {t[i + 1]}"
            )
        if self.last_t is not None and t[0] <= self.last_t:
            raise SessionError(
                f"{what}: timestamp {t[0]} is not after the previous one {self.last_t}"
            )
        self.last_t = int(t[-1])


def _rows_text(t_ns: np.ndarray, values: np.ndarray) -> str:
    """'t,v1,...,vk\\n' per row: int stamps, floats as shortest repr (exact round trip)."""
    ts = t_ns.tolist()
    vals = values.tolist()
    return "".join(f"{t},{','.join(map(repr, row))}\n" for t, row in zip(ts, vals, strict=True))


def _as_stamps(t_ns, what: str) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t_ns))
    if t.ndim != 1:
        raise SessionError(
            f"{what}: timestamps must be a scalar or a 1-D array, got shape {t.shape}"
        )
    if t.dtype.kind == "f":
        if not np.all(np.isfinite(t)) or np.any(t != np.round(t)):
            raise SessionError(f"{what}: timestamps must be integer nanoseconds")
    elif t.dtype.kind not in "iu":
        raise SessionError(f"{what}: timestamps must be integer nanoseconds, got dtype {t.dtype}")
    return t.astype(np.int64)


def _as_block(x, n: int, k: int, what: str, finite: bool = True) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and n == 1:
        a = a[None, :]
    if a.shape != (n, k):
        raise SessionError(f"{what}: expected shape ({n}, {k}), got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise SessionError(
            f"{what}: values must be finite (NaN/inf is only allowed in ground truth)"
        )
    return a


# -- the writer -----------------------------------------------------------------------------


def _link_or_copy(source, target: Path) -> bool:
    """Hard-link ``source`` to ``target`` (a copy across file systems); False when it is unreadable."""
    try:
        os.link(source, target)
        return True
    except OSError:
        pass
    try:
        shutil.copyfile(source, target)
        return True
    except OSError:
        target.unlink(missing_ok=True)
        return False


def _prepare_dir(path: Path, force: bool) -> None:
    if path.exists() and not path.is_dir():
        raise SessionError(f"{path}: exists and is not a folder")
    if path.exists() and any(path.iterdir()):
        if not force:
            raise SessionError(f"{path}: folder is not empty (use --force to overwrite it)")
        for child in path.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    path.mkdir(parents=True, exist_ok=True)


class SessionWriter:
    """Append IMU / magnetometer / frame / truth rows to a new session folder.

    >>> with SessionWriter(out, rig=Rig(), imu_sensor=ImuSensor(rate_hz=1000.0)) as w:
    ...     w.add_imu(t_ns, gyr, acc)      # one sample or (N,), (N,3), (N,3)
    ...     w.add_frame(t_frame_ns, image)

    Files are created lazily: ``mag0``, ``cam0`` and the truth folder only appear when
    their first row arrives; ``imu0/data.csv`` is always created (the one required file).
    """

    def __init__(
        self,
        path,
        *,
        rig: Rig,
        imu_sensor: ImuSensor | None = None,
        camera: CameraModel | None = None,
        frames: str = "png",
        video_fps: float = 30.0,
        force: bool = False,
    ):
        if frames not in ("png", "video"):
            raise SessionError(f"SessionWriter: frames must be 'png' or 'video', got {frames!r}")
        self.path = Path(path)
        _prepare_dir(self.path, force)
        self.rig = rig
        self.imu_sensor = imu_sensor if imu_sensor is not None else ImuSensor()
        self.camera = camera
        self.frames_mode = frames
        self.video_fps = float(video_fps)
        self.video_path: Path | None = None
        self.video_lossless: bool | None = None
        self._video = None
        self._video_shape: tuple | None = None
        self._n_frames = 0
        self._closed = False
        write_rig_yaml(self.path / L.WELD_YAML, rig)
        write_imu_yaml(self.path / L.IMU_YAML, self.imu_sensor)
        if camera is not None:
            write_camera_yaml(
                self.path / L.CAM_YAML, camera, rate_hz=video_fps if frames == "video" else None
            )
        self._imu = _CsvAppender(self.path / L.IMU_CSV, L.IMU_HEADER)
        self._mag: _CsvAppender | None = None
        self._cam: _CsvAppender | None = None
        self._truth: _CsvAppender | None = None
        self._movement: _CsvAppender | None = None

    # -- rows -------------------------------------------------------------------------------
    def add_imu(self, t_ns, gyr, acc) -> None:
        """One sample (int, (3,), (3,)) or many ((N,), (N,3), (N,3)); rad/s and m/s² in S."""
        self._check_open()
        t = _as_stamps(t_ns, "add_imu")
        g = _as_block(gyr, len(t), 3, "add_imu gyr")
        a = _as_block(acc, len(t), 3, "add_imu acc")
        self._imu.check_stamps(t, "add_imu")
        self._imu.append(_rows_text(t, np.hstack([g, a])), len(t))

    def add_mag(self, t_ns, mag) -> None:
        """Magnetometer, µT in S: one sample or many."""
        self._check_open()
        if self._mag is None:
            self._mag = _CsvAppender(self.path / L.MAG_CSV, L.MAG_HEADER)
        t = _as_stamps(t_ns, "add_mag")
        m = _as_block(mag, len(t), 3, "add_mag mag")
        self._mag.check_stamps(t, "add_mag")
        self._mag.append(_rows_text(t, m), len(t))

    def add_truth(self, t_ns, p, q, v, b_w, b_a, movement=None) -> None:
        """Ground truth rows: tip p (m), q_WT [w,x,y,z], v (m/s), b_w (rad/s), b_a (m/s²).

        NaN is allowed here (reference unavailable at that instant).  ``movement``
        (bool per row, optional) goes to ``movement.csv`` beside the truth file.
        """
        self._check_open()
        if self._truth is None:
            self._truth = _CsvAppender(self.path / L.TRUTH_CSV, L.TRUTH_HEADER)
        t = _as_stamps(t_ns, "add_truth")
        n = len(t)
        blocks = [
            _as_block(p, n, 3, "add_truth p", finite=False),
            _as_block(q, n, 4, "add_truth q", finite=False),
            _as_block(v, n, 3, "add_truth v", finite=False),
            _as_block(b_w, n, 3, "add_truth b_w", finite=False),
            _as_block(b_a, n, 3, "add_truth b_a", finite=False),
        ]
        if movement is not None:
            mv = np.atleast_1d(np.asarray(movement)).astype(bool)
            if mv.shape != (n,):
                raise SessionError(f"add_truth movement: expected shape ({n},), got {mv.shape}")
        elif self._movement is not None:
            raise SessionError(
                "add_truth: movement was given before, it must be given for every row"
            )
        if movement is not None and self._movement is None:
            if self._truth.rows:
                raise SessionError("add_truth: movement must be given from the first truth row on")
            self._movement = _CsvAppender(self.path / L.MOVEMENT_CSV, L.MOVEMENT_HEADER)
        self._truth.check_stamps(t, "add_truth")
        self._truth.append(_rows_text(t, np.hstack(blocks)), n)
        if movement is not None:
            text = "".join(
                f"{ti},{int(m)}\n" for ti, m in zip(t.tolist(), mv.tolist(), strict=True)
            )
            self._movement.append(text, n)

    def add_frame(self, t_ns: int, image, source=None) -> None:
        """One frame, uint8 HxW (grayscale) or HxWx3 (BGR): a PNG, or the next video frame.

        ``source``: a PNG file that holds exactly this image (a replayed recording); it is
        hard-linked (copied across file systems) instead of encoded again.
        """
        self._check_open()
        t = _as_stamps(t_ns, "add_frame")
        if t.size != 1:
            raise SessionError("add_frame: one frame at a time (t_ns must be a single integer)")
        img = np.asarray(image)
        if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
            raise SessionError(
                f"add_frame: expected uint8 HxW or HxWx3, got {img.dtype} {img.shape}"
            )
        if self._cam is None:
            self._cam = _CsvAppender(self.path / L.CAM_CSV, L.CAM_HEADER)
            if self.frames_mode == "png":
                (self.path / L.CAM_FRAMES).mkdir(parents=True, exist_ok=True)
        self._cam.check_stamps(t, "add_frame")
        stamp = int(t[0])
        import cv2

        if self.frames_mode == "png":
            name = f"{stamp}.png"
            target = self.path / L.CAM_FRAMES / name
            tmp = target.with_name(f".{name}.tmp.png")
            if not (source is not None and str(source).lower().endswith(".png") and _link_or_copy(source, tmp)):
                # no source, or it is gone (a temporary recording already removed): encode it
                if not cv2.imwrite(str(tmp), img):
                    raise SessionError(f"add_frame: could not write {tmp}")
            os.replace(tmp, target)  # the row below only ever names a complete file
            self._cam.append(f"{stamp},{name}\n", 1)
        else:
            if self._video is None:
                self._open_video(img)
            if img.shape != self._video_shape:
                raise SessionError(
                    f"add_frame: every video frame must have the first one's shape {self._video_shape}, got {img.shape}"
                )
            self._video.write(img)
            self._cam.append(f"{stamp},{self._n_frames}\n", 1)
        self._n_frames += 1

    def _open_video(self, img: np.ndarray) -> None:
        import cv2

        h, w = img.shape[:2]
        color = img.ndim == 3
        for fourcc, name, lossless in VIDEO_CODECS:
            target = self.path / L.CAM_DIR / name
            vw = cv2.VideoWriter(
                str(target), cv2.VideoWriter_fourcc(*fourcc), self.video_fps, (w, h), isColor=color
            )
            if vw.isOpened():
                self._video, self.video_path, self.video_lossless = vw, target, lossless
                self._video_shape = img.shape
                self._video_info = {
                    "file": name,
                    "codec": fourcc,
                    "lossless": lossless,
                    "fps": self.video_fps,
                    "channels": 1 if img.ndim == 2 else 3,
                    "width": int(w),
                    "height": int(h),
                }
                _dump_yaml(self.path / L.VIDEO_YAML, self._video_info)
                if not lossless:
                    log.warning("%s: lossless FFV1 unavailable, writing lossy %s", target, fourcc)
                return
            vw.release()
            target.unlink(missing_ok=True)
        raise SessionError(
            f"{self.path / L.CAM_DIR}: this OpenCV build cannot write FFV1 or MJPG video"
        )

    # -- lifetime ---------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise SessionError(f"{self.path}: SessionWriter is closed")

    def _appenders(self):
        return [
            a
            for a in (self._imu, self._mag, self._cam, self._truth, self._movement)
            if a is not None
        ]

    def flush(self) -> None:
        """Make everything written so far durable (os.write + fsync of every CSV)."""
        for a in self._appenders():
            a.flush()

    def close(self) -> None:
        if self._closed:
            return
        if self._video is not None:
            self._video.release()
            self._video = None
            _dump_yaml(self.path / L.VIDEO_YAML, {**self._video_info, "frames": self._n_frames})
        for a in self._appenders():
            a.close()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing sensible left to do
            pass


def write_session(path, session: Session, *, frames: str = "png", force: bool = False) -> Path:
    """Write a whole :class:`Session` (frames taken from ``session.frames()``)."""
    fps = 30.0
    if session.n_frames >= 2:
        ft = session.frame_t_ns
        fps = float((len(ft) - 1) / ((ft[-1] - ft[0]) * 1e-9))
    with SessionWriter(
        path,
        rig=session.rig,
        imu_sensor=session.imu_sensor,
        camera=session.camera,
        frames=frames,
        video_fps=fps,
        force=force,
    ) as w:
        imu = session.imu
        w.add_imu(imu.t_ns, imu.gyr, imu.acc)
        if imu.mag is not None:
            if imu.t_mag_ns is not None:
                t_mag_ns = imu.t_mag_ns
            else:
                t_mag = imu.t if imu.t_mag is None else imu.t_mag
                t_mag_ns = session.t0_ns + np.round(np.asarray(t_mag) * 1e9).astype(np.int64)
            w.add_mag(t_mag_ns, imu.mag)
        if session.truth is not None:
            tr = session.truth
            w.add_truth(tr.t_ns, tr.p, tr.q, tr.v, tr.b_w, tr.b_a, movement=tr.movement)
        if session.n_frames:
            for t_ns, (_, image) in zip(session.frame_t_ns.tolist(), session.frames(), strict=True):
                w.add_frame(int(t_ns), image)
    return Path(path)
