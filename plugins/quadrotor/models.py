"""The planar quadrotor as an ODE (:mod:`mgmpc.ode`), and its projection to a point mass.

States ``(x, z, theta, vx, vz, omega)`` (m, m, rad, m/s, m/s, rad/s), inputs the two rotor
thrusts ``(T1, T2)`` (N); mass ``m``, moment of inertia ``I``, arm ``l``, gravity ``g``::

    dx/dt = vx,  dz/dt = vz,  dtheta/dt = omega,
    dvx/dt = -(T1 + T2) sin(theta) / m,  dvz/dt = (T1 + T2) cos(theta) / m - g,
    domega/dt = (T2 - T1) l / I

The coarse model is a point mass ``(x, vx, z, vz)`` with accelerations ``(ax, az)`` (for example
the generic ``model:linear-ode`` with exact ZOH); the projection keeps position and velocity and
maps the thrusts to the acceleration they produce at the switch:
``ax = -(T1 + T2) sin(theta) / m``, ``az = (T1 + T2) cos(theta) / m - g``. Its right inverse:
``F = m |(ax, az + g)|``, ``theta = atan2(-ax, az + g)``, ``T1 = T2 = F / 2``, ``omega = 0``.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.errors import ModelError
from mgmpc.model import Model
from mgmpc.ode import ODE, Discretisation
from mgmpc.projection import Projection

__all__ = ["PlanarQuadrotor", "QuadrotorToPointMass", "quadrotor_ode"]

STATES = ("x", "z", "theta", "vx", "vz", "omega")
POINT_MASS = ("x", "vx", "z", "vz")


def quadrotor_ode(m: float = 0.5, inertia: float = 0.01, arm: float = 0.15, g: float = 9.81) -> ODE:
    """The planar quadrotor.

    Parameters
    ----------
    m : float
        Mass in kg.
    inertia : float
        Moment of inertia about the rotor axis' normal, kg m^2.
    arm : float
        Distance of each rotor from the centre, m.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    ODE
    """
    def rhs(x: Any, u: Any, p: dict[str, Any]) -> Any:
        th, F = x[2], u[0] + u[1]
        return ca.vertcat(x[3], x[4], x[5], -F * ca.sin(th) / p["m"], F * ca.cos(th) / p["m"] - p["g"],
                          (u[1] - u[0]) * p["l"] / p["I"])

    return ODE("planar-quadrotor", STATES, ("T1", "T2"), rhs,
               parameters={"m": m, "I": inertia, "l": arm, "g": g})


class PlanarQuadrotor:
    """Plugin ``model:planar-quadrotor``."""

    class Params(BaseModel):
        """Sampling time, physical parameters and the discretisation (default RK4, 2 substeps)."""

        model_config = ConfigDict(extra="forbid")
        dt: float = Field(default=0.1, gt=0, allow_inf_nan=False)
        m: float = Field(default=0.5, gt=0, allow_inf_nan=False)
        inertia: float = Field(default=0.01, gt=0, allow_inf_nan=False)
        arm: float = Field(default=0.15, gt=0, allow_inf_nan=False)
        g: float = Field(default=9.81, ge=0, allow_inf_nan=False)
        discretisation: Discretisation = Field(
            default_factory=lambda: Discretisation(method="rk4", substeps=2))

    @staticmethod
    def create(params: PlanarQuadrotor.Params) -> Model:
        """Discretise the quadrotor for ``params.dt``."""
        ode = quadrotor_ode(params.m, params.inertia, params.arm, params.g)
        return ode.discretise(params.dt, params.discretisation)


class QuadrotorToPointMass:
    """Plugin ``projection:quadrotor-point-mass``."""

    class Params(BaseModel):
        """No parameters (mass and gravity are the quadrotor model's)."""

        model_config = ConfigDict(extra="forbid")

    @staticmethod
    def create(params: QuadrotorToPointMass.Params, source: Model, target: Model) -> Projection:
        """The map of the module docstring."""
        if tuple(source.states) != STATES or tuple(target.states) != POINT_MASS:
            raise ModelError(
                f"projection 'quadrotor-point-mass': expected the states {list(STATES)} -> "
                f"{list(POINT_MASS)}, found {list(source.states)} -> {list(target.states)}."
            )
        m, g = float(source.parameters["m"]), float(source.parameters["g"])

        def fn(x: Any, u: Any) -> tuple[Any, Any]:
            F = u[0] + u[1]
            return (ca.vertcat(x[0], x[3], x[1], x[4]),
                    ca.vertcat(-F * ca.sin(x[2]) / m, F * ca.cos(x[2]) / m - g))

        def lift(z: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            F = m * float(np.hypot(v[0], v[1] + g))
            th = float(np.arctan2(-v[0], v[1] + g))
            return np.array([z[0], z[2], th, z[1], z[3], 0.0]), np.array([F / 2, F / 2])

        return Projection("quadrotor-point-mass", source, target, fn, lift=lift)
