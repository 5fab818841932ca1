"""Robot models of Section IV: the detailed double integrator (5) and the coarse single integrator (6)."""

from __future__ import annotations

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.model import LinearModel, Model

__all__ = ["RobotDetailed", "RobotCoarse", "RobotDrag", "detailed_model", "coarse_model", "drag_model"]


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


def drag_model(m: float = 0.5, dt: float = 0.5, drag: float = 0.05) -> Model:
    """A nonlinear detailed robot: the double integrator with quadratic drag on each velocity.

    ``v+ = v + dt/m (F - drag * v * |v|)``, positions as in (5). Same names as the linear model, so
    the robot projection and the coarse model work unchanged.
    """
    def f(x, u):  # noqa: ANN001, ANN202 - numbers or CasADi symbols
        px, vx, py, vy = x[0], x[1], x[2], x[3]
        ax = (u[0] - drag * vx * ca.fabs(vx)) / m
        ay = (u[1] - drag * vy * ca.fabs(vy)) / m
        return ca.vertcat(px + dt * vx, vx + dt * ax, py + dt * vy, vy + dt * ay)

    return Model("robot-drag", ("px", "vx", "py", "vy"), ("Fx", "Fy"), dt, f,
                 parameters={"m": m, "dt": dt, "drag": drag})


class RobotDrag:
    """Plugin ``model:robot-drag``: the detailed robot with quadratic drag (nonlinear)."""

    class Params(BaseModel):
        """Mass (kg), sampling time (s) and drag coefficient (N s^2/m^2)."""

        model_config = ConfigDict(extra="forbid")
        m: float = Field(default=0.5, gt=0)
        dt: float = Field(default=0.5, gt=0)
        drag: float = Field(default=0.05, ge=0)

    @staticmethod
    def create(params: RobotDrag.Params) -> Model:
        """The nonlinear double integrator."""
        return drag_model(params.m, params.dt, params.drag)
