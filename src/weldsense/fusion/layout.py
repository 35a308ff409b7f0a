"""Where each number lives in the flat state and coefficient arrays of the kernels.

The compiled kernels (:mod:`.kernels`) keep the whole filter in one float64
array ``s`` (so saving and restoring a state is one copy) and read every
setting and the rig/camera geometry from one float64 array ``c`` packed once
by :func:`weldsense.fusion.estimator.pack_coefficients`.  Module-level ints
are compile-time constants for numba.
"""

NE = 9  # dimension of the attitude error state [δθ, δb, δḃ]

# ---- state s -----------------------------------------------------------------------
Q = 0  # q_WT [w, x, y, z]
BG = 4  # gyro bias, expressed in T (b_T = R_TS b_S), rad/s
BD = 7  # gyro-bias rate ḃ in T, rad/s² (stays 0 with gyro_bias_rate_walk = 0)
PA = 10  # NE x NE covariance of [δθ (T), δb_g (T), δḃ_g (T)], row-major
P = 91  # tip position in W, m
V = 94  # tip velocity in W, m/s
BA = 97  # accelerometer bias in W (absorbs gravity leaking through tilt errors), m/s²
PP = 100  # 3 blocks of 3x3: covariance of [p_i, v_i, ba_i] for world axis i
T_LAST = 127  # time of the last IMU sample, s (NaN before the first)
ACC_SUM = 128  # Σ f_T since the last gravity update (3)
N_ACC = 131  # number of samples in ACC_SUM
GYR_SUM = 132  # Σ ω_T (raw, bias not removed) since the last gravity update (3)
RS_CUR = 135  # rest detector, the block being summed: Σ ω_T raw (3), Σ |ω_T|², Σ f_T (3), Σ |f_T|² (8)
OMEGA = 143  # last bias-corrected ω_T (3), for extrapolating to a frame's time
HV = 146  # vision health probabilities [good, degraded, lost]
HI = 149  # IMU health probabilities [good, degraded, lost]
INIT = 152  # 0 nothing, 1 tilt from gravity, 2 heading fixed by vision
T_VIS = 153  # time of the last accepted vision update, s (−inf: never)
FLAGS = 154  # bits of settings.FLAG_NAMES at the last IMU sample
POS_INIT = 155  # 1 once the tip filter has been seeded by a vision tip
T_GRAV = 156  # time of the last gravity update
NIS_G = 157  # last gravity NIS
T_FRAME = 158  # time of the last frame event (any quality)
T_TIP = 159  # time of the last vision tip update
VS = 160  # tip velocity smoothed over ~0.5 s (3), the coasting velocity
BPREV = 164  # gyro bias at the previous gravity step (3), for the drift-rate health check
WPREV = 168  # last raw ω_T sample (3), for the rate at the sample's instant
W_GRAV = 171  # ω_T at the instant of the last gravity update (3): the window's start
CENT_SUM = 174  # Σ ω × (ω × r) (bias-corrected ω_T, r the IMU's lever from the tip) since then (3)
RIG = 177  # rigid tip: the sums behind the learned body-end-to-tip distance D, from tips
#   whose electrode end was seen (forgotten with time), at these offsets:
RD_N, RD_W, RD_SUM, RD_VAR, RD_T = 0, 1, 2, 3, 4  # frames n, Σ w_j, Σ w_j D_j (m), Σ w_j σ_j² (m²), last frame's time (s)
RS_N = 182  # rest detector: samples in the block being summed
RS_PREV = 183  # the block before it: its 8 sums (as RS_CUR) and its count (9)
RS_T0 = 192  # start time of the block being summed, s
N_STATE = 193

# ---- flags (bit positions follow settings.FLAG_NAMES) --------------------------------
F_INIT = 1
F_VIS_USED = 2
F_VIS_REJ = 4
F_ACC_REJ = 8
F_REST = 16
F_RECOVER = 32
F_VIS_OK = 64
F_IMU_OK = 128

