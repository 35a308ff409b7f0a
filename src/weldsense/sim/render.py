"""Camera frames of a welding scene seen from the side (the ``gtaw-side`` camera).

Everything goes through the session's :class:`CameraModel` (pinhole + radial-
tangential distortion), so what is drawn agrees with what the estimators assume.
The static scene (shop wall, welding table, the two plates with their joint) is
rendered once; per frame only the moving parts are drawn on a copy, at 2x
supersampling with anti-aliased polygons, then area-downsampled:

    bead and puddle -> filler rod -> forearm -> hose -> torch (shaded frusta, tail to tip)
    -> IMU box -> marker plate -> glove -> exposure/vignetting -> arc glow and glare
    -> vision events (smoke, occlusion, flash) -> defocus blur -> shot + read noise

The torch is a stack of frusta along its axis (Z_T from the handle to the tip),
each drawn as a few strips across its width with Lambert + Blinn shading, its outline
trimmed by the anti-aliased fill's reach (:data:`AA_GROWTH`) so each part's edges and ends
land where its geometry projects.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry import quaternion as quat
from .projector import Projector
from .textures import add_sprite, fractal_noise, glare_sprite, glow_sprite, mul_sprite

SS = 2  # supersampling factor
_LIGHT = np.array([-0.35, -0.55, 0.76]) / np.linalg.norm([-0.35, -0.55, 0.76])  # key light (to the light)


#: how far (supersampled px) cv2.fillPoly's anti-aliased fill reaches past a polygon's edge:
#: an edge's coverage ramps over about 1.4 px instead of 1, centred 0.7 px outside the edge
#: (a 40 px wide rectangle covers 41.4 px), so a part drawn over another would eat this much
#: of it — at the torch's body end, a third of a final pixel
AA_GROWTH = 0.7


def _inset(q, g, end=True):
    """A frustum's projected strip grid (n_strips + 1, n_ax, 2) with its outline moved inward
    by ``g`` px (its outer strips' long edges toward the axis, its start along it, and its end
    if ``end``), so the anti-aliased fill's reach (:data:`AA_GROWTH`) brings each edge back to
    where it projects.  Edges another polygon drawn later covers keep their reach, which that
    one's own reach meets without a seam: the strips' shared edges, and the end of every frustum
    but the last of a list (:meth:`SceneRenderer._draw_frusta` is given the hose's segments
    and the torch's sections tail to tip, each starting where the one before ends, and the
    hose's far end leaves the image)."""
    q = q.copy()
    across = q[-1] - q[0]  # (n_ax, 2), from the s = -1 edge to the s = +1 edge
    w = np.sqrt((across * across).sum(axis=1))[:, None]
    d = np.minimum(g, 0.5 * w) * across / np.maximum(w, 1e-9)
    q[0] += d
    q[-1] -= d
    along = q[:, -1] - q[:, 0]  # (n_strips + 1, 2), end to end along the axis
    ln = np.sqrt((along * along).sum(axis=1))[:, None]
    d = np.minimum(g, 0.5 * ln) * along / np.maximum(ln, 1e-9)
    q[:, 0] += d
    if end:
        q[:, -1] -= d
    return q


@functools.cache
def _grid(a, b, n):
    """np.linspace(a, b, n), made once (read-only)."""
    g = np.linspace(a, b, n)
    g.flags.writeable = False
    return g


@functools.cache
def _unit_sphere(n):
    """Points of the unit sphere on n latitudes (off the poles) x 2n longitudes, (2 n², 3)."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 2 * n, endpoint=False), np.linspace(0.05, np.pi - 0.05, n))
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], -1).reshape(-1, 3)
    unit.flags.writeable = False
    return unit


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass
class Section:
    """One frustum of the torch between z0 and z1 on its axis (m, torch frame), radii r0, r1."""

    z0: float
    z1: float
    r0: float
    r1: float
    albedo: tuple  # BGR 0..255
    spec: float = 0.2
    shine: float = 20.0
    ribs: float = 0.0  # spacing of dark ribs (m), 0 = none


#: the electrodes drawn (m): GTAW tungsten radius and ground-point length, GMAW wire radius
TUNGSTEN_RADIUS, TUNGSTEN_POINT, WIRE_RADIUS = 0.0012, 0.0012, 0.0006


def electrode_of(process: str) -> tuple[float, float]:
    """(radius_m, point_m) of the electrode :func:`torch_sections` draws (weld.yaml torch.electrode)."""
    return (WIRE_RADIUS, 0.0) if process == "GMAW" else (TUNGSTEN_RADIUS, TUNGSTEN_POINT)


#: the GTAW torch's black head ends (the alumina cup starts) this fraction of its length from the tip
GTAW_HEAD_FRONT_FRAC = 0.2
#: the GMAW torch's dark insulator ends (the copper nozzle starts) this fraction of its length
#: behind the contact tip, and the nozzle's front stands GMAW_TIP_RECESS (m) beyond the contact
#: tip: the tip is recessed in it, as on a short-circuit / spray torch (0-6 mm)
GMAW_INSULATOR_FRONT_FRAC, GMAW_TIP_RECESS = 0.23, 0.003


def body_end_to_tip(process: str, length: float) -> float:
    """Distance (m) along the axis from the front of the drawn torch's dark body to its tip,
    as a welder would measure it for weld.yaml ``torch.body_end_to_tip_m``: GTAW, from the
    head's front (where the light alumina cup starts) to the tungsten's point; GMAW, from the
    insulator's front (where the copper nozzle starts) to the contact tip, which the nozzle
    hides (with the nozzle off: the nozzle's length less the tip's recess)."""
    frac = GMAW_INSULATOR_FRONT_FRAC if process == "GMAW" else GTAW_HEAD_FRONT_FRAC
    return round(frac * length, 6)  # a ruler's reading: 0.046, not 0.046000000000000006


def torch_sections(process: str, length: float, radius: float, ctwd: float):
    """The torch's profile, tip at z = 0, tail at z = -length (GTAW: tungsten + ceramic cup)."""
    L, R = length, radius
    if process == "GMAW":
        return [
            Section(-L, -0.93 * L, 0.8 * R, 1.05 * R, (38, 38, 42), 0.15),  # cable boot
            Section(-0.93 * L, -0.55 * L, 1.15 * R, 1.2 * R, (42, 42, 48), 0.25, 25, ribs=0.008),  # handle
            Section(-0.55 * L, -0.28 * L, 0.7 * R, 0.7 * R, (70, 70, 75), 0.5, 40),  # neck
            Section(-0.28 * L, -GMAW_INSULATOR_FRONT_FRAC * L, 0.9 * R, 0.9 * R, (30, 30, 32), 0.2),  # insulator
            Section(-GMAW_INSULATOR_FRONT_FRAC * L, GMAW_TIP_RECESS, 0.95 * R, 0.75 * R, (105, 122, 140), 0.9, 60),  # copper nozzle
            # the wire, out of the nozzle to the arc: its end a fifth of the CTWD above the work
            Section(GMAW_TIP_RECESS, max(0.8 * ctwd, GMAW_TIP_RECESS + 0.001), WIRE_RADIUS, WIRE_RADIUS,
                    (70, 120, 175), 0.8, 60),  # wire stub
        ]
    return [
        Section(-L, -0.9 * L, 0.65 * R, 0.75 * R, (30, 30, 33), 0.3, 30),  # back cap
        Section(-0.9 * L, -0.45 * L, 0.85 * R, 0.95 * R, (48, 48, 52), 0.25, 25, ribs=0.007),  # handle
        Section(-0.45 * L, -GTAW_HEAD_FRONT_FRAC * L, 1.0 * R, 1.0 * R, (34, 34, 37), 0.35, 30),  # head
        Section(-GTAW_HEAD_FRONT_FRAC * L, -0.005, 0.85 * R, 0.55 * R, (120, 145, 200), 0.15, 10),  # alumina cup
        Section(-0.005, -TUNGSTEN_POINT, TUNGSTEN_RADIUS, TUNGSTEN_RADIUS, (150, 150, 158), 0.9, 60),  # tungsten stick-out
        Section(-TUNGSTEN_POINT, 0.0, TUNGSTEN_RADIUS, 0.0002, (170, 170, 178), 0.9, 60),  # ground point
    ]


class SceneRenderer:
    """Renders frames of one session; the static background is built in ``__init__``."""

    def __init__(self, camera, rng, *, process="GTAW", torch_length=0.20, torch_radius=0.010,
                 ctwd=0.003, x_end=0.06, T_TS=None, marker=None, color=True, filler=True):
        self.cam = camera
        self.proj = Projector(camera, SS)
        self.rng = rng
        self.process = process
        self.L, self.R = torch_length, torch_radius
        self.sections = torch_sections(process, torch_length, torch_radius, ctwd)
        self.T_TS = T_TS
        self.marker = marker
        self.color = color
        self.filler = filler and process == "GTAW"
        self.W, self.H = camera.width, camera.height
        # per-session look (lighting, paint, gloves), so trackers meet more than one scene
        li = _LIGHT + rng.normal(0.0, 0.12, 3)
        li[2] = max(li[2], 0.5)
        self.light = li / np.linalg.norm(li)
        self.wall_gain = rng.uniform(0.85, 1.1)
        self.table_gain = rng.uniform(0.85, 1.1)
        self.plate_gain = rng.uniform(0.85, 1.15)
        self.glove_col = [(75, 98, 118), (72, 80, 88), (58, 84, 118)][int(rng.integers(3))]
        dark = rng.uniform(0.85, 1.15)
        self.sections = [Section(c.z0, c.z1, c.r0, c.r1,
                                 tuple(a * dark for a in c.albedo) if max(c.albedo) < 60 else c.albedo,
                                 c.spec, c.shine, c.ribs) for c in self.sections]
        self.plate_t = 0.006
        self.x_end = x_end
        self.bead_w = 0.006 if process == "GTAW" else 0.009
        self.bead_h = 0.0012 if process == "GTAW" else 0.0022
        self.bg = self._background(x_end)
        self.glare = glare_sprite()
        self.glow = np.repeat(glow_sprite()[:, :, None], 3, axis=2)
        yy, xx = np.mgrid[0 : self.H, 0 : self.W].astype(np.float32)
        r2 = ((xx - self.W / 2) ** 2 + (yy - self.H / 2) ** 2) / ((self.W / 2) ** 2 + (self.H / 2) ** 2)
        self.vignette = np.repeat((1.0 - 0.28 * r2)[:, :, None], 3, axis=2).astype(np.float32)
        # the final-resolution scratch frames of render()
        shape = (self.H, self.W, 3)
        self._buffers = {"u8": np.empty(shape, np.uint8), "f0": np.empty(shape, np.float32),
                         "f1": np.empty(shape, np.float32), "f2": np.empty(shape, np.float32)}
        self.noise_bank = [rng.standard_normal((self.H + 40, self.W + 40, 3)).astype(np.float32) for _ in range(2)]
        self.smoke_tex = 0.5 + 0.5 * np.tanh(
            1.2 * fractal_noise(rng, 2 * self.H, self.W + 200, ((4, 1.0), (12, 0.6), (40, 0.25)))
        )
        occ = np.zeros((self.H * 2, self.W), np.float32)
        cv2.ellipse(occ, (self.W // 2, self.H), (int(0.38 * self.W), int(0.95 * self.H)), 8, 0, 360, 1.0, -1)
        self.occluder = cv2.GaussianBlur(occ, (0, 0), 18)
        self.occ_tex = fractal_noise(rng, self.H * 2, self.W, ((6, 1.0), (24, 0.4)))
        if marker is not None:
            self._marker_img = self._marker_texture(marker)

    # ------------------------------------------------------------------------------------
    # static scene
    def _fill(self, img, poly_W, color, tex=None, tex_amp=0.0):
        uv = self.proj.polygon(self.proj.to_camera(np.asarray(poly_W, float)))
        if uv is None:
            return
        pts = np.round(uv * 16).astype(np.int32)
        if tex is None:
            cv2.fillPoly(img, [pts], color, cv2.LINE_AA, 4)
            return
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(mask, [pts], 255, cv2.LINE_AA, 4)
        # blended only over the polygon's box (its anti-aliased rim a pixel beyond the vertices;
        # outside it the mask is 0 and the blend leaves the image as it is)
        h, w = mask.shape
        x0, y0 = np.maximum(pts.min(axis=0) // 16 - 2, 0)
        x1, y1 = np.minimum(pts.max(axis=0) // 16 + 3, (w, h))
        if x1 <= x0 or y1 <= y0:
            return
        box = np.s_[y0:y1, x0:x1]
        m = (mask[box].astype(np.float32) / 255.0)[:, :, None]
        layer = np.asarray(color, np.float32)[None, None, :] * (1.0 + tex_amp * tex[box][:, :, None])
        img[box] = (img[box] * (1 - m) + layer * m).clip(0, 255)

    def _background(self, x_end):
        rng = self.rng
        h, w = self.H * SS, self.W * SS
        img = np.zeros((h, w, 3), np.float32)
        # shop wall: painted block wall, lighter toward the top, large stains and fine grain
        yy = np.linspace(0, 1, h, dtype=np.float32)[:, None]
        base = np.array([150, 160, 165], np.float32) * self.wall_gain * (1.05 - 0.25 * yy)[:, :, None]
        stains = fractal_noise(rng, h, w, ((3, 1.0), (9, 0.5)))
        grain = fractal_noise(rng, h, w, ((200, 1.0), (400, 0.6)))
        img[:] = base * (1 + 0.06 * stains[:, :, None] + 0.025 * grain[:, :, None])
        # block joints on the wall (horizontal and staggered vertical mortar lines, out of focus)
        wall_y = 1.2
        for zb in np.arange(-0.4, 1.2, 0.2):
            self._fill(img, [[-3, wall_y, zb], [3, wall_y, zb], [3, wall_y, zb + 0.008], [-3, wall_y, zb + 0.008]],
                       (120, 128, 132))
            off = 0.2 if int(round(zb / 0.2)) % 2 else 0.0
            for xb in np.arange(-2.0, 2.0, 0.4) + off:
                self._fill(img, [[xb, wall_y, zb], [xb + 0.008, wall_y, zb], [xb + 0.008, wall_y, zb + 0.2],
                                 [xb, wall_y, zb + 0.2]], (125, 132, 136))
        # a shelf with a few boxes behind the table
        self._fill(img, [[-0.6, 1.1, 0.20], [0.7, 1.1, 0.20], [0.7, 1.1, 0.215], [-0.6, 1.1, 0.215]], (60, 70, 80))
        for x0, wdt, hgt, col in ((-0.45, 0.16, 0.12, (70, 110, 150)), (-0.2, 0.1, 0.2, (120, 90, 60)),
                                  (0.35, 0.22, 0.09, (90, 140, 90))):
            self._fill(img, [[x0, 1.08, 0.215], [x0 + wdt, 1.08, 0.215], [x0 + wdt, 1.08, 0.215 + hgt],
                             [x0, 1.08, 0.215 + hgt]], col)
        img = cv2.GaussianBlur(img, (0, 0), 3.0 * SS)  # the wall is far out of focus
        # welding table: steel top (z = -plate thickness) and its front face
        zt = -self.plate_t
        blot = fractal_noise(rng, h, w, ((6, 1.0), (20, 0.5)))
        brushed = cv2.resize(fractal_noise(rng, h, w // 8, ((300, 1.0),)), (w, h), interpolation=cv2.INTER_LINEAR)
        tex = 0.5 * blot + 0.8 * brushed
        self._fill(img, [[-1.5, -0.17, zt], [1.5, -0.17, zt], [1.5, 0.9, zt], [-1.5, 0.9, zt]],
                   tuple(c * self.table_gain for c in (112, 116, 118)),
                   tex, 0.06)
        self._fill(img, [[-1.5, -0.17, zt], [1.5, -0.17, zt], [1.5, -0.17, -0.3], [-1.5, -0.17, -0.3]],
                   (55, 58, 62), tex, 0.1)
        # the two plates of the butt joint, mill scale on top, ground bright strip at the joint
        x0, x1, yw = -0.09, max(x_end + 0.09, 0.15), 0.065
        scale = fractal_noise(rng, h, w, ((20, 1.0), (90, 0.7), (350, 0.5)))
        for y0, y1 in ((-yw, -0.0005), (0.0005, yw)):
            self._fill(img, [[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]],
                       tuple(c * self.plate_gain for c in (88, 84, 80)), scale, 0.18)
            g0, g1 = (-0.009, -0.0005) if y0 < 0 else (0.0005, 0.009)  # ground bright near the joint
            self._fill(img, [[x0, g0, 1e-5], [x1, g0, 1e-5], [x1, g1, 1e-5], [x0, g1, 1e-5]],
                       (150, 150, 152), scale, 0.12)
        self._fill(img, [[x0, -yw, 0], [x1, -yw, 0], [x1, -yw, zt], [x0, -yw, zt]], (62, 62, 64), scale, 0.2)
        self._fill(img, [[x1, -yw, 0], [x1, yw, 0], [x1, yw, zt], [x1, -yw, zt]], (75, 75, 78), scale, 0.2)
        self._fill(img, [[x0, -0.0005, 0.00002], [x1, -0.0005, 0.00002], [x1, 0.0005, 0.00002],
                         [x0, 0.0005, 0.00002]], (25, 25, 25))
        # tack welds at both ends of the joint
        for xt in (x0 + 0.006, x1 - 0.006):
            self._fill(img, [[xt - 0.003, -0.003, 0.0006], [xt + 0.003, -0.003, 0.0006], [xt + 0.003, 0.003, 0.0006],
                             [xt - 0.003, 0.003, 0.0006]], (110, 112, 118))
        return np.clip(img, 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------------------------
    # moving parts
    def _poly(self, img, pts_ss, color):
        cv2.fillPoly(img, [np.round(pts_ss * 16).astype(np.int32)], color, cv2.LINE_AA, 4)

    def _frustum(self, A, B, rA, rB, albedo, spec=0.2, shine=20.0, n_strips=7, ribs=0.0, glow=None):
        """Geometry and colours of a shaded truncated cone between axis points A, B (world).

        Returns (points (n_strips+1, n_ax, 3) in W, strip colours, rib segments (K, 2, 3)) or
        None; :meth:`_draw_frusta` projects a whole list at once.
        """
        C = self.proj.center_W
        axis = B - A
        length = float(np.sqrt(axis @ axis))
        if length < 1e-6:
            return None
        axis = axis / length
        view = 0.5 * (A + B) - C
        view = view / np.sqrt(view @ view)
        e = _cross(axis, view)
        ne = np.sqrt(e @ e)
        if ne < 1e-3:  # seen end on
            e = _cross(axis, np.array([1.0, 0.0, 0.0]))
            ne = np.sqrt(e @ e)
        e = e / ne
        wdir = _cross(e, axis)
        if wdir @ view > 0:
            wdir = -wdir
        # keep the part of the axis that projects inside the drawable box (hoses leave the image)
        g = _grid(0.0, 1.0, 21)
        Pa = A + np.outer(g, B - A)
        ra = (rA + g * (rB - rA))[:, None]
        ok = self.proj.inside(self.proj.to_camera(np.concatenate([Pa + ra * e, Pa - ra * e])))
        ok = ok[:21] & ok[21:]
        if not ok.all():
            if not ok.any():
                return None
            i0 = int(np.argmax(ok))
            i1 = i0 + int(np.argmin(ok[i0:])) - 1 if not ok[i0:].all() else 20
            if i1 <= i0:
                return None
            A, B, rA, rB = Pa[i0], Pa[i1], float(ra[i0, 0]), float(ra[i1, 0])
            length = float(np.sqrt((B - A) @ (B - A)))
        s = _grid(-1.0, 1.0, n_strips + 1)
        n_ax = max(2, int(np.ceil(length / 0.02)) + 1)
        g = _grid(0.0, 1.0, n_ax)
        P = A + np.outer(g, B - A)
        r = rA + g * (rB - rA)
        pts = P[None, :, :] + (s[:, None, None] * r[None, :, None]) * e[None, None, :]
        # strip normals n = s e + sqrt(1 - s²) w; Lambert + Blinn with the key light
        sc = 0.5 * (s[1:] + s[:-1])
        n = sc[:, None] * e + np.sqrt(np.maximum(0.0, 1 - sc * sc))[:, None] * wdir
        h = self.light - view
        h = h / np.sqrt(h @ h)
        diff = np.maximum(0.0, n @ self.light)
        sp = spec * np.maximum(0.0, n @ h) ** shine
        cols = np.asarray(albedo, float)[None, :] * (0.35 + 0.75 * diff)[:, None] + 255.0 * sp[:, None]
        if glow is not None:
            cols = cols + glow
        cols = np.clip(cols, 0, 255)
        ribs_seg = None
        if ribs > 0:
            zr = np.arange(ribs, length, ribs)
            if zr.size:
                P0 = A + np.outer(zr, axis)
                rr = (rA + (rB - rA) * zr / length)[:, None]
                ribs_seg = np.stack([P0 - rr * e, P0 + rr * e], axis=1)
        return pts, cols, ribs_seg, np.asarray(albedo, float) * 0.55

    def _draw_frusta(self, img, items):
        items = [it for it in items if it is not None]
        if not items:
            return
        chunks = []
        for pts, _, ribs_seg, _ in items:
            chunks.append(pts.reshape(-1, 3))
            if ribs_seg is not None:
                chunks.append(ribs_seg.reshape(-1, 3))
        allp = np.concatenate(chunks)
        pc = self.proj.to_camera(allp)
        ok = self.proj.inside(pc)
        uv = np.full((len(allp), 2), np.nan)
        if ok.any():
            uv[ok] = self.proj.pixels(pc[ok])
        k = 0
        for j, (pts, cols, ribs_seg, dark) in enumerate(items):
            m = pts.shape[0] * pts.shape[1]
            q = uv[k : k + m].reshape(pts.shape[0], pts.shape[1], 2)
            k += m
            good = ok[k - m : k].all()
            if good:
                qi = np.round(_inset(q, AA_GROWTH, end=j == len(items) - 1) * 16).astype(np.int32)
                for i in range(len(cols)):
                    poly = np.concatenate([qi[i], qi[i + 1][::-1]])
                    cv2.fillPoly(img, [poly], tuple(cols[i].tolist()), cv2.LINE_AA, 4)
            if ribs_seg is not None:
                m2 = ribs_seg.shape[0] * 2
                r = uv[k : k + m2]
                k += m2
                if good and np.isfinite(r).all():
                    ri = np.round(r * 16).astype(np.int32).reshape(-1, 2, 2)
                    cv2.polylines(img, list(ri), False, tuple(dark.tolist()), max(1, SS), cv2.LINE_AA, 4)

    def _blob(self, img, center_W, axes_W, color, n=14, levels=6):
        """Shaded ellipsoid (axes_W: 3x3, columns = semi-axes in W)."""
        unit = _unit_sphere(n)
        to_cam = -(center_W - self.proj.center_W)
        to_cam /= np.linalg.norm(to_cam)
        # nested, shrinking ellipsoids shifted toward the light: inner ones stay inside the outer
        l_loc = np.linalg.solve(axes_W, 0.6 * self.light + 0.4 * to_cam)
        l_loc /= np.linalg.norm(l_loc)
        steps = ((1.0, 0.55), (0.88, 0.64), (0.76, 0.72), (0.62, 0.8), (0.48, 0.87), (0.32, 0.93))
        steps = steps[:: max(1, len(steps) // levels)]
        shell = unit @ axes_W.T
        pts = np.concatenate([center_W + (1.0 - sc) * 0.9 * (axes_W @ l_loc) + sc * shell for sc, _ in steps])
        pts_C = self.proj.to_camera(pts)
        if not np.all(self.proj.inside(pts_C)):
            return
        uv = self.proj.pixels(pts_C).astype(np.float32).reshape(len(steps), -1, 2)
        for k, (_, shade) in enumerate(steps):
            hull = cv2.convexHull(uv[k])
            self._poly(img, hull.reshape(-1, 2), tuple(float(c) * shade for c in color))

    def _bead(self, img, x_tip, t, heat):
        """The bead from x = 0 to the puddle, coloured by how far behind the arc it lies."""
        if x_tip <= 0.0005:
            return
        step = 0.0015
        x0 = np.arange(0.0, x_tip, step)
        x1 = np.minimum(x0 + step, x_tip)
        d = x_tip - x0
        hot = (heat * np.exp(-d / 0.006))[:, None]
        ripple = (1.0 + 0.06 * np.cos(np.pi * x0 / step))[:, None]
        if self.process == "GTAW":
            cold = np.array([150, 150, 158]) * ripple
            temper = np.where((d < 0.03)[:, None], np.array([150, 110, 130]), cold)  # straw/purple band
            base = np.where((d > 0.035)[:, None], cold, 0.5 * (cold + temper))
        else:
            base = np.array([95, 98, 105]) * ripple
        cols = np.clip(base * (1 - hot) + np.array([60, 140, 255]) * hot, 0, 255)
        wb, hb = self.bead_w, self.bead_h
        n = len(x0)
        quad = np.stack([np.column_stack([x0, np.full(n, -0.5 * wb), np.full(n, 1e-4)]),
                         np.column_stack([x1, np.full(n, -0.5 * wb), np.full(n, 1e-4)]),
                         np.column_stack([x1, np.full(n, -0.15 * wb), np.full(n, hb)]),
                         np.column_stack([x0, np.full(n, -0.15 * wb), np.full(n, hb)])], axis=1)
        pc = self.proj.to_camera(quad.reshape(-1, 3))
        ok = self.proj.inside(pc).reshape(n, 4).all(axis=1)
        if not ok.any():
            return
        uv = np.round(self.proj.pixels(pc.reshape(n, 4, 3)[ok].reshape(-1, 3)) * 16).astype(np.int32).reshape(-1, 4, 2)
        for q, c in zip(uv, cols[ok], strict=True):
            cv2.fillConvexPoly(img, q, tuple(c.tolist()), cv2.LINE_AA, 4)

    def _marker_texture(self, marker):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
        px = 240
        m = cv2.aruco.generateImageMarker(d, int(marker.id), px)
        border = int(round(px * self.marker_border / marker.size_m))
        plate = cv2.copyMakeBorder(m, border, border, border, border, cv2.BORDER_CONSTANT, value=255)
        return plate

    marker_border = 0.006  # white margin around the marker (m)

    def _rays_C(self):
        """Undistorted ray (x, y, 1) in C of every supersampled pixel, computed once."""
        if getattr(self, "_rays", None) is None:
            h, w = self.H * SS, self.W * SS
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
            pix = np.column_stack([(xx.ravel() - 0.5 * (SS - 1)) / SS, (yy.ravel() - 0.5 * (SS - 1)) / SS])
            xy = self.cam.undistort_points(pix)
            self._rays = np.column_stack([xy, np.ones(len(xy))]).reshape(h, w, 3)
        return self._rays

    def _marker(self, img, T_WT):
        """The marker plate by exact inverse mapping (undistort pixel -> ray -> plate plane)."""
        mk = self.marker
        T_WM = T_WT @ mk.T_TM
        half = 0.5 * mk.size_m + self.marker_border
        corners_M = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
        corners_W = corners_M @ T_WM[:3, :3].T + T_WM[:3, 3]
        n_W = T_WM[:3, 2]
        if n_W @ (self.proj.center_W - T_WM[:3, 3]) <= 0:  # plate seen from behind
            return
        uv = self.proj.pixels(self.proj.to_camera(corners_W))
        x0, y0 = np.floor(uv.min(0)).astype(int) - 2
        x1, y1 = np.ceil(uv.max(0)).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, img.shape[1]), min(y1, img.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d_W = (self._rays_C()[y0:y1, x0:x1].reshape(-1, 3)) @ self.cam.T_WC[:3, :3].T
        c_W = self.proj.center_W
        o = T_WM[:3, 3]
        s = ((o - c_W) @ n_W) / (d_W @ n_W)
        X_W = c_W + s[:, None] * d_W
        X_M = (X_W - o) @ T_WM[:3, :3]
        tex = self._marker_img
        n = tex.shape[0]
        mu = ((X_M[:, 0] + half) / (2 * half) * n - 0.5).astype(np.float32)
        mv = ((half - X_M[:, 1]) / (2 * half) * n - 0.5).astype(np.float32)
        inside = (mu >= -0.5) & (mu <= n - 0.5) & (mv >= -0.5) & (mv <= n - 0.5)
        val = cv2.remap(tex, mu.reshape(yy.shape), mv.reshape(yy.shape), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
        # shading of the plate (matte white plastic): lambert with the key light
        shade = 0.55 + 0.45 * max(0.0, n_W @ self.light)
        val = val * shade * 0.9 + 10
        a = inside.reshape(yy.shape).astype(np.float32)
        a = cv2.GaussianBlur(a, (3, 3), 0.6)
        roi = img[y0:y1, x0:x1].astype(np.float32)
        out = roi * (1 - a[:, :, None]) + (val[:, :, None] * a[:, :, None])
        img[y0:y1, x0:x1] = np.clip(out, 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------------------------
    def render(self, t, p_tip, q_WT, *, arc=0.0, exposure=1.0, x_bead=0.0, heat=0.0, events=(), rng=None):
        """One frame (uint8 BGR HxWx3, or HxW when grayscale).

        arc: arc brightness 0..1 (0 = off); exposure: auto-exposure gain; x_bead: the bead
        reaches from x = 0 to here (m); heat: glow of the fresh bead 0..1; events:
        ``(kind, progress 0..1, strength 0..1)`` of the vision events active at ``t``.
        """
        rng = rng if rng is not None else self.rng
        img = self.bg.copy()
        R = quat.to_matrix(q_WT)
        a = R[:, 2]
        T_WT = np.eye(4)
        T_WT[:3, :3], T_WT[:3, 3] = R, p_tip
        glow_col = None
        if arc > 0:
            glow_col = np.array([20, 40, 70]) * arc if self.process == "GTAW" else np.array([8, 20, 35]) * arc

        def W(pt_T):
            return R @ np.asarray(pt_T, float) + p_tip

        # bead and puddle
        self._bead(img, x_bead, t, heat)
        if arc > 0 or heat > 0.05:
            pw = 1.2 * self.bead_w
            cx = p_tip[0] + 0.5 * p_tip[2] * a[0] / max(-a[2], 0.2) * 2
            poly = [[cx + 0.5 * pw * np.cos(th), p_tip[1] + 0.5 * pw * np.sin(th), 0.0003]
                    for th in np.linspace(0, 2 * np.pi, 20, endpoint=False)]
            uv = self.proj.polygon(self.proj.to_camera(np.array(poly)), max_step=1.0)
            if uv is not None:
                hot = max(arc, heat)
                self._poly(img, uv, tuple(float(c) for c in (60 + 160 * hot, 150 + 100 * hot, 255)))
        # filler rod: from the puddle's leading edge, forward, away from the camera
        if self.filler and x_bead > 0.0:
            dab = 0.003 * (0.5 + 0.5 * np.sin(2 * np.pi * 0.9 * t))
            d = np.array([0.9, 0.35, 0.27])
            d /= np.linalg.norm(d)
            P0 = np.array([p_tip[0] + 0.004 + dab, p_tip[1], 0.0012]) + dab * d
            self._draw_frusta(img, [self._frustum(P0 + 0.35 * d, P0, 0.0012, 0.0012, (150, 150, 160), 0.8, 40,
                                                  n_strips=3)])
        # the hose from the tail
        hand = W([0.004, 0.006, -0.69 * self.L])
        items = []
        tail = W([0.0, 0.0, -self.L])
        b = -a
        hose = [tail + s * 0.09 * b + (s**2) * np.array([-0.02, 0.3, 0.02]) for s in np.linspace(0, 1.2, 9)]
        for i in range(len(hose) - 1):
            items.append(self._frustum(hose[i], hose[i + 1], 0.0065, 0.0065, (28, 28, 30), 0.2, 15, n_strips=3))
        # torch body, tail to tip
        for sec in self.sections:
            g = None
            if glow_col is not None and sec.z1 > -0.01:
                g = glow_col
            items.append(self._frustum(W([0, 0, sec.z0]), W([0, 0, sec.z1]), sec.r0, sec.r1, sec.albedo,
                                       sec.spec, sec.shine, ribs=sec.ribs, glow=g))
        self._draw_frusta(img, items)
        # the IMU box at the tail
        if self.T_TS is not None:
            self._box(img, T_WT @ self.T_TS, (0.028, 0.022, 0.012), (110, 70, 40))
        if self.marker is not None:
            self._marker(img, T_WT)
        # the glove holding the handle (a shaded leather blob in front of the handle)
        axes_T = np.diag([0.024, 0.022, 0.034])
        self._blob(img, hand, R @ axes_T, self.glove_col)
        for k in range(4):  # fingers wrapped round the handle on the camera side
            f_T = [0.012 - 0.002 * k, -(self.R + 0.008), -0.69 * self.L + 0.022 - 0.015 * k]
            self._blob(img, W(f_T), R @ np.diag([0.014, 0.008, 0.0085]), tuple(c * 1.06 for c in self.glove_col),
                       levels=3)
        # -- to the final resolution, photometry --
        # (the frame-sized steps write into the renderer's own buffers: a fresh array each is a
        # page-faulted allocation of up to 3.7 MB, as slow as the step)
        buf = self._buffers
        np.copyto(buf["f0"], cv2.resize(img, (self.W, self.H), dst=buf["u8"], interpolation=cv2.INTER_AREA))
        small = cv2.multiply(buf["f0"], self.vignette, dst=buf["f0"], scale=float(exposure))
        if arc > 0 or any(k == "flash" for k, _, _ in events):
            arc_W = p_tip + a * (0.5 * p_tip[2] / max(-a[2], 0.2)) if self.process == "GTAW" else \
                p_tip + a * 0.85 * p_tip[2] / max(-a[2], 0.2)
            u, v = self.cam.project(arc_W[None])[0]
            flick = arc * (1.0 + 0.12 * rng.standard_normal())
            mul_sprite(small, self.glow, u, v, 1.6 * flick)
            col = (255, 235, 220) if self.process == "GTAW" else (190, 235, 255)
            add_sprite(small, self.glare, u, v, np.array(col, np.float32) * flick)
            if self.process == "GMAW" and arc > 0:
                for _ in range(rng.poisson(2.0)):  # spatter
                    ang = rng.uniform(np.pi, 2 * np.pi) if rng.random() < 0.8 else rng.uniform(0, np.pi)
                    r0, r1 = rng.uniform(5, 30), rng.uniform(20, 80)
                    p0 = (int((u + r0 * np.cos(ang)) * 4), int((v + r0 * np.sin(ang)) * 4))
                    p1 = (int((u + r1 * np.cos(ang)) * 4), int((v + r1 * np.sin(ang)) * 4))
                    cv2.line(small, p0, p1, (150, 230, 255), 1, cv2.LINE_AA, 2)
        else:
            u, v = self.cam.project(p_tip[None])[0]
        for kind, prog, strength in events:
            if kind == "smoke":
                self._smoke(small, t, strength, u, v)
            elif kind == "occlusion":
                self._occlude(small, prog, strength, u, v)
            elif kind == "flash":
                e = strength
                mul_sprite(small, self.glow, u, v, 6.0 * e)
                small[:] = small * (1.0 + 2.5 * e) + 160.0 * e
        small = cv2.GaussianBlur(small, (0, 0), 0.7, dst=buf["f1"])
        # shot + read noise: σ² = σ_read² + k·I
        nb = self.noise_bank[int(rng.integers(len(self.noise_bank)))]
        oy, ox = int(rng.integers(0, 40)), int(rng.integers(0, 40))
        n = nb[oy : oy + self.H, ox : ox + self.W]
        np.clip(small, 0, 255, out=small)
        sigma = cv2.sqrt(cv2.addWeighted(small, 0.04, small, 0.0, 2.0, dst=buf["f2"]), dst=buf["f2"])
        noisy = cv2.add(small, cv2.multiply(sigma, n, dst=sigma), dst=sigma)
        out = np.clip(noisy, 0, 255, out=noisy).astype(np.uint8)
        if not self.color:
            out = cv2.cvtColor(out, cv2.COLOR_BGR2GRAY)
        return out

    def _box(self, img, T_WS, size, color):
        hx, hy, hz = 0.5 * np.asarray(size)
        corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        P = corners @ T_WS[:3, :3].T + T_WS[:3, 3]
        faces = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
        C = self.proj.center_W
        Pc = self.proj.to_camera(P)
        if not np.all(self.proj.inside(Pc)):
            return
        uv = self.proj.pixels(Pc)
        for f in faces:
            q = P[list(f)]
            n = np.cross(q[1] - q[0], q[3] - q[0])
            n /= np.linalg.norm(n)
            ctr = q.mean(0)
            if n @ (ctr - T_WS[:3, 3]) < 0:
                n = -n
            if n @ (C - ctr) <= 0:
                continue
            shade = 0.4 + 0.7 * max(0.0, n @ self.light)
            self._poly(img, uv[list(f)], tuple(float(c) * shade for c in color))

    def _smoke(self, img, t, strength, u, v):
        h, w = self.H, self.W
        off = int(40 * t) % h
        tex = self.smoke_tex[off : off + h, 100 : 100 + w]
        yy, xx = np.ogrid[0:h, 0:w]
        mask = np.exp(-(((xx - u) / 260.0) ** 2) - (((yy - (v - 120)) / 260.0) ** 2)).astype(np.float32)
        alpha = np.clip(strength * (0.45 + 0.5 * tex) * mask, 0, 0.9)[:, :, None]
        img[:] = img * (1 - alpha) + np.float32(185.0) * alpha

    def _occlude(self, img, prog, strength, u, v):
        """A gloved hand close to the camera, out of focus, passing in front of the torch."""
        h, w = self.H, self.W
        # slides in from the left, sits over the torch, leaves to the right
        cx = u - 1.3 * w * (1 - strength) if prog < 0.5 else u + 1.3 * w * (1 - strength)
        cy = v - 0.35 * h
        x0, y0 = int(cx) - w // 2, int(cy) - h
        ys, xs = slice(max(0, y0), min(h, y0 + 2 * h)), slice(max(0, x0), min(w, x0 + w))
        if ys.start >= ys.stop or xs.start >= xs.stop:
            return
        a = self.occluder[ys.start - y0 : ys.stop - y0, xs.start - x0 : xs.stop - x0]
        tx = self.occ_tex[ys.start - y0 : ys.stop - y0, xs.start - x0 : xs.stop - x0]
        col = np.array([35, 45, 60], np.float32)[None, None, :] * (1 + 0.15 * tx[:, :, None])
        roi = img[ys, xs]
        img[ys, xs] = roi * (1 - a[:, :, None]) + col * a[:, :, None]
