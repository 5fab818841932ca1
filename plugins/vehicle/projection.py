"""The projection from the kinematic bicycle to the point mass.

``z = (px, v cos(psi), py, v sin(psi))``: position and velocity vector; ``(ax, ay)``: the
bicycle's acceleration vector at the switch, the time derivative of ``(v cos psi, v sin psi)``::

    ax = a cos(psi) - v sin(psi) * v tan(delta) / L
    ay = a sin(psi) + v cos(psi) * v tan(delta) / L

Nonlinear, and surjective where ``v > 0``: the right inverse takes ``v = |(vx, vy)|``,
``psi = atan2(vy, vx)``, ``a`` the tangential and ``v^2 tan(delta) / L`` the normal component of
``(ax, ay)``, ``omega = 0``. The point mass then goes on to the single integrator with the
generic ``select`` projection (positions, velocities as inputs).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict

from mgmpc.errors import ModelError
from mgmpc.model import Model
from mgmpc.projection import Projection

__all__ = ["BicycleToPointMass"]


class BicycleToPointMass:
    """Plugin ``projection:vehicle-point-mass``."""

    class Params(BaseModel):
        """No parameters (the wheelbase is the bicycle model's)."""

        model_config = ConfigDict(extra="forbid")

    @staticmethod
    def create(params: BicycleToPointMass.Params, source: Model, target: Model) -> Projection:
        """The map of the module docstring between the two vehicle models."""
        need = {"source": ("px", "py", "psi", "v", "delta"), "target": ("px", "vx", "py", "vy")}
        for what, m in (("source", source), ("target", target)):
            if tuple(m.states) != need[what]:
                raise ModelError(
                    f"projection 'vehicle-point-mass': the {what} model '{m.name}' must have the "
                    f"states {list(need[what])}, found {list(m.states)}; use the vehicle models."
                )
        L = float(source.parameters.get("L", 2.7))

        def fn(x: Any, u: Any) -> tuple[Any, Any]:
            psi, v, delta = x[2], x[3], x[4]
            c, s, r = ca.cos(psi), ca.sin(psi), v * ca.tan(delta) / L
            z = ca.vertcat(x[0], v * c, x[1], v * s)
            w = ca.vertcat(u[0] * c - v * s * r, u[0] * s + v * c * r)
            return z, w

        def lift(z: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            v = float(np.hypot(z[1], z[3]))
            if v <= 0.0:
                raise ModelError("projection 'vehicle-point-mass': no bicycle state has velocity "
                                 "(0, 0) with a heading; the lift needs v > 0.")
            psi = float(np.arctan2(z[3], z[1]))
            a = w[0] * np.cos(psi) + w[1] * np.sin(psi)
            normal = -w[0] * np.sin(psi) + w[1] * np.cos(psi)
            delta = float(np.arctan(normal * L / v**2))
            return np.array([z[0], z[2], psi, v, delta]), np.array([a, 0.0])

        return Projection("vehicle-point-mass", source, target, fn, lift=lift)
