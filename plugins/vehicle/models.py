"""The vehicle's three models, written as ODEs (:mod:`mgmpc.ode`).

Kinematic bicycle (nonlinear; wheelbase ``L``)::

    dpx/dt = v cos(psi),  dpy/dt = v sin(psi),  dpsi/dt = v tan(delta) / L,
    dv/dt = a,            ddelta/dt = omega

states ``(px, py, psi, v, delta)`` (m, m, rad, m/s, rad), inputs acceleration ``a`` (m/s^2) and
steering rate ``omega`` (rad/s). Point mass: ``d(px, vx, py, vy)/dt = (vx, ax, vy, ay)``. Single
integrator: ``d(px, py)/dt = (vx, vy)``. The bicycle is discretised by RK4 (default 2 substeps),
the two linear models by exact zero-order hold, each for its stage's ``dt``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import casadi as ca
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.model import Model
from mgmpc.ode import ODE, Discretisation

__all__ = ["Bicycle", "PointMass", "SingleIntegrator", "bicycle_ode", "point_mass_ode",
           "single_integrator_ode"]


def bicycle_ode(wheelbase: float = 2.7) -> ODE:
    """The kinematic bicycle.

    Parameters
    ----------
    wheelbase : float
        Distance between the axles in metres.

    Returns
    -------
    ODE
    """
    def rhs(x: Any, u: Any, p: dict[str, Any]) -> Any:
        psi, v, delta = x[2], x[3], x[4]
        return ca.vertcat(v * ca.cos(psi), v * ca.sin(psi), v * ca.tan(delta) / p["L"], u[0], u[1])

    return ODE("vehicle-bicycle", ("px", "py", "psi", "v", "delta"), ("a", "omega"), rhs,
               parameters={"L": wheelbase})


def point_mass_ode() -> ODE:
    """The planar double integrator ``(px, vx, py, vy)`` with accelerations ``(ax, ay)``.

    Returns
    -------
    ODE
    """
    return ODE("vehicle-point-mass", ("px", "vx", "py", "vy"), ("ax", "ay"),
               lambda x, u, p: ca.vertcat(x[1], u[0], x[3], u[1]))


def single_integrator_ode() -> ODE:
    """The planar single integrator ``(px, py)`` with velocities ``(vx, vy)``.

    Returns
    -------
    ODE
    """
    return ODE("vehicle-single-integrator", ("px", "py"), ("vx", "vy"), lambda x, u, p: u)


class _Sampled(BaseModel):
    model_config = ConfigDict(extra="forbid")
    dt: float = Field(default=0.2, gt=0, allow_inf_nan=False, description="sampling time, s")


class Bicycle:
    """Plugin ``model:vehicle-bicycle``."""

    class Params(_Sampled):
        """Sampling time, wheelbase (m) and the discretisation (default RK4, 2 substeps)."""

        wheelbase: float = Field(default=2.7, gt=0, allow_inf_nan=False)
        discretisation: Discretisation = Field(
            default_factory=lambda: Discretisation(method="rk4", substeps=2))

    @staticmethod
    def create(params: Bicycle.Params) -> Model:
        """Discretise the bicycle for ``params.dt``."""
        return bicycle_ode(params.wheelbase).discretise(params.dt, params.discretisation)


class _LinearPlugin:
    """A linear vehicle model plugin: one ODE, discretised for the stage's ``dt``."""

    ode: ClassVar[Callable[[], ODE]]

    class Params(_Sampled):
        """Sampling time and the discretisation (default exact ZOH)."""

        discretisation: Discretisation = Field(default_factory=Discretisation)

    @classmethod
    def create(cls, params: _LinearPlugin.Params) -> Model:
        """Discretise the ODE for ``params.dt``."""
        return cls.ode().discretise(params.dt, params.discretisation)


class PointMass(_LinearPlugin):
    """Plugin ``model:vehicle-point-mass``."""

    ode = staticmethod(point_mass_ode)


class SingleIntegrator(_LinearPlugin):
    """Plugin ``model:vehicle-single-integrator``."""

    ode = staticmethod(single_integrator_ode)
