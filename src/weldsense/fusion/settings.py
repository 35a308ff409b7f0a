"""Settings of the fusion estimator (units and defaults), and the flags it reports.

Modelled on VQF's parameter struct and x-io Fusion's settings + flags: every
parameter has its unit and default here; the derived constants the compiled
kernels need are packed once into a float array by :func:`pack`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import ConfigError


@dataclass
class FusionSettings:
    """Parameters of the error-state Kalman filter and the tip filter.

    Orientation / bias (error state δθ in T, δb_g in T, δḃ_g in T):

    * ``gyro_interval_mean`` — 1: gyro sample k is the mean rate over (t_{k−1}, t_k]
      (the simulator's and most MEMS IMUs' convention); 0: an instantaneous rate,
      integrated with the trapezoid (default 1).  A wrong choice shifts the estimated
      time offset by half an IMU period.
    * ``gyro_noise`` — gyro white noise density σ_g, rad/s/√Hz (default 0.003).
    * ``gyro_bias_walk`` — bias random walk σ_bw, rad/s/√s (default 5e-4; covers thermal
      drift near the arc).
    * ``gyro_bias_rate_walk`` — random-walk density σ_bd of the bias's rate of change ḃ
      (the error state gains δḃ; b ← b + ḃ Δt), rad/s²/√s (default 3e-5).  0: no rate
      state (ḃ ≡ 0: exactly the 6-state [δθ, δb] filter).  It lets the bias follow the
      thermal ramp after arc-on (the torch warms along a first-order rise of tens of
      seconds, so ḃ changes slowly: 3e-5 over 10 s is 1e-4 rad/s², the prior below).
    * ``init_bias_rate_std`` — prior std of ḃ, rad/s² (default 1e-4 ≈ 0.006 °/s per s;
      larger priors measured worse: the rate then soaks up every unmodelled error).
    * ``bias_rate_pose_only`` — 1: use the rate state only when vision gives full poses
      (marker mode), 0: in every mode with vision; never IMU-only (default 1).  With
      marker poses every bias axis is observable, and the rate state measured better on
      every bias metric with unchanged angles (ideal tracker, 5 simulated sessions: bias
      error at 10 s −3…−16 %, at the end −15…−74 %, travel/work angle ±1 %).  A
      silhouette measures only the rotation about the camera ray (gravity the tilt): the
      bias about the vertical, hence its rate, is barely observable, and on 8 silhouette
      sessions the rate state measured a final-bias gain (−19 % mean) for no gain at
      10 s (−1 %) and a work-angle loss (+2.5 % mean, +0.05° on two of them).
    * ``init_tilt_std`` — prior std of tilt after gravity alignment, rad (0.05).
    * ``init_heading_std`` — prior std of heading, rad (0.5; vision pins it).
    * ``init_bias_std`` — prior std of the gyro bias, rad/s (0.02).

    Gravity (tilt) update:

    * ``gravity`` — |g|, m/s² (9.81).
    * ``gravity_rate_hz`` — rate of gravity updates; the accelerometer is averaged
      over each interval, Hz (50).
    * ``acc_dir_noise`` — std of the unit gravity direction measured by the averaged
      accelerometer, rad (0.1: with the lever arm's accelerations removed, see
      ``gravity_lever_arm``, the tip's own tremor and the sampled α still leave 1.4–3.7° RMS
      on simulated passes; 0.04 and 0.02 measured no better on the fused angles).
    * ``acc_reject`` — reject the gravity update when ||f| − g| exceeds this, m/s² (0.8).
    * ``gravity_lever_arm`` — 1: the accelerations of the IMU's lever r from the tip (the
      translation of T_TS), α × r + ω × (ω × r), are removed from the averaged specific
      force before the gravity update (α the window's mean angular acceleration, exact
      from the rates at its two ends).  The hand's 8–12 Hz tremor swings an IMU 0.2 m
      up the handle by metres per second squared: on simulated passes the 20 ms-averaged
      accelerometer's direction was 7–18° RMS off gravity, 1.4–3.7° once compensated
      (default 1).
    * ``decouple_heading`` — 1: the gravity update never rotates the estimate about the
      vertical (its gain is projected off it, as VQF and x-io Fusion keep the heading
      free of the accelerometer).  Gravity carries no heading information; the optimal
      gain moves the heading only through the cross-covariance that vision's weak
      side-view heading information builds, which turned the few-tenths-of-a-degree bias
      of the gravity direction (accelerometer bias, misalignment, tangential
      acceleration) into heading errors of 2–5° and, once the torch turned, travel-angle
      errors of 1.6° (default 1).

    * ``heading_scan`` — 1: replace the assumed initial heading by the one that best
      explains the first good silhouette angle (nearest the assumption); 0: keep the
      assumption and let the updates refine it (default 1).
    * ``angle_ray_only`` — 1: a silhouette's in-image axis angle corrects only the
      rotation about the camera's viewing ray (what it measures directly); the other
      two directions it sees only through perspective, which an unmodelled aim (tip off
      the plane y = 0) or a guessed tip corrupts (default 0: measured worse on the
      simulator's side view, where perspective carries useful information).
    * ``vision_axis_plane`` — 1: a silhouette's axis is measured as the plane through the
      camera centre that holds it (``Observation.diagnostics["axis_plane_W"]``: the tracker's
      fitted line, undistorted), 0: as the in-image angle of the chord from tail to tip
      (default 1).  The two agree without lens distortion.  Through a distorting lens the
      straight axis images to a curve; the tracker fits it locally, which is not the chord
      the angle means: on simulated passes (k1 ≈ −0.2) the fitted angle drifted 0.1–0.3° from
      the chord's as the torch moved along the seam.  The plane is exact for any lens and
      needs no guess of where the tail is; the update is the plane's rotation about the ray
      to the tip that would make it hold the estimated axis (:func:`kernels.predict_plane`),
      with the angle's noise ``vision_angle_noise``.
    * ``tip_sigma_from_tracker`` — 1: add the tracker's per-frame tip std
      (``Observation.diagnostics["tip_sigma_px"]`` along the torch axis and
      ``tip_sigma_across_px`` across it, converted to m at the tip's depth and shared
      between x and z by the axis direction, :func:`kernels.tip_noise_xz`) to the tip
      measurement noise, and gate tip updates by their NIS (default 1).

    Vision update:

    * ``vision_angle_noise`` — std of the in-image axis angle at quality 1, rad (0.01).
    * ``vision_pose_rot_noise`` — marker rotation std at quality 1 if no covariance, rad (0.01).
    * ``vision_pos_noise`` — tip position std at quality 1, m (0.0005).
    * ``min_quality`` — observations below this quality are not used ([0, 1], 0.5 =
      ``Observation.is_good``).
    * ``gate_prob`` — chi-square gate probability of the innovation test (0.999).
    * ``marker_resolve_ambiguity`` — a marker frame flagged ambiguous (its two IPPE
      solutions fit the corners about equally well) that carries both is used when the
      predicted attitude passes exactly one of them through the gate (1), or never (0)
      (:func:`kernels.marker_branch`; default 1).  Used, it corrects the tip by the
      marker's origin, not the attitude: a near head-on view, whose tilt is the least
      determined.  The camera–IMU time offset is searched with it off: a prediction at a
      wrong offset would pick the branch that suits it.
    * ``recover_s`` — after vision has been absent this long the filter is *recovering*
      (flag): vision_ok drops until frames pass the gate again, s (1.0).  The gate is
      not widened: the covariance has grown by itself during the gap.

    Rest (zero-rate) update:

    * ``rest_gyr_std`` — gyro std over the window below which the torch is at rest, rad/s (0.01).
    * ``rest_acc_std`` — accelerometer std over the window for rest, m/s² (0.15).
    * ``rest_window_s`` — the rest detector's window: the statistics of the last
      rest_window_s / 2 … rest_window_s (two blocks of half of it), s (0.25).
    * ``zero_rate_noise`` — std of the zero-rate measurement, rad/s (0.002).

    Tip filter (per world axis: position, velocity, accelerometer bias in W):

    * ``tip_acc_noise`` — std density of the tip's white acceleration, m/s²/√Hz (0.02).
    * ``tip_acc_bias_walk`` — random walk of the tip's slowly varying acceleration β,
      m/s²/√s (0.02).
    * ``tip_init_vel_std`` — m/s (0.02);
      ``tip_init_bias_std`` — m/s² (0.1).
    * ``tip_hold_s`` — after this long without a vision tip the tip coasts at constant
      velocity instead of integrating the accelerometer, s (0.3).
    * ``tip_coast_max_s`` — after this long without a vision tip the tip (and the travel
      speed, CTWD and aim from it) is not output: NaN until vision gives a tip again, s
      (3.0; 0 = output the coasting tip however long).  A coasting tip is the last
      velocity carried on: a guess that a welder holds speed and height, fair over a
      dropout of a second or two, not over a camera lost for the rest of the pass (a
      tip wrong by 100 mm and a speed of −21 mm/s for 6 s after a bad fix, dropouts
      seed 5).  The angles come from the IMU and are output throughout.
    * ``tip_max_sigma_px`` — silhouette tips whose ``tip_sigma_px`` exceeds this are not
      used for the tip (their axis angle still is), px (12; 0 = use every tip).  A tip the
      tracker places the learned distance beyond the silhouette with the electrode unknown
      claims up to ~9 px; those keep the tip followed once the torch is lifted off the work
      (with 8 they were dropped, and the tip coasted at the height it had mid-lift:
      gtaw-side seed 12 CTWD 4.2 -> 2.1 mm, speed 0.60 -> 0.40 mm/s).  The silhouette's
      end alone (σ >= 20 px) says less about the tip height than the procedure's CTWD band.
    * ``aim_prior_noise`` — std of the "tip on the side plane" pseudo-measurement of
      p_y in silhouette mode, m (0.002).

    Rigid torch (silhouette mode): the tracker reports the body's end where its grey steps
    (``diagnostics["body_end_ray_W"]``), which the arc's glow does not move; frames whose
    electrode end is seen teach the distance D from there to the tip along the filter's
    torch axis, and under the arc's glare (the tip only placed) the tip is put D beyond
    the body's end in 3-D instead (see ``kernels._rigid_tip``):

    * ``rigid_tip`` — 1: use the rigid torch's tip, 0: the tracker's placed tip (1).
    * ``rigid_tip_memory_s`` — time constant over which learned frames are forgotten, s
      (60: a pass; a tungsten reground or a new wire stick-out is learned again).
    * ``rigid_tip_min_frames`` — frames behind D before it places tips (5).
    * ``rigid_tip_stated_sigma_m`` — std of a distance stated in weld.yaml
      (``torch.body_end_to_tip_m``: measured on the torch, from the front of its dark
      body — the head, where a ceramic cup starts — to the electrode's tip), m (0.0005).
      It places tips from the first frame on; once frames see the electrode it is
      combined with their distance by the two's variances (theirs a typical sighting's:
      their errors share the electrode end's bias), and dropped where the two disagree by
      more than 3 σ of their difference (``kernels.rigid_estimate``).

    Offline (``process``), a pass whose electrode no frame saw places its tips with the
    distance all its placed tips agree on (their weighted mean over the pass), so the tip
    no longer jumps where the tracker's placement changes (arc on, arc off); its CTWD keeps
    the placements' mean error (``summary.json`` ``rigid_tip.offline_distance_from``).

    Offline tip smoother (``process`` only; live shows the causal filter):

    * ``tip_smooth`` — 1: the batch output's tip, travel speed and CTWD come from a
      fixed-interval (Rauch–Tung–Striebel) smoother over the vision tips the filter
      accepted, 0: from the causal filter (1).
    * ``tip_smooth_acc_noise`` — the smoother's white-acceleration density of a hand-held
      torch tip along the travel and the aim, silhouette mode, m/s²/√Hz (0.01).  Its best
      value depends on how white the tips' errors are, not only on the hand: once the
      rigid torch placed every tip under the glare on one distance, the travel speed's
      error was 0.18 mm/s mean at 0.005, 0.133 at 0.01 and 0.015, 0.14 at 0.02, 0.16 at
      0.03 (22 simulated 20 s passes with the real tracker), and 0.16–0.19 → 0.11–0.15 mm/s
      at 0.01 on 4 passes not used to choose it.
    * ``tip_smooth_acc_noise_marker`` — the same in marker mode, m/s²/√Hz (0.002).  A
      marker's tip is its origin less the fused attitude times the lever, whose error
      follows the attitude's from frame to frame; more smoothing pays: 0.106 mm/s mean at
      0.005, 0.100 at 0.003, 0.095 at 0.002 (gmaw-marker seeds 1–4), 0.122 → 0.111 on
      seeds 5–6 not used to choose it.
    * ``tip_smooth_acc_noise_z`` — the same for the tip's height, m/s²/√Hz (0.02: the
      torch is lowered onto the work before the arc and lifted off after it, ~13 mm in
      half a second, far faster than it travels; with the travel's 0.005 the smoothed
      height lags that lift by a second.  On 17 simulated 20 s passes with the real
      tracker CTWD is 0.0–0.3 mm better at 0.02 than at 0.005, and 0.0–0.1 mm better
      again at 0.05, where a 2 s vision gap is bridged worse: an ideal tracker's CTWD on
      dropouts seeds 1 / 2 is 0.64 / 0.20 mm at 0.005, 0.76 / 0.30 at 0.02, 1.02 / 0.62 at 0.05).
    * ``tip_smooth_max_gap_s`` — vision gaps longer than this are not bridged by the
      smoother along the travel and the aim (x, y); the causal filter's coasting estimate
      is kept there, s (6.0).  Within a bridged gap the smoother has the tips at both of
      its ends, where the coast carries the velocity at its start on the IMU's
      accelerations (whose noise alone moves the velocity by ~1.5 mm/s over 1 s); what is
      output still ends ``tip_coast_max_s`` into the gap.  A camera at 0.6 m that loses
      64 % of its frames, in gaps of 3-4 s: travel speed 1.23 mm/s RMS at 3.0, 0.40 at
      6.0 (with ``tip_smooth_acc_noise`` 0.005; 0.60 at its 0.01, which bends more across a
      long gap); no gap in the 22 benchmark passes is longer than 3 s.
    * ``tip_smooth_maneuver_level`` — where the smoothed track misses its tips by more than
      their noise allows (the mean of the normalised residuals over a window, times the
      square root of its frame count, beyond this level: a run of one sign), the density over
      those frames is raised by the smallest factor (2, 4, … up to
      ``tip_smooth_maneuver_max_factor``; where none does, the one that came nearest) that
      brings those windows within half the level, in units of the pass's typical statistic,
      never over a vision gap (5.0; 0: off;
      on 20 simulated passes the descents and lift-offs stood at 7–31 times the typical
      statistic, chance windows at 4.5 at most).  The torch
      brought down 13 mm at up to 25 mm/s to strike the arc and stopped within 0.3 s: at
      the white-acceleration density the track rounded that stop, 0.9 mm off in height and
      0.35 mm along the travel, and the travel speed 0.6–0.7 mm/s RMS off for the half second
      after the arc struck.
    * ``tip_smooth_maneuver_window_s`` — that window, s (0.3).
    * ``tip_smooth_maneuver_max_factor`` — the largest factor tried (32.0).
    * ``tip_smooth_maneuver_max_interval_s`` — intervals between tips longer than this are
      vision gaps, whose density is never raised: the cubic bridging a gap bends with it
      (dropouts seed 2's height across its 2 s occlusion went 0.33 → 1.9 mm of CTWD), s
      (1.0; at 0.3 a fillet's short gaps around the arc's strike kept the rounded track:
      travel speed 0.18 mm/s on gtaw-fillet seed 3 instead of 0.12).
    * ``tip_smooth_max_gap_z_s`` — the same for the tip's height, s (3.0).  The height
      moves fast when the torch is lifted off: a cubic across a 4 s gap that ends in a
      lift dipped 10 mm below the truth (the far camera's CTWD 0.9 -> 4.2 mm at 6.0),
      where the coast holds the height it had.

    Offline orientation smoother (``process`` only):

    * ``smooth_orientation`` — 1: the batch output's orientation (travel and work angle,
      the axis behind CTWD) and gyro bias are the two-filter smoother's
      (:mod:`weldsense.fusion.two_filter`: the same filter run once more over the pass
      played backwards, the two combined by their covariances), 0: the causal filter's
      (1).  The causal filter needs seconds of vision to learn the heading, which a side
      view sees only weakly, and its bias lags the torch's warming; the backward run
      brings what the whole pass knows to its start.  Real tracker, 7 simulated 20 s
      passes (the axis by its angle): work angle 0.09–0.94° → 0.05–0.61° RMS (worse by
      0.03–0.06° on two), gyro bias error at 10 s 0.056–0.094 → 0.009–0.020 °/s.  Without
      vision there is no heading to combine and the causal filter's output is kept.

    Sensor health (X1, hidden Markov model):

    * ``health_stay`` — probability of staying in the same health state per step (0.98).
    * ``health_ok`` — probability of "good" above which a sensor is trusted (0.5).

    IMU health:

    * ``bias_drift_max`` — estimated gyro-bias drift rate above which the IMU counts as
      degraded, rad/s² (0.01; thermal drift near the arc is ~1e-4..1e-3).
    * ``gyro_range`` — |ω| component at or above which the gyro is saturated, rad/s (34.9 = 2000°/s).
    * ``acc_range`` — accelerometer component at or above which it is saturated, m/s² (156.9 = 16 g).

    Time offset:

    * ``max_time_offset_s`` — the search range of the camera–IMU offset, s (0.2).
    * ``time_offset_confident_std_s`` — the cross-correlation's offset is called confident
      only when its standard error (the larger of the curvature's and the windows'
      jackknife, :attr:`TimeOffset.std_s`) is at most this, s (0.0015: a 2 σ claim of 3 ms).

    Mounting check (``process``, and ``LiveProcessor`` from 6 s of data on):

    * ``mounting_check_deg`` — where imu0/sensor.yaml gives T_BS, the mounting is estimated
      from the pass's motion all the same (:func:`weldsense.fusion.mounting.estimate_mounting`)
      and summary.json's ``mounting.check`` reports how far the two put the torch axis (and,
      in marker mode, the whole rotation); above this and above three of the fit's own std a
      warning names T_BS (and vision.marker.T_TM) to be checked, deg (10; 0: no check).  The
      estimate's own error on simulated passes with the true T_BS: from marker poses at the
      scenario's distance the axis 0.1–0.9°, the rotation 0.4–1.2° (1–10° with the camera at
      0.7–0.9 m, within 0.2–0.8 of its std); from silhouette angles 0.2–1.8° on 21 side-view
      passes and probes, 1.3–17° on seven fillets (the torch's lean), within 0.1–2.4 of its std
      (the rotation about the axis is not observable there).  It finds a swapped or flipped axis
      and a clip put on 10° or more crooked where the fit is that sure (a side view: std
      0.2–2°; a fillet's 1.2–50°); a smaller mounting error tilts the torch in the IMU's
      gravity by as much, which the work angle of a side view carries.

    Outputs:

    * ``speed_window_s`` — causal least-squares window of the travel speed (DESIGN §3,
      at most 0.5), s (0.5).
    """

    gyro_interval_mean: float = 1.0
    gyro_noise: float = 0.003
    gyro_bias_walk: float = 5e-4
    gyro_bias_rate_walk: float = 3e-5
    init_bias_rate_std: float = 1e-4
    bias_rate_pose_only: float = 1.0
    init_tilt_std: float = 0.05
    init_heading_std: float = 0.5
    init_bias_std: float = 0.02
    heading_scan: float = 1.0
    angle_ray_only: float = 0.0
    vision_axis_plane: float = 1.0
    tip_sigma_from_tracker: float = 1.0
    gravity: float = 9.81
    gravity_rate_hz: float = 50.0
    acc_dir_noise: float = 0.1
    acc_reject: float = 0.8
    gravity_lever_arm: float = 1.0
    decouple_heading: float = 1.0
    vision_angle_noise: float = 0.01
    vision_pose_rot_noise: float = 0.01
    vision_pos_noise: float = 0.0005
    min_quality: float = 0.5
    gate_prob: float = 0.999
    marker_resolve_ambiguity: float = 1.0
    recover_s: float = 1.0
    rest_gyr_std: float = 0.01
    rest_acc_std: float = 0.15
    rest_window_s: float = 0.25
    zero_rate_noise: float = 0.002
    tip_acc_noise: float = 0.02
    tip_acc_bias_walk: float = 0.02
    tip_init_vel_std: float = 0.02
    tip_init_bias_std: float = 0.1
    tip_hold_s: float = 0.3
    tip_coast_max_s: float = 3.0
    aim_prior_noise: float = 0.002
    rigid_tip: float = 1.0
    rigid_tip_memory_s: float = 60.0
    rigid_tip_min_frames: float = 5.0
    rigid_tip_stated_sigma_m: float = 0.0005
    tip_max_sigma_px: float = 12.0
    tip_smooth: float = 1.0
    smooth_orientation: float = 1.0
    tip_smooth_acc_noise: float = 0.01
    tip_smooth_acc_noise_marker: float = 0.002
    tip_smooth_acc_noise_z: float = 0.02
    tip_smooth_max_gap_s: float = 6.0
    tip_smooth_max_gap_z_s: float = 3.0
    tip_smooth_maneuver_level: float = 5.0
    tip_smooth_maneuver_window_s: float = 0.3
    tip_smooth_maneuver_max_factor: float = 32.0
    tip_smooth_maneuver_max_interval_s: float = 1.0
    health_stay: float = 0.98
    health_ok: float = 0.5
    bias_drift_max: float = 0.01
    gyro_range: float = 34.9
    acc_range: float = 156.9
    max_time_offset_s: float = 0.2
    time_offset_confident_std_s: float = 0.0015
    mounting_check_deg: float = 10.0
    speed_window_s: float = 0.5

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ConfigError(f"fusion settings: {f.name} must be a finite number >= 0, got {v!r}")
        for name in ("min_quality", "gate_prob", "health_stay", "health_ok"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"fusion settings: {name} must lie in [0, 1], got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FusionSettings:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"fusion settings: unknown key(s) {sorted(unknown)}; expected some of {sorted(known)}")
        return cls(**d)


@dataclass
class Flags:
    """What the filter is doing at one instant (x-io Fusion's flags)."""

    initialised: bool = False
    vision_used: bool = False
    vision_rejected: bool = False
    accel_rejected: bool = False
    at_rest: bool = False
    recovering: bool = False
    vision_ok: bool = False
    imu_ok: bool = True

    @classmethod
    def from_bits(cls, bits: int) -> Flags:
        return cls(**{name: bool(int(bits) >> i & 1) for i, name in enumerate(FLAG_NAMES)})


FLAG_NAMES = [f.name for f in fields(Flags)]
