"""The thesis's silhouette pipeline (METHODS.md V3-V9) as a per-frame tracker.

Per frame, inside a region of interest (ROI) around the last place the torch was
found, its margin the larger of ``roi_margin_frac`` of the torch's length and
``roi_motion_k`` times the silhouette's last per-frame motion (a wider one, margin
``roi_wide_frac`` of its length, when the torch is not in it just after it was found;
the full frame when lost for ``max_lost_s``, trying the learned polarity and
threshold first; the candidates are scored against the last good frame's place and
direction with a reach that grows with the time lost, ``lost_reach_s``, and one
beyond that reach (``reacquire_place_min``) after a frame that was not good is never good,
so a wrong blob found during a loss cannot become the place the torch is looked for):

1. V3 denoise: ``cv2.GaussianBlur`` (3x3, σ = 1.5, BORDER_REFLECT) on the grey ROI
   (BGR frames are converted only inside the ROI).
2. V5 thresholds from the ROI's histogram: the background is the histogram's mode;
   the object levels are the peaks of the tails beyond the background's own spread;
   the candidate thresholds sit half way between successive levels of the chain
   background -> nearest peak -> ... (so a glove or the plate between the background
   and the torch gets its own cut), each at least k σ_noise from the background, σ_noise
   the sensor noise from the blur residual.  ``threshold="otsu"``: Otsu instead.
   Polarity (dark or bright torch) is whichever gives the better blob; while tracking,
   last frame's threshold is tried first; if the blob degrades, the candidates, then cuts
   nearer the torch's own level (the arc's glow may have brought the glove past the old one).
   Two spaces of grey levels: the blurred ones, and the same divided by their local mean
   (a box of ``normalize_widths`` torch widths).  A frame is searched first in the space that
   last showed the torch good; where it shows the torch but flags it for its shape (not a
   flash, nor smoke that blurs: :meth:`SilhouetteTracker._may_fall_back`), the other space is
   searched too (``normalize_fallback``, the levels each space learned kept apart:
   ``LEVELS``), and what is good there is taken and its space kept; after two such retries
   failed running, the next ones wait 1, 2, 4 ... flagged frames (``fallback_wait_max``).  Under the arc a
   far camera's or a GMAW nozzle's lit lower part reaches the glove's grey, which the
   normalised levels keep apart; a glossy body's highlight the raw levels keep whole.
3. V6 opening with an ellipse (cuts noise and thin bridges, e.g. to a filler rod),
   closing with a cross (fills pin holes) — done on the grey levels, once per search and
   polarity, whose cut is the cut's morphology exactly (:meth:`SilhouetteTracker._segment`).
4. Work-piece removal: pixels beyond the plate's image line (the joint line
   y = z = 0 of W projected with T_WC, only its points on the lens model's one-to-one
   branch: far outside the field of view a k1 < 0 polynomial folds them back into the frame)
   are cleared.
5. Connected components (``CCL_GRANA``) scored by shape against what the calibration
   expects (width 2 r of the torch at the side plane's distance, in px; no longer than
   its length L), elongation, a plate-side end near the plate line, an axis that is
   not along the plate line (that is the plate or the bead), not cut by the image
   border, and continuity with the last frame (position, angle, width, length):
   separates the torch from the glove (too wide), a filler rod (too thin), arc glare
   (round), the plate and the table.
   A torch split lengthwise — a glossy body's highlight along its middle, a lit side at the
   background's grey, as a torch leaning toward the camera (a fillet's work angle) or a GMAW
   neck shows it — leaves the cut with a bar narrower than the torch (its edges below
   ``split_width_frac`` of the width apart), or a ring around the highlight whose axis finds
   no edges: its outline is completed (:meth:`SilhouetteTracker._complete`) in a band along it,
   each station's run taken out to k σ_noise from its own surround across gaps up to
   ``split_gap_frac`` of the width (:func:`kernels.outline_runs`), stations wider than the
   torch (the glove) dropped; the outline's edges are then found on their outer flanks.
   Where the search finds nothing clearly the torch, its best such bar is completed and
   compared (:meth:`SilhouetteTracker._complete_part`).  A completed outline measures the
   axis; its end is the last station's, so its tip is placed (σ >= ``glare_tip_sigma_px``),
   its body end (by the grey step) is reported only where the torch is never seen whole, and
   it moves none of the usual values it measures differently (nor the tip's distance).
6. V7 centroid and three axis estimators: the V8 sweep line
   (:func:`weldsense.vision.sweep.sweep_axis`), the principal axis of the image
   moments, and a line fit on the two long edges (sub-pixel, each edge at the half
   level between the axis and its own background, outliers refit; the line through the
   edges' steepest points, which the body's shading does not move, the crossings'
   residual judging straightness: ``settings.edge_locator``) over the middle 70 %
   of the blob, or over the half of it that is straight when a glove or the arc's halo
   bends the other (:meth:`SilhouetteTracker._fit_clear_half`) — the edge fit is
   ``angle_rad`` by default (``settings.angle_estimator``), the others are in the
   diagnostics and checked against it.
7. The tip: the silhouette's plate-side end (sub-pixel) plus the torch body beyond it
   (cup, nozzle) found on a colour-contrast profile along the axis against the sides
   (sides taken along the plate line, so lines on the work piece cancel); on grey frames
   the body is sampled on and beside the axis and the rectified differences averaged (a
   lit cup of the background's mean grey still shows by its bright and shaded sides).  Beyond the
   body's end the thin electrode is followed on its own narrow profile
   (:func:`kernels.electrode_end`, window from the electrode's radius and search length
   its longest stick-out — weld.yaml's ``torch.electrode`` or the process's usual one,
   :func:`settings.electrode_geometry` — converted to px with the calibration's scale; it must stand above the
   background's own texture, :func:`kernels.contrast_clutter`, whose level also enters the
   tip's σ as σ_tex = √(2π) σ_b c₉₀ / A — a static texture biases every frame alike); its
   half-level end is moved on by half the ground point's length (the contrast of a
   rod thinner than the blur falls linearly along the cone).  The torch is rigid: the
   distance D from the silhouette's end to the electrode's end is tracked (EMA over the
   frames where it is seen, with its innovation variance) and the tip is end + D̂, which
   averages the electrode's noisy end over frames.  An electrode whose first px the body's
   blurred rim hides (the side samples still on the lit and shaded body) is counted from
   where the rim lets go; one that needed that share to be a diameter long is a weak
   sighting: it places its own frame's tip (and the learned distance used when the
   electrode goes unseen), not the track.  Under the arc's glare the arc column
   runs from the electrode's end to the work surface along the axis and its luminance
   peaks at the electrode: the centre of the saturated glare, projected on the axis and
   capped at the work surface (the plate's image line), places the tip
   (:meth:`SilhouetteTracker._glare_centroid`); without glare centre the learned distance
   from the silhouette's end, moved on by the visible length the glare ate.
   ``diagnostics["tip_quality"]`` says how the tip was got and ``tip_sigma_px`` (1 σ, px)
   its uncertainty:

   ====  =====================================================  ===========================
   tq    source                                                 σ (px)
   ====  =====================================================  ===========================
   1.0   electrode end seen, rigid-body track established       σ_D̂ ⊕ σ_end ⊕ l_p/√12 (≈0.7)
   0.8   body end seen, electrode tracked (not resolved now)    same
   0.6   electrode end seen, track not yet established          ≥ 2 r_electrode
   0.6   electrode end seen weakly (not a track point)          ≥ ``glare_tip_sigma_px``
   0.5   body end only (electrode unseen), tip mid-way on l     l/√12 ⊕ σ_b, ≥ ``glare_tip_sigma_px``
   0.5   body end + weld.yaml's stated distance (``stated``)    σ_b ⊕ 5 % ⊕ deficit, ≥ ``glare_tip_sigma_px``
   0.3   placed from the glare's centre (``tip_source`` glare)  ≥ ``glare_tip_sigma_px``
   ≤0.3  placed at the learned distance (``offset``)            ≥ ``glare_tip_sigma_px``
   0.1   the silhouette's end                                   ≥ stick-out
   ====  =====================================================  ===========================

   GMAW (weld.yaml ``process``): the tip is the contact tip, inside the nozzle, and what is
   seen beyond the body (the wire's end, the glare) is a stick-out further on, which the
   welder varies; it is never the tip.  The tip is placed from the dark insulator's front
   (the body's step, ``body_end_uv``) with weld.yaml's ``torch.body_end_to_tip_m``
   (:meth:`SilhouetteTracker._contact_tip`): ``tip_source`` "stated", tq 0.5, σ ≥
   ``glare_tip_sigma_px``; where the step is not found or nothing is stated, tq 0.1 with σ
   of the span from the silhouette's end to the work (``tip_source`` "silhouette").  The
   tracker's region of interest and learning follow what it sees (``seen_end_uv``).

   GTAW likewise, where weld.yaml states ``torch.body_end_to_tip_m``: a good frame whose
   electrode end it does not see (the arc's glare hides it; in practice the rows from 0.5
   down) takes the tip that distance beyond the cup's front (:meth:`SilhouetteTracker._stated_placement`),
   unless the procedure leans the torch out of the side plane (a fillet); the visible
   length's shortfall from its usual value (the torch turned toward the camera) joins σ.

   *Tip-good* (:attr:`Observation.tip_is_good`) is a good frame with ``tip_sigma_px`` <=
   ``TIP_GOOD_SIGMA_PX`` (1 px): in practice the first two rows.  These σ are *along*
   the axis, where the tip's place is uncertain; *across* it the tip lies on the fitted
   midline, known far better whatever the source: ``tip_sigma_across_px`` (the line
   fit's prediction error at the tip, at least 0.1 px) — the fusion weighs the two
   directions apart.
8. Quality (honest, see :mod:`weldsense.vision.observation`): flash (saturated
   fraction of the frame, jump of its mean level), smoke (contrast or V4 edge
   sharpness lost against their usual values, or contrast at the noise), occlusion and
   features lost (V9: width off the expected, stubby or foreshortened blob, length
   far from the usual, edge-fit residual large, the three estimators disagreeing,
   an angle jump, or the line's misfit able to turn it by more than the estimators may
   disagree: ε = 6 r / ℓ for a residual r over a fit of length ℓ, ``diagnostics
   ["axis_misfit_rad"]`` — such a frame is still the torch to the tracker (``diagnostics
   ["tracked"]``), only its axis is not good); a silhouette whose plate-side end stops short of the work (farther from
   the plate line than weld.yaml's ``body_end_to_tip_m``, the longest stick-out and a width,
   else ``max_end_frac`` of the torch's length) is the handle above a glove that hides the
   rest: occlusion.  An electrode end at the plate line may be the pool or a glowing bead run
   on: a sighting, never a measured tip.  ``quality`` speaks for the axis; the tip's own uncertainty is
   ``diagnostics["tip_sigma_px"]``.

Buffers are allocated once for the full frame; the ROI steps work on views of
them through OpenCV's ``dst=`` arguments.  Component statistics, the flash test's
photometry and the tip's ray-plane intersection are small numba / in-place steps (no
per-frame array allocations beyond the Observation itself).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..errors import ConfigError
from ..geometry import pose
from ..geometry.camera import CameraModel
from ..weld.procedures import load_procedure
from . import kernels
from .observation import GOOD_QUALITY, TIP_GOOD_SIGMA_PX, Observation
from .plane import hit_y0, ray_plane_y0
from .settings import TrackerSettings, electrode_geometry, process_of
from .sweep import GAP, moments_axis, sweep_axis


@dataclass
class _Candidate:
    lab: int
    area: float
    cx: float
    cy: float
    theta: float
    length: float
    width: float
    score: float
    x0: int
    y0: int
    w: int
    h: int
    place: float = 1.0  # the continuity prior's factor for its place and direction (1 with no last good frame)


@dataclass
class TrackerState:
    """What the tracker carries from frame to frame (save with get_state, restore with set_state)."""

    have: bool = False  # a good observation exists
    tip: tuple = (0.0, 0.0)
    tail: tuple = (0.0, 0.0)
    angle: float = 0.0  # rad, last good axis angle (tail -> tip)
    polarity: str = ""  # "bright" | "dark" | ""
    misses: int = 0  # frames since the torch was last found (good, or flagged yet scoring anchor_score)
    t_found: float = math.nan  # s, stamp of the last frame the torch was found in
    last_good: bool = False  # the last frame showed the torch, tracked without a break (its axis good, or flagged only for its misfit)
    ref_contrast: float = 0.0  # usual |object - background| grey levels
    ref_edge: float = 0.0  # usual boundary gradient
    ref_length: float = 0.0  # usual visible length (px)
    ref_width: float = 0.0  # usual width (px)
    ref_bg: float = -1.0  # usual mean grey level of the frame
    thr: float = 0.0  # last good threshold (grey level)
    ref_object: float = -1.0  # usual grey level on the torch's axis (its own level, whatever is behind it)
    end: tuple = (0.0, 0.0)  # plate-side end of the silhouette (px)
    centroid: tuple = (0.0, 0.0)  # last good centroid (px)
    tip_offset: float = 0.0  # learned distance (px) from the silhouette's end to the tip along the axis
    tip_n: int = 0  # rod measurements behind tip_offset
    ref_score: float = 0.0  # usual shape/continuity score of the torch's blob
    ref_fit_rms: float = 0.0  # px, usual residual of the (used) edge fit
    tip_elec: bool = False  # tip_offset includes a seen electrode
    elec_offset: float = 0.0  # px, tracked distance from the silhouette's end to the seen electrode's end
    elec_var: float = 0.0  # px², EMA of its squared innovations
    elec_tex_var: float = 0.0  # px², EMA of the texture's share σ_tex² of the seen electrode end's uncertainty
    elec_n: int = 0  # frames behind elec_offset
    anchor: tuple = ((0.0, 0.0), (0.0, 0.0))  # (tip, tail) px of the last frame the torch was found in
    motion: float = 0.0  # px, silhouette motion between the last two frames it was found in
    anchor_c: tuple = (0.0, 0.0)  # centroid (px) of the last frame the torch was found in
    anchor_angle: float = 0.0  # rad, its axis angle
    whole_seen: bool = False  # a good frame has shown the torch whole (not an outline completed around a part)
    whole_thr: float = 0.0  # threshold of the last good frame that showed the torch whole (what a lost search tries first)
    space: str = ""  # grey levels searched first: "raw" | "norm" (normalised by the local mean) | "" (settings.normalize's)
    other_levels: tuple = ()  # the other space's LEVELS as it last left them, () before it was searched
    fallback_fails: int = 0  # frames running on which the other space did not show the torch good either
    fallback_wait: int = 0  # frames left before the other space is tried again
    noise: float = -1.0  # sensor noise σ (grey levels) from the blur residual, re-measured every noise_every frames (< 0: not yet)
    noise_age: int = 0  # frames since it was measured
    smoke_run: tuple = ()  # (contrast, edge gradient) of the frames running flagged smoke against the usual values alone
    ref_n: int = 0  # good frames that taught the usual contrast and sharpness since they were last learned anew


#: the state's grey levels, each of one space (see SilhouetteTracker._swap_space)
LEVELS = ("thr", "whole_thr", "ref_object")
#: the flags the other space's levels may lift: the segmentation's (the torch merged, cut,
#: ended short, bent), not the scene's (a flash; smoke that blurs: the other levels would only
#: hide them — see SilhouetteTracker._may_fall_back)
FALLBACK_REASONS = ("features_lost", "occlusion", "ambiguous")


def _frame_buffer(H, W, dtype):
    """An H x W scratch image, a view one column short of its storage: every region of it,
    the whole frame included, is then a strided view, so each compiled kernel it is handed to
    is compiled once (numba compiles a C-contiguous and a strided array apart, a few seconds
    each on a fresh install)."""
    return np.zeros((H, W + 1), dtype)[:, :W]


class SilhouetteTracker:
    """V3-V9 on each frame; see the module docstring."""

    def __init__(self, camera: CameraModel, rig=None, settings: TrackerSettings | None = None):
        self.camera = camera
        self.rig = rig
        self.s = settings or TrackerSettings()
        # the electrode's size (settings, else weld.yaml, else the process's usual one)
        self._el_radius_m, self._el_point_m, self._el_max_m = electrode_geometry(self.s, rig)
        # GMAW's tip (the contact tip) sits inside the nozzle: placed from the body, never seen
        self._tip_hidden = process_of(rig) == "GMAW"
        # a GTAW tip the glare hides placed from the body's end too, where the procedure holds
        # the torch in the side plane (see _stated_placement)
        self._stated_ok = self.s.stated_tip and not self._tip_hidden and _in_side_plane(rig, self.s.stated_lean_frac)
        W, H = int(camera.width), int(camera.height)
        self.W, self.H = W, H
        self._gray = _frame_buffer(H, W, np.uint8)
        self._blur = _frame_buffer(H, W, np.uint8)
        self._local = _frame_buffer(H, W, np.uint8)
        # the image segmentation works on: the blurred one itself, or its normalised copy (_search)
        self._norm = _frame_buffer(H, W, np.uint8) if (self.s.normalize or self.s.normalize_fallback) else None
        # the raw levels' saturated pixels of a region searched in the normalised ones (no
        # per-frame allocation: a flat buffer viewed as the region)
        self._sat_mask = np.empty(H * W, np.uint8) if self._norm is not None else None
        self._seg = self._blur
        self._mask = _frame_buffer(H, W, np.uint8)
        self._tmp = _frame_buffer(H, W, np.uint8)
        # the search's grey levels after V6's morphology, per polarity (see _segment)
        self._morphed = {"dark": _frame_buffer(H, W, np.uint8), "bright": _frame_buffer(H, W, np.uint8)}
        self._morphed_for = {"dark": -1, "bright": -1}  # the search each is of
        self._n_search = 0
        self._labels = _frame_buffer(H, W, np.int32)
        self._labels_best = _frame_buffer(H, W, np.int32)
        self._labels_part = _frame_buffer(H, W, np.int32)
        self._labels_cand = _frame_buffer(H, W, np.int32)  # the search's best bar narrower than the torch
        self._uv1 = None  # (1, 1, 2) pixel buffer of _ray (cv2 path)
        self._stats = np.zeros((256, 10), np.int64)  # per-label (x, y, w, h, area) and sums, grown on demand
        self._moms = np.zeros((256, 6))  # per-label (m00, cx, cy, μ20, μ02, μ11)
        self._hist = np.zeros((256, 1), np.float32)
        self._peaks = np.zeros(4)
        self._lev = np.zeros(2 * (W + H) + 5)
        self._prof = np.zeros(4 * (W + H))
        # the edge fit's scratch: its stations, their walked profiles (a body up to the frame's size)
        self._fitbuf = np.zeros((7, max(64, 2 * (W + H) + 32)))
        if self.s.edge_locator not in ("steepest", "level"):
            raise ValueError(f"edge_locator is {self.s.edge_locator!r}, expected 'steepest' or 'level'")
        self._steep = self.s.edge_locator == "steepest"
        self._tex_var = 0.0
        self._frame_no = 0
        self._prepared = None  # (frame, region) whose grey and blurred levels are in _gray, _blur
        g = kernels.gaussian_weights(self.s.blur_ksize, self.s.blur_sigma)
        self._blur_gain = float(np.sqrt(np.sum(g * g)))  # noise gain √(Σ g²) of the 2-D blur
        self._cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (self.s.close_px, self.s.close_px))
        self.state = TrackerState()
        self._geometry()

    # -- what the calibration knows ------------------------------------------------------------
    def _geometry(self):
        self.keep = None  # uint8 mask, 255 where the torch may be (not the work piece)
        self.plate_sign = 0.0
        self.px_per_m, self.exp_length, self.exp_width = torch_size_px(self.camera, self.rig)
        # how far from the plate line the torch's dark body may end (px, see _quality)
        d0 = getattr(self.rig, "body_end_to_tip_m", None)
        if self.exp_length is None:
            self._end_reach = math.inf
        elif d0:
            self._end_reach = (float(d0) + self._el_max_m) * self.px_per_m + self.exp_width
        else:
            self._end_reach = self.s.max_end_frac * self.exp_length
        # the lens for the compiled undistortion of _ray (kernels.undistort_px): fx, fy, cx, cy
        # and OpenCV's k1 k2 p1 p2 k3; None for a model beyond those five (cv2.undistortPoints)
        cam = self.camera
        d = np.zeros(5) if cam.dist is None else np.asarray(cam.dist, float).ravel()
        self._lens = None
        if not np.any(d[5:] != 0.0):
            d5 = np.zeros(5)
            d5[: min(5, len(d))] = d[:5]
            self._lens = (float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy), *map(float, d5))
        if self.camera.T_WC is not None:
            self._plate_mask()
        self._set_open_kernel(self.exp_width)

    def _set_open_kernel(self, width_px):
        k = 3 if not width_px else max(3, int(round(self.s.open_frac * width_px)) | 1)
        self._ellipse = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self._morphed_for = {"dark": -1, "bright": -1}  # made with the old ellipse: re-made on use

    def _plate_mask(self):
        """Keep-mask: 255 on the torch's side of the joint line's image, 0 on the work piece."""
        cam = self.camera
        xs = np.linspace(-2.0, 2.0, 4001)
        P = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
        Pc = pose.apply(cam.T_CW, P)
        front = Pc[:, 2] > 0.05
        if front.sum() < 2:
            return
        uv = cam.project(P[front])
        # the lens polynomial is only a valid (one-to-one) model inside the field of view:
        # far outside it the radial term turns over and points fold back into the frame
        # (k1 < 0: a point metres to the side projects onto a visible column).  Keep only the
        # points whose projection undistorts back to their own ray (the invertible branch)
        # and that land near the frame
        xy = Pc[front, :2] / Pc[front, 2:3]
        back = cam.undistort_points(uv)
        ok = (np.linalg.norm(back - xy, axis=1) < 1e-3 * (1.0 + np.linalg.norm(xy, axis=1)))
        ok &= (uv[:, 0] > -self.W) & (uv[:, 0] < 2 * self.W) & (uv[:, 1] > -self.H) & (uv[:, 1] < 2 * self.H)
        if ok.sum() < 2:
            return
        P = P[front][ok]
        uv = uv[ok]
        below = cam.project(P + np.array([0.0, 0.0, -0.01]))
        n = below - uv
        # the plate side is the side where points below z = 0 project; mostly +v
        sign = 1.0 if np.median(n[:, 1]) > 0 else -1.0
        order = np.argsort(uv[:, 0])
        u, v = uv[order, 0], uv[order, 1]
        cols = np.arange(self.W, dtype=float)
        vp = np.interp(cols, u, v)  # plate line row per column
        rows = np.arange(self.H, dtype=float)[:, None]
        if sign > 0:
            keep = rows <= vp[None, :] + self.s.plate_margin_px
        else:
            keep = rows >= vp[None, :] - self.s.plate_margin_px
        self.keep = np.where(keep, 255, 0).astype(np.uint8)
        self.plate_v = vp
        self.plate_sign = sign

    # -- state -------------------------------------------------------------------------------------
    def get_state(self) -> TrackerState:
        from dataclasses import replace

        return replace(self.state)

    def set_state(self, state: TrackerState):
        from dataclasses import replace

        self.state = replace(state)

    def reset(self):
        self.state = TrackerState()

    # -- the pipeline ---------------------------------------------------------------------------------
    def _roi(self, wide=False):
        st, s = self.state, self.s
        if not (s.roi and st.have and not self._lost_long()):
            return 0, 0, self.W, self.H, True
        L = self.exp_length or st.ref_length or 0.5 * max(self.W, self.H)
        # margin: the torch may move by about its last per-frame motion again (times k), but
        # never less than a small fraction of its length plus the blur/morphology reach
        # (wide: the fallback when the torch is not in that region)
        m = max((s.roi_wide_frac if wide else s.roi_margin_frac) * L, s.roi_motion_k * st.motion) + 8
        (tu, tv), (lu, lv) = st.anchor
        u0 = min(tu, lu) - m
        u1 = max(tu, lu) + m
        v0 = min(tv, lv) - m
        v1 = max(tv, lv) + m
        x0 = int(max(0, math.floor(u0)))
        y0 = int(max(0, math.floor(v0)))
        x1 = int(min(self.W, math.ceil(u1)))
        y1 = int(min(self.H, math.ceil(v1)))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return 0, 0, self.W, self.H, True
        return x0, y0, x1 - x0, y1 - y0, False

    def _lost_long(self) -> bool:
        """Not found for ``max_lost_s`` or longer (by this frame's stamp; never found: True)."""
        st = self.state
        return st.misses > 0 and not (self._t - st.t_found < self.s.max_lost_s)

    def update(self, image: np.ndarray, t: float) -> Observation | None:
        """One frame (HxW grey or HxWx3 BGR uint8) at stamp t (s) -> Observation or None (not found)."""
        obs = self._update(image, t)
        return obs

    def _check(self, image):
        img = np.asarray(image)
        if img.shape[:2] != (self.H, self.W):
            raise ValueError(f"frame is {img.shape[1]}x{img.shape[0]}, the camera is {self.W}x{self.H}")
        if img.dtype != np.uint8:
            img = np.clip(np.nan_to_num(np.asarray(img, float)), 0, 255).astype(np.uint8)
        if img.ndim == 3 and img.shape[2] == 1:
            img = img[:, :, 0]
        return img

    def _to_gray(self, x0, y0, w, h):
        """Grey levels of the region (BGR -> grey only where it is needed); V3's blur of them
        follows in _search — both once per frame and region (the other space's search of the
        same region reuses them)."""
        if self._prepared == (self._frame_no, x0, y0, w, h):
            return
        self._prepared = None
        img = self._img
        dst = self._gray[y0 : y0 + h, x0 : x0 + w]
        src = img[y0 : y0 + h, x0 : x0 + w]
        if img.ndim == 3:
            cv2.cvtColor(src, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY, dst=dst)
        else:
            np.copyto(dst, src)

    def _find(self, t):
        """V3-V9 in the region of interest, or (just lost) a wider one."""
        x0, y0, w, h, full = self._roi()
        self._to_gray(x0, y0, w, h)
        obs = self._search(t, x0, y0, w, h)
        if obs is None and not full and self.state.misses == 0:
            # not in the region, just after it was found: search a wider one (the torch cannot
            # have moved further than roi_wide_frac of its length in one frame); while it stays
            # hidden (flash, smoke, a hand) the region is searched, and once lost for
            # max_lost_s the full frame (_roi)
            x0, y0, w, h, full = self._roi(wide=True)
            self._to_gray(x0, y0, w, h)
            obs = self._search(t, x0, y0, w, h)
        return obs

    def _may_fall_back(self, obs) -> bool:
        """Whether the other space may lift this frame's flag: one of FALLBACK_REASONS — or
        smoke flagged for the contrast alone, its edges as sharp as usual (the arc's glow
        lowers the raw contrast of a lit torch; smoke blurs)."""
        if obs.reason == "smoke":
            return obs.diagnostics["edge_gradient"] >= self.s.smoke_edge_frac * self.state.ref_edge
        return obs.reason in FALLBACK_REASONS

    def _space(self) -> str:
        return self.state.space or ("norm" if self.s.normalize else "raw")

    def _swap_space(self):
        """Search the other grey levels: the state's LEVELS swapped with the other space's.
        The usual contrast and sharpness are learned anew from the first good frame there:
        they hold for the levels and the light they were learned in (the normalised torch's,
        learned before the arc, flagged it as smoke under the arc's glow frame after frame)."""
        st = self.state
        mine = tuple(getattr(st, k) for k in LEVELS)
        other = st.other_levels or tuple(getattr(TrackerState, k) for k in LEVELS)
        for k, v in zip(LEVELS, other, strict=True):
            setattr(st, k, v)
        st.other_levels = mine
        st.space = "raw" if self._space() == "norm" else "norm"
        st.ref_contrast = st.ref_edge = 0.0

    def _find_in_other_space(self, t, first):
        """The frame searched in the other space after ``first`` (found, not good): its
        observation and state where it shows the torch good, else ``first`` and the state as
        ``first`` left it — the other space then waits 1, 2, 4 ... frames (at most
        fallback_wait_max) from its second failure running."""
        kept = replace(self.state)
        self._swap_space()
        obs = self._find(t)
        if obs is not None and obs.is_good:
            self.state.fallback_fails = 0
            return obs
        self.state = kept
        kept.fallback_fails += 1
        if kept.fallback_fails >= 2:
            kept.fallback_wait = min(self.s.fallback_wait_max, 2 ** (kept.fallback_fails - 2))
        return first

    def _update(self, image, t):
        s, st = self.s, self.state
        self._img = self._check(image)
        self._t = float(t)
        self._frame_no += 1
        # whole-frame photometry for the flash test (every 32nd pixel of every 32nd row of a
        # VGA frame: 300 samples, the saturated fraction to ~1 % against the 5 % of a flash;
        # green ~ luminance)
        self._frame_mean, self._frame_sat = kernels.frame_photometry(self._img, 32, 1, 250)
        obs = self._find(t)
        if s.normalize_fallback and obs is not None and self._may_fall_back(obs):
            if st.fallback_wait > 0:
                st.fallback_wait -= 1
            else:
                obs = self._find_in_other_space(t, obs)
                st = self.state
        st.last_good = obs is not None and obs.diagnostics["tracked"]
        self._steady_smoke(obs)
        if obs is None:
            st.misses += 1
            return None
        if st.last_good or (obs.diagnostics["score"] >= s.anchor_score and not obs.diagnostics.get("merged")):
            # the torch is there (maybe flagged): keep the region of interest on it — not on a
            # blob merged with something, whose ends and centre are the merge's (smoke and the
            # arc's light merged with the torch into a 160 px blob on the yawed camera: the
            # region moved onto its middle and the torch was not found for 1.1 s)
            # per-frame motion of the silhouette (not of the tip, whose estimate may switch
            # source): centroid shift plus the rotation's sweep at half the visible length
            c = obs.diagnostics["centroid_uv"]
            if st.misses == 0 and st.have:
                rot = abs(_wrap(obs.angle_rad - st.anchor_angle)) * 0.5 * obs.diagnostics["length_px"]
                st.motion = math.hypot(c[0] - st.anchor_c[0], c[1] - st.anchor_c[1]) + rot
            else:
                st.motion = 0.0
            st.anchor_c = (float(c[0]), float(c[1]))
            st.anchor_angle = float(obs.angle_rad)
            st.misses = 0
            st.t_found = float(t)
            st.anchor = (tuple(obs.diagnostics.get("seen_end_uv", obs.tip_uv)), tuple(obs.tail_uv))
        else:
            st.misses += 1
        return obs

    def _steady_smoke(self, obs):
        """The usual contrast and sharpness learned anew from a steady run of smoke flags.

        They are learned from good frames, and anew from the first good frame after a switch
        of grey levels (:meth:`_swap_space`) — which may be one inside smoke, where a bright
        haze sharpened a dark torch's edges (a nearly level camera: 14.8 there against
        7.2-7.7 on the arc-lit frames after the smoke, which were all flagged smoke until the
        pass ended, 0.9 s).  So usual values taught by fewer good frames than
        ``smoke_relearn_frames`` yield to a run of that many frames that contradicts them: frames
        flagged smoke against the usual values alone (not against the noise), the torch as
        wide as usual and where it was, whose contrast and edge gradient are both steady
        (relative std ≤ ``smoke_steady_cv``) — the run's medians replace them, and the next
        frame is judged by them.  Usual values taught by more frames stand: real smoke holds
        a level too while it is thickest (a 0.84 s puff, 10 frames steady within 10 %, re-learned
        the normalised levels' usual contrast 115 -> 31 and let the smoky frames pass).
        """
        s, st = self.s, self.state
        d = obs.diagnostics if obs is not None else None
        relative = (d is not None and obs.reason == "smoke" and obs.quality >= 0.2 and st.have
                    and st.ref_n < s.smoke_relearn_frames
                    and d["contrast"] >= 2 * s.noise_k * lv_noise(d)
                    # the torch itself as usual: its width, and its axis where the last frame
                    # it was found in had it (to the per-frame jump limit)
                    and st.ref_width > 0 and abs(d["width_px"] / st.ref_width - 1.0) <= s.ref_width_tol
                    and abs(_wrap(obs.angle_rad - st.anchor_angle)) <= math.radians(s.max_jump_deg))
        if not relative:
            st.smoke_run = ()
            return
        st.smoke_run = (st.smoke_run + ((float(d["contrast"]), float(d["edge_gradient"])),))[-s.smoke_relearn_frames:]
        if len(st.smoke_run) < s.smoke_relearn_frames:
            return
        run = np.array(st.smoke_run)
        mean = run.mean(axis=0)
        if (mean > 0).all() and (run.std(axis=0) <= s.smoke_steady_cv * mean).all():
            st.ref_contrast, st.ref_edge = (float(v) for v in np.median(run, axis=0))
            st.smoke_run, st.ref_n = (), s.smoke_relearn_frames  # taught by the run's frames

    def _levels(self, x0, y0, w, h):
        """V5: the ROI's histogram -> background mode, noise σ, saturated fraction, object peaks."""
        s = self.s
        blur = self._seg[y0 : y0 + h, x0 : x0 + w]
        cv2.calcHist([blur], [0], None, [256], [0, 256], hist=self._hist)
        hist = self._hist[:, 0]
        mode, sigma, _, _, _, _ = kernels.histogram_levels(hist, s.noise_k)
        if self._seg is self._blur:
            sat = float(hist[250:].sum()) / float(w * h)
        else:
            # the saturated share is the sensor's: the normalised levels hide it (a flash)
            mask = self._sat_mask[: w * h].reshape(h, w)
            cv2.inRange(self._blur[y0 : y0 + h, x0 : x0 + w], 250, 255, dst=mask)
            sat = float(cv2.countNonZero(mask)) / float(w * h)
        # sensor noise from the blur residual (the histogram's width is mostly texture); it
        # changes slowly, so it is re-measured every noise_every frames
        st = self.state
        st.noise_age += 1
        if st.noise < 0 or st.noise_age >= s.noise_every or (w == self.W and h == self.H):
            st.noise = float(kernels.noise_sigma(self._gray, self._blur, x0, y0, w, h, 3))
            st.noise_age = 0
        noise = st.noise * self._seg_gain
        return dict(mode=float(mode), sigma=float(sigma), noise=float(noise), sat=sat)

    def _peaks_of(self, lv, pol):
        """Object levels of one polarity: the histogram's peaks beyond the background's own
        spread (2 σ_hist); found when the candidate thresholds are first needed."""
        key = "peaks_" + pol
        if key not in lv:
            n = kernels.histogram_peaks(self._hist[:, 0], lv["mode"], lv["sigma"], 2.0, pol == "dark", self._peaks)
            lv[key] = [float(v) for v in self._peaks[:n]]
        return lv[key]

    def _thresholds(self, lv, pol, x0, y0, w, h):
        """Candidate thresholds of one polarity: half way between successive levels of the chain
        background -> nearest peak -> ... -> farthest peak (so a plate or glove level between
        the background and the torch gets its own cut), each at least k σ from the background."""
        s = self.s
        mode = lv["mode"]
        lim = s.noise_k * lv["noise"]
        if s.threshold == "otsu":
            blur = self._seg[y0 : y0 + h, x0 : x0 + w]
            thr, _ = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU, dst=self._tmp[y0 : y0 + h, x0 : x0 + w])
            thr = float(thr)
            ok = thr < mode - lim if pol == "dark" else thr > mode + lim
            return [thr] if ok else []
        pk = sorted(self._peaks_of(lv, pol), key=lambda v: abs(v - mode))
        chain = [mode] + pk
        out = []
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            t = 0.5 * (a + b)
            t = min(t, mode - lim) if pol == "dark" else max(t, mode + lim)
            if all(abs(t - o) > 1.0 for o in out):
                out.append(t)
        return out

    def _own_level_cuts(self, lv, thr=None):
        """Cuts nearer the torch's own level: the learned threshold (``thr``, default st.thr)
        sat between the torch and what was behind it then; over the whole frame, after the torch
        has moved in front of a darker floor or a brighter wall, or under the arc's glow, that
        background (or the glove) may reach it, while a cut half or a quarter of the way from
        the torch's level still separates them (when the learned threshold lies at least
        2 k σ_noise from that level)."""
        s, st = self.s, self.state
        obj = st.ref_object
        thr = st.thr if thr is None else thr
        if obj < 0 or thr <= 0 or abs(thr - obj) <= 2 * s.noise_k * lv["noise"]:
            return []
        return [(st.polarity, obj + f * (thr - obj)) for f in (0.5, 0.25)]

    def _segment(self, x0, y0, w, h, pol, thr):
        """Binary mask of one polarity and threshold in the ROI, V6 morphology, plate removed.

        A flat structuring element's erosion and dilation (min and max over it) commute with
        a monotone map of the grey levels φ, and the cut is one: φ(I) = [I > t] (bright) or
        [I <= t] (dark, order-reversing, which swaps min and max).  With E the ellipse and C
        the cross, the mask's opening then closing (V6) is therefore the cut of the grey
        image's own morphology, the same for every threshold:

            close_C(open_E([I > t]))  = [close_C(open_E(I)) > t]
            close_C(open_E([I <= t])) = [open_C(close_E(I)) <= t]

        (the replicated border is a grey level like any other), so the morphology is done
        once per search and polarity, and each threshold tried costs a cut.
        """
        J = self._morphed[pol][y0 : y0 + h, x0 : x0 + w]
        if self._morphed_for[pol] != self._n_search:
            seg = self._seg[y0 : y0 + h, x0 : x0 + w]
            tmp = self._tmp[y0 : y0 + h, x0 : x0 + w]
            first, second = (cv2.MORPH_CLOSE, cv2.MORPH_OPEN) if pol == "dark" else (cv2.MORPH_OPEN, cv2.MORPH_CLOSE)
            cv2.morphologyEx(seg, first, self._ellipse, dst=tmp, borderType=cv2.BORDER_REPLICATE)
            cv2.morphologyEx(tmp, second, self._cross, dst=J, borderType=cv2.BORDER_REPLICATE)
            self._morphed_for[pol] = self._n_search
        mask = self._mask[y0 : y0 + h, x0 : x0 + w]
        cv2.threshold(J, thr, 255, cv2.THRESH_BINARY_INV if pol == "dark" else cv2.THRESH_BINARY, dst=mask)
        self._clear_plate(x0, y0, w, h)

    def _morph(self, x0, y0, w, h):
        """V6 on the ROI's mask: opening (ellipse) then closing (cross); the work piece cleared."""
        mask = self._mask[y0 : y0 + h, x0 : x0 + w]
        tmp = self._tmp[y0 : y0 + h, x0 : x0 + w]
        cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._ellipse, dst=tmp, borderType=cv2.BORDER_REPLICATE)
        cv2.morphologyEx(tmp, cv2.MORPH_CLOSE, self._cross, dst=mask, borderType=cv2.BORDER_REPLICATE)
        self._clear_plate(x0, y0, w, h)

    def _clear_plate(self, x0, y0, w, h):
        """The work piece (beyond the plate's image line) cleared from the ROI's mask."""
        if self.keep is not None:
            cv2.bitwise_and(self._mask[y0 : y0 + h, x0 : x0 + w], self.keep[y0 : y0 + h, x0 : x0 + w],
                            dst=self._mask[y0 : y0 + h, x0 : x0 + w])

    def _plate_distance(self, u, v):
        """Signed distance (px, image rows) from (u, v) to the plate line; > 0 on the torch side."""
        if self.keep is None:
            return None
        i = min(max(int(round(u)), 0), self.W - 1)
        return self.plate_sign * (self.plate_v[i] - v)

    def _candidates(self, x0, y0, w, h, outline=False):
        """The mask's components, scored (best first).  ``outline``: the mask holds an outline
        completed around a part of the torch (:meth:`_complete`), whose short piece of the
        torch's width (a glove low on the handle) is not stubby.  A mask with fewer pixels than
        the smallest component kept gives none, without labelling (``_labels`` untouched)."""
        s, st = self.s, self.state
        exp_w = self.exp_width or st.ref_width or None
        exp_l = self.exp_length or None
        min_area = 20.0
        if exp_w:
            min_area = max(min_area, s.min_area_frac * exp_w * exp_w * 2 * s.min_elongation)
        mask = self._mask[y0 : y0 + h, x0 : x0 + w]
        if cv2.countNonZero(mask) < min_area:
            return []  # no component can be large enough (a cut under a flash, past the torch's level): not labelled
        labels = self._labels[y0 : y0 + h, x0 : x0 + w]
        n, _ = cv2.connectedComponentsWithAlgorithm(mask, 8, cv2.CV_32S, cv2.CCL_GRANA, labels=labels)
        if n > len(self._stats):
            self._stats = np.zeros((2 * n, 10), np.int64)
            self._moms = np.zeros((2 * n, 6))
        stats, moms = self._stats, self._moms
        kernels.label_stats(labels, n, stats, moms)
        out = []
        for k in range(1, n):
            area = float(stats[k, 4])
            if area < min_area:
                continue
            bx, by, bw, bh = int(stats[k, 0]), int(stats[k, 1]), int(stats[k, 2]), int(stats[k, 3])
            m00, cx, cy, mu20, mu02, mu11 = moms[k].tolist()
            th, length, width = moments_axis(m00, mu20, mu02, mu11)
            if not math.isfinite(th) or width <= 0:
                continue
            elong = length / max(width, 1e-6)
            # shape: width near the expected (calibration: 2 r at the side plane), slender,
            # not longer than the whole torch
            score = 1.0
            if exp_w:
                score *= math.exp(-0.5 * (math.log(width / exp_w) / s.width_tol) ** 2)
            if exp_l:
                over = max(0.0, math.log(length / exp_l) - 0.15)
                score *= math.exp(-0.5 * (over / 0.2) ** 2)
            score *= min(1.0, elong / (2.0 * s.min_elongation))
            # stubby: not the torch — unless a completed outline of the torch's width at least
            # min_cut_elongation widths long (a glove low on the handle leaves a short piece in view)
            if elong < s.min_elongation and not (
                    outline and elong >= s.min_cut_elongation and abs(math.log(width / exp_w)) < math.log1p(s.cut_width_tol)):
                score *= 0.3
            # the torch reaches toward the work piece: its plate-side end is near the plate line
            ux, uy = math.cos(th), math.sin(th)
            ends = ((cx + 0.5 * length * ux + x0, cy + 0.5 * length * uy + y0),
                    (cx - 0.5 * length * ux + x0, cy - 0.5 * length * uy + y0))
            dp = [self._plate_distance(*e) for e in ends]
            if dp[0] is not None and exp_l:
                near = min(dp)
                far = max(0.0, near - 0.4 * exp_l)
                score *= math.exp(-0.5 * (far / (0.15 * exp_l)) ** 2)
                if near < -0.05 * exp_l:
                    score *= 0.2
            # a torch never lies along the weld axis: blobs parallel to the plate line are the
            # plate, the bead, the table's edge
            if self.keep is not None:
                du, dv = self._plate_dir(cx + x0)
                cross = abs(du * uy - dv * ux)  # sin of the angle to the plate line
                score *= min(1.0, (cross / math.sin(math.radians(s.min_plate_angle_deg))) ** 4)
            # blobs cut by the image border are hoses, arms, the table
            if bx + x0 <= 0 or by + y0 <= 0 or bx + x0 + bw >= self.W or by + y0 + bh >= self.H:
                score *= 0.5
            # continuity with the last good frame: within half its length and 20° of it, the
            # reach growing with the time since it was last found (k = 1 + Δt / lost_reach_s,
            # once a frame has gone without it): a torch lost for seconds may have moved
            # anywhere near the work, and a prior that stayed as tight would never let it be
            # found elsewhere
            place = 1.0
            if st.have:
                scale = st.ref_length or exp_l or 100.0
                lost_s = self._t - st.t_found if st.misses > 0 and math.isfinite(st.t_found) else 0.0
                k_lost = 1.0 + max(0.0, lost_s) / max(1e-3, s.lost_reach_s)
                d = math.hypot(cx + x0 - st.centroid[0], cy + y0 - st.centroid[1]) / (0.5 * scale * k_lost)
                dth = _axis_diff(th, st.angle) / k_lost
                place = math.exp(-0.5 * d * d) * math.exp(-0.5 * (dth / math.radians(20.0)) ** 2)
                score *= place
                if st.ref_width > 0:
                    score *= math.exp(-0.5 * (math.log(width / st.ref_width) / 0.25) ** 2)
                if st.ref_length > 0:
                    score *= math.exp(-0.5 * (math.log(length / st.ref_length) / 0.3) ** 2)
            out.append(_Candidate(k, area, cx, cy, th, length, width, score, bx, by, bw, bh, place))
        out.sort(key=lambda c: -c.score)
        return out

    def _search(self, t, x0, y0, w, h):
        s, st = self.s, self.state
        self._n_search += 1  # (a new region's grey levels: the morphed ones are re-made)
        blur = self._blur[y0 : y0 + h, x0 : x0 + w]
        if self._prepared != (self._frame_no, x0, y0, w, h):
            cv2.GaussianBlur(
                self._gray[y0 : y0 + h, x0 : x0 + w], (s.blur_ksize, s.blur_ksize), s.blur_sigma,
                dst=blur, borderType=cv2.BORDER_REFLECT,
            )
            self._prepared = (self._frame_no, x0, y0, w, h)
        self._seg = self._norm if self._space() == "norm" else self._blur
        seg = self._seg[y0 : y0 + h, x0 : x0 + w]
        if self._seg is not self._blur:
            # illumination normalisation: I / (box mean over ~3 torch widths) x 128, so the
            # arc's glow (multiplicative) and exposure changes leave the torch's contrast
            k = int(s.normalize_widths * (self.exp_width or st.ref_width or 20.0)) | 1
            local = self._local[y0 : y0 + h, x0 : x0 + w]
            cv2.blur(blur, (k, k), dst=local, borderType=cv2.BORDER_REFLECT)
            cv2.divide(blur, local, dst=seg, scale=128.0)
            self._seg_gain = 128.0 / max(cv2.mean(blur)[0], 1.0)
        else:
            self._seg_gain = 1.0  # self._seg is self._blur
        lv = self._levels(x0, y0, w, h)
        tracking = bool(st.polarity and st.have and not self._lost_long())
        if s.polarity in ("bright", "dark"):
            pols = [s.polarity]
        elif tracking:
            pols = [st.polarity]
        elif st.polarity:
            # lost, but the torch's polarity is known: a torch does not change from dark to
            # bright against its background within a pass, while the arc's glow and the hot
            # cup are bright blobs that can outscore a partly hidden dark torch — the other
            # polarity is tried only when the learned one finds nothing torch-like
            pols = [st.polarity, "bright" if st.polarity == "dark" else "dark"]
        else:
            pols = ["dark", "bright"]
        best = None
        last = None
        thr0 = st.thr
        if tracking and thr0 > 0:
            # continuity first: last frame's winning threshold; the histogram's candidates
            # only when the torch does not come out as it looked
            self._segment(x0, y0, w, h, st.polarity, thr0)
            cands = self._candidates(x0, y0, w, h)
            last = (st.polarity, thr0)
            if cands:
                best = (cands[0], st.polarity, thr0, len(cands))
                if cands[0].score >= s.keep_score_frac * st.ref_score:
                    return self._measure(t, *best, lv, x0, y0, w, h)
        trials = []
        thr_lost = st.thr if st.thr > 0 else st.whole_thr
        if not tracking and st.polarity and thr_lost > 0 and s.polarity not in ("bright", "dark"):
            # lost: the threshold that last cut the torch out comes first — over a whole frame
            # the torch is too small a part of the histogram to make a peak of its own.  (A
            # completed outline found anew leaves no threshold to continue with, st.thr = 0,
            # but the last cut that showed the torch whole still does for a search once lost)
            trials.append((st.polarity, thr_lost))
            trials += self._own_level_cuts(lv, thr_lost)
        for pol in pols:
            trials += [(pol, v) for v in self._thresholds(lv, pol, x0, y0, w, h) if (pol, v) != last and (pol, v) not in trials]
        if tracking and thr0 > 0:
            # tracking, and neither the last threshold nor the histogram's cuts show the torch as
            # it looked: the arc's glow or a brighter background behind may have brought the
            # glove to the torch's side of them (the two merge) — cuts nearer the torch's own level
            trials += [c for c in self._own_level_cuts(lv) if c not in trials]
        best = None
        last = None
        part = None
        exp_w = self.exp_width or st.ref_width
        # good enough to stop: a clear torch, or (tracking) one scoring as it usually does
        enough = min(s.accept_score, s.keep_score_frac * st.ref_score) if tracking else s.accept_score
        labels = self._labels[y0 : y0 + h, x0 : x0 + w]
        saved = self._labels_best[y0 : y0 + h, x0 : x0 + w]
        for pol, thr in trials:
            if best is not None and best[0].score >= enough:
                break  # the other candidates cannot do much better
            if not tracking and st.polarity and pol != st.polarity and best is not None and best[1] == st.polarity \
                    and best[0].score >= s.keep_score_frac * st.ref_score:
                break  # the learned polarity found a torch scoring as it usually does
            self._segment(x0, y0, w, h, pol, thr)
            cands = self._candidates(x0, y0, w, h)
            last = (pol, thr)
            if cands and (best is None or cands[0].score > best[0].score):
                best = (cands[0], pol, thr, len(cands))
                np.copyto(saved, labels)  # keep the winner's labels (later trials overwrite them)
            if exp_w:
                # the best slender bar narrower than the torch: maybe one lengthwise part of it
                for o in cands[:3]:
                    if (s.split_min_frac * exp_w <= o.width < s.split_width_frac * exp_w
                            and o.length >= s.min_elongation * o.width and (part is None or o.score > part[0].score)):
                        part = (o, pol, thr, len(cands))
                        np.copyto(self._labels_cand[y0 : y0 + h, x0 : x0 + w], labels)  # (its labels, kept)
        if best is not None and best[0].score < enough and part is not None and part[0] is not best[0]:
            # nothing clearly the torch: a bar completed to the torch's outline may be it
            done = self._complete_part(t, best, part, lv, x0, y0, w, h)
            if done is not None:
                return done
            last = (part[1], part[2])
        if best is None:
            return None
        c, pol, thr, ncand = best
        if (pol, thr) != last:  # a later trial overwrote the buffers: restore the winner's labels
            np.copyto(labels, saved)
        return self._measure(t, c, pol, thr, ncand, lv, x0, y0, w, h)

    def _complete_part(self, t, best, part, lv, x0, y0, w, h):
        """Where the search found nothing clearly the torch (``best`` scores below what would
        stop it) but a slender bar narrower than the torch (``part``): that bar's outline
        (:meth:`_complete`, about its moments' axis) is measured instead when it outscores
        ``best``; None otherwise (the labels then hold ``part``'s cut)."""
        c, pol, thr, ncand = part
        np.copyto(self._labels[y0 : y0 + h, x0 : x0 + w], self._labels_cand[y0 : y0 + h, x0 : x0 + w])
        c2, thr2 = self._complete(c, pol, thr, lv, x0, y0, w, h, c.width, (c.cx, c.cy, c.theta))
        if c2 is c or c2.score <= best[0].score:
            return None
        return self._measure(t, c2, pol, thr2, ncand, lv, x0, y0, w, h, cut=thr)

    def _complete(self, c, pol, thr, lv, x0, y0, w, h, width, axis):
        """The torch's whole outline where the cut showed a lengthwise part of it.

        A glossy body's highlight along its middle, or a lit side at the background's grey,
        leaves a cut between the torch's own levels with one bar of it, narrower than the
        calibration's width: its edges below ``split_width_frac`` of it apart (``width``, px;
        the moments' width of a wedge, or of a blob the glow has grown, is no guide; 0: no edges
        were found from its axis — the axis on a highlight the part rings).  Along the
        bar's fitted midline (``axis`` = (cx, cy, θ), ROI px) over the blob's length, each
        station's run is taken out to k σ_noise from its own surround
        (:func:`kernels.outline_runs`: the arc's glow brightens the surround toward the tip),
        across gaps up to ``split_gap_frac`` of the torch's width (a highlight the glow has
        brought to the surround's grey);
        stations wider than (1 + cut_width_tol) x the torch (the glove, the hand), or adding
        less than cut_width_tol x the bar's width to it, keep nothing.  That outline replaces the
        bar when its width is in the calibration's ``width_range`` and nearer the expected than
        the bar's edges, and runs the bar's way (within ``split_turn_deg``: a bar beside a highlight
        is a wedge, its edges are not the torch's); its edges are then found on
        their outer flanks (:func:`kernels.midline_fit` ``outer``).  Returns (candidate, its cut).
        """
        s, st = self.s, self.state
        exp_w = self.exp_width or st.ref_width
        if not exp_w or width >= s.split_width_frac * exp_w:
            return c, thr
        dark = pol == "dark"
        acx, acy, ath = axis
        ux, uy = math.cos(ath), math.sin(ath)
        # the blob's extent along the fitted axis
        e_pos = kernels.axis_extent(self._labels[y0 : y0 + h, x0 : x0 + w], c.lab, acx, acy, ux, uy, c.length + 8, GAP)
        e_neg = kernels.axis_extent(self._labels[y0 : y0 + h, x0 : x0 + w], c.lab, acx, acy, -ux, -uy, c.length + 8, GAP)
        # (at least the moments' half length either way: a ring's axis may miss its pixels)
        s_lo, s_hi = -max(e_neg, 0.5 * c.length) - 2.0, max(e_pos, 0.5 * c.length) + 2.0
        max_w = (1.0 + s.cut_width_tol) * exp_w
        half = max_w - 0.5 * width
        n_st = int(s_hi - s_lo) + 1
        if self._lev.shape[0] < 4 * n_st + 5:
            self._lev = np.zeros(4 * n_st + 5)
        labels = self._labels[y0 : y0 + h, x0 : x0 + w]
        saved = self._labels_part[y0 : y0 + h, x0 : x0 + w]  # (not _labels_best: the search's winner is there)
        np.copyto(saved, labels)
        seg = self._seg[y0 : y0 + h, x0 : x0 + w]
        # a station must add to the part's width (a ring: be of the torch's width at least)
        min_w = (1.0 + s.cut_width_tol) * width if width > 0 else s.width_range[0] * exp_w
        thr_o = kernels.outline_runs(seg, self._mask[y0 : y0 + h, x0 : x0 + w], acx, acy, ux, uy, s_lo, s_hi,
                                     half, half + 2.0, s.noise_k * lv["noise"], min_w, max_w,
                                     s.split_gap_frac * exp_w, dark, self._lev)
        if not math.isfinite(thr_o):
            return c, thr
        self._morph(x0, y0, w, h)
        cands = self._candidates(x0, y0, w, h, outline=True)
        # the best of the band's outlines (the glove's stations dropped, a blob around the torch
        # and its glove leaves the torch's part below the glove and the handle's above)
        c2 = cands[0] if cands else None
        if (c2 is None or (width > 0 and abs(math.log(c2.width / exp_w)) >= abs(math.log(width / exp_w)))
                or not s.width_range[0] * exp_w < c2.width < s.width_range[1] * exp_w
                or abs(_axis_diff(c2.theta, ath)) > math.radians(s.split_turn_deg)):
            np.copyto(labels, saved)
            return c, thr
        return c2, thr_o

    def _measure(self, t, c, pol, thr, ncand, lv, x0, y0, w, h, cut=None):
        """``thr``: the cut the edges are found at; ``cut``: where :meth:`_complete` completed the
        outline, the cut that found the torch's part (which the next frame tries first)."""
        s, st = self.s, self.state
        labels = self._labels[y0 : y0 + h, x0 : x0 + w]
        blur = self._seg[y0 : y0 + h, x0 : x0 + w]
        dark = pol == "dark"
        # V8 sweep line and the moments axis (both undirected)
        rmax = 0.6 * c.length + 4 * GAP
        # (8 bisections of the coarse ray step, 6° / 2⁸ = 0.02°: far below the estimators' scatter)
        th_sweep, fmin, _ = sweep_axis(labels, c.lab, c.cx, c.cy, rmax, s.sweep_rays, 1.0, 8)
        th_mom = c.theta
        ux, uy = math.cos(th_mom), math.sin(th_mom)
        e_pos = kernels.axis_extent(labels, c.lab, c.cx, c.cy, ux, uy, rmax + 8, GAP)
        e_neg = kernels.axis_extent(labels, c.lab, c.cx, c.cy, -ux, -uy, rmax + 8, GAP)
        # line fit on the two long edges over the middle of the blob (ends are cut by
        # gloves, hoses and the cup, the long edges are not)
        half = 0.5 * c.width + 6.0
        span = e_pos + e_neg
        f_lo, f_hi = -e_neg + 0.15 * span, e_pos - 0.15 * span
        # (a completed outline: each edge is its outer flank's, see kernels.midline_fit)
        self._completed = cut is not None
        self._outer = s.noise_k * lv["noise"] if cut is not None else 0.0
        self._gap = s.split_gap_frac * (self.exp_width or st.ref_width or c.width)
        fit = kernels.midline_fit(blur, c.cx, c.cy, ux, uy, f_lo, f_hi, 24, half, thr, dark, 4.0, self._fitbuf, self._steep,
                                  self._outer, self._gap)
        if st.last_good:
            fit, f_lo, f_hi = self._fit_clear_half(blur, c, ux, uy, e_pos, e_neg, half, thr, dark, fit, f_lo, f_hi)
        fa, fb, fk, frms, fwidth, v_in, v_out, frms_line = fit
        if cut is None:
            # one lengthwise part of the torch (a highlight along it), or a ring around one (the
            # edges were not found from the axis): its whole outline, measured anew
            if fk >= 6 and math.isfinite(frms):
                ax, wd = (c.cx - fa * uy, c.cy + fa * ux, math.atan2(uy + fb * ux, ux - fb * uy)), fwidth
            else:
                ax, wd = (c.cx, c.cy, c.theta), 0.0
            c2, thr2 = self._complete(c, pol, thr, lv, x0, y0, w, h, wd, ax)
            if c2 is not c:
                return self._measure(t, c2, pol, thr2, ncand, lv, x0, y0, w, h, cut=thr)
        # the fit's stations as fractions of the length from the −axis end
        fit_frac = ((f_lo + e_neg) / span, (f_hi + e_neg) / span) if span > 0 else (math.nan, math.nan)
        th_edge = float("nan")
        cx, cy = c.cx, c.cy
        if fk >= 6 and math.isfinite(frms):
            nx, ny = -uy, ux
            th_edge = math.atan2(uy + fb * ny, ux + fb * nx)
            cx, cy = c.cx + fa * nx, c.cy + fa * ny
        # the combined estimate: the mean of the sweep line (V8) and the edge fit, which agree
        # when the silhouette is clean (their disagreement is checked in _quality)
        th_comb = th_mom
        if math.isfinite(th_sweep) and math.isfinite(th_edge):
            th_comb = th_edge + 0.5 * _axis_diff(th_sweep, th_edge)
        elif math.isfinite(th_edge):
            th_comb = th_edge
        elif math.isfinite(th_sweep):
            th_comb = th_sweep
        est = {"moments": th_mom, "sweep": th_sweep, "edges": th_edge, "combined": th_comb}
        th = est.get(s.angle_estimator, th_comb)
        if not math.isfinite(th):
            th = th_comb
        ux, uy = math.cos(th), math.sin(th)
        e_pos = kernels.axis_extent(labels, c.lab, cx, cy, ux, uy, rmax + 8, GAP)
        e_neg = kernels.axis_extent(labels, c.lab, cx, cy, -ux, -uy, rmax + 8, GAP)
        e_pos = kernels.edge_crossing(blur, cx, cy, ux, uy, e_pos, 2.0, thr, dark)
        e_neg = kernels.edge_crossing(blur, cx, cy, -ux, -uy, e_neg, 2.0, thr, dark)
        p_pos = (cx + e_pos * ux + x0, cy + e_pos * uy + y0)
        p_neg = (cx - e_neg * ux + x0, cy - e_neg * uy + y0)
        if self._tip_is_pos(p_pos, p_neg):
            end, tail, sgn = p_pos, p_neg, 1.0
        else:
            end, tail, sgn = p_neg, p_pos, -1.0
        e = (sgn * ux, sgn * uy)  # tail -> tip
        angle = math.atan2(e[1], e[0])
        vis_len = e_pos + e_neg
        # the body's end where its grey steps to what follows it (kernels.end_step), for the
        # fusion's rigid-torch tip under the arc's glare: the glow brightens the body's last
        # pixels past the threshold (the silhouette's end is eaten, by about a body width and
        # at times more: the step is sought up to 1.5 widths beyond), not the step.  Taken when
        # the step is at least half the body's contrast with its surround and lies before the
        # work surface.  Its σ along the axis: the profile's
        # noise over the step's slope (a blurred step of height A falls at most A / (√(2π) σ_b)
        # per px), at least a tenth of the blur:
        #     σ_end = max(0.1 σ_b, √(2π) σ_b σ_prof / A),   σ_prof = σ_noise √(Σ g²) / √3
        body_end, body_sig = None, math.nan
        wb = fwidth if fwidth > 0 else c.width
        reach = 1.5 * wb
        s_pl = self._plate_along(end, e)
        if s_pl is not None:
            reach = min(reach, max(0.0, s_pl))
        # (The step is sought in the blurred grey levels, whichever space found the silhouette:
        # its levels v_in, v_out, in the normalised space, are the raw ones times about
        # _seg_gain.  It is sought from a body width back: the normalised silhouette, less
        # eaten by the glow, may end a little past the step, and with the arc out a GMAW
        # nozzle about as dark as the threshold joins the silhouette, which then ends 10-13 px
        # past the insulator's front: searched from 3 px back, no step was found once the
        # welder lifted the torch at the pass's end, and the contact tip's height coasted
        # 7 mm off, weave seed 4's CTWD 2.5 mm RMS, 0.15 mm searched from a width back)
        if reach > 2.0 and math.isfinite(v_in) and math.isfinite(v_out):
            s_st, step = kernels.end_step(self._blur, end[0], end[1], e[0], e[1], -e[1], e[0], max(3.0, wb),
                                          reach, 0.25 * wb, 3.0, dark, self._prof)
            # ... and lies inside the window by the blur's reach: a step at the window's end
            # is the window's cut (with the window one body width long, the glow ate 33 px of
            # a 28 px wide torch on gtaw-side seed 2: its step "found" 0.8 px before the
            # window's end, 1-1.7 px short of the cup)
            if (math.isfinite(s_st) and s_st <= reach - 2.0 * s.blur_sigma
                    and step >= 0.5 * abs(float(v_out) - float(v_in)) / self._seg_gain):
                body_end = (float(end[0] + s_st * e[0]), float(end[1] + s_st * e[1]))
                sig_prof = lv["noise"] / self._seg_gain * self._blur_gain / math.sqrt(3.0)
                body_sig = max(0.1 * s.blur_sigma, math.sqrt(2.0 * math.pi) * s.blur_sigma * sig_prof / step)
        # the tip: a thin electrode/wire may continue the axis beyond the silhouette; where it
        # is seen (no glare), its end is the tip and the offset from the silhouette's end is
        # learned; under glare the learned offset places the tip
        glare = self._glare_near(end, lv)
        if not glare and st.tip_offset > 0:
            # ... or at the tip, a learned distance beyond: a cup or nozzle longer than the
            # body is wide puts the arc outside the window around the silhouette's end
            glare = self._glare_near((end[0] + st.tip_offset * e[0], end[1] + st.tip_offset * e[1]), lv)
        rod = -1.0
        elec, weak = -1.0, False
        e_far = 0.0
        if not glare:
            side = 0.5 * (fwidth if fwidth > 0 else c.width) + 3.0
            s_far = 0.5 * (self.exp_length or 2 * vis_len)
            s_pl = self._plate_along(end, e, 4.0)
            if s_pl is not None:
                s_far = min(s_far, max(4.0, s_pl))
            sig = lv["noise"]
            # sideways along the plate line's direction: lines on the work piece (joint,
            # ground strips, bead) run along X_W and cancel in the contrast
            nx, ny = self._plate_dir(end[0]) if self.keep is not None else (-e[1], e[0])
            if abs(nx * e[1] - ny * e[0]) < 0.3:
                nx, ny = -e[1], e[0]
            if self._img.ndim == 3:
                # colour contrast: a ceramic cup or a brass nozzle may match the background's grey
                n = kernels.color_contrast_profile(self._img, end[0], end[1], e[0], e[1], nx, ny, s_far, side, self._prof)
                rod = kernels.profile_end(self._prof, n, 4.0 * sig * math.sqrt(3.0) / self._seg_gain)
            else:
                # grey: a lit cup or nozzle is bright on one side and shaded on the other, its
                # middle may match the background's grey: sampled at ±body_inner_frac widths too
                inner = s.body_inner_frac * (fwidth if fwidth > 0 else c.width)
                rod = kernels.rod_tip(self._blur, end[0], end[1], e[0], e[1], nx, ny, s_far, side, 4.0 * sig, self._prof, inner)
            # the thin electrode beyond the body (cup, nozzle): its own narrow profile on the
            # blurred grey image, out to the longest stick-out (settings, metres -> px at the
            # side plane's scale) but not beyond the plate line
            body = max(rod, 0.0)
            bx, by = end[0] + body * e[0], end[1] + body * e[1]
            e_far = self._el_max_m * self.px_per_m if self.px_per_m else 0.1 * (st.ref_length or vis_len)
            s_pl = self._plate_along((bx, by), e, 2.0)
            if s_pl is not None:
                e_far = min(e_far, max(2.0, s_pl))
            side_e = self._electrode_r_px() + 2.0 * s.blur_sigma + 0.5
            # noise of the contrast on the blurred image: σ_con = σ √(Σ g²) √(3/2) (g the 2-D blur
            # weights; three inner samples against the mean of two sides); the electrode must stand 4 σ_con out
            sig_con = sig / self._seg_gain * self._blur_gain * math.sqrt(1.5 / 3.0)
            # ... and above the background's own texture: the same (rectified) contrast beside
            # the axis, two windows out, past the body's blurred rim; the electrode must stand
            # above what the background reaches on 1 sample in 10 there (a textured plate, the
            # bead's ripples would otherwise continue the electrode beyond its end)
            clutter = kernels.contrast_clutter(
                self._blur, bx, by, e[0], e[1], nx, ny, 2.0 * s.blur_sigma, e_far, 0.7 * self._electrode_r_px(), side_e,
                2.0 * side_e, 0.9)
            thr_e = max(4.0 * sig_con, clutter)
            # (strict: the end stands above the threshold over a whole diameter on its own; a
            # faint one that needed the rim's share to count is a sighting, not a track point)
            elec, strict = kernels.electrode_end(self._blur, bx, by, e[0], e[1], nx, ny, e_far, 0.7 * self._electrode_r_px(),
                                                 side_e, thr_e, 2.0 * s.blur_sigma, 2.0 * self._electrode_r_px(), self._prof)
            weak = elec > 0 and not strict
            if elec > 0 and self.keep is not None:
                # an end at the work surface (within a pixel of the plate line, or past it) may be
                # the electrode run on into what glows there (the pool, a bead still hot after the
                # arc): a sighting, not a measured tip
                d_end = self._plate_distance(bx + elec * e[0], by + elec * e[1])
                weak = weak or (d_end is not None and d_end < 1.0)
            if elec > 0:
                # the texture moves the half-level crossing: a contrast error δ shifts it by
                # δ / slope, the blurred fall's slope at most A / (√(2π) σ_b) (A the electrode's
                # peak contrast, σ_b the blur): σ_tex = √(2π) σ_b c₉₀ / A, c₉₀ the clutter level.
                # A static texture (torch at rest) biases every frame alike, so this is not in
                # the tracked distance's scatter and is carried on its own (elec_tex_var)
                n_p = min(int((elec + 2.0) / 0.25) + 1, len(self._prof))
                peak = float(self._prof[:n_p].max()) if n_p > 0 else 0.0
                self._tex_var = (math.sqrt(2.0 * math.pi) * s.blur_sigma * max(clutter, 0.0) / peak) ** 2 if peak > 0 else 0.0
                # the half-level point of a blurred cone (the ground point, length l_p): a rod
                # thinner than the blur shows a contrast proportional to its width times its
                # brightness against the background, k times the rod's on the cone.  The width
                # falls linearly to the apex, so the contrast falls through the rod's half level
                # l_p / (2k) short of it: l_p / 2 for a cone as bright as the rod (k = 1), at
                # the apex for a much brighter one (k → ∞: a ground point is polished and
                # catches the light).  k is unknown: the tip is put mid-way, l_p / 4 past the
                # crossing; the σ keeps the whole length's l_p² / 12 (the crossings of 5
                # simulated passes lie from 0.83 px short of the apex to 0.27 px past it,
                # l_p = 1.8 px)
                elec += 0.25 * self._point_px()
            rod = body + elec if elec >= 0 else -1.0
        # a rigid torch: once learned, the electrode's length beyond the silhouette changes
        # only slowly (foreshortening); a rod end far from it is the bead, the puddle or the filler
        if rod > 0 and st.tip_n >= 3 and abs(rod - st.tip_offset) > max(2.0, 0.04 * st.tip_offset):
            rod = -1.0
        seen = rod > 0 and elec > 0
        if not seen:
            self._tex_var = 0.0
        if seen and st.elec_n >= s.tip_track_n and abs(rod - st.elec_offset) > max(2.0, 4.0 * math.sqrt(st.elec_var)):
            seen, rod = False, -1.0  # an electrode end far off its track: the filler, the bead
        # a strict sighting joins the rigid-body track; a weak one places this frame's tip only
        strong = seen and not weak
        eaten = 0.0
        g_sig = 0.0
        tip_src = "silhouette"
        tip_off = 0.0
        measured = False  # the tip is this frame's electrode end (not placed from a track or a guess)
        n_e = st.elec_n + (1 if strong else 0)
        if strong or (rod > 0 and st.elec_n >= s.tip_track_n):
            # rigid body: tip = silhouette end + D, D the end-to-tip distance along the axis,
            # tracked by its EMA over the frames whose electrode end was seen (this one
            # included):  D̂ ← (1 − α) D̂ + α D,  α = 4 × reference_rate; the EMA's noise is
            # σ_D̂² = σ_D² α / (2 − α), σ_D² the EMA of the squared innovations
            a4 = 4.0 * s.reference_rate
            if st.elec_n > 0:
                d_hat = (1.0 - a4) * st.elec_offset + a4 * rod if strong else st.elec_offset
            else:
                d_hat = rod
            tip_off, tip_src = d_hat, "rod"
        elif rod > 0:
            tip_off, tip_src = rod, "rod"
        elif glare and self.keep is not None:
            # under the arc's glare: the arc column runs from the electrode's end to the work
            # surface along the axis; its luminance peaks at the electrode (GTAW: the cathode
            # region under the tungsten; GMAW: the droplet at the wire's end), so the centre of
            # the saturated glare, projected on the axis, marks the tip (capped at the work
            # surface P, the axis meeting the plate line):
            #     s_T = min((C − end)·e, s_P),   σ_T² = (0.1 R_sat)² + (s_P − s_C)²/12
            # (the centroid of a clipped, asymmetric blob of radius R_sat moves by a fraction of
            # it; the peak may lie anywhere along the column up to P)
            g = self._glare_centroid(end, e)
            if g is not None:
                s_c, r_sat = g
                tip_off, tip_src = max(s_c, 0.0), "glare"
                s_pl = self._plate_along(end, e)
                s_p = tip_off
                if s_pl is not None:
                    s_p = max(0.0, s_pl)
                    tip_off = min(tip_off, s_p)
                g_sig = math.hypot(0.1 * r_sat, (s_p - tip_off) / math.sqrt(12.0))
        if tip_src == "silhouette" and st.tip_offset > 0:
            # under glare the learned distance, from where the silhouette's end would be: the
            # glare eats the body's end, the far end (tail) stays, so the end moved back by
            # the visible length lost against its usual value; never beyond the work surface
            # (the plate's image line)
            eaten = max(0.0, st.ref_length - vis_len) if glare else 0.0
            base = st.elec_offset if st.elec_n >= s.tip_track_n else st.tip_offset
            tip_off, tip_src = base + eaten, "offset"
            s_pl = self._plate_along(end, e)
            if s_pl is not None:
                tip_off = min(tip_off, max(0.0, s_pl))
        tip = (end[0] + tip_off * e[0], end[1] + tip_off * e[1])
        # the tip's honesty (σ in px, quality): tracked rigid-body tip with the electrode's
        # end seen often enough; the body's end seen only (the electrode, if any, unseen: up
        # to the longest stick-out beyond); placed from the glare; placed at the learned
        # distance (the silhouette's end itself moves under glare)
        e_max = self._el_max_m * self.px_per_m if self.px_per_m else 0.1 * (st.ref_length or vis_len)
        if tip_src == "rod" and (strong or st.elec_n >= s.tip_track_n) and n_e >= s.tip_track_n:
            # σ² = σ_D̂² + σ_end² + σ_p²: the tracked distance's noise (its scatter, at least the
            # blur's reach over the track length), the silhouette end's own jitter (its share
            # of the scatter, at least a tenth of the blur) and the ground point's length
            # uncertainty (uniform over ± l_p / 2)
            a4 = 4.0 * s.reference_rate
            var_d = max(st.elec_var, 0.25 * s.blur_sigma**2)
            # ... and the background texture's share σ_tex² (this frame's where the end is seen,
            # else its usual value: a bias, it does not average out over the track)
            tex = self._tex_var if strong else st.elec_tex_var
            tip_sigma = math.sqrt(var_d * a4 / (2.0 - a4) + max(0.25 * var_d, (0.1 * s.blur_sigma) ** 2)
                                  + self._point_px() ** 2 / 12.0 + tex)
            tip_q = 1.0 if strong else 0.8
            measured = strong  # 0.8: the track's distance placed the tip, no end seen in this frame
        elif tip_src == "rod" and seen:
            # an electrode end seen before its track is established: the ground point fades
            # over about the electrode's diameter in the blurred image; a weak sighting's end
            # (its plateau shorter than a diameter) is no surer than a placed tip
            tip_sigma, tip_q = math.hypot(max(s.blur_sigma, 2.0 * self._electrode_r_px()), math.sqrt(self._tex_var)), 0.6
            measured = True
            if weak:
                tip_sigma = max(tip_sigma, s.glare_tip_sigma_px)
        elif tip_src == "rod":
            # the body's end seen, the electrode not (none, or too faint against the
            # background): its stick-out is anywhere in [0, l], l the longest one l_e or less
            # where the work surface stops it; the tip is placed at that interval's mean
            # (the least-squares estimate under the uniform prior, unbiased under it), with the
            # blurred body end's own error beside it; placed, not measured, so never below the
            # other placed tips' floor:
            #     s_T = s_body + l / 2,   σ_T = max(σ_placed, √(l² / 12 + σ_b²)),   l = min(l_e, s_P − s_body)
            l_el = self._feasible_stickout(end, e, tip_off, e_max)
            tip_off += 0.5 * l_el
            tip_sigma, tip_q = max(s.glare_tip_sigma_px, math.hypot(s.blur_sigma, l_el / math.sqrt(12.0))), 0.5
        elif tip_src == "glare":
            tip_sigma, tip_q = max(s.glare_tip_sigma_px, g_sig), 0.3
        elif tip_src == "offset":
            tip_sigma = max(s.glare_tip_sigma_px, 0.1 * tip_off + 2.0 + 0.5 * eaten)
            if not st.tip_elec:
                # the learned distance stops at the body: the electrode is unknown, uniform
                # over its feasible stick-out as above
                l_el = self._feasible_stickout(end, e, tip_off, e_max)
                tip_off += 0.5 * l_el
                tip_sigma = math.hypot(tip_sigma, l_el / math.sqrt(12.0))
            tip_q = 0.3 if st.tip_elec else 0.2
        else:
            # only the silhouette's end: the body beyond it (cup, nozzle) and the electrode are
            # unknown; the tip is at the end or anywhere up to the work surface (the torch does
            # not go through the plate), at distance s_P along the axis; without the plate's
            # line, within the torch's unseen length plus the longest stick-out.  The tip stays
            # at the end (on a bare torch it is the tip); for a tip uniform over [0, s_P] the
            # RMS error of that is s_P / √3
            span = self._span_to_work(end, e, vis_len, e_max)
            tip_sigma, tip_q = max(s.blur_sigma, e_max, span / math.sqrt(3.0)), 0.1
        if self._completed:
            # an outline completed across a highlight ends where its stations did: its axis is
            # measured, its end is not — the tip is placed, σ at least glare_tip_sigma_px and the
            # longest stick-out (what lies past the last station is not known: on gtaw-fillet
            # seed 3, at the arc's ignition, a cup end sighted there put the tip 48 px off
            # under a 7 px σ, and the fused travel speed went from 0.22 to 0.31 mm/s RMS).  The
            # body's end by its grey step (found from there) still places the tip on the rigid
            # torch (body end + the stated or learned distance).  It was kept only while the
            # torch had never been seen whole: one whole frame in a fillet pass (seed 5) left
            # every later completed frame without a tip.  When the welder lifted the torch at
            # the pass's end, the height then coasted 13 mm off: CTWD RMSE 5.9-10 mm on fillet
            # seeds 2, 5 and 6, 0.36-1.2 mm with it, every side-view pass within ±0.01 mm.
            # GMAW places its only tip from it too: the insulator's front, found from a
            # completed neck to 0.3-1 px (weave seeds 1-5).
            tip_sigma, tip_q = max(tip_sigma, s.glare_tip_sigma_px, e_max), min(tip_q, 0.3)
            measured = False
        # the tracker's own tip: the end of what it sees (its region of interest, its learning)
        tip_seen = (end[0] + tip_off * e[0], end[1] + tip_off * e[1])
        if self._tip_hidden:
            # GMAW: the tip is the contact tip, inside the nozzle; what the camera sees beyond
            # the body (the wire's end, the arc's glare) lies a stick-out further on, which the
            # welder varies: it is not the tip, and never a measured one
            tip_off, tip_sigma, tip_q, tip_src = self._contact_tip(end, e, body_end, body_sig, vis_len, e_max)
            measured = False
        tip = (end[0] + tip_off * e[0], end[1] + tip_off * e[1])
        # across the axis the tip lies on the fitted midline: its lateral std at the tip's
        # station s_T is the line fit's prediction error from stations spread evenly over
        # [s₀, s₁] (mean s̄, Σ(s − s̄)² = n (s₁ − s₀)² / 12) with the station scatter rms.
        # The stations' errors are not independent (the background's texture and the blur
        # move neighbouring edges alike), so they are not averaged (n = 1), with a floor of
        # a tenth of a pixel (the edges' sub-pixel interpolation):
        #     σ_⊥² = rms² (1 + 12 (s_T − s̄)² / (s₁ − s₀)²)
        def across(tip, tip_sigma):
            s_t = (tip[0] - x0 - c.cx) * ux + (tip[1] - y0 - c.cy) * uy
            if fk >= 2 and math.isfinite(frms_line) and f_hi > f_lo:
                lever = 12.0 * (s_t - 0.5 * (f_lo + f_hi)) ** 2 / (f_hi - f_lo) ** 2
                return min(math.hypot(frms_line * math.sqrt(1.0 + lever), 0.1), tip_sigma)
            return tip_sigma

        tip_sigma_across = across(tip, tip_sigma)
        # (every second row: means over a long boundary, compared with their own usual values)
        edge, inner, outer = kernels.boundary_gradient(blur, labels, c.lab, c.x0, c.y0, c.w, c.h, 2)
        # contrast against the immediate surround (pixels just outside the boundary sit
        # on the blurred edge, so this is about half the full step)
        contrast = abs(float(v_in) - float(v_out)) if math.isfinite(v_in) and math.isfinite(v_out) else 0.0
        diag = dict(
            moments_angle_rad=_directed(th_mom, e),
            sweep_angle_rad=_directed(th_sweep, e),
            edges_angle_rad=_directed(th_edge, e),
            edge_fit_rms_px=float(frms),
            edge_line_rms_px=float(frms_line),
            # the edge fit's stations along the axis, as fractions of the visible length from
            # the tail (0.15-0.85: the middle; one half of it when the other was bent)
            edge_fit_range=(float(fit_frac[0]), float(fit_frac[1])) if sgn > 0 else (float(1.0 - fit_frac[1]), float(1.0 - fit_frac[0])),
            sweep_min_count=float(fmin),
            blob_area_px=c.area,
            length_px=float(vis_len),
            width_px=float(fwidth if fwidth > 0 else c.width),
            moments_length_px=float(c.length),
            threshold=float(thr),
            cut_threshold=float(thr if cut is None else cut),
            completed=bool(self._completed),
            polarity=pol,
            space=self._space(),
            background=float(lv["mode"]),
            noise_sigma=float(lv["sigma"]),
            contrast=contrast,
            inner_level=float(inner),
            outer_level=float(outer),
            axis_level=float(v_in),
            surround_level=float(v_out),
            edge_gradient=float(edge),
            saturated_frac=self._frame_sat,
            roi_saturated_frac=float(lv["sat"]),
            frame_mean=self._frame_mean,
            glare_at_tip=bool(glare),
            tip_source=tip_src,
            # the tip is seen ("rod": the body's or the electrode's end) or placed ("glare": the
            # glare's centre; "offset": the learned distance beyond the silhouette)
            tip_observed=tip_src == "rod",
            # the tip is this frame's own electrode end (strictly seen and tracked, or a sighting
            # before the track): what the fusion's rigid torch learns its distance from
            tip_measured=bool(measured),
            tip_sigma_px=float(tip_sigma),
            # 1 σ (px) across the axis: the fitted midline's (the tip σ above is along it)
            tip_sigma_across_px=float(tip_sigma_across),
            # 1: the electrode's end seen (0.8: tracked); 0.5: the body's end only; <= 0.3: the
            # tip is placed, not seen (fusion down-weights the tip by this and by
            # tip_sigma_px, independently of ``quality``); see the module docstring
            tip_quality=float(tip_q),
            electrode_px=float(elec),
            tip_offset_px=float(tip_off),
            # the end of what the tracker sees along the axis (the tip, but for GMAW: the wire's
            # end or the glare, a stick-out beyond the hidden contact tip)
            seen_end_uv=tip_seen,
            # the body's end by its step (px), its σ along the axis (px) and the undistorted
            # ray through it in W (unit; None without the camera's pose or the step)
            body_end_uv=body_end,
            body_end_sigma_px=float(body_sig),
            body_end_ray_W=self._ray_world(body_end) if body_end is not None else None,
            sensor_noise=float(lv["noise"]),
            candidates=int(ncand),
            score=float(c.score),
            roi=(int(x0), int(y0), int(w), int(h)),
            centroid_uv=(float(cx + x0), float(cy + y0)),
        )
        dp = self._plate_distance(*end)
        diag["end_plate_px"] = float(dp) if dp is not None else math.nan
        quality, reason = self._quality(diag, angle, vis_len, c)
        # the torch, tracked (what the tracker itself goes on from: its region, what it learns,
        # the next frame's fit) — but its axis is good only where the line's misfit cannot turn
        # it by more than the estimators may disagree.  A residual of rms r about the fitted
        # midline (its steepest points', edge_line_rms_px) over a fit of length ℓ may be a
        # step of height δ = 4r (two parts of unequal outline: a nozzle under an insulator, a
        # completed band's end), which turns the least-squares line by
        #     ε = cov(s, step) / var(s) = (δ ℓ / 8) / (ℓ² / 12) = 1.5 δ / ℓ = 6 r / ℓ
        # (a 32 px fit over a GMAW nozzle piece with r = 0.39 px: ε ≈ 4°, measured 5.5° off)
        # A piece taken only as the torch cut by a glove (diag["cut_piece"]: a few widths long,
        # often an outline completed over two parts) keeps half that bound: the step model is a
        # model (a 46 px piece completed over a GMAW nozzle and insulator at the arc's start,
        # ε = 1.8°, was 2.3° off), and such a piece has no length to spare
        tracked = quality >= GOOD_QUALITY
        misfit = 6.0 * diag["edge_line_rms_px"] / (f_hi - f_lo) if f_hi > f_lo else math.inf
        diag["axis_misfit_rad"] = float(misfit)
        diag["tracked"] = bool(tracked)
        bound = math.radians(s.max_disagreement_deg) * (0.5 if diag["cut_piece"] else 1.0)
        if tracked and not misfit <= bound:
            quality, reason = 0.3, "features_lost"
        # the plane through the camera centre that holds the axis: the fitted line's two ends,
        # undistorted, are rays of it (exact for a straight axis through any lens, where the
        # in-image angle is the lens-bent curve's local direction); the fusion's axis measurement
        diag["axis_plane_W"] = self._axis_plane(cx + x0, cy + y0, e, 0.35 * vis_len)
        if self._stated_ok and quality >= GOOD_QUALITY and not measured and tip_sigma > TIP_GOOD_SIGMA_PX:
            # a good GTAW frame whose tip is only placed (the arc's glare hides the electrode):
            # on the rigid torch from the cup's front, as GMAW's contact tip always is — the
            # glare's centre sits 2-3 px RMS from the electrode's end, the cup's front (its grey
            # step, which the glow does not move) about 0.2 px from its own.  Good frames only
            # (the axis is the placement's direction); _stated_ok: not where the procedure leans
            # the torch out of the side plane (a fillet's 45° shortens the distance's image by 29 %)
            placed = self._stated_placement(end, e, body_end, body_sig, vis_len)
            if placed is not None:
                tip_off, tip_sigma, tip_q, tip_src = placed
                tip = (end[0] + tip_off * e[0], end[1] + tip_off * e[1])
                diag.update(tip_source=tip_src, tip_sigma_px=float(tip_sigma), tip_quality=float(tip_q),
                            tip_offset_px=float(tip_off), tip_sigma_across_px=float(across(tip, tip_sigma)))
        obs = Observation(
            t=float(t),
            axis_uv=np.array(e),
            angle_rad=float(angle),
            tip_uv=np.array(tip, float),
            tail_uv=np.array(tail, float),
            tip_W=self._tip_world(tip),
            quality=float(quality),
            reason=reason,
            diagnostics=diag,
        )
        if tracked:
            found_again = st.have and self._lost_long()
            self._learn(diag, angle, end, tip_seen, tail, vis_len, c, pol, rod, strong, sighted=seen)
            if found_again:
                st.ref_width = diag["width_px"]  # lost that long: its width is what it is now
        return obs

    def _fit_clear_half(self, blur, c, ux, uy, e_pos, e_neg, half, thr, dark, fit, lo, hi):
        """The edge fit over the middle 70 % (``fit``), or over one half of it where the other
        half's edges are bent (a torch tracked without a break only).

        Something lying on one end of the torch bends its edges there: a glove's fingers over
        the handle, the arc's halo brightening the body's lower part.  The bend turns the
        whole fit by a few tenths of a degree, often within the straightness tolerance.  Each
        half is fit alone; the straighter is used when its residual is at most half the
        whole's and within the tolerance (the whole is then no line, that half is).  Fewer
        stations (the angle's noise grows about 2.8x), but the torch's own straight edges; a
        blob bent as a whole stays rough in both halves, and flagged.  Tried only when the
        whole's residual is above twice its usual value (learned from the fits used), so a
        clean torch keeps all its stations.  Returns (fit, its range along the axis).
        """
        ref = self.state.ref_fit_rms
        best = (fit, lo, hi)
        if not math.isfinite(fit[3]) or not (ref > 0 and fit[3] > 2.0 * ref):
            return best
        span = e_pos + e_neg
        need = min(self.s.max_edge_rms_px, 0.5 * fit[3])
        for h0, h1 in ((-e_neg + 0.15 * span, -e_neg + 0.55 * span), (e_pos - 0.55 * span, e_pos - 0.15 * span)):
            refit = kernels.midline_fit(blur, c.cx, c.cy, ux, uy, h0, h1, 24, half, thr, dark, 4.0, self._fitbuf, self._steep,
                                        self._outer, self._gap)
            if refit[2] >= 6 and refit[3] <= need and not refit[3] >= best[0][3]:
                best = (refit, h0, h1)
        return best

    def _electrode_r_px(self):
        """The electrode's radius in px at the side plane (from settings, metres), >= 0.5 px."""
        if self.px_per_m:
            return max(0.5, self._el_radius_m * self.px_per_m)
        return max(0.5, 0.12 * 0.5 * (self.state.ref_width or 16.0))

    def _stated_placement(self, end, e, body_end, body_sig, vis_len):
        r"""The tip weld.yaml's ``torch.body_end_to_tip_m`` D beyond the body's end B:
        (offset along e from ``end`` in px, σ px, tip quality 0.5, "stated"), or None without D,
        the body's step or the camera's pose.

        The torch is taken in the side plane y = 0 (as the side-plane tip position is): B and
        a point a little further along the image axis are cast onto the plane, the tip put D
        on along their line and projected back, T = π(B_W + D (B'_W − B_W) / |B'_W − B_W|).
        Its σ along the axis: the body end's, a lean of the torch out of the plane
        (foreshortening, ``stated_lean_frac`` of D's length in px) and the visible length's
        shortfall from its usual value — a torch turned toward or away from the camera (its
        axis still seen) looks shorter, and its body's end, cast onto the side plane, lies off
        it: on the dropouts' 1.6 s turn the placement ran about as far from the tip as the
        length fell short (2.3 / 6 / 12 px short: 4.5 / 7.5 / 12 px off),

            σ² = max(σ_placed, √(σ_b² + (f D_px)²))² + (ℓ_usual − ℓ)²

        with σ_placed = ``glare_tip_sigma_px`` (placed, not measured: never tip-good).
        """
        s = self.s
        d0 = getattr(self.rig, "body_end_to_tip_m", None)
        if not d0 or body_end is None or self.camera.T_WC is None:
            return None
        b_w = self._tip_world(body_end)
        b2_w = self._tip_world((body_end[0] + 10.0 * e[0], body_end[1] + 10.0 * e[1]))
        n = float(np.linalg.norm(b2_w - b_w)) if b_w is not None and b2_w is not None else 0.0
        if not n > 0:
            return None
        uv = self._project(b_w + float(d0) * (b2_w - b_w) / n)
        d_px = (uv[0] - body_end[0]) * e[0] + (uv[1] - body_end[1]) * e[1]
        if not (math.isfinite(d_px) and d_px > 0):
            return None
        off0 = (body_end[0] - end[0]) * e[0] + (body_end[1] - end[1]) * e[1]
        sig_b = body_sig if math.isfinite(body_sig) else s.blur_sigma
        short = max(0.0, self.state.ref_length - vis_len) if self.state.ref_length > 0 else 0.0
        sig = max(s.glare_tip_sigma_px, math.hypot(sig_b, s.stated_lean_frac * d_px))
        return off0 + d_px, math.hypot(sig, short), 0.5, "stated"

    def _contact_tip(self, end, e, body_end, body_sig, vis_len, e_max):
        r"""A hidden tip (GMAW's contact tip) placed from the dark body's end: (offset along e
        from ``end`` in px, σ px, tip quality, source).

        With weld.yaml's ``torch.body_end_to_tip_m`` the stated placement
        (:meth:`_stated_placement`).  Where the body's step was not found the silhouette's end
        is no body end: the nozzle's shaded side may continue it (before the arc lights the
        nozzle) up to the nozzle's front, about the tip, or the insulator and the neck may be
        cut off it (the arc's glow, a cut threshold), so the tip lies anywhere from the
        silhouette's end to the work surface (:meth:`_span_to_work`): at that span's middle,
        σ = span / √12 (with a third of the body's width), tip quality 0.1.  Without the
        statement the same, from the end.  (The fusion leaves tips that uncertain out, and
        CTWD is not output rather than wrong.)
        """
        placed = self._stated_placement(end, e, body_end, body_sig, vis_len)
        if placed is not None:
            return placed
        span = self._span_to_work(end, e, vis_len, e_max)
        width = self.state.ref_width or self.exp_width or 0.0
        sig = max(self.s.glare_tip_sigma_px, math.hypot(span / math.sqrt(12.0), width / 3.0))
        return 0.5 * span, sig, 0.1, "silhouette"

    def _span_to_work(self, end, e, vis_len, e_max):
        """How far (px, along e) the tip can lie beyond the silhouette's end ``end``: to the
        work surface (the plate's image line, s_P), or without that line the torch's unseen
        length plus the longest stick-out ``e_max``."""
        s_pl = self._plate_along(end, e)
        if s_pl is not None:
            return max(0.0, s_pl)
        return max(0.0, (self.exp_length or self.state.ref_length or vis_len) - vis_len) + e_max

    def _feasible_stickout(self, end, e, s_body, e_max):
        """The longest stick-out (px) an electrode unseen beyond the body's end at ``s_body``
        px along e from ``end`` can have: ``e_max``, or less where the work surface (the
        plate's image line, at s_P along the axis) stops it."""
        s_pl = self._plate_along(end, e)
        return e_max if s_pl is None else min(e_max, max(0.0, s_pl - s_body))

    def _plate_along(self, p, e, margin=0.0):
        """Distance (px) along the image axis e from p to ``margin`` px past the work surface
        (the plate's image line), (d_P + margin) / |e_v|, d_P the vertical distance to the line;
        None without the plate's line or for an axis within ~12° of it."""
        dpl = self._plate_distance(*p)
        if dpl is None or not abs(e[1]) > 0.2:
            return None
        return (dpl + margin) / abs(e[1])

    def _point_px(self):
        """Length of the electrode's ground point (settings, metres) in px at the side plane."""
        if self.px_per_m:
            return self._el_point_m * self.px_per_m
        return 0.0

    def _glare_centroid(self, end, e):
        """Centre of the saturated glare beyond the silhouette's end, as (s_C, R_sat): s_C its
        distance (px) along the axis e from ``end``, R_sat = √(n/π) the radius of a disc of its
        n saturated pixels; None when none are saturated.  The window reaches 3 torch widths
        around the axis beyond the end."""
        r = 3.0 * (self.exp_width or self.state.ref_width or 20.0)
        cu, cv = end[0] + 0.5 * r * e[0], end[1] + 0.5 * r * e[1]
        x0, x1 = max(0, int(cu - r)), min(self.W, int(cu + r) + 1)
        y0, y1 = max(0, int(cv - r)), min(self.H, int(cv + r) + 1)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return None
        # every third pixel in both directions (the centroid of the sampled grid is unbiased)
        n, mu, mv = kernels.saturated_centroid(self._img, x0, y0, x1, y1, 250, 3)
        n *= 9
        if n < 36:
            return None
        s_c = (mu - end[0]) * e[0] + (mv - end[1]) * e[1]
        return s_c, math.sqrt(n / math.pi)

    def _plate_dir(self, u):
        """Unit image direction of the plate line (the weld axis X_W) at column u."""
        i = min(max(int(round(u)), 2), self.W - 3)
        dv = float(self.plate_v[i + 2] - self.plate_v[i - 2])
        n = math.hypot(4.0, dv)
        return 4.0 / n, dv / n

    def _glare_near(self, p, lv):
        """Saturated pixels within a window around p (the arc hides the electrode)."""
        r = int(max(8, 0.6 * (self.exp_width or 20)))
        u, v = int(round(p[0])), int(round(p[1]))
        x0, x1 = max(0, u - r), min(self.W, u + r + 1)
        y0, y1 = max(0, v - r), min(self.H, v + 3 * r + 1)
        if x1 <= x0 or y1 <= y0:
            return False
        # green (~ luminance; the glare is white) on every second pixel: the arc's saturated
        # glare is many pixels across
        return kernels.any_at_least(self._img, x0, y0, x1, y1, 250, 1, 2)

    def _tip_is_pos(self, p_pos, p_neg):
        """Is the +axis end the tip?  The tip is the end nearer the work piece (plate line);
        without a camera pose, the end nearer the last tip, else the lower one."""
        st = self.state
        if self.keep is not None:
            return self._plate_distance(*p_pos) < self._plate_distance(*p_neg)
        if st.have:
            d1 = math.hypot(p_pos[0] - st.end[0], p_pos[1] - st.end[1])
            d2 = math.hypot(p_neg[0] - st.end[0], p_neg[1] - st.end[1])
            return d1 <= d2
        return p_pos[1] >= p_neg[1]

    def _quality(self, diag, angle, vis_len, c):
        s, st = self.s, self.state
        q, reason = 1.0, ""

        def worse(val, why):
            nonlocal q, reason
            if val < q:
                q, reason = val, why

        # flash: saturation, or the background level jumps far beyond its usual value
        if diag["saturated_frac"] >= s.flash_saturated_frac:
            worse(0.05, "flash")
        if st.ref_bg > 0 and diag["frame_mean"] > (1.0 + s.flash_level_jump) * st.ref_bg:
            worse(0.1, "flash")
        # smoke: contrast or sharpness lost against their usual values, or against the noise
        if st.ref_contrast > 0 and diag["contrast"] < s.smoke_contrast_frac * st.ref_contrast:
            worse(0.2, "smoke")
        if st.ref_edge > 0 and diag["edge_gradient"] < s.smoke_edge_frac * st.ref_edge:
            worse(0.2, "smoke")
        if diag["contrast"] < 2 * s.noise_k * lv_noise(diag):
            worse(0.25, "smoke")
        # shape against what this torch usually looks like (learned from good frames) and
        # what the calibration allows
        width = diag["width_px"]
        ratio = width / max(vis_len, 1e-6)
        exp_w = self.exp_width or st.ref_width
        if exp_w and not (s.width_range[0] * exp_w < width < s.width_range[1] * exp_w):
            worse(0.3, "occlusion" if width < exp_w else "features_lost")
        if st.ref_width > 0 and st.have and not self._lost_long():
            # while tracked: the usual width (once lost, the calibration's range judges it, and
            # the first good frame sets the usual width anew, see _measure)
            rw = width / st.ref_width
            if rw < 1.0 / (1.0 + s.ref_width_tol) or rw > 1.0 + s.ref_width_tol:
                worse(0.3, "occlusion" if rw < 1.0 else "features_lost")
        sw, ed, mo = diag["sweep_angle_rad"], diag["edges_angle_rad"], diag["moments_angle_rad"]
        dis = abs(_wrap(sw - ed)) if math.isfinite(sw) and math.isfinite(ed) else math.pi
        diag["axis_disagreement_rad"] = float(dis)
        # V9 shows as disagreement: the sweep line and the edge fit agree (bent: they do not),
        # and the edges are straight lines (rough: they are not — a glove, glare).  The arc's
        # glare eats the silhouette's end unevenly, which turns the whole-blob estimators
        # (sweep line, moments) by a few degrees while the edge fit over the blob's middle is
        # untouched: under glare at the tip the sweep line is held to the moments' looser bound
        # — and so is it on an outline completed across a highlight (_complete), whose ends are the
        # band's, not the torch's
        tol = s.max_disagreement_deg * (3.0 if diag["glare_at_tip"] or diag["completed"] else 1.0)
        bent = dis > math.radians(tol)
        rough = not (math.isfinite(ed) and diag["edge_fit_rms_px"] <= s.max_edge_rms_px)
        straight = not bent and not rough
        # the torch's own outline: two straight edges, its usual width (while tracked: what it has
        # looked like — weld.yaml's radius may be another part's, a GMAW neck is 0.7 of the
        # handle — else the expected)
        own_w = st.ref_width if (st.have and st.ref_width > 0 and not self._lost_long()) else exp_w
        outline = bool(straight and own_w and abs(math.log(max(width, 1e-6) / own_w)) < math.log1p(s.cut_width_tol))
        # short: seen end-on (the axis is lost, V9) — or cut by a glove or a hand that has slid
        # down the handle, its outline still showing the axis over at least
        # min_cut_elongation widths (measured, but with less weight).  Only while the torch
        # was found in the last frame: a short straight piece found after a loss (the handle
        # between the glove and the IMU box, the hose) has the torch's width and direction,
        # not its place
        # Found anew, such a piece is taken only as an outline completed across a highlight
        # (_complete: a glove low on a torch seen split) that reaches the work: its plate-side
        # end within cut_reach_frac of the torch's length of the plate line
        reach = s.cut_reach_frac * (self.exp_length or math.inf)
        cut = outline and ratio <= 1.0 / s.min_cut_elongation and (
            (st.have and st.misses == 0) or (diag["completed"] and 0.0 <= diag["end_plate_px"] <= reach))
        diag["cut_piece"] = False  # taken (at most cut_quality) as the torch cut by a glove or a hand
        diag["merged"] = False  # longer than usual, not by the torch's own outline: merged with something
        if ratio > 1.0 / s.min_elongation:
            worse(s.cut_quality if cut else 0.1, "occlusion" if cut else "features_lost")
            diag["cut_piece"] = cut
        if st.ref_length > 0:
            frac = vis_len / st.ref_length
            if frac < s.short_frac:
                diag["cut_piece"] = diag["cut_piece"] or cut
                # foreshortened (end on, wide for its length) or cut (occluded)
                why = "features_lost" if ratio > 1.3 * st.ref_width / st.ref_length else "occlusion"
                worse(s.cut_quality if cut else 0.15, why)
            if frac > 1.0 / s.short_frac:
                worse(0.3, "occlusion")  # merged with something (a hand, the rod)
                own = outline and vis_len <= (self.exp_length or math.inf)  # the torch's own outline
                diag["merged"] = not own
                if own and st.misses == 0:
                    # ... or more of the torch seen (the glove moved back up the handle): its own
                    # outline, tracked without a break and no longer than the torch, teaches the
                    # usual length — slowly, so a passing merge stays flagged while a lasting
                    # change is learned (never while the torch is lost: a turn toward the camera
                    # shows a straight outline off the axis)
                    st.ref_length += s.reference_rate * (vis_len - st.ref_length)
        # the axis estimators must agree: sweep line and edge fit closely, the moments (biased
        # by cut ends) loosely
        if bent:
            worse(0.3, "features_lost")
        if not math.isfinite(mo) or abs(_wrap(mo - angle)) > math.radians(3 * s.max_disagreement_deg):
            worse(0.3, "features_lost")
        if rough:
            worse(0.35, "features_lost")
        if st.have and st.misses == 0 and st.last_good:
            # per frame: after a frame that was not good the torch may have turned further (the
            # continuity prior's reach judges it then, "ambiguous" below) — measured from the
            # last good frame's angle, a torch found again turned was flagged frame after frame
            jump = abs(_wrap(angle - st.angle))
            if jump > math.radians(s.max_jump_deg):
                worse(0.3, "features_lost")
        # the torch reaches the work: its dark body ends no farther from the plate line than
        # its front is from the tip (weld.yaml's body_end_to_tip_m), the longest stick-out and
        # one body width the arc's glare may eat — or, without that distance, than
        # max_end_frac of its length.  What ends farther is the handle above a glove that hides
        # the rest (the torch turned toward the camera), or not the torch
        if math.isfinite(diag["end_plate_px"]) and diag["end_plate_px"] > self._end_reach:
            worse(0.3, "occlusion")
        if not st.have and c.score < 0.3:
            worse(0.4, "ambiguous")
        elif st.have and not st.last_good and c.place < s.reacquire_place_min:
            # found after a frame that was not good, away from where the torch was (beyond the
            # continuity prior's reach in place or direction): not taken for the torch — the
            # straight handle above the glove, found while the torch was turned toward the
            # camera and learned as the torch, moved the prior onto it and held the search
            # there.  The reach widens while the torch stays lost (_candidates), so the torch
            # itself is taken again wherever it went
            worse(0.4, "ambiguous")
        elif st.have and self._lost_long() and c.score < s.anchor_score:
            # found again after a loss, but scoring too weakly to anchor the region of interest
            # (shape, place or direction unlike the torch it was): a weak candidate needs
            # stronger evidence — the straightness tolerances tightened (hysteresis: a tighter
            # gate to acquire than to keep); a torch turned toward the camera shows an outline
            # nearly straight yet off the axis
            k = s.reacquire_tol_frac
            if dis > k * math.radians(s.max_disagreement_deg) or not diag["edge_fit_rms_px"] <= k * s.max_edge_rms_px:
                worse(0.4, "ambiguous")
        q = min(q, 0.5 + 0.5 * min(1.0, c.score / 0.3)) if q >= 0.5 else q
        return q, reason if q < 0.5 else ""

    def _learn(self, diag, angle, end, tip, tail, vis_len, c, pol, rod, seen=False, sighted=None):
        """Learn the torch's usual look from a good frame.  ``seen``: the electrode's end was
        seen strictly (it joins the rigid-body track); ``sighted`` (default ``seen``): seen at
        all, weak sightings included (they set the learned tip distance)."""
        st, a = self.state, self.s.reference_rate
        sighted = seen if sighted is None else sighted
        first = not st.have

        def ema(old, new):
            return new if (first or old <= 0) else (1 - a) * old + a * new

        # an outline completed across a highlight (_complete) starts what is not known yet but
        # moves no usual value its own measures differently (its length ends where the band's
        # stations did, its contrast is the body's darkest against the surround, its axis may lie
        # on the highlight) — nor, while tracked, the cut tried first, which showed only a part
        comp = bool(diag.get("completed"))

        def ema_whole(old, new):
            return ema(old, new) if (not comp or first or old <= 0) else old

        st.ref_n = 1 if (first or st.ref_edge <= 0) else st.ref_n + 1
        st.ref_contrast = ema_whole(st.ref_contrast, diag["contrast"])
        st.ref_edge = ema(st.ref_edge, diag["edge_gradient"])
        st.ref_length = ema_whole(st.ref_length, vis_len)
        st.ref_width = ema(st.ref_width, diag["width_px"])
        st.ref_bg = ema(st.ref_bg, diag["frame_mean"])
        if math.isfinite(diag["axis_level"]):
            st.ref_object = ema_whole(st.ref_object, diag["axis_level"])
        if comp:
            # its end is the last station's, not the body's: it teaches no distance to the tip
            # (a wrong one learned first would turn every electrode seen later away as too far)
            rod, seen, sighted = -1.0, False, False
        if rod > 0:
            # the learned distance to the tip: to the electrode's end once one was seen (the
            # first sighting replaces what the body's end taught; a body-only end later is not
            # mixed in), to the body's end until then
            if sighted and not st.tip_elec:
                st.tip_offset = rod
            elif sighted or not st.tip_elec:
                st.tip_offset = rod if st.tip_offset <= 0 else (1 - 4 * a) * st.tip_offset + 4 * a * rod
            st.tip_n += 1
            st.tip_elec = st.tip_elec or sighted
        if seen:
            # the electrode end's track: D̂ (EMA, rate 4a) and its innovation variance σ_D²
            tv = getattr(self, "_tex_var", 0.0)
            st.elec_tex_var = tv if st.elec_n == 0 else (1 - 4 * a) * st.elec_tex_var + 4 * a * tv
            if st.elec_n == 0:
                st.elec_offset, st.elec_var = rod, 0.0
            else:
                dv = rod - st.elec_offset
                st.elec_offset += 4 * a * dv
                st.elec_var = dv * dv if st.elec_n == 1 else (1 - 4 * a) * st.elec_var + 4 * a * dv * dv
            st.elec_n += 1
        st.have = True
        st.tip, st.tail, st.end = tuple(tip), tuple(tail), tuple(end)
        st.anchor = (st.tip, st.tail)
        st.centroid = diag["centroid_uv"]
        st.angle = angle
        st.polarity = pol
        if not comp:
            st.thr = float(diag.get("cut_threshold", diag["threshold"]))
            st.whole_seen = True
            st.whole_thr = st.thr
        elif first or st.thr <= 0 or not st.last_good:
            # found anew as a completed outline: the cut that showed its part is the one to try
            # first where the torch is only ever seen split; where it has been seen whole, that
            # cut shows the torch with what merges with it (a glove), and the last whole cut is
            # stale: the next frame searches the histogram's cuts
            st.thr = 0.0 if st.whole_seen else float(diag.get("cut_threshold", diag["threshold"]))
        st.ref_score = ema(st.ref_score, diag["score"])
        if math.isfinite(diag["edge_fit_rms_px"]):
            st.ref_fit_rms = ema(st.ref_fit_rms, diag["edge_fit_rms_px"])
        if self.exp_width is None:
            self._set_open_kernel(st.ref_width)

    def _ray(self, uv):
        """The undistorted ray d = R_WC [x, y, 1] through the distorted pixel uv in W, as three
        floats (no per-call arrays), or None without the camera's pose."""
        cam = self.camera
        if cam.T_WC is None:
            return None
        self._cache_pose()
        if self._lens is not None:  # compiled, converged: OpenCV's five-coefficient model
            fx, fy, ccx, ccy = self._lens[:4]
            uu, vv = kernels.undistort_px(float(uv[0]), float(uv[1]), *self._lens)
            x, y = (uu - ccx) / fx, (vv - ccy) / fy
        else:
            self._uv1[0, 0, 0], self._uv1[0, 0, 1] = uv
            x, y = (float(v) for v in cv2.undistortPoints(self._uv1, cam.K, cam.dist)[0, 0])
        r0, r1, r2 = self._R_WC
        return r0[0] * x + r0[1] * y + r0[2], r1[0] * x + r1[1] * y + r1[2], r2[0] * x + r2[1] * y + r2[2]

    def _cache_pose(self):
        """The camera's rotation R_WC and centre in W as floats (once), with _ray's pixel buffer."""
        if self._uv1 is None:
            self._uv1 = np.zeros((1, 1, 2))
            self._R_WC = tuple(tuple(float(v) for v in row) for row in self.camera.T_WC[:3, :3])
            self._c_W = tuple(float(v) for v in self.camera.T_WC[:3, 3])

    def _axis_plane(self, cu, cv, e, half):
        """Unit normal in W of the plane through the camera centre and the axis: the cross
        product of the undistorted rays (:meth:`_ray`) through the fitted line's points
        c ± half·e (None without the camera's pose)."""
        a = self._ray((cu - half * e[0], cv - half * e[1]))
        if a is None or not half > 0.0:
            return None
        b = self._ray((cu + half * e[0], cv + half * e[1]))
        n0, n1, n2 = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
        nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        return np.array([n0 / nn, n1 / nn, n2 / nn]) if nn > 0.0 else None

    def _ray_world(self, uv):
        """Unit direction in W of the undistorted ray through pixel uv (None without the pose)."""
        r = self._ray(uv)
        if r is None:
            return None
        n = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        return np.array([r[0] / n, r[1] / n, r[2] / n])

    def _project(self, p):
        """The distorted pixel (u, v) of the point p in W (three floats out, no per-call arrays;
        :meth:`CameraModel.project` for a lens model beyond OpenCV's five coefficients):

            [X, Y, Z] = R_CW (p − c),  x = X / Z,  y = Y / Z,  r² = x² + y²
            x_d = x (1 + k₁ r² + k₂ r⁴ + k₃ r⁶) + 2 p₁ x y + p₂ (r² + 2 x²)
            y_d = y (1 + k₁ r² + k₂ r⁴ + k₃ r⁶) + p₁ (r² + 2 y²) + 2 p₂ x y
            u = f_x x_d + c_x,  v = f_y y_d + c_y
        """
        if self._lens is None:
            return tuple(float(v) for v in self.camera.project(np.asarray(p, float)[None])[0])
        self._cache_pose()
        fx, fy, ccx, ccy, k1, k2, p1, p2, k3 = self._lens
        d0, d1, d2 = p[0] - self._c_W[0], p[1] - self._c_W[1], p[2] - self._c_W[2]
        r0, r1, r2 = self._R_WC  # R_CW = R_WCᵀ: its rows are R_WC's columns
        X = r0[0] * d0 + r1[0] * d1 + r2[0] * d2
        Y = r0[1] * d0 + r1[1] * d1 + r2[1] * d2
        Z = r0[2] * d0 + r1[2] * d1 + r2[2] * d2
        x, y = X / Z, Y / Z
        rr = x * x + y * y
        rad = 1.0 + rr * (k1 + rr * (k2 + rr * k3))
        xd = x * rad + 2.0 * p1 * x * y + p2 * (rr + 2.0 * x * x)
        yd = y * rad + p1 * (rr + 2.0 * y * y) + 2.0 * p2 * x * y
        return fx * xd + ccx, fy * yd + ccy

    def _tip_world(self, tip):
        """The tip on the side plane y = 0 of W: the undistorted ray d from the camera centre c
        meets y = 0 at λ = −c_y / d_y (:func:`~.plane.hit_y0`, on the ray without its per-call arrays)."""
        d = self._ray(tip)
        return None if d is None else hit_y0(self._c_W, d)


