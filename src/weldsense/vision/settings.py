"""Parameters of the trackers, with their units and defaults.

No constant here is tied to one scene: thresholds come from each frame's histogram
(V5) and sizes from the calibration and the rig (torch radius and length and the
camera's distance to the side plane), or, without a camera pose, from the first
confident detections.  The numbers below are *relative* tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TrackerSettings:
    """Silhouette (V3-V9) and marker tracker parameters."""

    # -- V3 denoise -------------------------------------------------------------------------
    blur_ksize: int = 3  # px, Gaussian kernel side (odd)
    blur_sigma: float = 1.5  # px, Gaussian σ; border mirrored (BORDER_REFLECT)

    # -- V5 segmentation --------------------------------------------------------------------
    # divide by the local mean (box of normalize_widths torch widths) before V5 — in the first
    # search of a pass; then each frame is searched first in the grey levels that last showed
    # the torch good (see normalize_fallback)
    normalize: bool = False
    normalize_widths: float = 3.0
    # where the levels searched show the torch but flag it for its shape (not a flash, nor smoke that blurs),
    # search the other levels too — the raw normalised by their local mean, or the normalised
    # raw — and go on in whichever shows it good: the arc's glow lights a torch's lower part
    # to the glove's grey (a far camera, a GMAW nozzle), where the normalised levels keep the
    # two apart; a glossy body's highlight, where the raw ones keep it whole
    normalize_fallback: bool = True
    # after the other levels failed on two flagged frames running, they are tried again only
    # after 1, 2, 4 ... more flagged frames, at most this many (a hand hides the torch in both)
    fallback_wait_max: int = 8
    threshold: str = "histogram"  # "histogram" (background mode + object mode) | "otsu"
    polarity: str = "auto"  # "auto" (chosen per search, kept while tracking) | "bright" | "dark"
    noise_every: int = 8  # frames between re-measurements of the sensor noise
    noise_k: float = 4.0  # threshold at least noise_k σ_bg away from the background mode (σ from the histogram)

    # -- V6 morphology ------------------------------------------------------------------------
    open_frac: float = 0.15  # ellipse opening element = this fraction of the expected width (>= 3 px)
    close_px: int = 3  # cross closing element side (px)

    # -- component selection --------------------------------------------------------------------
    min_area_frac: float = 0.05  # ignore components below this fraction of the expected area
    width_tol: float = 0.45  # log-width tolerance of the shape score (≈ ±55 %)
    width_range: tuple = (0.55, 1.6)  # measured / expected width outside this: occluded (narrower) or features lost
    min_elongation: float = 2.5  # length/width below which a blob cannot be the torch (unless features lost)
    min_cut_elongation: float = 1.5  # ... unless cut (glove): straight edges of the torch's width this many widths long
    cut_quality: float = 0.55  # quality of such a cut torch (>= 0.5: good, down-weighted by fusion)
    # ... found anew (not tracked), only as an outline completed across a highlight whose plate-side
    # end is this fraction of the torch's expected length or less from the plate line (a short
    # piece farther up is the handle, the hose)
    cut_reach_frac: float = 0.3
    # the silhouette's plate-side end farther than this fraction of the torch's expected length
    # from the plate line is not the torch reaching the work (a glove hides the rest): occlusion.
    # With weld.yaml's torch.body_end_to_tip_m the bound is that distance, the longest stick-out
    # and one torch width instead
    max_end_frac: float = 0.45
    # a blob narrower than this fraction of the expected width may be one lengthwise part of the
    # torch (a highlight along it, a lit side at the background's grey): its outline is sought
    split_width_frac: float = 0.75
    split_min_frac: float = 0.2  # ... and at least this fraction of it wide (thinner: a filler rod, a wire)
    split_gap_frac: float = 0.3  # ... the outline's runs bridge gaps up to this fraction of the expected width
    split_turn_deg: float = 15.0  # ... and the outline runs within this of the part's direction
    cut_width_tol: float = 0.25  # the torch's own outline: width within this factor (1 ± tol) of the expected
    min_plate_angle_deg: float = 30.0  # the torch's image axis makes at least this angle with the plate line
    plate_margin_px: float = 1.0  # pixels beyond the plate's image line (joint line at z = 0) are the work piece

    # -- region of interest (speed) ---------------------------------------------------------------
    roi: bool = True  # search around the last observation; full frame when lost
    roi_margin_frac: float = 0.05  # least ROI margin as a fraction of the expected torch length
    roi_wide_frac: float = 0.25  # margin (fraction of the torch length) of the wider region searched when the torch is not in the ROI
    roi_motion_k: float = 3.0  # ROI margin at least this many times the silhouette's last per-frame motion (px)
    keep_score_frac: float = 0.5  # tracking keeps last frame's threshold while the blob scores >= this x usual
    anchor_score: float = 0.1  # a found blob scoring this keeps the ROI on it even when flagged
    accept_score: float = 0.8  # a candidate scoring this ends the threshold search early
    # s without the torch found (good, or flagged yet anchoring the region) before the full frame is
    # searched and what was learned of its usual width stops judging it: a time, not a count of
    # frames, so a 15 fps and a 60 fps camera wait alike (10 frames missed at 30 fps: the 11th is
    # 0.367 s after the last found)
    max_lost_s: float = 0.35
    lost_reach_s: float = 2.0  # s lost after which the continuity prior's reach (place, direction) has doubled

    # -- quality (honest flags) ---------------------------------------------------------------------
    flash_saturated_frac: float = 0.05  # fraction of the region at grey >= 250 that means a flash
    flash_level_jump: float = 0.35  # the frame's mean grey level above (1 + this) x its usual value means a flash
    smoke_contrast_frac: float = 0.6  # object/background contrast below this fraction of the usual means smoke
    smoke_edge_frac: float = 0.55  # edge sharpness (V4 gradient) below this fraction of the usual means smoke
    # usual contrast / sharpness taught by fewer good frames than this (just learned anew,
    # after a switch of grey levels) yield to a run of this many frames flagged smoke against
    # them alone, both steady (relative std at most smoke_steady_cv): the run's level is the
    # light they were not learned in (see SilhouetteTracker._steady_smoke)
    smoke_relearn_frames: int = 10
    smoke_steady_cv: float = 0.1
    short_frac: float = 0.8  # visible length below this fraction of the expected: occlusion or features lost
    features_ratio: float = 0.3  # width/length above this: torch seen end-on (features lost, V9)
    max_disagreement_deg: float = 2.5  # sweep line vs edge fit; above: features lost (moments: 3x this)
    max_edge_rms_px: float = 0.5  # residual of the edge line fit above this: edges not straight (glove, glare)
    max_jump_deg: float = 12.0  # angle change from the last good frame above this (per frame): not trusted
    reacquire_tol_frac: float = 0.5  # found again after a loss scoring < anchor_score: straightness tolerances x this
    # found after a frame that was not good: the continuity prior's factor for the blob's place and
    # direction (exp(−d²/2) exp(−Δθ²/2σ²), the reach widened by the frames lost) at least this, or never good
    reacquire_place_min: float = 0.1
    reference_rate: float = 0.05  # EMA rate of the usual contrast / sharpness / length from good frames
    # a cylinder's image width does not change with its tilt, only with its distance (slowly)
    # and with what hides or joins it: while tracked (lost for less than max_lost_s),
    # a width this far (factor 1 ± tol) from the usual one is part of the torch (a highlight
    # splitting it) or the torch merged with something
    ref_width_tol: float = 0.3

    # -- the tip (electrode beyond the torch body) ---------------------------------------------------
    body_inner_frac: float = 0.25  # grey frames: the body beyond the silhouette (cup, nozzle) also sampled this fraction of the width either side of the axis
    # None: weld.yaml's torch.electrode, else the process's usual electrode (electrode_defaults)
    electrode_radius_m: float | None = None  # m, radius of the electrode / wire stub (side window of its profile)
    electrode_max_m: float | None = None  # m, longest stick-out searched beyond the cup / nozzle
    glare_tip_sigma_px: float = 3.0  # px, floor of the tip σ when the tip is placed, not measured (arc glare, electrode unseen)
    electrode_point_m: float | None = None  # m, length of the electrode's ground point (cone to the apex; 0 = blunt)
    tip_track_n: int = 3  # electrode ends seen before the rigid-body tip track is trusted
    # a good frame whose electrode end is not seen (GTAW under the arc's glare) places its tip
    # weld.yaml's torch.body_end_to_tip_m beyond the body's end, the torch taken in the side
    # plane, as GMAW always does (SilhouetteTracker._stated_placement) — where the procedure's work
    # angle leans the torch out of that plane by at most acos(1 − stated_lean_frac) (18°):
    # stated_lean_frac is the foreshortening of that distance such a placement allows (its σ)
    stated_tip: bool = True
    stated_lean_frac: float = 0.05

    # -- estimators ------------------------------------------------------------------------------------
    # the edge fit's line: through the edges' "steepest" points (a step's place whatever the
    # levels beside it: a body shaded across its width or under the arc's glow) or their half
    # "level" crossings; the crossings judge straightness either way
    edge_locator: str = "steepest"
    angle_estimator: str = "edges"  # in angle_rad: "combined" (mean of sweep and edges) | "edges" | "sweep" (V8) | "moments"
    sweep_rays: int = 60  # rays over 360° in the coarse sweep (6°; it only brackets the level crossings, which bisection refines)

    # -- marker mode --------------------------------------------------------------------------------
    pixel_sigma: float = 0.3  # px, corner noise for the pose covariance Σ = σ² (JᵀJ)⁻¹
    ambiguity_ratio: float = 2.0  # second IPPE solution's error / first's below this: ambiguous
    # the corners' evidence between the two IPPE solutions, Δχ² = 8 (e₂² − e₁²)/σ², below this
    # (odds under 100:1): the frame alone does not decide its pose (diagnostics
    # pose_decided_by_corners; camera-only output leaves the frame out, the fusion resolves it)
    ambiguity_chi2: float = 9.21
    marker_roi: bool = True  # detect in a window around the last marker first


#: the usual electrode per process: (radius_m, point_m, stickout_max_m).  GTAW: a 2.4 mm
#: tungsten ground to a point about half its diameter long, up to 15 mm out of the cup;
#: GMAW: a 1.2 mm wire cut blunt, up to 20 mm beyond the nozzle; SMAW: a 3.2 mm rod.
ELECTRODE_DEFAULTS = {
    "GTAW": (0.0012, 0.0012, 0.015),
    "GMAW": (0.0006, 0.0, 0.020),
    "SMAW": (0.0016, 0.0, 0.010),
}


def process_of(rig=None) -> str:
    """weld.yaml's process, upper case (GTAW when the rig or its process is missing)."""
    return str(getattr(rig, "process", "GTAW") or "GTAW").upper()


def electrode_geometry(settings: TrackerSettings, rig=None) -> tuple[float, float, float]:
    """(radius_m, point_m, stickout_max_m) of the tip's electrode: the settings where they
    are set, else weld.yaml's ``torch.electrode`` (Rig.electrode), else the process's usual."""
    base = ELECTRODE_DEFAULTS.get(process_of(rig), ELECTRODE_DEFAULTS["GTAW"])
    el = getattr(rig, "electrode", None)

    def pick(mine, key, usual):
        return float(next(v for v in (mine, getattr(el, key, None), usual) if v is not None))

    return (pick(settings.electrode_radius_m, "radius_m", base[0]), pick(settings.electrode_point_m, "point_m", base[1]),
            pick(settings.electrode_max_m, "stickout_max_m", base[2]))
