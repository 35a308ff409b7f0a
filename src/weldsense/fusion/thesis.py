r"""The thesis's own pipeline (METHODS.md V8, I1, I5-I7, F1), kept for comparison.

No Kalman filter:

1. gyro integration (I1) from the gravity-aligned first orientation, with the static
   bias of the initial rest subtracted (I5):  q_{k+1} = q_k ⊗ exp(Ts/2 · R_TS(ω_k − b₀));
2. the sweep-line angle of each good frame (V8, ``Observation.angle_rad``) smoothed by
   the switching RLS predictor (I6, I7: ``weldsense.imu.rls.filter_signal``);
3. vision compensates the gyro drift (F1): at each good frame the drift is the angle
   between the smoothed vision angle and the angle the gyro orientation projects to,
   d_k = wrap(α_vision − α_gyro); it is smoothed by a second switching predictor and
   applied as a rotation of the orientation about the camera's optical axis
   (q ← exp(φ z_C / 2) ⊗ q), held between frames;
4. the tip is the last good vision tip (zero-order hold); speed by DESIGN §3.

Heading (the rotation about the vertical) comes from the first orientation's
assumption as in the fusion filter, corrected only through the image angle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import quaternion as quat
from .estimator import new_state, pack_coefficients
from .kernels import init_attitude, predict_angle


@dataclass
class ThesisOutput:
    t: np.ndarray
    q_WT: np.ndarray
    tip_W: np.ndarray
    vision_ok: np.ndarray
    imu_ok: np.ndarray
    diagnostics: dict = field(default_factory=dict)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def run_thesis(t, gyr, acc, observations, time_offset, geometry, settings, use_vision=True, rest_s=0.5, rls_order=3, rls_lambda=0.98, rls_threshold=0.02):
    from ..imu.rls import filter_signal

    t = np.asarray(t, float)
    R_TS = np.asarray(geometry.R_TS, float)
    w_T = np.asarray(gyr, float) @ R_TS.T
    f_T = np.asarray(acc, float) @ R_TS.T
    n0 = max(2, int(np.searchsorted(t, t[0] + rest_s)))
    b0 = w_T[:n0].mean(axis=0)
    c = pack_coefficients(settings, geometry, use_vision)
    s = new_state()
    f0 = f_T[:n0].mean(axis=0)
    init_attitude(s, c, f0[0], f0[1], f0[2])
    q0 = s[:4].copy()
    wm = 0.5 * (w_T[1:] + w_T[:-1]) - b0
    q = quat.integrate_gyro(q0, wm, np.diff(t))
    tip = np.full((len(t), 3), np.nan)
    vision_ok = np.zeros(len(t), bool)
    diag = {}
    if use_vision and geometry.camera is not None and geometry.camera.T_WC is not None:
        good = []
        for it in observations:
            st, ob = it if isinstance(it, tuple) else (it.t, it)
            if ob is not None and ob.is_good and ob.tip_W is not None:
                good.append((float(st) - time_offset, ob))
        good.sort(key=lambda x: x[0])
        if len(good) > rls_order + 2:
            tc = np.array([g[0] for g in good])
            alpha = np.unwrap(np.array([g[1].angle_rad for g in good]))
            alpha_s = filter_signal(alpha, rls_order, rls_lambda, 1e-2, rls_threshold)
            k = np.clip(np.searchsorted(t, tc) - 1, 0, len(t) - 1)
            a_gyro = np.array([predict_angle(c, *q[k[i]], *good[i][1].tip_W) for i in range(len(good))])
            d = np.unwrap(_wrap(alpha_s - a_gyro))
            d_s = filter_signal(d, rls_order, rls_lambda, 1e-2, rls_threshold)
            # hold the correction (and the tip) from each frame until the next one
            idx = np.searchsorted(tc, t, side="right") - 1
            have = idx >= 0
            phi = np.where(have, d_s[np.clip(idx, 0, None)], 0.0)
            z_C = geometry.camera.T_WC[:3, 2]
            corr = quat.from_rotvec(phi[:, None] * z_C[None, :])
            q = quat.multiply(corr, q)
            tips = np.array([g[1].tip_W for g in good])
            tip[have] = tips[idx[have]]
            age = t - np.where(have, tc[np.clip(idx, 0, None)], -np.inf)
            vision_ok = have & (age < 0.2)
            diag = {"thesis_frame_t": tc, "thesis_drift_rad": d, "thesis_drift_smoothed_rad": d_s}
    return ThesisOutput(t, q, tip, vision_ok, np.ones(len(t), bool), diag)
