"""Shared fixtures: the real data in ../shared/data and cached simulator sessions."""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Tests (and the commands they start) never write into the user's own pass history; the
# stand-in goes when the run ends.
_HISTORY = tempfile.mkdtemp(prefix="weldsense-test-history-")
atexit.register(shutil.rmtree, _HISTORY, True)
os.environ["WELDSENSE_HISTORY"] = str(Path(_HISTORY) / "history.db")


def shared_data_dir() -> Path:
    """../shared/data beside the checkout (override with WELDSENSE_SHARED_DATA)."""
    env = os.environ.get("WELDSENSE_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = shared_data_dir()
    if not d.is_dir():
        raise FileNotFoundError(f"real test data not found at {d} (set WELDSENSE_SHARED_DATA)")
    return d


@pytest.fixture(scope="session")
def sim_session(tmp_path_factory):
    """Factory: ``sim_session("gtaw-side", seed=1, **overrides)`` -> session folder Path.

    Sessions are simulated once per test run and cached by their arguments, so
    several test modules can share an expensive scenario — also across pytest-xdist's
    workers: the sessions live in the run's common temporary folder, each simulated by the
    first worker that needs it while the others wait on its lock (filelock, as
    pytest-xdist documents for session fixtures run once).
    """
    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "sim-cache"
    root.mkdir(exist_ok=True)
    cache: dict = {}

    def make(scenario: str, seed: int = 0, **overrides) -> Path:
        key = (scenario, seed, tuple(sorted(overrides.items())))
        if key not in cache:
            from weldsense.sim import simulate

            tag = hashlib.sha1(repr(key).encode()).hexdigest()[:12]
            folder = root / f"sim-{scenario}-{seed}-{tag}"
            with FileLock(str(folder) + ".lock"):
                if not (folder / "done").exists():
                    shutil.rmtree(folder, ignore_errors=True)  # a worker's half-written one
                    simulate(scenario, seed=seed, out=folder / "session", **overrides)
                    (folder / "done").touch()
            cache[key] = folder / "session"
        return cache[key]

    return make


@pytest.fixture(scope="session")
def tracked(sim_session):
    """Factory: ``tracked("gtaw-side", seed=2, **overrides)`` -> (session folder, observations):
    every frame of the simulated session through one TorchTracker in the session's own
    vision mode (weld.yaml: silhouette, or marker for gmaw-marker), in frame order (None
    where nothing was found) — once per test run, for the tests that judge the tracker and
    those that fuse its output."""
    cache: dict = {}

    def make(scenario: str, seed: int = 0, **overrides):
        key = (scenario, seed, tuple(sorted(overrides.items())))
        if key not in cache:
            from weldsense.session.reader import load_session
            from weldsense.vision import TorchTracker

            path = sim_session(scenario, seed=seed, **overrides)
            s = load_session(path)
            tr = TorchTracker(s.camera, mode=s.rig.vision_mode or "silhouette", rig=s.rig)
            cache[key] = (path, [tr.update(img, float(t)) for t, img in s.frames()])
        return cache[key]

    return make
