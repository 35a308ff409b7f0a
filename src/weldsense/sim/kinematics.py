"""What an ideal IMU on the torch senses, derived exactly from the truth trajectory.

The IMU sits at ``T_TS`` (lever arm r = t_TS, rotation R_TS) on the torch:

    q_WS(t)  = q_WT(t) ⊗ q_TS
    p_S(t)   = p_tip(t) + R_WT(t) r                          IMU origin in W
    ω_k      = (2/Ts) · log(q_WS,k* ⊗ q_WS,k+1)              mean rate over [t_k, t_k+1]
    f_S(t)   = R_SW(t) · (p̈_S(t) - g_W),   g_W = (0, 0, -9.81)   specific force

The gyro sample is the *exact* rotation of its interval, so integrating it with
q_{k+1} = q_k ⊗ exp(Ts/2 · ω_k) (METHODS.md I1) reproduces q_WS to round-off.
p̈_S is a central second difference of the smooth trajectory with a step of
20 µs (truncation and round-off both below 1e-6 m/s² for welding motion).
"""

from __future__ import annotations

import numpy as np

from ..geometry import quaternion as quat

G_W = np.array([0.0, 0.0, -9.81])
_H = 2e-5


def imu_position(traj, t, T_TS):
    """IMU origin in W (N, 3) at times t."""
    p, q = traj.pose(t)
    return p + quat.rotate(q, np.broadcast_to(T_TS[:3, 3], p.shape))


def ideal_imu(traj, t, T_TS):
    """Ideal gyro (N, 3) rad/s, specific force (N, 3) m/s² in S, and q_WS (N, 4) at the samples t.

    ``t`` must be uniformly spaced.  Like a real IMU (whose sample at t_k reports the
    rotation of the interval that ends at t_k), gyro sample k is the mean rate over
    [t_{k-1}, t_k]; the first sample uses the orientation one step before ``t[0]``.
    Integrating q_k = q_{k-1} ⊗ exp(Ts/2 · ω_k) therefore reproduces q_WS exactly.
    """
    t = np.asarray(t, dtype=float)
    dt = (t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 else 1e-3
    q_TS = quat.from_matrix(T_TS[:3, :3])
    t_ext = np.insert(t, 0, t[0] - dt)
    _, q_WT = traj.pose(t_ext)
    q_WS = quat.multiply(q_WT, q_TS)
    # ω_k = 2/Ts · log(q_{k-1}* ⊗ q_k): the exact increment of the interval ending at t_k
    dq = quat.normalize(quat.multiply(quat.conjugate(q_WS[:-1]), q_WS[1:]))
    gyr = 2.0 * quat.log(dq) / dt
    # f_S = R_SW (p̈_S - g_W)
    p_m, p_0, p_p = (imu_position(traj, t + s, T_TS) for s in (-_H, 0.0, _H))
    a_W = (p_p - 2.0 * p_0 + p_m) / (_H * _H)
    f_S = quat.rotate(quat.conjugate(q_WS[1:]), a_W - G_W)
    return gyr, f_S, q_WS[1:]
