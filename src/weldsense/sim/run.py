"""``simulate()``: build a scenario's truth, derive the sensors, write the session folder.

Randomness: one :class:`numpy.random.SeedSequence` per seed, spawned into one child
stream per component (``STREAMS``), so changing one component's parameters never
shifts another's random numbers.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..geometry import quaternion as quat
from ..session.model import ElectrodeSpec, ImuSensor, MarkerSpec, Rig
from . import events as ev
from . import kinematics, rig
from .imu_model import ImuErrorModel
from .motion import weld_motion, weld_timeline
from .scenarios import Scenario, draw, get
from .truth_files import FrameTruth, write_sim_truth

log = logging.getLogger(__name__)

STREAMS = ("motion", "imu", "camera", "render", "events", "mount", "frames", "mag")
MAG_W = np.array([20.0, 0.0, -45.0])  # µT, a mid-latitude field in W (heading arbitrary)


def _streams(seed: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return {name: np.random.default_rng(c) for name, c in zip(STREAMS, children, strict=True)}


def simulate(scenario: str | Scenario = "gtaw-side", seed: int = 0, out=Path("session"), *, force: bool = False,
             progress: Callable | None = None, **overrides) -> Path:
    """Write a synthetic session with truth to ``out`` and return its path.

    ``overrides`` replace scenario fields (``duration_s``, ``imu_rate_hz``, ``camera_fps``,
    ``frames="png"|"video"|"none"`` (none: frame stamps and truth, no images), ``latency_s``,
    ``imu_noise=False`` for an ideal IMU,
    ``weave=True|(freq_hz, amp_mm)``, ...; see :class:`weldsense.sim.scenarios.Scenario`).
    ``progress`` wraps the frame loop (e.g. a tqdm bar).  Refuses a non-empty ``out``
    unless ``force``.
    """
    scn = scenario if isinstance(scenario, Scenario) else get(scenario)
    scn = scn.with_overrides(**overrides)
    scn.validate()
    rngs = _streams(seed)
    out = Path(out)
    if scn.kind == "weld":
        return _simulate_weld(scn, seed, out, rngs, force, progress)
    if scn.kind == "chessboard":
        from .chessboard import simulate_chessboard

        return simulate_chessboard(scn, seed, out, rngs, force, progress)
    from .static import simulate_static

    return simulate_static(scn, seed, out, rngs, force, progress)


# -- shared pieces ------------------------------------------------------------------------------


def make_rig(scn: Scenario, marker: MarkerSpec | None = None) -> Rig:
    from .render import body_end_to_tip, electrode_of

    mode = scn.vision_mode if scn.vision_mode in ("silhouette", "marker") else "silhouette"
    return Rig(
        process=scn.process,
        procedure=scn.procedure,
        torch_length_m=float(scn.torch_length_m),
        torch_radius_m=float(scn.torch_radius_m),
        vision_mode=mode,
        marker=marker,
        electrode=ElectrodeSpec(*electrode_of(scn.process)),
        body_end_to_tip_m=body_end_to_tip(scn.process, float(scn.torch_length_m)),
        extra={"simulator": {"scenario": scn.name}},
    )


def make_imu_sensor(scn: Scenario, T_TS) -> ImuSensor:
    u = scn.imu_unit or {}  # a given unit's noise, else the scenario's
    return ImuSensor(
        T_BS=T_TS if scn.mounting_known else None,
        rate_hz=float(scn.imu_rate_hz),
        gyroscope_noise_density=float(u.get("gyroscope_noise_density", scn.gyro_noise_density)),
        gyroscope_random_walk=float(u.get("gyroscope_random_walk", scn.gyro_random_walk)),
        accelerometer_noise_density=float(u.get("accelerometer_noise_density", scn.acc_noise_density)),
        accelerometer_random_walk=float(u.get("accelerometer_random_walk", scn.acc_random_walk)),
    )


def imu_stamps(scn: Scenario):
    """Sample times (s from the start) and their int64 ns stamps on the IMU clock."""
    n = int(np.floor(scn.duration_s * scn.imu_rate_hz)) + 1
    k = np.arange(n, dtype=np.int64)
    period_ns = int(round(1e9 / scn.imu_rate_hz))
    t_ns = int(scn.t0_ns) + k * period_ns
    return k * period_ns * 1e-9, t_ns


def imu_measurements(scn, traj, t, T_TS, rngs, arc_on=None):
    """Ideal kinematics -> error model; returns gyr, acc, true biases, q_WS and the model."""
    gyr_true, f_true, q_WS = kinematics.ideal_imu(traj, t, T_TS)
    model = ImuErrorModel.from_scenario(scn, rngs["imu"])
    if scn.imu_unit is not None:  # the same unit as another recording (the draws above still made)
        model = model.with_unit(scn.imu_unit, where=f"scenario {scn.name}: imu_unit")
    dt = 1.0 / scn.imu_rate_hz
    gyr, acc, b_w, b_a = model.apply(gyr_true, f_true, dt, rngs["imu"], arc_on=arc_on)
    return gyr, acc, b_w, b_a, q_WS, model


def frame_times(scn: Scenario, rng: np.random.Generator, latency: float):
    """Regular capture times (s) and their stamps: capture + latency + jitter (strictly increasing)."""
    period = 1.0 / scn.camera_fps
    first = rng.uniform(0.0, period)
    sig = float(scn.frame_jitter_s)
    last = scn.duration_s - latency - 4 * sig - 1e-3
    n = int(np.floor((last - first) / period)) + 1 if last > first else 0
    t_cap = first + period * np.arange(n)
    jitter = np.clip(rng.standard_normal(n) * sig, -3 * sig, 3 * sig)
    stamp = t_cap + latency + jitter
    return t_cap, stamp


def to_ns(scn, t):
    return int(scn.t0_ns) + np.round(np.asarray(t) * 1e9).astype(np.int64)


def _mag(scn, q_WS, rng):
    """Magnetometer (µT in S): m_S = R_SW m_W + noise."""
    m = quat.rotate(quat.conjugate(q_WS), np.broadcast_to(MAG_W, q_WS[:, 1:].shape))
    if scn.imu_noise:
        m = m + 0.3 * rng.standard_normal(m.shape)
    return m


# -- the weld pass ------------------------------------------------------------------------------


class FrameSink:
    """Hands frames to ``writer.add_frame`` on a worker thread (PNG encoding releases the GIL,
    so it overlaps with rendering the next frame).  Order is kept; errors re-raise on close."""

    def __init__(self, writer, maxsize=6):
        import queue
        import threading

        self.writer = writer
        self.q = queue.Queue(maxsize=maxsize)
        self.error = None
        self.thread = threading.Thread(target=self._work, name="sim-frames", daemon=True)
        self.thread.start()

    def _work(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is None:
                try:
                    self.writer.add_frame(*item)
                except BaseException as exc:  # re-raised in the caller's thread on close()
                    self.error = exc

    def put(self, stamp_ns, image):
        if self.error is not None:
            raise self.error
        self.q.put((stamp_ns, image))

    def close(self):
        self.q.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error


def _simulate_weld(scn, seed, out, rngs, force, progress):
    from ..session.writer import SessionWriter
    from .render import SceneRenderer

    tl = weld_timeline(scn)
    events = ev.plan_events(scn, tl.t_on, tl.t_off, rngs["events"])
    traj, tl, welder = weld_motion(scn, rngs["motion"], [(e.kind, e.t0, e.t1) for e in events])
    T_TS = rig.mounting(scn, rngs["mount"])
    t, t_ns = imu_stamps(scn)
    arc_on = tl.arc_on(t)
    gyr, acc, b_w, b_a, q_WS, model = imu_measurements(scn, traj, t, T_TS, rngs, arc_on)
    p, q_WT = traj.pose(t)
    v = traj.velocity(t)

    with_camera = scn.vision_mode in ("silhouette", "marker")
    # camera looks at the middle of the pass, a little behind the tip (the torch leans back)
    x_end = float(traj.channels([tl.t_off])[0, 0])
    target = np.array([0.5 * x_end - 0.02 * np.sin(np.radians(scn.travel_angle_deg)) * 3, 0.0,
                       0.42 * scn.torch_length_m])
    cam_rng = rngs["camera"]
    camera = rig.camera(scn, cam_rng, target)
    latency = draw(rngs["frames"], scn.latency_s)
    marker = None
    if scn.vision_mode == "marker":
        marker = MarkerSpec(T_TM=rig.marker_pose(scn.torch_length_m, scn.torch_radius_m, scn.process))

    writer = SessionWriter(out, rig=make_rig(scn, marker), imu_sensor=make_imu_sensor(scn, T_TS),
                           camera=camera if with_camera else None, frames="png" if scn.frames == "none" else scn.frames,
                           video_fps=float(scn.camera_fps), force=force)
    frame_rows = []
    with writer:
        writer.add_imu(t_ns, gyr, acc)
        writer.add_truth(t_ns, p, q_WT, v, b_w, b_a)
        if scn.mag:
            writer.add_mag(t_ns, _mag(scn, q_WS, rngs["mag"]))
        writer.flush()
        if with_camera:
            t_cap, stamp = frame_times(scn, rngs["frames"], latency)
            stamp_ns = to_ns(scn, stamp)
            cap_ns = to_ns(scn, t_cap)
            ctwd0 = welder["target_ctwd_mm"] * 1e-3
            render = scn.frames != "none"  # "none": the frames' times and truth only (an ideal tracker's input)
            renderer = SceneRenderer(camera, rngs["render"], process=scn.process, torch_length=scn.torch_length_m,
                                     torch_radius=scn.torch_radius_m, ctwd=ctwd0, x_end=x_end, T_TS=T_TS,
                                     marker=marker, color=scn.color) if render else None
            p_f, q_f = traj.pose(t_cap) if len(t_cap) else (np.zeros((0, 3)), np.zeros((0, 4)))
            x_pass = traj.channels(np.clip(t_cap, tl.t_on, tl.t_off))[:, 0] if len(t_cap) else np.zeros(0)
            ft = FrameTruth(camera, scn.torch_length_m)
            idx = range(len(t_cap))
            if progress is not None:
                idx = progress(idx, total=len(t_cap), desc=f"simulate {scn.name}", unit="frame")
            sink = FrameSink(writer)
            try:
                for j in idx:
                    tc = float(t_cap[j])
                    active = [(e.kind, e.progress(tc), e.strength(tc)) for e in events if e.strength(tc) > 0]
                    heat = 0.0 if tc < tl.t_on else (1.0 if tc < tl.t_off else float(np.exp(-(tc - tl.t_off) / 1.5)))
                    if render:
                        img = renderer.render(tc, p_f[j], q_f[j], arc=_arc_level(tc, tl), exposure=_exposure(tc, tl),
                                              x_bead=max(0.0, x_pass[j]) if tc >= tl.t_on else 0.0, heat=heat,
                                              events=active)
                        sink.put(int(stamp_ns[j]), img)
                    hidden = [e.kind for e in events if e.covers(tc)]
                    frame_rows.append(ft.row(int(stamp_ns[j]), int(cap_ns[j]), p_f[j], q_f[j], hidden))
            finally:
                sink.close()
    if with_camera:
        ft.write(out, frame_rows)
    write_sim_truth(
        out,
        scenario=scn,
        seed=seed,
        camera=camera if with_camera else None,
        latency_s=latency if with_camera else None,
        imu_model=model,
        T_TS=T_TS,
        events=events,
        welder=welder,
        extra={"timeline": {"t_rest_end_s": tl.t_rest_end, "t_arc_on_s": tl.t_on, "t_arc_off_s": tl.t_off,
                            "t_lifted_s": tl.t_lifted},
               "torch_temperature_c": {"t_s": t[:: max(1, len(t) // 200)].round(4).tolist(),
                                       "T": model.temperature(len(t), 1.0 / scn.imu_rate_hz, arc_on)[
                                           :: max(1, len(t) // 200)].round(3).tolist()}},
    )
    return out


def _arc_level(t, tl):
    """Arc brightness: on between t_on and t_off with 30 ms ramps."""
    return float(np.clip(min((t - tl.t_on) / 0.03, (tl.t_off - t) / 0.03), 0.0, 1.0))


def _exposure(t, tl):
    """Auto-exposure gain: drops to 0.65 with a 0.3 s time constant once the arc is on, recovers after."""
    if t < tl.t_on:
        return 1.0
    on = 1.0 - np.exp(-(min(t, tl.t_off) - tl.t_on) / 0.3)
    if t >= tl.t_off:
        on *= np.exp(-(t - tl.t_off) / 0.5)
    return float(1.0 - 0.35 * on)
