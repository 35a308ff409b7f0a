"""Closed-form torch trajectories and the IMU / vision measurements they imply.

For tests and benchmarks of the fusion estimator without the renderer: the truth
is analytic (angles and tip as sums of sines), the IMU is differentiated from it,
the vision observations are the truth projected through the CameraModel with
pixel noise.  Every random number comes from one seeded generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import pose
from ..geometry import quaternion as quat
from ..geometry.camera import CameraModel
from ..geometry.quantities import torch_from_angles


@dataclass
class SyntheticRun:
    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    q_WT: np.ndarray
    p_tip: np.ndarray
    b_S: np.ndarray
    observations: list  # list of (stamp, Observation | None)
    camera: CameraModel
    R_TS: np.ndarray
    t_TS: np.ndarray
    latency_s: float
    torch_length_m: float


def side_camera(distance=0.45, fx=800.0, dist=(-0.12, 0.05, 0.001, -0.0008, 0.0)) -> CameraModel:
    """A camera on −Y at ``distance`` looking along +Y at the plane y = 0, x right, z up in view."""
    # camera axes in W: x_C = +X_W, y_C = −Z_W (image down), z_C = +Y_W
    R_WC = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    T_WC = pose.make(R_WC, [0.06, -distance, 0.08])
    return CameraModel.from_intrinsics(fx, fx, 320.0, 240.0, dist=dist, width=640, height=480, T_WC=T_WC)


def make_run(
    duration_s=12.0,
    rate_hz=400.0,
    fps=30.0,
    seed=0,
    latency_s=0.045,
    marker=False,
    dropouts=(),
    gyro_noise=2e-4,
    acc_noise=0.02,
    pixel_noise=0.3,
    bias0=(0.004, -0.006, 0.003),
    bias_drift=(2e-4, 1.5e-4, -2.5e-4),
    R_TS=None,
    torch_length_m=0.20,
    speed=0.004,
    rest_s=1.0,
) -> SyntheticRun:
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * np.pi, 6)
    up = 8  # truth oversampled for differentiation
    n = int(round(duration_s * rate_hz)) + 1
    tf = np.arange((n - 1) * up + 1 + 2 * up) / (rate_hz * up) - 1.0 / rate_hz
    move = np.clip((tf - rest_s) / 1.0, 0.0, 1.0)
    move = move * move * (3 - 2 * move)  # smooth start after a rest
    tau = np.radians(10 + 6 * move * np.sin(0.9 * tf + ph[0]) + 2 * move * np.sin(2.3 * tf + ph[1]))
    om = np.radians(80 + 5 * move * np.sin(0.6 * tf + ph[2]) + 1.5 * move * np.sin(1.9 * tf + ph[3]))
    roll = np.radians(3 * move * np.sin(0.4 * tf + ph[4]))
    q = torch_from_angles(tau, om, roll)
    # keep a continuous hemisphere
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    tt = np.maximum(tf - rest_s, 0)
    px = speed * tt + 0.002 * move * np.sin(1.3 * tf + ph[5])
    py = np.zeros_like(tf) if not marker else 0.0015 * move * np.sin(2.0 * tf)
    pz = 0.004 + 0.001 * move * np.sin(0.8 * tf + ph[1])
    p = np.column_stack([px, py, pz])
    if R_TS is None:
        R_TS = quat.to_matrix(quat.from_rotvec([0.05, -0.08, 0.6]))
    R_TS = np.asarray(R_TS, float)
    t_TS = np.array([0.0, 0.01, -torch_length_m])
    q_TS = quat.from_matrix(R_TS)
    q_WS = quat.multiply(q, q_TS)
    dtf = 1.0 / (rate_hz * up)
    p_imu = p + quat.rotate(q, np.broadcast_to(t_TS, p.shape))
    a_W = (p_imu[2:] - 2 * p_imu[1:-1] + p_imu[:-2]) / dtf**2
    f_W = a_W + np.array([0.0, 0.0, 9.81])
    f_S = quat.rotate(quat.conjugate(q_WS[1:-1]), f_W)
    idx = np.arange(n) * up + up - 1  # indices into the interior arrays
    t = tf[1:-1][idx]
    t = t - t[0]
    # gyro sample k: the mean rate over the interval ending at t_k (the simulator's convention)
    qs = q_WS[1:-1][idx]
    qprev = q_WS[1:-1][np.maximum(idx - up, 0)]
    gyr_true = 2 * quat.log(quat.multiply(quat.conjugate(qprev), qs)) * rate_hz
    acc_true = f_S[idx]
    # bias: constant, then a linear thermal drift (rad/s²) once the "arc" is on at 2 s
    b_S = np.asarray(bias0) + np.outer(np.clip(t - 2.0, 0, None), bias_drift)
    gyr = gyr_true + b_S + gyro_noise * np.sqrt(rate_hz) * rng.standard_normal((n, 3))
    acc = acc_true + acc_noise * np.sqrt(rate_hz) * rng.standard_normal((n, 3)) * 0.1
    q_true = q[1:-1][idx]
    p_true = p[1:-1][idx]
    cam = side_camera()
    obs = _observations(rng, t, q_true, p_true, cam, fps, latency_s, marker, dropouts, pixel_noise, torch_length_m)
    return SyntheticRun(t, gyr, acc, q_true, p_true, b_S, obs, cam, R_TS, t_TS, latency_s, torch_length_m)


def _observations(rng, t, q, p, cam, fps, latency, marker, dropouts, pixel_noise, L):
    Observation = _observation_class()
    out = []
    tc = np.arange(0.0, t[-1] - latency - 1e-9, 1.0 / fps)
    for tk in tc:
        k = min(int(np.searchsorted(t, tk)), len(t) - 1)
        # truth at the capture time (interpolated linearly: sub-sample accurate at 400 Hz)
        k0 = max(k - 1, 0)
        w = 0.0 if k == k0 else (tk - t[k0]) / (t[k] - t[k0])
        qk = quat.normalize((1 - w) * q[k0] + w * q[k])
        pk = (1 - w) * p[k0] + w * p[k]
        stamp = tk + latency
        if any(a <= tk < b for a, b in dropouts):
            out.append((stamp, None))
            continue
        a = quat.rotate(qk, [0.0, 0.0, 1.0])
        uv = cam.project(np.vstack([pk, pk - L * a]))
        uv = uv + pixel_noise * rng.standard_normal(uv.shape)
        tip_uv, tail_uv = uv[0], uv[1]
        axis = tip_uv - tail_uv
        axis /= np.linalg.norm(axis)
        ray, c0 = cam.ray_world(tip_uv[None])
        s_ = -c0[1] / ray[0, 1]
        tip_W = c0 + s_ * ray[0]
        pose_WT = cov = None
        if marker:
            dq = quat.from_rotvec(0.004 * rng.standard_normal(3))
            pose_WT = pose.from_quat(quat.multiply(qk, dq), pk + 0.0004 * rng.standard_normal(3))
            cov = np.diag([0.004**2] * 3 + [0.0004**2] * 3)
        out.append(
            (
                stamp,
                Observation(
                    t=stamp,
                    axis_uv=axis,
                    angle_rad=float(np.arctan2(axis[1], axis[0])),
                    tip_uv=tip_uv,
                    tail_uv=tail_uv,
                    tip_W=tip_W,
                    pose_WT=pose_WT,
                    pose_cov=cov,
                    quality=0.9,
                ),
            )
        )
    return out


def _observation_class():
    """vision.observation.Observation, or a stand-in with the same fields while vision is incomplete."""
    try:
        from ..vision.observation import Observation

        return Observation
    except ImportError:  # pragma: no cover - only while the vision package is being written
        from dataclasses import field, make_dataclass

        return make_dataclass(
            "Observation",
            [("t", float), ("axis_uv", object), ("angle_rad", float), ("tip_uv", object), ("tail_uv", object),
             ("tip_W", object, field(default=None)), ("pose_WT", object, field(default=None)),
             ("pose_cov", object, field(default=None)), ("quality", float, field(default=1.0)),
             ("reason", str, field(default="")), ("diagnostics", dict, field(default_factory=dict))],
        )


def to_session(run: SyntheticRun, T_BS_known=True, path="synthetic"):
    """An in-memory Session (no frames; pass ``run.observations`` to ``process``)."""
    from pathlib import Path

    from ..session.model import GroundTruth, ImuData, ImuSensor, Rig, Session

    t0_ns = 1_700_000_000_000_000_000
    t_ns = t0_ns + np.round(run.t * 1e9).astype(np.int64)
    T_BS = pose.make(run.R_TS, run.t_TS) if T_BS_known else None
    n = len(run.t)
    truth = GroundTruth(t=run.t, t_ns=t_ns, p=run.p_tip, q=run.q_WT, v=np.gradient(run.p_tip, run.t, axis=0), b_w=run.b_S, b_a=np.zeros((n, 3)))
    stamps = np.array([s for s, _ in run.observations])
    return Session(
        path=Path(path),
        rig=Rig(torch_length_m=run.torch_length_m, vision_mode="marker" if any(o is not None and o.pose_WT is not None for _, o in run.observations) else "silhouette"),
        imu=ImuData(t=run.t, gyr=run.gyr, acc=run.acc, t_ns=t_ns),
        imu_sensor=ImuSensor(T_BS=T_BS, rate_hz=float((n - 1) / run.t[-1])),
        camera=run.camera,
        frame_t_ns=t0_ns + np.round(stamps * 1e9).astype(np.int64),
        truth=truth,
        t0_ns=t0_ns,
    )


def observations_from_sim_truth(session, pixel_noise=0.3, rot_noise=0.003, pos_noise=0.0003, seed=0):
    """Ideal-tracker observations of a simulated session, from its ``mav0/cam0/truth.csv``.

    Test and benchmark support only (the estimators never read simulator truth): the
    true tip and tail pixels plus Gaussian pixel noise, the tip on the side plane from
    the camera ray, and in marker mode the true pose plus noise.  Frames that are not
    visible or that lie in a vision event give None.  Returns (stamp, Observation|None).
    """
    import pandas as pd

    Observation = _observation_class()
    rng = np.random.default_rng(seed)
    df = pd.read_csv(session.path / "mav0" / "cam0" / "truth.csv")
    cam = session.camera
    tr = session.truth
    marker = session.rig.vision_mode == "marker"
    out = []
    for row in df.itertuples(index=False):
        stamp = (int(row.t_ns) - session.t0_ns) * 1e-9
        ev = row.event if isinstance(row.event, str) else ""
        if not int(row.visible) or ev:
            out.append((stamp, None))
            continue
        uv = np.array([[row.tip_u, row.tip_v], [row.tail_u, row.tail_v]]) + pixel_noise * rng.standard_normal((2, 2))
        axis = uv[0] - uv[1]
        axis /= np.linalg.norm(axis)
        ray, c0 = cam.ray_world(uv[:1])
        tip_W = c0 + (-c0[1] / ray[0, 1]) * ray[0]
        pose_WT = cov = None
        if marker:
            tc = (int(row.t_capture_ns) - session.t0_ns) * 1e-9
            k = int(np.clip(np.searchsorted(tr.t, tc), 1, len(tr.t) - 1))
            w = (tc - tr.t[k - 1]) / (tr.t[k] - tr.t[k - 1])
            q = quat.normalize((1 - w) * tr.q[k - 1] + w * tr.q[k])
            p = (1 - w) * tr.p[k - 1] + w * tr.p[k]
            pose_WT = pose.from_quat(quat.multiply(quat.from_rotvec(rot_noise * rng.standard_normal(3)), q), p + pos_noise * rng.standard_normal(3))
            cov = np.diag([rot_noise**2] * 3 + [pos_noise**2] * 3)
        out.append((stamp, Observation(t=stamp, axis_uv=axis, angle_rad=float(np.arctan2(axis[1], axis[0])), tip_uv=uv[0], tail_uv=uv[1], tip_W=tip_W, pose_WT=pose_WT, pose_cov=cov, quality=0.9)))
    return out
