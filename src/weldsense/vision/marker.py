"""Marker mode: an ArUco marker clipped to the torch gives its full 6-DoF pose.

Detection: ``cv2.aruco.ArucoDetector`` with sub-pixel corner refinement, first in a
window around the last marker, then on the whole frame.  Pose: ``cv2.solvePnPGeneric``
with ``SOLVEPNP_IPPE_SQUARE``, which returns both solutions of the planar
ambiguity; when the second's reprojection error is within ``ambiguity_ratio`` of the
first's the frame is flagged "ambiguous", and it carries the second solution for a consumer
that can tell the two apart (``pose_WT_alt``, ``pose_cov_alt`` and ``quality_resolved``, the
quality it has apart from the ambiguity, in the diagnostics: the fusion, by its predicted
attitude, :func:`weldsense.fusion.kernels.marker_branch`).

    T_WT = T_WC · T_CM · T_TM⁻¹

Covariance: with J = ∂(projected corners)/∂[r; t] (from ``cv2.projectPoints``) and
corner noise σ (px), Σ_CM = σ² (JᵀJ)⁻¹ over the rotation vector r and translation t of
T_CM.  A small change δr of r turns the marker by δθ_C = J_l(r) δr (J_l the left
Jacobian of SO(3)); the torch's rotation in W turns by δθ_W = R_WC δθ_C and its tip
p_W = R_WC (R_CM p_MT + t_CM) + t_WC moves by δp_W = R_WC (δt − [R_CM p_MT]× δθ_C).
So Σ_W = A Σ_CM Aᵀ with A = [[R_WC J_l, 0], [−R_WC [R_CM p_MT]× J_l, R_WC]].
An edge whose margin the arc's light clips adds its unknown offset to Σ_CM
(:func:`refine_quad`, :meth:`MarkerTracker._solution`); the corners' noise alone is in the
diagnostics (``pose_cov_noise``; ``marker_origin_cov_W`` is the origin's share of it).

Marker frame M (OpenCV's): origin at the marker's centre, x right, y up (as printed),
z out of the marker towards the viewer; corners in ArUco's order: top-left, top-right,
bottom-right, bottom-left = (−s/2, s/2), (s/2, s/2), (s/2, −s/2), (−s/2, −s/2).
In marker mode ``tip_W`` is the tip's 3-D position from the pose (not a plane point).
The diagnostics also carry the marker's origin in W (``marker_origin_W``, the translation
of T_WC T_CM, covariance R_WC Σ_tt R_WCᵀ in ``marker_origin_cov_W``) and in T
(``marker_origin_T``, from T_TM): the origin is not moved by the pose's rotation error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ConfigError
from ..geometry import pose
from ..geometry.camera import CameraModel
from .observation import Observation
from .settings import TrackerSettings


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def left_jacobian(r) -> np.ndarray:
    """J_l(φ) = I + (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×², θ = |φ|."""
    r = np.asarray(r, float).ravel()
    th = float(np.linalg.norm(r))
    S = _skew(r)
    if th < 1e-8:
        return np.eye(3) + 0.5 * S
    return np.eye(3) + (1 - math.cos(th)) / th**2 * S + (th - math.sin(th)) / th**3 * (S @ S)


def refine_quad(gray, corners, reach=3.0, n=12, max_move=1.5, clip_level=250.0):
    r"""The marker's corners as the intersections of lines fit to its four outer edges.

    The detector's corner refinement (``cornerSubPix`` in a window that also holds the
    marker's inner cells) pulls the corners of a small marker inward by a few tenths of a
    pixel — the marker looks smaller, hence farther, by as much (0.3 px on a 44 px marker:
    3 mm of depth at 0.4 m).  An edge has no such neighbour: along each edge, between 20 %
    and 80 % of its length, the grey profile across it (``reach`` px to either side,
    bilinear) is cut at the half level between its dark inside and bright outside (the
    marker's black border against its white margin: the darkest sample of the inner half,
    the brightest of the outer), the n crossings fit a line
    (``cv2.fitLine``), and corner k is where edges k − 1 and k meet.  A corner that would
    move more than ``max_move`` px, or a profile without a crossing, keeps the detector's
    corners.

    A margin at the sensor's top (its brightest sample at or above ``clip_level``: the arc's
    light) clips the step, so its half level is too low and the crossing lies inward of the
    edge.  For a blurred step from L to H clipped at C the true edge is where the profile
    would reach (L + H)/2: between the measured crossing ((L + C)/2, H = C) and the point
    where the profile reaches C (H = 2C − L), d px further out.  H is unknown, so the edge's
    offset b is taken uniform on [0, d] and the line is not moved: it carries the mean square
    offset E[b²] = d²/3 (px², the median d over the edge's clipped stations; 0 where fewer
    than half are clipped).  The offset shifts the whole line, so both of its corners move
    together: ``edge_shift[k]`` (8,) is how the four corners move, [u₀, v₀, u₁, ...], for
    edge k (corner k to k + 1) moved 1 px outward.

    Returns (corners, their std in px from the edges' scatter — or None where the detector's
    corners are kept —, clip: (4,) per edge, the mean square offset d²/3 in px², and
    edge_shift (4, 8)).
    """
    c = np.asarray(corners, np.float64).reshape(4, 2)
    # only the marker's neighbourhood, as float (bilinear profiles keep sub-level precision)
    m = reach + max_move + 2.0
    ox = max(0, int(c[:, 0].min() - m))
    oy = max(0, int(c[:, 1].min() - m))
    x1 = min(gray.shape[1], int(c[:, 0].max() + m) + 1)
    y1 = min(gray.shape[0], int(c[:, 1].max() + m) + 1)
    none = (corners, None, np.zeros(4), np.zeros((4, 8)))
    if x1 - ox < 4 or y1 - oy < 4:
        return none
    g = gray[oy:y1, ox:x1].astype(np.float32)
    c = c - [ox, oy]
    centre = c.mean(axis=0)
    offs = np.arange(-reach, reach + 1e-9, 0.25)
    st = np.linspace(0.2, 0.8, n)
    lines, res_all, clip = [], [], np.zeros(4)
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        d = b - a
        t = d / np.linalg.norm(d)
        nrm = np.array([-t[1], t[0]])
        if np.dot(nrm, 0.5 * (a + b) - centre) < 0:
            nrm = -nrm  # outward
        base = a[None, :] + st[:, None] * d[None, :]
        pts = base[:, None, :] + offs[None, :, None] * nrm[None, None, :]
        prof = cv2.remap(g, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
        # the border's darkest and the margin's brightest on either side of the edge (an end's
        # mean took in the bits' white cells past a small marker's border: its corners drawn
        # in by 0.1 px, 26 px at 0.7 m)
        h = prof.shape[1] // 2
        inside, outside = prof[:, :h].min(axis=1), prof[:, h:].max(axis=1)
        level = 0.5 * (inside + outside)
        if not np.all(outside - inside > 10.0):
            return none  # not a dark border on a bright margin here
        above = prof >= level[:, None]
        j = np.argmax(above, axis=1)  # first sample at or above the half level
        if np.any(j == 0):
            return none
        rows = np.arange(n)
        y0, y1 = prof[rows, j - 1], prof[rows, j]
        e = offs[j - 1] + (level - y0) / np.maximum(y1 - y0, 1e-6) * 0.25
        clipped = outside >= clip_level
        if 2 * np.count_nonzero(clipped) >= n:
            # d: from the crossing to the first sample past it at the clip level
            top = np.where(np.arange(prof.shape[1])[None, :] >= j[:, None], prof, -1.0) >= clip_level
            d = offs[np.argmax(top, axis=1)] - e
            clip[k] = float(np.median(d[clipped])) ** 2 / 3.0
        edge = base + e[:, None] * nrm[None, :]
        vx, vy, x0, y0_ = cv2.fitLine(edge.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        lines.append((np.array([x0, y0_], np.float64), np.array([vx, vy], np.float64)))
        res_all.append((edge - [x0, y0_]) @ np.array([-vy, vx]))
    out = _meet(lines)
    if out is None or not np.all(np.isfinite(out)) or np.max(np.linalg.norm(out - c, axis=1)) > max_move:
        return none
    shift = np.zeros((4, 8))
    for k in np.flatnonzero(clip):
        p, d = lines[k]
        moved = list(lines)
        nk = np.array([-d[1], d[0]])
        nk = nk if np.dot(nk, p - centre) > 0 else -nk  # outward
        moved[k] = (p + nk, d)
        shift[k] = (_meet(moved) - out).ravel()
    # a corner's std: the edge points' scatter about their lines, σ_e, carried to the line's
    # end (stations over [0.2, 0.8] of the edge, mean 0.5, extrapolated to 0 or 1: the
    # prediction error σ_e √((1 + 12 · 0.5² / 0.6²) / n)), in each of its two edges' normals
    res = np.concatenate(res_all)
    sig = float(np.sqrt(np.mean(res**2)) * math.sqrt((1.0 + 12.0 * 0.25 / 0.36) / n))
    return (out + [ox, oy]).astype(np.float32), sig, clip, shift


def _meet(lines):
    """Corner k where lines k − 1 and k (point, direction) meet; None if two are parallel."""
    out = np.empty((4, 2))
    for k in range(4):
        (p1, d1), (p2, d2) = lines[k - 1], lines[k]
        # p1 + u d1 = p2 + w d2:  [d1, −d2] (u, w)ᵀ = p2 − p1, by Cramer's rule
        det = float(d2[0] * d1[1] - d1[0] * d2[1])
        if abs(det) < 1e-6:
            return None
        rx, ry = float(p2[0] - p1[0]), float(p2[1] - p1[1])
        u = (d2[0] * ry - rx * d2[1]) / det
        out[k] = p1 + u * d1
    return out


def _copy(a):
    return None if a is None else np.array(a, copy=True)


def _turn(Ra, Rb) -> float:
    """The angle (rad) of the rotation between two rotation matrices."""
    return float(np.arccos(np.clip(0.5 * (np.trace(Ra.T @ Rb) - 1.0), -1.0, 1.0)))


def marker_object_points(size_m: float) -> np.ndarray:
    h = 0.5 * size_m
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)


@dataclass
class MarkerState:
    """What a marker tracker carries from frame to frame (get_state / set_state)."""

    corners: np.ndarray | None = None  # (4, 2) px, the last frame's detected corners (its search window)
    R_CM: np.ndarray | None = None  # (3, 3) the last good frame's marker rotation in C
    since: int = 0  # frames since it


class MarkerTracker:
    """ArUco + IPPE pose of the torch; see the module docstring."""

    def __init__(self, camera: CameraModel, rig=None, settings: TrackerSettings | None = None):
        self.camera = camera
        self.s = settings or TrackerSettings()
        spec = getattr(rig, "marker", None)
        if spec is None:
            raise ConfigError("weld.yaml vision.marker: marker mode needs dictionary, id, size_m and T_TM")
        name = str(spec.dictionary)
        if not hasattr(cv2.aruco, name):
            raise ConfigError(f"weld.yaml vision.marker.dictionary: unknown ArUco dictionary {name!r}")
        self.marker_id = int(spec.id)
        self.size_m = float(spec.size_m)
        self.T_TM = np.asarray(spec.T_TM, float).reshape(4, 4)
        self.T_MT = pose.inverse(self.T_TM)
        self.length_m = float(getattr(rig, "torch_length_m", 0.20) or 0.20)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        self.detector = cv2.aruco.ArucoDetector(dictionary, params)
        # cells across the marker: its bits and the black border's on either side
        self._cells = int(dictionary.markerSize) + 2 * int(params.markerBorderBits)
        self.obj = marker_object_points(self.size_m)
        self._gray = np.zeros((camera.height, camera.width), np.uint8)
        self._last = None  # last corners (4, 2)
        self._last_R = None  # R_CM of the last good frame, and the frames since it
        self._since = 0

    def reset(self):
        self._last = None
        self._last_R = None

    def get_state(self) -> MarkerState:
        return MarkerState(_copy(self._last), _copy(self._last_R), int(self._since))

    def set_state(self, state: MarkerState):
        self._last = None if state.corners is None else np.array(state.corners, np.float32)
        self._last_R = None if state.R_CM is None else np.array(state.R_CM, float)
        self._since = int(state.since)

    def _detect(self, gray):
        if self.s.marker_roi and self._last is not None:
            c = self._last
            span = float(np.max(np.ptp(c, axis=0)))
            m = span + 16
            x0 = int(max(0, c[:, 0].min() - m))
            y0 = int(max(0, c[:, 1].min() - m))
            x1 = int(min(gray.shape[1], c[:, 0].max() + m))
            y1 = int(min(gray.shape[0], c[:, 1].max() + m))
            if x1 - x0 > 16 and y1 - y0 > 16:
                found = self._detect_in(gray[y0:y1, x0:x1])
                if found is not None:
                    return found + np.array([x0, y0], np.float32)
        return self._detect_in(gray)

    def _detect_in(self, gray):
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None:
            return None
        for c, i in zip(corners, ids.ravel(), strict=True):
            if int(i) == self.marker_id:
                return c.reshape(4, 2).astype(np.float32)
        return None

    def _solution(self, rvec, tvec, sig, clip, shift):
        """T_CM of one PnP solution and the covariance of its [r; t] from the reprojection
        Jacobian J (NaN where JᵀJ is singular): the corners' own noise and, for each edge k
        whose margin is clipped (:func:`refine_quad`), its unknown offset, mean square b_k²,
        which moves the corners by s_k (px per px) together — a least-squares pose moves by
        Δ_k = (JᵀJ)⁻¹ Jᵀ s_k per px of it:

            Σ_CM = σ² (JᵀJ)⁻¹ + Σ_k b_k² Δ_k Δ_kᵀ

        Returns (T_CM, Σ_CM, the corners' noise alone σ² (JᵀJ)⁻¹ — the same array where no
        edge is clipped).
        """
        cam = self.camera
        T_CM = pose.make(cv2.Rodrigues(rvec)[0], tvec)
        _, jac = cv2.projectPoints(self.obj, rvec, tvec, cam.K, cam.dist)
        J = jac[:, :6]
        try:
            JtJ_inv = np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError:
            nan = np.full((6, 6), np.nan)
            return T_CM, nan, nan
        noise = sig**2 * JtJ_inv
        cov_cm = noise
        if np.any(clip > 0):
            D = JtJ_inv @ J.T @ shift[clip > 0].T  # (6, edges clipped)
            cov_cm = noise + (D * clip[clip > 0]) @ D.T
        return T_CM, cov_cm, noise

    def _cov_W(self, rvec, T_CM, cov_cm):
        """Σ_W = A Σ_CM Aᵀ (module docstring): the torch's rotation and tip in W."""
        R_WC = self.camera.T_WC[:3, :3]
        Jl = left_jacobian(rvec)
        p_MT_C = T_CM[:3, :3] @ self.T_MT[:3, 3]
        A = np.zeros((6, 6))
        A[:3, :3] = R_WC @ Jl
        A[3:, :3] = -R_WC @ _skew(p_MT_C) @ Jl
        A[3:, 3:] = R_WC
        return A @ cov_cm @ A.T

    def update(self, image, t) -> Observation | None:
        img = np.asarray(image)
        if img.ndim == 3:
            cv2.cvtColor(img, cv2.COLOR_BGR2GRAY, dst=self._gray)
            gray = self._gray
        else:
            gray = img if img.dtype == np.uint8 else np.clip(np.nan_to_num(img.astype(float)), 0, 255).astype(np.uint8)
        self._since += 1  # frames since the last good one, this one included (found or not)
        corners = self._detect(gray)
        if corners is None:
            self._last = None
            return None
        self._last = corners
        # a small marker's detector corners are off by more than 1.5 px: the refined ones may
        # move up to half a cell; where 3 px profiles find no edge (the bits' white cells past
        # a thin border), profiles reaching half the border's width
        cell = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1))) / self._cells
        move = max(1.5, 0.5 * cell)
        corners0 = corners
        corners, sig_fit, clip, shift = refine_quad(gray, corners0, max_move=move)
        if sig_fit is None and 0.5 * cell < 3.0:
            corners, sig_fit, clip, shift = refine_quad(gray, corners0, reach=0.5 * cell, max_move=move)
        cam = self.camera
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            self.obj, corners.astype(np.float64), cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        if n < 1:
            return None
        errs = np.asarray(errs, float).ravel()
        order = np.argsort(errs)
        rvec, tvec = rvecs[order[0]].ravel(), tvecs[order[0]].ravel()
        e1 = float(errs[order[0]])
        e2 = float(errs[order[1]]) if n > 1 else float("inf")
        # corner noise: the refined corners' own (at least a hundredth of a pixel), else the setting
        sig = max(sig_fit, 0.01) if sig_fit is not None else self.s.pixel_sigma
        T_CM, cov_cm, cov_noise = self._solution(rvec, tvec, sig, clip, shift)
        T_CT = T_CM @ self.T_MT
        # tip and tail in the image
        tip_C = T_CT[:3, 3]
        tail_C = pose.apply(T_CT, np.array([0.0, 0.0, -self.length_m]))
        uv = cam.project_camera(np.vstack([tip_C, tail_C]))
        tip_uv, tail_uv = uv[0], uv[1]
        ax = tip_uv - tail_uv
        nrm = float(np.hypot(*ax))
        axis = ax / nrm if nrm > 0 else np.array([1.0, 0.0])
        angle = math.atan2(axis[1], axis[0])
        # quality: ambiguity, reprojection error against the pixel noise, saturation, size
        quality, reason = 1.0, ""
        ratio = e2 / max(e1, 1e-9)
        ambiguous = ratio < self.s.ambiguity_ratio and e2 < 3 * max(sig, 0.5)
        if not ambiguous and n > 1 and self._last_R is not None and self._since <= 3:  # within 3 frames
            # ... or the better-fitting solution turned farther from the last good frame's than
            # the torch turns in a frame (max_jump_deg) while the other did not: a small marker's
            # noise made the wrong one fit twice better (1-3 frames a pass at 0.7-0.9 m, 10-35°
            # off, marked good)
            R2 = cv2.Rodrigues(rvecs[order[1]])[0]
            jump = math.radians(self.s.max_jump_deg)
            ambiguous = _turn(T_CM[:3, :3], self._last_R) > jump and _turn(R2, self._last_R) <= jump
        if e1 > 4 * max(sig, 0.5):
            quality, reason = 0.3, "features_lost"
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
        if side < 12:
            quality, reason = min(quality, 0.4), reason or "features_lost"
        sat = float(np.count_nonzero(gray[:: 4, :: 4] >= 250)) / gray[::4, ::4].size
        if sat >= self.s.flash_saturated_frac:
            quality, reason = min(quality, 0.05), "flash"
        # the quality apart from the ambiguity: what the frame is worth to whoever can tell the
        # two solutions apart (the fusion, by its predicted attitude)
        resolved_quality = quality
        if ambiguous:
            quality, reason = min(quality, 0.3), reason if reason == "flash" else "ambiguous"
        if quality >= 0.5 and not ambiguous:
            self._last_R, self._since = T_CM[:3, :3].copy(), 0
        # the corners' own evidence between the two solutions: Δχ² = 8 (e₂² − e₁²) / σ² (e the
        # RMS over the 8 coordinates, σ per coordinate), a log-likelihood ratio of Δχ²/2.  Under
        # ambiguity_chi2 the frame alone does not tell the pose from its mirror image about the
        # line of sight, however much better one fits: a small marker's corners carry a bias of a
        # few hundredths of a pixel for seconds, which makes the mirror image fit 3-4x better
        # (at 0.7 m two thirds of the frames; none at 0.3-0.5 m).  Whoever holds a prediction
        # (the fusion's attitude) may take the pose; a camera-only output may not.  σ² is at
        # least what the better solution's own misfit shows, 8 e₁² / 2 (2 degrees of freedom:
        # 8 coordinates, 6 pose parameters): corners that fit no pose to their σ are not
        # evidence to it.
        sig_gap = max(sig, 2.0 * e1)
        gap = 8.0 * (e2 * e2 - e1 * e1) / (sig_gap * sig_gap) if n > 1 else float("inf")
        diag = dict(
            marker_corners=corners.copy(),
            corner_sigma_px=float(sig_gap),
            solution_chi2_gap=gap,
            pose_decided_by_corners=bool(gap >= self.s.ambiguity_chi2),
            reprojection_error_px=e1,
            second_solution_error_px=e2,
            ambiguity_ratio=ratio,
            marker_side_px=side,
            saturated_frac=sat,
            T_CT=T_CT,
            cov_CM=cov_cm,
            edges_clipped=int(np.count_nonzero(clip)),
        )
        if cam.T_WC is not None:
            T_WT = cam.T_WC @ T_CT
            cov = self._cov_W(rvec, T_CM, cov_cm)
            # the corners' noise alone (a clipped edge's offset is constant over frames: it
            # does not hide when the torch turned, which the time-offset search asks)
            diag["pose_cov_noise"] = self._cov_W(rvec, T_CM, cov_noise) if cov_noise is not cov_cm else cov
            tip_W = T_WT[:3, 3].copy()
            if ambiguous and n > 1:
                # the other solution, for a consumer that can tell the two apart
                ra, ta = rvecs[order[1]].ravel(), tvecs[order[1]].ravel()
                T_CMa, cov_a, _ = self._solution(ra, ta, sig, clip, shift)
                diag["pose_WT_alt"] = cam.T_WC @ T_CMa @ self.T_MT
                diag["pose_cov_alt"] = self._cov_W(ra, T_CMa, cov_a)
                diag["quality_resolved"] = float(resolved_quality)
            # the marker's origin is measured far better than the tip: the tip adds the
            # marker's rotation error times the lever from the origin (a few cm); the fusion
            # can take the origin and its own attitude instead (diagnostics below)
            diag["marker_origin_W"] = pose.apply(cam.T_WC, T_CM[:3, 3])
            R_WC = cam.T_WC[:3, :3]
            # (its noise alone: a clipped edge's offset moves it by a constant, which the
            # tip's speed does not see and the CTWD sees through the attitude)
            diag["marker_origin_cov_W"] = R_WC @ cov_noise[3:, 3:] @ R_WC.T
            diag["marker_origin_T"] = self.T_TM[:3, 3].copy()
        else:
            T_WT, cov, tip_W = None, None, None
        return Observation(
            t=float(t),
            axis_uv=axis,
            angle_rad=float(angle),
            tip_uv=tip_uv,
            tail_uv=tail_uv,
            tip_W=tip_W,
            pose_WT=T_WT,
            pose_cov=cov,
            quality=float(quality),
            reason=reason,
            diagnostics=diag,
        )
