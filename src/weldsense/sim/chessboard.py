"""``chessboard``: a camera calibration session (METHODS.md V1, V2).

Views of a printed chessboard (``board_cols`` x ``board_rows`` inner corners,
``board_square_m`` squares, white margin) in varied, tilted poses, rendered by
exact inverse mapping through the session camera — each supersampled pixel is
undistorted to a ray, intersected with the board plane and looked up in the
pattern — then area-downsampled, blurred slightly and given sensor noise.  One
view has the board lying in the side plane y = 0 (for the frontal-parallel
homography, V2).  Board frame B: origin at the first inner corner, x along a row
of corners, y down the columns, z into the board — OpenCV's object points
(i·s, j·s, 0).  The torch (and its IMU) lie still on the bench meanwhile.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..geometry import pose
from ..geometry import quaternion as quat
from .render import SS
from .textures import fractal_noise


def _rot(rx, ry, rz):
    return quat.to_matrix(quat.from_rotvec(np.array([rx, 0, 0]))) @ quat.to_matrix(
        quat.from_rotvec(np.array([0, ry, 0]))) @ quat.to_matrix(quat.from_rotvec(np.array([0, 0, rz])))


class BoardRenderer:
    def __init__(self, camera, scn, rng, background):
        self.cam = camera
        self.scn = scn
        self.rng = rng
        w, h = camera.width * SS, camera.height * SS
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        pix = np.column_stack([(xx.ravel() - 0.5 * (SS - 1)) / SS, (yy.ravel() - 0.5 * (SS - 1)) / SS])
        xy = camera.undistort_points(pix)
        self.rays_C = np.column_stack([xy, np.ones(len(xy))]).astype(np.float64)  # z = 1
        self.shape = (h, w)
        self.bg = background
        self.paper = 1.0 + 0.03 * fractal_noise(rng, h, w, ((8, 1.0), (64, 0.4)))
        self.noise = rng.standard_normal((camera.height, camera.width, 3)).astype(np.float32)

    def extent(self):
        s = self.scn.board_square_m
        nx, ny = self.scn.board_cols, self.scn.board_rows
        m = 0.6 * s  # white margin beyond the outer squares
        return -s - m, nx * s + m, -s - m, ny * s + m  # x0, x1, y0, y1 in B

    def corners_B(self):
        s = self.scn.board_square_m
        j, i = np.mgrid[0 : self.scn.board_rows, 0 : self.scn.board_cols]
        return np.column_stack([i.ravel() * s, j.ravel() * s, np.zeros(i.size)])

    def render(self, T_CB, light):
        R, o = T_CB[:3, :3], T_CB[:3, 3]
        n = R[:, 2]
        s = self.scn.board_square_m
        x0, x1, y0, y1 = self.extent()
        # only the pixels inside the board's (projected, padded) bounding box
        edge = np.linspace(0, 1, 40)
        outline = np.concatenate([
            np.column_stack([x0 + edge * (x1 - x0), np.full(40, y0)]),
            np.column_stack([x0 + edge * (x1 - x0), np.full(40, y1)]),
            np.column_stack([np.full(40, x0), y0 + edge * (y1 - y0)]),
            np.column_stack([np.full(40, x1), y0 + edge * (y1 - y0)]),
        ])
        uv = self.cam.project_camera(pose.apply(T_CB, np.column_stack([outline, np.zeros(len(outline))])))
        h, w = self.shape
        ua, va = np.floor(uv.min(0) * SS).astype(int) - 4
        ub, vb = np.ceil(uv.max(0) * SS).astype(int) + 4
        ua, va, ub, vb = max(ua, 0), max(va, 0), min(ub, w), min(vb, h)
        img = self.bg.astype(np.float32).copy()
        if ua < ub and va < vb:
            rays = self.rays_C.reshape(h, w, 3)[va:vb, ua:ub].reshape(-1, 3)
            den = rays @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = (o @ n) / den
            B = (rays * lam[:, None] - o) @ R
            on = (lam > 0) & (B[:, 0] >= x0) & (B[:, 0] <= x1) & (B[:, 1] >= y0) & (B[:, 1] <= y1)
            sq = np.floor(B[:, 0] / s).astype(np.int64) + np.floor(B[:, 1] / s).astype(np.int64)
            in_squares = (B[:, 0] >= -s) & (B[:, 0] <= self.scn.board_cols * s) & (B[:, 1] >= -s) & (
                B[:, 1] <= self.scn.board_rows * s)
            val = np.where(in_squares & (sq % 2 == 0), 28.0, 225.0)
            # illumination across the board (a soft gradient) and paper texture
            g = light[0] + light[1] * (B[:, 0] - x0) / (x1 - x0) + light[2] * (B[:, 1] - y0) / (y1 - y0)
            roi_shape = (vb - va, ub - ua)
            val = (val * g).reshape(roi_shape) * self.paper[va:vb, ua:ub]
            m = on.reshape(roi_shape)
            roi = img[va:vb, ua:ub]
            roi[m] = val[m][:, None]
        small = cv2.resize(img, (self.cam.width, self.cam.height), interpolation=cv2.INTER_AREA)
        small = cv2.GaussianBlur(small, (0, 0), 0.6)
        small += np.sqrt(2.0 + 0.04 * np.clip(small, 0, 255)) * np.roll(self.noise, int(self.rng.integers(0, 400)), 1)
        return np.clip(small, 0, 255).astype(np.uint8)

    def fits(self, T_CB, margin=12):
        x0, x1, y0, y1 = self.extent()
        pts = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
        pts = np.concatenate([pts, self.corners_B()])
        p_C = pose.apply(T_CB, pts)
        if np.any(p_C[:, 2] < 0.1):
            return False
        xy = p_C[:, :2] / p_C[:, 2:]
        if np.any(np.abs(xy) > 0.9):
            return False
        uv = self.cam.project_camera(p_C)
        return bool(np.all((uv[:, 0] > margin) & (uv[:, 0] < self.cam.width - margin) & (uv[:, 1] > margin)
                           & (uv[:, 1] < self.cam.height - margin)))


def board_poses(br, rng, n_views, T_WC, plane_center):
    """Varied tilted board poses T_CB that keep the whole board in view, and the side-plane pose."""
    s = br.scn.board_square_m
    cxB = 0.5 * (br.scn.board_cols - 1) * s
    cyB = 0.5 * (br.scn.board_rows - 1) * s
    poses = []
    tries = 0
    while len(poses) < n_views and tries < 5000:
        tries += 1
        tilt = np.radians(rng.uniform(10, 45))
        az = rng.uniform(0, 2 * np.pi)
        rz = np.radians(rng.uniform(-25, 25))
        R = _rot(tilt * np.cos(az), tilt * np.sin(az), rz)
        dist = rng.uniform(0.28, 0.55)
        off = np.array([rng.uniform(-0.35, 0.35) * dist, rng.uniform(-0.25, 0.25) * dist, dist])
        t = off - R @ np.array([cxB, cyB, 0.0])
        T = pose.make(R, t)
        if br.fits(T):
            poses.append(T)
    # the view in the side plane y = 0: x_B = X_W, y_B = -Z_W, z_B = +Y_W (facing the camera)
    R_WB = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    o_W = np.asarray(plane_center) - R_WB @ np.array([cxB, cyB, 0.0])
    T_WB = pose.make(R_WB, o_W)
    return poses, pose.inverse(T_WC) @ T_WB, T_WB


def simulate_chessboard(scn, seed, out, rngs, force, progress):
    from ..session.writer import SessionWriter
    from . import rig
    from .render import SceneRenderer
    from .run import (
        FrameSink,
        frame_times,
        imu_measurements,
        imu_stamps,
        make_imu_sensor,
        make_rig,
        to_ns,
    )
    from .scenarios import draw
    from .static import StaticTrajectory, q_up
    from .truth_files import matrix, write_sim_truth

    target = np.array([0.02, 0.0, 0.42 * scn.torch_length_m])
    camera = rig.camera(scn, rngs["camera"], target)
    latency = draw(rngs["frames"], scn.latency_s)
    T_TS = rig.mounting(scn, rngs["mount"])
    # the torch lies on the bench: still
    traj = StaticTrajectory(knots=[], q0=q_up((0, 1, 0), 0.3), p_S=np.array([0.3, -0.1, 0.01]), T_TS=T_TS)
    n_views = int(scn.board_views)
    fps = float(scn.camera_fps)
    duration = max(float(scn.duration_s), (n_views + 2) / fps)
    scn = scn.with_overrides(duration_s=duration)
    t, t_ns = imu_stamps(scn)
    gyr, acc, b_w, b_a, _, model = imu_measurements(scn, traj, t, T_TS, rngs)
    p, q_WT = traj.pose(t)
    v = np.zeros_like(p)
    # background: the empty bench scene
    scene = SceneRenderer(camera, rngs["render"], process=scn.process, x_end=0.05)
    br = BoardRenderer(camera, scn, rngs["render"], scene.bg)
    poses, T_CB_plane, T_WB_plane = board_poses(br, rngs["render"], n_views - 1, camera.T_WC, target + [0, 0, 0.01])
    plane_index = len(poses) // 2
    poses.insert(plane_index, T_CB_plane)
    t_cap, stamp = frame_times(scn, rngs["frames"], latency)
    n = min(len(poses), len(t_cap))
    stamp_ns, cap_ns = to_ns(scn, stamp[:n]), to_ns(scn, t_cap[:n])
    boards = []
    with SessionWriter(out, rig=make_rig(scn), imu_sensor=make_imu_sensor(scn, T_TS), camera=camera,
                       frames=scn.frames, video_fps=fps, force=force) as w:
        w.add_imu(t_ns, gyr, acc)
        w.add_truth(t_ns, p, q_WT, v, b_w, b_a)
        sink = FrameSink(w)
        idx = range(n) if progress is None else progress(range(n), total=n, desc="simulate chessboard", unit="frame")
        try:
            for k in idx:
                light = (rngs["render"].uniform(0.75, 0.95), rngs["render"].uniform(-0.15, 0.15),
                         rngs["render"].uniform(-0.15, 0.15))
                img = br.render(poses[k], light)
                if not scn.color:
                    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
                sink.put(int(stamp_ns[k]), img)
                boards.append({"frame": k, "t_ns": int(stamp_ns[k]), "t_capture_ns": int(cap_ns[k]),
                               "plane_view": k == plane_index, "T_CB": matrix(poses[k]),
                               "T_WB": matrix(camera.T_WC @ poses[k])})
        finally:
            sink.close()
    write_sim_truth(
        out, scenario=scn, seed=seed, camera=camera, latency_s=latency, imu_model=model, T_TS=T_TS, events=[],
        welder={},
        extra={"board": {"cols": int(scn.board_cols), "rows": int(scn.board_rows),
                         "square_m": float(scn.board_square_m),
                         "frame": "x along a row of inner corners, y down the columns, z into the board; "
                                  "object point (i*s, j*s, 0)"},
               "plane_view_frame": int(plane_index), "T_WB_plane": matrix(T_WB_plane), "boards": boards},
    )
    return out
