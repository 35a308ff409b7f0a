"""Simulator scenarios: one dataclass of parameters per named session type.

A parameter given as a number is used as is; a parameter given as a ``(lo, hi)``
pair is drawn uniformly from that range with the seeded generator of the
component it belongs to (motion, imu, camera, ...).  Every draw happens in a
fixed order whether the value is fixed or not, so overriding one parameter never
shifts the random numbers of another (see :func:`draw`).

Units are in the names at this edge (``_deg``, ``_mm``, ``_mm_s``, ``_hz``, ``_s``);
the simulator converts to SI immediately.

Vision events are ``(kind, at, duration_s)`` with kind one of ``flash``,
``occlusion``, ``smoke``, ``features_lost`` and ``at`` the start as a fraction of
the welding pass (0 = arc on, 1 = arc off), so events scale with ``duration_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import ConfigError

Range = float | tuple[float, float]

EVENT_KINDS = ("flash", "occlusion", "smoke", "features_lost")


@dataclass(frozen=True)
class Scenario:
    """Parameters of one simulated session (defaults: the ``gtaw-side`` demo)."""

    name: str = "gtaw-side"
    description: str = "GTAW butt weld seen from the side, silhouette tracking"
    kind: str = "weld"  # weld | chessboard | imu-static
    process: str = "GTAW"  # GTAW | GMAW
    procedure: str = "gtaw-flat-butt"
    vision_mode: str = "silhouette"  # silhouette | marker | none (no camera)

    # -- session -----------------------------------------------------------------------
    duration_s: float = 20.0  # whole session, rests included
    imu_rate_hz: float = 200.0  # 100..1000
    camera_fps: float = 30.0
    frames: str = "png"  # png | video | none (the camera, its frame times and their truth, no images: for ideal-tracker studies)
    t0_ns: int = 1_765_584_000_000_000_000  # IMU clock at the first sample (ns)
    mag: bool = False  # also write mav0/mag0 (world field, no arc disturbance)

    # -- torch and rig -------------------------------------------------------------------
    torch_length_m: float = 0.20
    torch_radius_m: float = 0.010
    mounting_known: bool = True  # write T_BS in imu0/sensor.yaml
    mount_roll_deg: Range = (20.0, 40.0)  # IMU rotation about X_T (sign drawn too)
    mount_tilt_deg: Range = (1.0, 5.0)  # small extra rotations about Y_T and Z_T
    lever_arm_m: Range = (0.185, 0.205)  # IMU origin this far back along -Z_T
    lever_lateral_m: Range = (0.008, 0.016)  # and this far off the axis (box on the body)

    # -- welder behaviour (X3) -------------------------------------------------------------
    travel_angle_deg: float = 17.5  # procedure target, > 0 push
    work_angle_deg: float = 90.0
    speed_mm_s: Range = (2.5, 3.5)  # target travel speed
    ctwd_mm: Range = (2.0, 3.0)  # arc length (GTAW) / contact-tip-to-work (GMAW)
    habit_travel_deg: Range = (-4.0, 4.0)  # habitual offsets from the target
    habit_work_deg: Range = (-4.0, 4.0)
    habit_aim_mm: Range = (-0.8, 0.8)
    habit_speed_frac: Range = (-0.12, 0.12)
    drift_travel_deg_s: Range = (-0.25, 0.25)  # fatigue: slow linear drift during the pass
    drift_work_deg_s: Range = (-0.15, 0.15)
    drift_speed_frac_s: Range = (-0.008, 0.002)
    drift_ctwd_mm_s: Range = (0.0, 0.04)
    wander_angle_deg: float = 1.2  # band-limited (0.05-0.5 Hz) wander, std
    wander_aim_mm: float = 0.3
    wander_speed_frac: float = 0.05
    wander_ctwd_mm: float = 0.25
    wander_roll_deg: float = 3.0
    tremor_freq_hz: Range = (8.0, 12.0)  # physiological tremor
    tremor_amp_deg: Range = (0.1, 0.3)
    tremor_amp_mm: Range = (0.03, 0.07)
    rest_tremor_factor: float = 0.01  # torch resting on its support at start and end
    weave_freq_hz: float = 0.0  # 0 = no weave; 2-6 Hz
    weave_amp_mm: float = 0.0  # 1-3 mm
    n_shifts: int = 2  # sudden shifts, corrected by the welder
    shift_travel_deg: Range = (4.0, 8.0)
    shift_work_deg: Range = (4.0, 8.0)
    shift_speed_frac: Range = (0.2, 0.35)
    shift_aim_mm: Range = (1.0, 2.0)
    shift_tau_s: Range = (0.8, 1.2)  # correction time constant
    rest_start_s: float = 2.0
    rest_end_s: float = 1.5

    # -- IMU errors (METHODS.md I3, I5); each axis draws a value and a random sign --------
    imu_noise: bool = True  # False: ideal sensor (no noise, bias, scale, quantisation)
    gyro_bias_deg_s: Range = (-0.6, 0.6)
    acc_bias_m_s2: Range = (-0.06, 0.06)
    gyro_scale_frac: Range = (-0.005, 0.005)
    gyro_misalign_rad: Range = (-0.003, 0.003)
    acc_scale_frac: Range = (-0.005, 0.005)
    acc_misalign_rad: Range = (-0.003, 0.003)
    gyro_noise_density: float = 1.0e-4  # rad/s/sqrt(Hz)
    acc_noise_density: float = 1.5e-3  # m/s^2/sqrt(Hz)
    gyro_random_walk: float = 2.0e-5  # rad/s^2/sqrt(Hz)
    acc_random_walk: float = 3.0e-4  # m/s^3/sqrt(Hz)
    gyro_temp_coeff_deg_s_K: Range = (-0.02, 0.02)  # per axis, gyro bias per kelvin
    torch_temp_rise_K: Range = (30.0, 50.0)  # steady-state rise while arcing
    torch_temp_tau_s: Range = (30.0, 60.0)
    gyro_range_deg_s: float = 2000.0
    acc_range_m_s2: float = 16 * 9.81
    gyro_lsb_deg_s: float = 1.0 / 16.4
    acc_lsb_m_s2: float = 9.81 / 2048.0
    # the same IMU unit as another simulated recording: its sim_truth.yaml ``imu`` block (scale and
    # misalignment, biases, noise, temperature coefficient, LSB, range), e.g. an imu-static
    # recording to calibrate the IMU of a weld session with; None: the errors drawn from the ranges
    # above.  The simulated unit repeats its biases exactly from one recording to the next.
    imu_unit: dict | None = None

    # -- camera (V1) -----------------------------------------------------------------------
    fx_px: Range = (585.0, 615.0)
    fy_over_fx: Range = (0.997, 1.003)
    cx_offset_px: Range = (-8.0, 8.0)
    cy_offset_px: Range = (-8.0, 8.0)
    k1: Range = (-0.3, -0.1)
    k2: Range = (0.02, 0.12)
    p1: Range = (-1.0e-3, 1.0e-3)
    p2: Range = (-1.0e-3, 1.0e-3)
    k3: Range = (-0.02, 0.02)
    width: int = 640
    height: int = 480
    camera_distance_m: Range = (0.35, 0.45)
    camera_elevation_deg: Range = (8.0, 14.0)  # looking slightly down on the side plane
    camera_yaw_deg: Range = (-3.0, 3.0)
    latency_s: Range = (0.030, 0.060)  # frame stamp = capture + latency + jitter
    frame_jitter_s: float = 0.002  # std of the stamp jitter
    color: bool = True  # BGR frames (False: grayscale)

    # -- vision events ---------------------------------------------------------------------
    events: tuple = ()
    hiccups: int = 0  # short random natural hiccups (glove passes, puffs of smoke)

    # -- chessboard --------------------------------------------------------------------
    board_cols: int = 9  # inner corners
    board_rows: int = 6
    board_square_m: float = 0.025
    board_views: int = 18

    # -- imu-static --------------------------------------------------------------------
    static_hold_s: Range = (3.5, 4.5)
    static_move_s: float = 2.0

    extra: dict = field(default_factory=dict)

    def with_overrides(self, **overrides) -> Scenario:
        """A copy with fields replaced; ``weave=True|(freq_hz, amp_mm)|False`` is a shortcut."""
        names = {f.name for f in fields(self)}
        ov = dict(overrides)
        if "weave" in ov:
            w = ov.pop("weave")
            if w is True:
                w = (3.0, 2.0)
            elif w in (False, None, 0):
                w = (0.0, 0.0)
            elif isinstance(w, dict):
                w = (w.get("freq_hz", 3.0), w.get("amp_mm", 2.0))
            try:
                f, a = (float(v) for v in w)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"weave: expected True, False or (freq_hz, amp_mm), got {w!r}") from exc
            ov["weave_freq_hz"], ov["weave_amp_mm"] = f, a
        if "video" in ov:
            ov["frames"] = "video" if ov.pop("video") else "png"
        bad = sorted(set(ov) - names)
        if bad:
            raise ConfigError(f"scenario {self.name}: unknown parameter(s) {', '.join(bad)}")
        out = replace(self, **ov)
        out.validate()
        return out

    def validate(self):
        if self.imu_unit is not None and not self.imu_noise:
            raise ConfigError(f"scenario {self.name}: an imu_unit (a real unit's errors) and an ideal IMU contradict")
        if self.kind not in ("weld", "chessboard", "imu-static"):
            raise ConfigError(f"scenario {self.name}: kind must be weld|chessboard|imu-static, got {self.kind!r}")
        if self.frames not in ("png", "video", "none"):
            raise ConfigError(f"scenario {self.name}: frames must be 'png', 'video' or 'none', got {self.frames!r}")
        if not 50.0 <= float(self.imu_rate_hz) <= 2000.0:
            raise ConfigError(f"scenario {self.name}: imu_rate_hz must be in 50..2000, got {self.imu_rate_hz}")
        if not 1.0 <= float(self.camera_fps) <= 240.0:
            raise ConfigError(f"scenario {self.name}: camera_fps must be in 1..240, got {self.camera_fps}")
        if not float(self.duration_s) > 0.5:
            raise ConfigError(f"scenario {self.name}: duration_s must be > 0.5 s, got {self.duration_s}")
        for ev in self.events:
            if len(ev) != 3 or ev[0] not in EVENT_KINDS:
                raise ConfigError(
                    f"scenario {self.name}: event {ev!r}: expected (kind, at_fraction, duration_s) "
                    f"with kind in {EVENT_KINDS}"
                )


def draw(rng: np.random.Generator, spec: Range) -> float:
    """A value from ``spec``: a ``(lo, hi)`` range drawn uniformly, or a fixed number.

    One uniform number is consumed either way, so fixing a parameter keeps the
    stream of every later draw unchanged.
    """
    u = rng.random()
    if isinstance(spec, tuple | list):
        lo, hi = float(spec[0]), float(spec[1])
        return lo + u * (hi - lo)
    return float(spec)


_GMAW = dict(
    process="GMAW",
    procedure="gmaw-flat-butt",
    travel_angle_deg=10.0,
    speed_mm_s=(5.5, 7.5),
    ctwd_mm=(13.0, 18.0),
)

SCENARIOS: dict[str, Scenario] = {
    "gtaw-side": Scenario(
        events=(("flash", 0.0, 0.10),),
        hiccups=2,
    ),
    "gmaw-marker": Scenario(
        name="gmaw-marker",
        description="GMAW butt weld, ArUco marker clipped to the torch (marker tracking)",
        vision_mode="marker",
        events=(("flash", 0.0, 0.10),),
        hiccups=1,
        **_GMAW,
    ),
    "dropouts": Scenario(
        name="dropouts",
        description="gtaw-side with planned vision failures: 2 s occlusion, flash, smoke, features lost",
        duration_s=24.0,
        events=(
            ("flash", 0.0, 0.10),
            ("occlusion", 0.15, 2.0),
            ("flash", 0.38, 0.15),
            ("smoke", 0.50, 1.2),
            ("features_lost", 0.72, 1.6),
        ),
        hiccups=0,
    ),
    "chessboard": Scenario(
        name="chessboard",
        description="camera calibration: chessboard views (9x6 inner corners, 25 mm) and one view in the side plane",
        kind="chessboard",
        duration_s=20.0,
        camera_fps=1.0,
        n_shifts=0,
    ),
    "imu-static": Scenario(
        name="imu-static",
        description="multi-position static IMU recording for accelerometer/gyro calibration (no camera)",
        kind="imu-static",
        vision_mode="none",
        duration_s=75.0,
        acc_bias_m_s2=(0.05, 0.2),
        acc_scale_frac=(0.005, 0.02),
        acc_misalign_rad=(-0.01, 0.01),
        gyro_scale_frac=(0.005, 0.02),
        gyro_misalign_rad=(-0.01, 0.01),
    ),
    "gtaw-fillet": Scenario(
        name="gtaw-fillet",
        description="GTAW fillet weld (work angle 45 deg) seen from the side",
        procedure="gtaw-fillet",
        work_angle_deg=45.0,
        hiccups=1,
        events=(("flash", 0.0, 0.10),),
    ),
    "weave": Scenario(
        name="weave",
        description="GMAW pass with a lateral weave (3 Hz, 2.5 mm)",
        weave_freq_hz=3.0,
        weave_amp_mm=2.5,
        hiccups=1,
        events=(("flash", 0.0, 0.10),),
        **_GMAW,
    ),
}


def get(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