# ---- coefficients c --------------------------------------------------------------------
C_GYRO_NOISE = 0
C_BIAS_WALK = 1
C_INIT_TILT = 2
C_INIT_HEADING = 3
C_INIT_BIAS = 4
C_G = 5
C_GRAV_DT = 6
C_ACC_DIR = 7
C_ACC_REJ = 8
C_VIS_ANGLE = 9
C_VIS_ROT = 10
C_VIS_POS = 11
C_MIN_Q = 12
C_RECOVER = 13
C_REST_GYR = 14
C_REST_ACC = 15
C_REST_TAU = 16
C_ZR_NOISE = 17
C_TIP_ACC = 18
C_TIP_BIAS = 19
C_TIP_HOLD = 20  # s without a vision tip after which the tip coasts
C_TIP_V0 = 21
C_TIP_B0 = 22
C_AIM_PRIOR = 23
C_HSTAY = 24
C_HOK = 25
C_CHI1 = 26  # chi-square gates for 1, 2, 3 degrees of freedom
C_CHI2 = 27
C_CHI3 = 28
C_R_TS = 29  # 9: mounting rotation R_TS (S -> T), row-major
C_T_TS = 38  # 3: IMU position in T, m
C_LEN = 41  # torch length tip -> tail, m
C_HAS_CAM = 42
C_FX = 43
C_FY = 44
C_CX = 45
C_CY = 46
C_DIST = 47  # 5: k1, k2, p1, p2, k3
C_R_CW = 52  # 9: world -> camera rotation
C_T_CW = 61  # 3
C_MARKER = 64  # 1 marker mode (poses), 0 silhouette
C_USE_VIS = 65  # 0: IMU only
C_GYR_RANGE = 66  # gyro range: |ω| at or above it counts as saturated, rad/s
C_ACC_RANGE = 67  # accelerometer range, m/s²
C_HEADING_SCAN = 68  # 1: fix the heading from the first silhouette angle
C_GYRO_INTERVAL = 69  # 1: gyro sample k is the mean rate over (t_{k-1}, t_k]
C_DRIFT_MAX = 70  # gyro-bias drift rate above which the IMU looks degraded, rad/s²
C_RAY_ONLY = 71  # 1: a silhouette angle corrects only the rotation about the viewing ray
C_TIP_SIG_PX = 72  # 1: scale the tip noise by the tracker's tip_sigma_px
C_DECOUPLE_HEADING = 73  # 1: the gravity update never rotates the estimate about the vertical
C_TIP_MAX_SIG = 74  # tip_sigma_px above which a silhouette tip is not used, px
C_BIAS_RATE_WALK = 75  # random-walk density of the gyro-bias rate ḃ, rad/s²/√s
C_INIT_BIAS_RATE = 76  # prior std of ḃ, rad/s²
C_LEVER = 77  # 1: the lever arm's accelerations removed from the gravity update's specific force
C_RIGID = 78  # 1: a placed silhouette tip is replaced by the rigid torch's (body end + learned distance)
C_RIGID_TAU = 79  # s, memory of the learned distance
C_RIGID_MIN_N = 80  # frames behind the learned distance before it places tips
C_CAM_C = 81  # 3: camera centre in W, m
C_AXIS_PLANE = 84  # 1: a silhouette's axis is measured by its plane through the camera centre (O_PLANE), 0: by the angle
C_TIP_COAST_MAX = 85  # s, a tip coasting this long without a vision tip is not output (NaN); 0: always output
C_RIGID_D0 = 86  # m, the body-end-to-tip distance stated in weld.yaml (torch.body_end_to_tip_m), NaN: none
C_RIGID_D0_VAR = 87  # m², its variance (settings.rigid_tip_stated_sigma_m²)
C_RESOLVE_AMB = 88  # 1: an ambiguous marker frame may be resolved by the prediction (settings.marker_resolve_ambiguity)
N_COEF = 89

