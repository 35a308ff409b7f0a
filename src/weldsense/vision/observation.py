"""One vision observation of the torch: what the trackers return and fusion consumes.

All pixel quantities are in the *distorted* image (as captured).  ``tip_W`` is
the tip on the side plane y = 0 of W (metres), found by intersecting the
undistorted ray through ``tip_uv`` with that plane; it is None when the
camera's pose T_WC is unknown.  ``pose_WT``/``pose_cov`` are filled in marker
mode only (6x6 covariance of [rotation vector (rad); translation (m)], both
expressed in W).

A frame is *good* (:attr:`Observation.is_good`) when ``quality >= GOOD_QUALITY``
(0.5).  The trackers lower the quality below that whenever they see a flash,
an occlusion, smoke, foreshortening (features lost, METHODS.md V9) or an
ambiguous marker pose, and put the cause in ``reason``.

The tip has its own honesty, in ``diagnostics["tip_sigma_px"]`` (1-σ uncertainty of
``tip_uv``, px) and ``diagnostics["tip_quality"]`` (how it was got, see
:mod:`weldsense.vision.silhouette`).  A frame is *tip-good*
(:attr:`Observation.tip_is_good`) when it is good and ``tip_sigma_px <=
TIP_GOOD_SIGMA_PX`` (1 px): the tip was measured, not placed — in the silhouette
tracker only where the electrode's end is seen and tracked on the rigid torch.  A
tip-good tip is within about 1 px RMS of the truth and never more than 3 px
(3 σ) off; a tip placed under the arc's glare (σ >= 3 px) never is tip-good.

The silhouette tracker also reports where the torch's body ends by its grey step
(``diagnostics["body_end_uv"]``, its σ along the axis ``body_end_sigma_px`` and the
undistorted ray through it in W, ``body_end_ray_W``): unlike the silhouette's threshold
end it does not move under the arc's glow, so the fusion can carry a tip measured before
the arc through it on the rigid torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: quality at or above which an observation counts as good (see Observation.is_good).
GOOD_QUALITY = 0.5

#: tip σ (px) at or below which a good observation's tip is tip-good (Observation.tip_is_good).
TIP_GOOD_SIGMA_PX = 1.0

#: the values ``Observation.reason`` may take ("" = nothing wrong).
REASONS = ("", "flash", "occlusion", "smoke", "features_lost", "not_found", "ambiguous")


@dataclass
class Observation:
    """The torch as one camera frame shows it."""

    t: float  # s, the frame's stamp as given to update()
    axis_uv: np.ndarray  # (2,) unit vector, image direction tail -> tip
    angle_rad: float  # atan2(axis_v, axis_u), distorted image
    tip_uv: np.ndarray  # (2,) px
    tail_uv: np.ndarray  # (2,) px
    tip_W: np.ndarray | None = None  # (3,) m, tip on the plane y = 0 of W, or None
    pose_WT: np.ndarray | None = None  # (4,4) torch pose in W (marker mode)
    pose_cov: np.ndarray | None = None  # (6,6) [rotvec; translation] in W (marker mode)
    quality: float = 1.0  # [0, 1]
    reason: str = ""  # one of REASONS
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def is_good(self) -> bool:
        """quality >= GOOD_QUALITY (0.5): fusion may trust the angle and the tip."""
        return bool(self.quality >= GOOD_QUALITY)

    @property
    def tip_is_good(self) -> bool:
        """is_good and diagnostics["tip_sigma_px"] <= TIP_GOOD_SIGMA_PX (1 px): the tip was
        measured to about a pixel (False when the tracker gives no tip σ)."""
        sig = (self.diagnostics or {}).get("tip_sigma_px")
        return bool(self.is_good and sig is not None and sig <= TIP_GOOD_SIGMA_PX)

    @property
    def angle_deg(self) -> float:
        return float(np.degrees(self.angle_rad))
