"""``sim`` / ``sim:SCENARIO?seed=N&speed=1&...``: the simulator streamed in real time.

The simulator writes a whole session quickly; this source simulates into a
temporary folder on its own thread (state ``connecting`` meanwhile), then plays it
back at ``speed`` (default 1, real time) exactly as ``replay:`` does.  Any other
option is passed to :func:`weldsense.sim.simulate` as an override (numbers parsed).
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from pathlib import Path

from .replay import ReplaySource

DEFAULT_SCENARIO = None  # the simulator's default


def _value(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


class SimSource(ReplaySource):
    """A live stand-in: like a camera, its frames may go untracked when the engine falls behind
    (the skipped stamps are recorded, so the pass still reprocesses to what was shown);
    ``sim?...&exact=1`` tracks every frame, however late."""

    def __init__(self, spec: str, scenario: str | None = None, seed: int = 0, speed: float = 1.0,
                 overrides: dict | None = None, **kw):
        self.scenario = scenario
        self.seed = int(seed)
        over = dict(overrides or {})
        exact = str(over.pop("exact", "0")).lower() in ("1", "true", "yes")
        self.overrides = {k: _value(str(v)) for k, v in over.items()}
        self._tmp = Path(tempfile.mkdtemp(prefix="weldsense-sim-"))
        # the folder goes when the source ends or is stopped (close), else when it is
        # collected or the process exits; a pass recorded from it re-encodes frames whose
        # file is gone, so nothing recorded depends on it
        self._remove = weakref.finalize(self, shutil.rmtree, self._tmp, ignore_errors=True)
        session = self._simulate()
        super().__init__(spec, session, speed=speed, **kw)
        self.exact = exact

    def _simulate(self):
        from ...session.reader import load_session
        from ...sim import simulate
        from ...sim.scenarios import SCENARIOS

        scenario = self.scenario or next(iter(SCENARIOS))
        self.scenario = scenario
        out = simulate(scenario, seed=self.seed, out=self._tmp / "session", **self.overrides)
        return load_session(out)

    def close(self) -> None:
        if self._done or self.stopped:
            self._remove()
