"""IMU error model of the simulator (METHODS.md I3, I5).

    ω_meas = S_w ω_true + b_w(t) + v_w        v_w ~ N(0, σ_w² I),  σ_w = N_w / √Ts
    a_meas = S_a f_true + b_a(t) + v_a        v_a ~ N(0, σ_a² I),  σ_a = N_a / √Ts
    b_w(t) = b_w0 + Σ K_w √Ts n_k + k_T (T(t) - T_amb)       random walk + temperature drift
    b_a(t) = b_a0 + Σ K_a √Ts n_k
    T_{k+1} = T_k + (Ts/τ_T) (T_amb + ΔT·arc_on_k - T_k)     torch temperature near the arc

S = I + diag(scale) + skew-free misalignment (off-diagonal terms); the output is
then quantised to the LSB and clipped to the full-scale range.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scenarios import Scenario, draw


def _signed(rng, spec):
    v = draw(rng, spec)
    return v * (1.0 if rng.random() < 0.5 else -1.0)


@dataclass
class ImuErrorModel:
    """Deterministic errors plus noise densities of one IMU (all SI, axes of S)."""

    S_w: np.ndarray = field(default_factory=lambda: np.eye(3))  # gyro scale/misalignment
    S_a: np.ndarray = field(default_factory=lambda: np.eye(3))  # accelerometer scale/misalignment
    b_w: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad/s, initial gyro bias
    b_a: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m/s², accelerometer bias
    gyro_noise_density: float = 0.0  # rad/s/√Hz
    acc_noise_density: float = 0.0  # m/s²/√Hz
    gyro_random_walk: float = 0.0  # rad/s²/√Hz
    acc_random_walk: float = 0.0  # m/s³/√Hz
    gyro_temp_coeff: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad/s/K
    temp_ambient_c: float = 25.0
    temp_rise_k: float = 0.0  # steady-state rise while the arc is on
    temp_tau_s: float = 45.0
    gyro_lsb: float = 0.0  # rad/s, 0 = no quantisation
    acc_lsb: float = 0.0  # m/s²
    gyro_range: float = np.inf  # rad/s full scale
    acc_range: float = np.inf  # m/s²

    @classmethod
    def ideal(cls) -> ImuErrorModel:
        """A perfect sensor: output = truth."""
        return cls()

    #: sim_truth.yaml keys of what belongs to the unit itself (not to the torch's heating)
    UNIT_KEYS = {
        "S_w": "S_w", "S_a": "S_a", "b_w0_rad_s": "b_w", "b_a0_m_s2": "b_a",
        "gyroscope_noise_density": "gyro_noise_density", "accelerometer_noise_density": "acc_noise_density",
        "gyroscope_random_walk": "gyro_random_walk", "accelerometer_random_walk": "acc_random_walk",
        "gyro_temp_coeff_rad_s_K": "gyro_temp_coeff", "gyro_lsb_rad_s": "gyro_lsb", "acc_lsb_m_s2": "acc_lsb",
        "gyro_range_rad_s": "gyro_range", "acc_range_m_s2": "acc_range",
    }
    UNIT_VECTORS = ("b_w0_rad_s", "b_a0_m_s2", "gyro_temp_coeff_rad_s_K")

    def with_unit(self, unit: dict, where: str = "imu unit") -> ImuErrorModel:
        """This model with the unit's own errors replaced by ``unit`` (the ``imu`` block of another
        session's sim_truth.yaml, :meth:`to_dict`'s keys): the same IMU in another recording.  The
        torch's heating (temp_rise_K, temp_tau_s) stays this session's."""
        from dataclasses import replace

        from ..errors import ConfigError

        if not isinstance(unit, dict):
            raise ConfigError(f"{where}: expected the imu block of a sim_truth.yaml (a mapping)")
        missing = [k for k in self.UNIT_KEYS if k not in unit]
        if missing:
            raise ConfigError(f"{where}: missing {', '.join(missing)} (not a simulated IMU's truth?)")
        kw = {}
        for key, name in self.UNIT_KEYS.items():
            shape = (3, 3) if key in ("S_w", "S_a") else (3,) if key in self.UNIT_VECTORS else ()
            try:
                v = np.asarray(unit[key], dtype=float)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}: {key} is not numeric: {unit[key]!r}") from None
            if v.shape != shape or np.isnan(v).any():
                raise ConfigError(f"{where}: {key} must be {'a number' if not shape else f'{shape} numbers'}, got {unit[key]!r}")
            kw[name] = v if shape else float(v)
        return replace(self, **kw)

    @classmethod
    def from_scenario(cls, scn: Scenario, rng: np.random.Generator) -> ImuErrorModel:
        """Draw the IMU's errors from the scenario's ranges (always the same number of draws)."""
        deg = np.pi / 180.0

        def matrix(scale, mis):
            S = np.eye(3)
            for i in range(3):
                S[i, i] += _signed(rng, scale)
            for i in range(3):
                for j in range(3):
                    if i != j:
                        S[i, j] = _signed(rng, mis)
            return S

        m = cls(
            S_w=matrix(scn.gyro_scale_frac, scn.gyro_misalign_rad),
            S_a=matrix(scn.acc_scale_frac, scn.acc_misalign_rad),
            b_w=np.array([_signed(rng, scn.gyro_bias_deg_s) for _ in range(3)]) * deg,
            b_a=np.array([_signed(rng, scn.acc_bias_m_s2) for _ in range(3)]),
            gyro_noise_density=scn.gyro_noise_density,
            acc_noise_density=scn.acc_noise_density,
            gyro_random_walk=scn.gyro_random_walk,
            acc_random_walk=scn.acc_random_walk,
            gyro_temp_coeff=np.array([_signed(rng, scn.gyro_temp_coeff_deg_s_K) for _ in range(3)]) * deg,
            temp_rise_k=draw(rng, scn.torch_temp_rise_K),
            temp_tau_s=draw(rng, scn.torch_temp_tau_s),
            gyro_lsb=scn.gyro_lsb_deg_s * deg,
            acc_lsb=scn.acc_lsb_m_s2,
            gyro_range=scn.gyro_range_deg_s * deg,
            acc_range=scn.acc_range_m_s2,
        )
        return m if scn.imu_noise else cls.ideal()

    def temperature(self, n, dt, arc_on=None):
        """Torch temperature (°C) per sample: first-order rise toward T_amb + ΔT while arcing."""
        T = np.full(n, self.temp_ambient_c)
        if arc_on is None or self.temp_rise_k == 0.0:
            return T
        a = dt / self.temp_tau_s
        target = self.temp_ambient_c + self.temp_rise_k * np.asarray(arc_on, dtype=float)
        for k in range(1, n):
            T[k] = T[k - 1] + a * (target[k - 1] - T[k - 1])
        return T

    def apply(self, omega_true, f_true, dt, rng, arc_on=None):
        """Measured (gyr, acc) and the true biases (b_w_t, b_a_t), each (N, 3), from true values in S."""
        w = np.asarray(omega_true, dtype=float)
        f = np.asarray(f_true, dtype=float)
        n = len(w)
        sq = np.sqrt(dt)
        # draws in a fixed order, whatever the densities are
        n_w, n_a = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
        rw_w, rw_a = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
        # b(t) = b0 + Σ K √Ts n_k (+ k_T ΔT for the gyro)
        b_w_t = self.b_w + np.cumsum(self.gyro_random_walk * sq * rw_w, axis=0) - self.gyro_random_walk * sq * rw_w[0]
        b_a_t = self.b_a + np.cumsum(self.acc_random_walk * sq * rw_a, axis=0) - self.acc_random_walk * sq * rw_a[0]
        T = self.temperature(n, dt, arc_on)
        b_w_t = b_w_t + np.outer(T - self.temp_ambient_c, self.gyro_temp_coeff)
        gyr = w @ self.S_w.T + b_w_t + self.gyro_noise_density / sq * n_w
        acc = f @ self.S_a.T + b_a_t + self.acc_noise_density / sq * n_a
        if self.gyro_lsb > 0:
            gyr = np.round(gyr / self.gyro_lsb) * self.gyro_lsb
        if self.acc_lsb > 0:
            acc = np.round(acc / self.acc_lsb) * self.acc_lsb
        gyr = np.clip(gyr, -self.gyro_range, self.gyro_range)
        acc = np.clip(acc, -self.acc_range, self.acc_range)
        return gyr, acc, b_w_t, b_a_t

    def to_dict(self):
        """The true parameters, for sim_truth.yaml (SI)."""
        r = lambda a: np.asarray(a, dtype=float).round(12).tolist()  # noqa: E731
        return {
            "S_w": r(self.S_w),
            "S_a": r(self.S_a),
            "b_w0_rad_s": r(self.b_w),
            "b_a0_m_s2": r(self.b_a),
            "gyroscope_noise_density": float(self.gyro_noise_density),
            "accelerometer_noise_density": float(self.acc_noise_density),
            "gyroscope_random_walk": float(self.gyro_random_walk),
            "accelerometer_random_walk": float(self.acc_random_walk),
            "gyro_temp_coeff_rad_s_K": r(self.gyro_temp_coeff),
            "temp_ambient_c": float(self.temp_ambient_c),
            "temp_rise_K": float(self.temp_rise_k),
            "temp_tau_s": float(self.temp_tau_s),
            "gyro_lsb_rad_s": float(self.gyro_lsb),
            "acc_lsb_m_s2": float(self.acc_lsb),
            "gyro_range_rad_s": float(self.gyro_range),
            "acc_range_m_s2": float(self.acc_range),
        }