def torch_size_px(camera: CameraModel, rig=None) -> tuple[float | None, float | None, float | None]:
    """What the calibration expects of the torch: (px per m, its length, its width in px)
    on the side plane y = 0 where the principal ray meets it (weld.yaml torch.length_m and
    2 torch.radius_m; 0.20 and 0.010 m when not given); Nones without the camera's pose."""
    if camera.T_WC is None:
        return None, None, None
    p = ray_plane_y0(camera, [camera.cx, camera.cy])
    if p is None:
        return None, None, None
    px_per_m = 0.5 * (camera.fx + camera.fy) / float(pose.apply(camera.T_CW, p)[2])
    L = float(getattr(rig, "torch_length_m", 0.20) or 0.20)
    r = float(getattr(rig, "torch_radius_m", 0.010) or 0.010)
    return px_per_m, L * px_per_m, 2 * r * px_per_m


def _in_side_plane(rig, lean_frac: float) -> bool:
    """Whether weld.yaml's procedure holds the torch within the side plane: its work angle's
    target w leans the torch out of it by 90° − w, which shortens a length along the torch
    in the side view by 1 − sin w; at most ``lean_frac``.  True without a procedure or a
    work angle in it (the side plane is what the tracker's tip positions assume anyway)."""
    name = getattr(rig, "procedure", None)
    if not name:
        return True
    try:
        band = load_procedure(name).band("work_angle")
    except (ConfigError, OSError):
        return True
    return band is None or 1.0 - math.sin(math.radians(band.target)) <= lean_frac


def lv_noise(diag):
    n = diag.get("sensor_noise", float("nan"))
    return n if math.isfinite(n) else 0.5 * diag["noise_sigma"]


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _axis_diff(a, b):
    """Difference of two undirected axis angles, in (-π/2, π/2]."""
    d = (a - b) % math.pi
    return d - math.pi if d > math.pi / 2 else d


def _directed(th, e):
    """Undirected axis angle th turned to point along direction e."""
    if not math.isfinite(th):
        return float("nan")
    if math.cos(th) * e[0] + math.sin(th) * e[1] < 0:
        th += math.pi
    return _wrap(th)
