"""Finding the torch again after it was lost (a flash at arc-on, smoke, the arc's light).

On these passes the tracker, once lost, searched the whole frame with thresholds from the
histogram, where the dark torch is too small a part to make a peak of its own, and took the
arc's bright glow for the torch: 10 % of the frames good in the second quarter.  A lost search
now tries the learned polarity and threshold first.
"""

import numpy as np
import pandas as pd
import pytest

from weldsense.session.reader import load_session
from weldsense.vision import TorchTracker


@pytest.mark.parametrize("seed", [3, 7])
def test_torch_found_again_after_it_was_lost(sim_session, seed):
    path = sim_session("gtaw-side", seed=seed, duration_s=20.0)
    s = load_session(path)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    tr = TorchTracker(s.camera, mode="silhouette", rig=s.rig)
    good, err = [], []
    for i, (t, img) in enumerate(s.frames()):
        ob = tr.update(img, float(t))
        ok = ob is not None and ob.is_good
        good.append(ok)
        if ok:
            err.append(np.degrees((ob.angle_rad - truth.axis_angle_rad[i] + np.pi) % (2 * np.pi) - np.pi))
    good = np.array(good)
    n = len(good)
    quarters = [good[k * n // 4 : (k + 1) * n // 4].mean() for k in range(4)]
    assert min(quarters) >= 0.4, quarters  # no quarter of the pass mostly lost
    err = np.asarray(err)
    assert np.sqrt(np.mean(err**2)) < 0.3 and not np.any(np.abs(err) > 5.0)
