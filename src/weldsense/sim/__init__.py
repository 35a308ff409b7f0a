"""The simulator: synthetic welding sessions with ground truth (writes session folders).

    from weldsense.sim import simulate
    simulate("gtaw-side", seed=1, out="session", duration_s=8)
    # the same IMU held still in several orientations, to calibrate it with
    simulate("imu-static", seed=1, out="calib", imu_unit=imu_unit_of("session"))

Scenarios live in :data:`weldsense.sim.scenarios.SCENARIOS`; see docs/simulator.md.
"""

from .run import simulate
from .scenarios import SCENARIOS, Scenario
from .truth_files import imu_unit_of

__all__ = ["simulate", "SCENARIOS", "Scenario", "imu_unit_of"]
