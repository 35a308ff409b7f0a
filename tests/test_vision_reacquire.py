"""Finding the torch again after it was lost (a flash at arc-on, smoke, the arc's light).

On these passes the tracker, once lost, searched the whole frame with thresholds from the
histogram, where the dark torch is too small a part to make a peak of its own, and took the
arc's bright glow for the torch: 10 % of the frames good in the second quarter.  A lost search
now tries the learned polarity and threshold first.
"""

import numpy as np
import pandas as pd
import pytest


# seed 2: under the arc's glare the sweep line disagreed with the edge fit by 4-6° and the
# frames were flagged although their axis was right (29 % good in the second quarter); seed
# 13: a glove over the handle turned the edge fit by 0.5° for seconds (0.35° RMS)
@pytest.mark.parametrize("seed", [2, 3, 7, 13])
def test_torch_found_again_after_it_was_lost(tracked, seed):
    path, obs = tracked("gtaw-side", seed=seed, duration_s=20.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    assert len(obs) == len(truth)
    good, err = [], []
    for i, ob in enumerate(obs):
        ok = ob is not None and ob.is_good
        good.append(ok)
        if ok:
            err.append(np.degrees((ob.angle_rad - truth.axis_angle_rad[i] + np.pi) % (2 * np.pi) - np.pi))
    good = np.array(good)
    n = len(good)
    quarters = [good[k * n // 4 : (k + 1) * n // 4].mean() for k in range(4)]
    # no quarter of the pass mostly lost (the glove sliding down the handle cuts the torch:
    # its straight outline still gives the axis; before, these quarters were 45-67 % good)
    assert min(quarters) >= 0.6, quarters
    err = np.asarray(err)
    assert np.sqrt(np.mean(err**2)) < 0.3 and not np.any(np.abs(err) > 5.0)


@pytest.mark.parametrize("seed", [2, 12])
def test_a_torch_turned_toward_the_camera_while_lost_is_not_learned(tracked, seed):
    """dropouts: the torch turns toward the camera (features lost) after it was lost to smoke;
    its nearly straight outline is then off the axis by 12-15 deg.  The length the tracker
    expects is learned only from a torch tracked without a break (seed 2), and a weak candidate
    found after a loss must be clearly straight (seed 12), so none of those frames is good."""
    path, obs = tracked("dropouts", seed=seed, duration_s=20.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    assert len(obs) == len(truth)
    err, n = [], 0
    for i, ob in enumerate(obs):
        n += 1
        if ob is not None and ob.is_good:
            err.append(np.degrees((ob.angle_rad - truth.axis_angle_rad[i] + np.pi) % (2 * np.pi) - np.pi))
    err = np.asarray(err)
    assert len(err) >= 0.4 * n
    assert not np.any(np.abs(err) > 5.0), np.sort(np.abs(err))[-5:]
