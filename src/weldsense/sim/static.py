"""``imu-static``: a multi-position static IMU recording for calibration (METHODS.md I5).

The IMU is set in 6 face-up orientations (+Z, +X, +Y, -Z, -X, -Y of S pointing up,
each 90° from the last) and 6 oblique ones (12: more than the full accelerometer model's
9 unknowns, see :func:`weldsense.imu.calibration.calibrate_accelerometer`), each held still for a few seconds,
with smooth rotations about its own origin in between:

    q_WS(t) = q_a ⊗ exp(s(t) · log(q_a* ⊗ q_b)),   s = minimum-jerk 0 -> 1

so the accelerometer senses gravity only while still, f_S = R_SW (0, 0, 9.81).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import quaternion as quat
from .motion import minimum_jerk
from .scenarios import draw

N_OBLIQUE = 6
UP_AXES = [("+Z", (0, 0, 1)), ("+X", (1, 0, 0)), ("+Y", (0, 1, 0)), ("-Z", (0, 0, -1)), ("-X", (-1, 0, 0)),
           ("-Y", (0, -1, 0))]


def q_up(up_S, heading):
    """q_WS that turns the sensor axis ``up_S`` to world +Z, then rotates about Z by ``heading``."""
    u = np.asarray(up_S, dtype=float)
    u /= np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    c = float(u @ z)
    if c < -0.999999:
        arc = quat.from_rotvec(np.array([np.pi, 0.0, 0.0]))
    else:
        axis = np.cross(u, z)
        s = np.linalg.norm(axis)
        arc = quat.IDENTITY.copy() if s < 1e-12 else quat.from_rotvec(axis / s * np.arctan2(s, c))
    return quat.multiply(quat.from_rotvec(np.array([0.0, 0.0, heading])), arc)


@dataclass
class StaticTrajectory:
    """Piecewise holds and minimum-jerk slerps of q_WS about a fixed IMU origin."""

    knots: list  # [(t_start_move, t_end_move, q_from, q_to)], sorted
    q0: np.ndarray
    p_S: np.ndarray
    T_TS: np.ndarray

    def q_WS(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q = np.broadcast_to(self.q0, (len(t), 4)).copy()
        for t0, t1, qa, qb in self.knots:
            d = quat.log(quat.normalize(quat.multiply(quat.conjugate(qa), qb)))
            s = minimum_jerk((t - t0) / (t1 - t0))
            m = t >= t0
            q[m] = quat.multiply(qa, quat.exp(s[m, None] * d))
        return q

    def pose(self, t):
        q_WS = self.q_WS(t)
        q_TS = quat.from_matrix(self.T_TS[:3, :3])
        q_WT = quat.multiply(q_WS, quat.conjugate(q_TS))
        p_tip = self.p_S - quat.rotate(q_WT, np.broadcast_to(self.T_TS[:3, 3], (len(q_WT), 3)))
        return p_tip, q_WT

    def velocity(self, t, h=1e-5):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return (self.pose(t + h)[0] - self.pose(t - h)[0]) / (2 * h)


def static_motion(scn, rng, T_TS):
    """The trajectory and the list of still intervals (t0, t1, label) with their q_WS."""
    orient = [(name, q_up(up, rng.uniform(-np.pi, np.pi))) for name, up in UP_AXES]
    for k in range(N_OBLIQUE):
        ax = rng.standard_normal(3)
        orient.append((f"oblique{k + 1}", quat.multiply(q_up(ax, rng.uniform(-np.pi, np.pi)), quat.IDENTITY)))
    holds = [draw(rng, scn.static_hold_s) for _ in orient]
    move = float(scn.static_move_s)
    total = sum(holds) + move * (len(orient) - 1) + 1.0
    scale = min(1.0, (float(scn.duration_s) - 1.0) / (total - 1.0))  # shorter sessions shrink every phase
    knots, intervals = [], []
    t = 0.5 * scale
    for i, (name, q) in enumerate(orient):
        if i > 0:
            qa = orient[i - 1][1]
            qb = q if float(q @ qa) >= 0 else -q
            orient[i] = (name, qb)
            knots.append((t, t + move * scale, qa, qb))
            t += move * scale
        intervals.append((t, t + holds[i] * scale, name, orient[i][1]))
        t += holds[i] * scale
    traj = StaticTrajectory(knots=knots, q0=orient[0][1], p_S=np.array([0.05, 0.02, 0.03]), T_TS=T_TS)
    return traj, intervals


def simulate_static(scn, seed, out, rngs, force, progress):
    from ..session.writer import SessionWriter
    from . import rig
    from .run import imu_measurements, imu_stamps, make_imu_sensor, make_rig
    from .truth_files import write_sim_truth

    T_TS = rig.mounting(scn, rngs["mount"])
    traj, intervals = static_motion(scn, rngs["motion"], T_TS)
    t, t_ns = imu_stamps(scn)
    gyr, acc, b_w, b_a, q_WS, model = imu_measurements(scn, traj, t, T_TS, rngs)
    p, q_WT = traj.pose(t)
    v = traj.velocity(t)
    with SessionWriter(out, rig=make_rig(scn), imu_sensor=make_imu_sensor(scn, T_TS), camera=None,
                       force=force) as w:
        w.add_imu(t_ns, gyr, acc)
        w.add_truth(t_ns, p, q_WT, v, b_w, b_a)
    g_S = [quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, 9.81])) for *_, q in intervals]
    write_sim_truth(
        out, scenario=scn, seed=seed, camera=None, latency_s=None, imu_model=model, T_TS=T_TS, events=[],
        welder={},
        extra={"static_positions": [
            {"label": name, "t0_s": float(a), "t1_s": float(b), "q_WS": q.tolist(), "gravity_S_m_s2": g.tolist()}
            for (a, b, name, q), g in zip(intervals, g_S, strict=True)
        ]},
    )
    return out
