"""Robot models of Section IV: the detailed double integrator (5) and the coarse single integrator (6)."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.model import LinearModel

__all__ = ["RobotDetailed", "RobotCoarse", "detailed_model", "coarse_model"]


def detailed_model(m: float = 0.5, dt: float = 0.5) -> LinearModel:
    """States ``(px, vx, py, vy)``, inputs ``(Fx, Fy)``; ``x+ = A x + B u`` as in (5)."""
    A = np.array([[1, dt, 0, 0], [0, 1, 0, 0], [0, 0, 1, dt], [0, 0, 0, 1]], float)
    B = np.array([[0, 0], [dt / m, 0], [0, 0], [0, dt / m]], float)
    return LinearModel("robot-detailed", ("px", "vx", "py", "vy"), ("Fx", "Fy"), dt, A, B,
                       parameters={"m": m, "dt": dt})


def coarse_model(dt: float = 0.5) -> LinearModel:
    """States ``(px, py)``, inputs ``(vx, vy)``; ``z+ = z + dt v`` as in (6)."""
    return LinearModel("robot-coarse", ("px", "py"), ("vx", "vy"), dt, np.eye(2), dt * np.eye(2),
                       parameters={"dt": dt})


class RobotDetailed:
    """Plugin ``model:robot-detailed``: mass ``m`` (kg) and sampling time ``dt`` (s)."""

    class Params(BaseModel):
        """Physical parameters (the paper: m = 0.5 kg, dt = 0.5 s)."""

        model_config = ConfigDict(extra="forbid")
        m: float = Field(default=0.5, gt=0)
        dt: float = Field(default=0.5, gt=0)

    @staticmethod
    def create(params: RobotDetailed.Params) -> LinearModel:
        """The double integrator."""
        return detailed_model(params.m, params.dt)


class RobotCoarse:
    """Plugin ``model:robot-coarse``: the single integrator with sampling time ``dt``."""

    class Params(BaseModel):
        """Sampling time (the paper: 0.5 s)."""

        model_config = ConfigDict(extra="forbid")
        dt: float = Field(default=0.5, gt=0)

    @staticmethod
    def create(params: RobotCoarse.Params) -> LinearModel:
        """The single integrator."""
        return coarse_model(params.dt)
