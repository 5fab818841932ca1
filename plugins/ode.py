"""A generic continuous-time linear model: ``dx/dt = A x + B u + c``, discretised per stage.

Plugin ``model:linear-ode``. The matrices are the continuous-time ones; ``dt`` and
``discretisation`` (see :class:`mgmpc.ode.Discretisation`) choose the discrete model, so two
stages with different ``dt`` name the same matrices.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc._arrays import as_matrix, as_vector
from mgmpc.model import Model
from mgmpc.ode import ODE, Discretisation

__all__ = ["LinearODEModel", "linear_ode"]


def linear_ode(name: str, states: list[str], inputs: list[str], A: Any, B: Any, c: Any = None) -> ODE:
    """The ODE ``dx/dt = A x + B u + c`` (shapes checked; ``c`` defaults to zero).

    Parameters
    ----------
    name : str
        Identifier of the ODE.
    states, inputs : list of str
        Names of the state and input components.
    A, B : array_like
        Continuous-time matrices, shapes ``(nx, nx)`` and ``(nx, nu)``.
    c : array_like, optional
        Constant term, shape ``(nx,)``.

    Returns
    -------
    ODE
    """
    nx, nu = len(states), len(inputs)
    Ac = as_matrix(A, (nx, nx), f"A of ODE '{name}'")
    Bc = as_matrix(B, (nx, nu), f"B of ODE '{name}'")
    cc = np.zeros(nx) if c is None else as_vector(c, nx, f"c of ODE '{name}'")
    return ODE(name, states, inputs,
               lambda x, u, p: ca.mtimes(ca.DM(Ac), x) + ca.mtimes(ca.DM(Bc), u) + ca.DM(cc))


class LinearODEModel:
    """``dx/dt = A x + B u + c`` with named states and inputs (plugin ``model:linear-ode``)."""

    class Params(BaseModel):
        """Continuous-time matrices, the sampling time and the discretisation."""

        model_config = ConfigDict(extra="forbid")
        name: str = "linear-ode"
        states: list[str] = Field(min_length=1)
        inputs: list[str] = Field(min_length=1)
        dt: float = Field(gt=0, allow_inf_nan=False)
        A: list[list[float]]
        B: list[list[float]]
        c: list[float] | None = None
        discretisation: Discretisation = Field(default_factory=Discretisation)

    @staticmethod
    def create(params: LinearODEModel.Params) -> Model:
        """Discretise the ODE for ``params.dt``."""
        ode = linear_ode(params.name, params.states, params.inputs, params.A, params.B, params.c)
        return ode.discretise(params.dt, params.discretisation)