# ---- vision observation rows (batch input) ------------------------------------------
O_T = 0  # capture time on the IMU clock (stamp − time offset), s
O_KIND = 1  # 0 frame without a usable observation, 1 silhouette, 2 marker pose
O_QUAL = 2
O_ANGLE = 3
O_TIP = 4  # 3, NaN if unknown
O_QWT = 7  # 4, marker pose rotation
O_PWT = 11  # 3, marker pose translation (the tip)
O_SROT = 14  # 3, rotation std (rad) from pose_cov, NaN if none
O_SPOS = 17  # 3, translation std (m), NaN if none
O_TSIG = 20  # tracker's tip std, px (NaN: not given)
O_TQ = 21  # tracker's tip quality [0, 1] (NaN: not given)
O_TSIG_AC = 22  # tracker's tip std across the axis, px (NaN: not given, = O_TSIG)
O_PM = 23  # 3, marker pose: the marker's origin in W, m (NaN: not given)
O_SPM = 26  # 3, its std per W axis, m
O_TM = 29  # 3, the marker's origin in T (the lever from the tip), m
O_END = 32  # 3, unit ray in W through the body's end (silhouette; NaN: not found)
O_END_SIG = 35  # its std along the image axis, px
O_TMEAS = 36  # 1: the tip is this frame's measured electrode end, 0: placed (NaN: not said; tip quality >= 0.6 then counts)
O_PLANE = 37  # 3, unit normal in W of the plane through the camera centre holding the axis (silhouette; NaN: not given)
O_QWT2 = 40  # 4, marker pose: the other IPPE solution's rotation where the frame is ambiguous (NaN: not ambiguous)
O_SROT2 = 44  # 3, its rotation std (rad)
O_QRES = 47  # the frame's quality were its ambiguity resolved (NaN: not ambiguous)
O_SROTC = 48  # 3, marker pose: its rotation covariance's off-diagonals in T [01, 02, 12], rad² (NaN: O_SROT alone)
O_SROTC2 = 51  # 3, the same of the other IPPE solution
N_OBS = 54

# ---- per-IMU-sample output rows ---------------------------------------------------------
R_Q = 0  # 4
R_TIP = 4  # 3 tip in W (NaN until seeded)
R_VTIP = 7  # 3 IMU velocity in W
R_BG = 10  # 3 gyro bias in T
R_FLAGS = 13
R_PDIAG = 14  # 9 attitude covariance diagonal [δθ, δb, δḃ]
R_PPDIAG = 23  # 3 position variances
R_NISG = 26  # gravity NIS at this sample (NaN if no gravity update)
R_HV = 27  # P(vision good)
R_HI = 28  # P(IMU good)
R_BD = 29  # 3 gyro-bias rate in T, rad/s²
R_POFF = 32  # 6 off-diagonals of the attitude covariance's δθ and δb blocks: θθ 01, 02, 12, bb 01, 02, 12
R_INIT = 38  # the filter's INIT level (0 nothing, 1 tilt, 2 heading fixed by vision)
N_ROW = 39

# ---- per-frame diagnostics ------------------------------------------------------------------
D_INNOV = 0  # 3 innovation (angle: [rad, NaN, NaN]; marker: rotvec)
D_NIS = 3
D_USED = 4  # 1 used, 0 rejected/not used
D_SYMBOL = 5  # health symbol fed to the HMM (0 good, 1 degraded, 2 lost)
D_POS_INNOV = 6  # 3 tip NIS per world axis (y² / S)
D_TIP_Z = 9  # 3 tip position used as a measurement per world axis, m (NaN: axis not updated)
D_TIP_R = 12  # 3 its variance, m² (what the fixed-interval smoother re-uses)
D_RIGID = 15  # 1: the tip measurement was the rigid torch's (body end + learned distance), 0: the tracker's
D_BRANCH = 16  # an ambiguous marker frame: 0 its first IPPE solution taken, 1 the other, -1 unresolved (NaN: not ambiguous)
N_DIAG = 17
