"""The projection between the building's models: keep the air temperature.

``z = T_air`` and ``Q`` = the heat that makes the lumped model take the 3R3C model's air step
(:func:`mgmpc.plugins.successor.successor_projection` with ``keep = ["T_air"]``): the first coarse
step reproduces the detailed air temperature whatever the wall and slab temperatures are, and
``Q`` contains the heater power and what the wall, the slab and the outside exchange with the air
during the step.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from mgmpc.model import Model
from mgmpc.plugins.successor import successor_projection
from mgmpc.projection import LinearProjection

__all__ = ["BuildingAirProjection"]


class BuildingAirProjection:
    """Plugin ``projection:building-air``."""

    class Params(BaseModel):
        """No parameters."""

        model_config = ConfigDict(extra="forbid")

    @staticmethod
    def create(params: BuildingAirProjection.Params, source: Model, target: Model) -> LinearProjection:
        """``(x, u) -> (T_air, Q)``; both models linear with one sampling time."""
        return successor_projection("building-air", source, target, ["T_air"])
