"""The projection between the robot's models (Assumption 2.1).

Choice: ``z(k_s) = (px, py)(k_s)`` and ``v(k_s) = (vx, vy)(k_s)``, the detailed velocities *at* the
switch. Why: the coarse model moves the position by ``dt * v`` and the detailed one by
``dt * (vx, vy)`` of the current state, so with this choice the first coarse step reproduces the
detailed position successor exactly, whatever ``u(k_s)`` is; the alternative ``v = vx + dt/m Fx``
(the velocity after the switch input) would make the first coarse position step disagree with the
detailed one. The map is linear and surjective (a right inverse: ``x = (z_x, v_x, z_y, v_y)``,
``u = 0``), and it does not depend on ``u``; the price is that ``u(k_s)`` is free in the OCP, which
is exactly where the proof of Proposition 3.2 needs the transition option ``exact_shift``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from mgmpc.errors import ModelError
from mgmpc.model import Model
from mgmpc.plugins.linear import select_projection
from mgmpc.projection import LinearProjection

__all__ = ["RobotProjection"]


class RobotProjection:
    """Plugin ``projection:robot``: positions to positions, velocities to coarse inputs."""

    class Params(BaseModel):
        """No parameters."""

        model_config = ConfigDict(extra="forbid")

    @staticmethod
    def create(params: RobotProjection.Params, source: Model, target: Model) -> LinearProjection:
        """``(x, u) -> ((px, py), (vx, vy))``; both models must share one sampling time."""
        if abs(source.dt - target.dt) > 1e-12:
            raise ModelError(
                f"projection 'robot': v(ks) = (vx, vy)(ks) reproduces the detailed position step only "
                f"when both models use the same dt, found {source.dt:g} s ('{source.name}') and "
                f"{target.dt:g} s ('{target.name}'); use equal dt or the 'select' projection."
            )
        return select_projection("robot", source, target, ["px", "py"], ["vx", "vy"])
