"""The building's models, written as ODEs and discretised per stage (:mod:`mgmpc.ode`).

Detailed (3R3C), temperatures in degrees Celsius, heat in kW, capacities in kJ/K, resistances in
K/kW::

    C_air  dT_air/dt  = (T_wall - T_air)/R_aw + (T_slab - T_air)/R_as + (T_out - T_air)/R_ao + q
    C_wall dT_wall/dt = (T_air - T_wall)/R_aw + (T_out - T_wall)/R_wo
    C_slab dT_slab/dt = (T_air - T_slab)/R_as

The heater puts ``q`` in ``[0, P_max]`` into the air. The outdoor temperature ``T_out`` is an ODE
parameter (its nominal value); its deviation from the nominal value over a step moves the
successor by ``parameter_gain(dt, "T_out") * deviation`` (:func:`outdoor_gain`), which is the
additive disturbance the tube and scenario-tree schemes take.

Lumped (1R1C): one temperature ``T`` with capacity ``C`` and loss resistance ``R`` to the outside,
heated by ``Q``::

    C dT/dt = (T_out - T)/R + Q

By default ``C = C_air`` and ``R`` is the parallel of the air's direct loss ``R_ao`` and the path
through the wall ``R_aw + R_wo``: the masses are not modelled, and what they exchange with the
air is part of ``Q`` (the ``successor`` projection makes ``Q`` the heat that reproduces the
detailed air step).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.model import Model
from mgmpc.ode import ODE, Discretisation
from mgmpc.sets import Box

__all__ = ["Building3R3C", "BuildingLumped", "building_ode", "lumped_ode", "outdoor_gain",
           "DEFAULTS"]

#: The default physical parameters of the 3R3C zone.
DEFAULTS: dict[str, float] = {
    "C_air": 2.0e3, "C_wall": 2.5e4, "C_slab": 2.6e4,  # kJ/K
    "R_aw": 10.0, "R_wo": 4.0, "R_as": 10.0, "R_ao": 4.0,  # K/kW
    "T_out": 5.0,  # degC, nominal
}


def _rhs_3r3c(x: Any, u: Any, p: dict[str, Any]) -> Any:
    Ta, Tw, Ts = x[0], x[1], x[2]
    return ca.vertcat(
        ((Tw - Ta) / p["R_aw"] + (Ts - Ta) / p["R_as"] + (p["T_out"] - Ta) / p["R_ao"] + u[0]) / p["C_air"],
        ((Ta - Tw) / p["R_aw"] + (p["T_out"] - Tw) / p["R_wo"]) / p["C_wall"],
        ((Ta - Ts) / p["R_as"]) / p["C_slab"],
    )


def building_ode(**params: float) -> ODE:
    """The 3R3C ODE; keyword arguments override :data:`DEFAULTS`.

    Parameters
    ----------
    **params : float
        Any of the keys of :data:`DEFAULTS`.

    Returns
    -------
    ODE
        States ``T_air``, ``T_wall``, ``T_slab``; input ``q``.
    """
    return ODE("building-3r3c", ("T_air", "T_wall", "T_slab"), ("q",), _rhs_3r3c,
               parameters={**DEFAULTS, **params})


def lumped_ode(C: float, R: float, T_out: float) -> ODE:
    """The 1R1C ODE ``C dT/dt = (T_out - T)/R + Q``.

    Parameters
    ----------
    C : float
        Capacity in kJ/K.
    R : float
        Loss resistance in K/kW.
    T_out : float
        Nominal outdoor temperature in degrees Celsius.

    Returns
    -------
    ODE
        State ``T_air`` (the zone's air temperature it stands for), input ``Q``.
    """
    return ODE("building-lumped", ("T_air",), ("Q",),
               lambda x, u, p: ((p["T_out"] - x[0]) / p["R"] + u[0]) / p["C"],
               parameters={"C": C, "R": R, "T_out": T_out})


def outdoor_gain(dt: float, discretisation: Discretisation | None = None, **params: float
                 ) -> dict[str, float]:
    """Per state, how far one kelvin of outdoor-temperature deviation over a step moves the successor.

    Parameters
    ----------
    dt : float
        Sampling time in seconds.
    discretisation : Discretisation, optional
        The method (default ``zoh``).
    **params : float
        Overrides of :data:`DEFAULTS`.

    Returns
    -------
    dict of str to float
        ``{"T_air": ..., "T_wall": ..., "T_slab": ...}`` in K per K; multiplied by the deviation's
        half-width, the disturbance half-widths of a tube, and the realisations of a scenario tree.
    """
    ode = building_ode(**params)
    g = ode.parameter_gain(dt, "T_out", discretisation)
    return {n: float(v) for n, v in zip(ode.states, g, strict=True)}


class _Physical(BaseModel):
    model_config = ConfigDict(extra="forbid")
    dt: float = Field(default=1800.0, gt=0, allow_inf_nan=False, description="sampling time, s")
    T_out: float = Field(default=DEFAULTS["T_out"], allow_inf_nan=False,
                         description="nominal outdoor temperature, degC")
    discretisation: Discretisation = Field(default_factory=Discretisation)


class Building3R3C:
    """Plugin ``model:building-3r3c``: the detailed zone, heater ``q`` in ``[0, P_max]``."""

    class Params(_Physical):
        """Sampling time, outdoor temperature, heater power, the RC values and the discretisation."""

        P_max: float = Field(default=10.0, gt=0, allow_inf_nan=False, description="heater power, kW")

        C_air: float = Field(default=DEFAULTS["C_air"], gt=0, allow_inf_nan=False)
        C_wall: float = Field(default=DEFAULTS["C_wall"], gt=0, allow_inf_nan=False)
        C_slab: float = Field(default=DEFAULTS["C_slab"], gt=0, allow_inf_nan=False)
        R_aw: float = Field(default=DEFAULTS["R_aw"], gt=0, allow_inf_nan=False)
        R_wo: float = Field(default=DEFAULTS["R_wo"], gt=0, allow_inf_nan=False)
        R_as: float = Field(default=DEFAULTS["R_as"], gt=0, allow_inf_nan=False)
        R_ao: float = Field(default=DEFAULTS["R_ao"], gt=0, allow_inf_nan=False)

    @staticmethod
    def create(params: Building3R3C.Params) -> Model:
        """Discretise the 3R3C ODE for ``params.dt``."""
        rc = params.model_dump(exclude={"dt", "P_max", "discretisation"})
        model = building_ode(**rc).discretise(params.dt, params.discretisation,
                                              input_set=Box([0.0], [params.P_max]))
        model.parameters["P_max"] = params.P_max
        return model


class BuildingLumped:
    """Plugin ``model:building-lumped``: the 1R1C zone (defaults from the 3R3C defaults)."""

    class Params(_Physical):
        """Sampling time, outdoor temperature, capacity and loss resistance, discretisation.

        The input ``Q`` has no bound of its own: it comes from the stage's constraints.
        """

        C: float = Field(default=DEFAULTS["C_air"], gt=0, allow_inf_nan=False)
        R: float = Field(default=1.0 / (1.0 / DEFAULTS["R_ao"] + 1.0 / (DEFAULTS["R_aw"] + DEFAULTS["R_wo"])),
                         gt=0, allow_inf_nan=False)

    @staticmethod
    def create(params: BuildingLumped.Params) -> Model:
        """Discretise the 1R1C ODE for ``params.dt``."""
        return lumped_ode(params.C, params.R, params.T_out).discretise(params.dt, params.discretisation)

