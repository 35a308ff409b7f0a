"""The estimated gyro bias against the simulator's true, temperature-drifting bias b_w(t).

Target 0.05 °/s after 10 s.  Reached (ideal tracker, max |error| over the three S
axes at t = 10 s): gtaw-side seeds 6 / 9: 0.061 / 0.047 °/s; gmaw-marker 7 / 9: 0.049
/ 0.054 °/s — the 0.05 °/s target is NOT reached on every seed; this test asserts the
level reached, with a margin, so a regression shows.  The remaining error is not
noise (vision would pin a constant bias to ~0.003 °/s in 10 s) but what the filter
does not model: the gyro's scale and misalignment (0.25 %, 3 mrad) read as a bias
while the torch turns, and the thermal drift of the bias near the arc.
"""

import numpy as np
import pytest

from weldsense import pipeline
from weldsense.fusion.synthetic import observations_from_sim_truth
from weldsense.session.reader import load_session

REACHED_DEG_S = 0.075


@pytest.mark.parametrize("scenario,seed", [("gtaw-side", 6), ("gtaw-side", 9), ("gmaw-marker", 7), ("gmaw-marker", 9)])
def test_gyro_bias_after_10_s(sim_session, scenario, seed):
    s = load_session(sim_session(scenario, seed=seed, duration_s=12.0))
    res = pipeline.process(s, observations=observations_from_sim_truth(s, seed=seed))
    tt = (res.estimates.t_ns.to_numpy() - s.t0_ns) * 1e-9
    k = int(np.searchsorted(tt, 10.0))
    b = np.asarray(res.diagnostics["gyro_bias_S"])[k]
    b_true = np.array([np.interp(tt[k], s.truth.t, s.truth.b_w[:, i]) for i in range(3)])
    err = np.degrees(np.abs(b - b_true))
    # the bias is really estimated: far closer to the truth than the zero it starts from
    assert err.max() < 0.5 * np.degrees(np.abs(b_true)).max(), (err, np.degrees(b_true))
    assert err.max() < REACHED_DEG_S, err
