"""The example problem files, shipped with mgmpc as ``mgmpc.examples`` (plugin kind ``example``).

Each example is registered under the entry-point group ``mgmpc.plugins`` as ``example.NAME``, so
``mgmpc run robot`` works in any installation, not only in a checkout:

>>> from mgmpc.registry import registry
>>> registry.get("example", "robot").path.name
'robot.toml'
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

__all__ = ["Example", "ROBOT", "ROBOT_FULL", "ROBOT_PAPER", "ROBOT_THREE_LEVEL", "ROBOT_THREE_STAGE",
           "ROBOT_MULTIRATE", "ROBOT_DRAG", "ROBOT_TUBE_FIRST", "ROBOT_SCENARIO", "ROBOT_SCENARIO_FULL", "ROBOT_SOFT",
           "ROBOT_NORM", "ROBOT_NORM_TERMINAL", "ROBOT_TRACKING", "BUILDING", "BUILDING_FULL", "BUILDING_TUBE",
           "BUILDING_SCENARIO", "BUILDING_TUBE_FULL", "BUILDING_SCENARIO_FULL", "VEHICLE",
           "VEHICLE_FULL", "QUADROTOR", "QUADROTOR_FULL"]


@dataclass(frozen=True)
class Example:
    """A problem file shipped with a distribution.

    Parameters
    ----------
    filename : str
        File name inside this package.
    description : str
        One line for ``mgmpc plugins``.
    """

    filename: str
    description: str

    @property
    def path(self) -> Path:
        """Where the file is on disk."""
        return Path(str(resources.files(__name__).joinpath(self.filename)))


ROBOT = Example("robot.toml", "paper Section IV: two granularities, exact shift")
ROBOT_FULL = Example("robot_full.toml", "paper Section IV baseline: detailed model only")
ROBOT_PAPER = Example("robot_paper.toml", "paper Section IV, literal formulation (u(ks) free)")
ROBOT_THREE_LEVEL = Example("robot_three_level.toml", "Section V: three granularities, one dt")
ROBOT_THREE_STAGE = Example("robot_three_stage.toml", "Section V: three stages, coarser dt = 1 s")
ROBOT_MULTIRATE = Example("robot_multirate.toml",
                          "Section V: three stages, coarser dt = 1 s pinned to whole seconds")
ROBOT_DRAG = Example("robot_drag.toml", "nonlinear detailed model (quadratic drag)")
ROBOT_TUBE_FIRST = Example("robot_tube_first.toml", "Section V: robust (tube) first stage")
ROBOT_SCENARIO = Example("robot_scenario.toml", "scenario tree on the first stage")
ROBOT_SCENARIO_FULL = Example("robot_scenario_full.toml", "full-horizon scenario tree, the do-mpc comparison")
ROBOT_SOFT = Example("robot_soft.toml", "start outside the state set, soft state constraints")
ROBOT_NORM = Example("robot_norm.toml", "Euclidean speed bound ||v||_2 <= 1.5 (second-order cone)")
ROBOT_NORM_TERMINAL = Example("robot_norm_terminal.toml",
                              "Euclidean speed bound and a Euclidean ball terminal set")
ROBOT_TRACKING = Example("robot_tracking.toml", "tracking a moving target (reference by time)")
BUILDING = Example("building.toml", "thermal zone: 3R3C detailed, lumped coarse, comfort windows")
BUILDING_FULL = Example("building_full.toml", "thermal zone baseline: 3R3C model only")
BUILDING_TUBE = Example("building_tube.toml", "thermal zone, outdoor temperature under a tube")
BUILDING_SCENARIO = Example("building_scenario.toml", "thermal zone, outdoor temperature scenario tree")
BUILDING_TUBE_FULL = Example("building_tube_full.toml", "baseline of building_tube: 3R3C tube stage only")
BUILDING_SCENARIO_FULL = Example("building_scenario_full.toml", "baseline of building_scenario: 3R3C tree only")
VEHICLE = Example("vehicle.toml", "road vehicle: bicycle, point mass, single integrator; lane closures")
VEHICLE_FULL = Example("vehicle_full.toml", "road vehicle baseline: kinematic bicycle only")
QUADROTOR = Example("quadrotor.toml", "planar quadrotor (6 states) and point mass; climb over a wall")
QUADROTOR_FULL = Example("quadrotor_full.toml", "planar quadrotor baseline: 6-state model only")
