"""Generic linear plugins: a model given by matrices, and projections by matrices or by names."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.errors import ConfigError
from mgmpc.model import LinearModel, Model
from mgmpc.projection import LinearProjection

__all__ = ["GenericLinearModel", "GenericLinearProjection", "SelectProjection", "select_projection"]


class GenericLinearModel:
    """``x+ = A x + B u + c`` with named states and inputs (plugin ``model:linear``)."""

    class Params(BaseModel):
        """Parameters of a linear model."""

        model_config = ConfigDict(extra="forbid")
        name: str = "linear"
        states: list[str] = Field(min_length=1)
        inputs: list[str] = Field(min_length=1)
        dt: float = Field(gt=0)
        A: list[list[float]]
        B: list[list[float]]
        c: list[float] | None = None

    @staticmethod
    def create(params: GenericLinearModel.Params) -> Model:
        """Build the model (shapes checked by :class:`~mgmpc.model.LinearModel`)."""
        return LinearModel(params.name, params.states, params.inputs, params.dt,
                           params.A, params.B, params.c)


class GenericLinearProjection:
    """``(z, v) = M (x, u) + c`` given as blocks (plugin ``projection:linear``)."""

    class Params(BaseModel):
        """Blocks of the projection matrix."""

        model_config = ConfigDict(extra="forbid")
        Pzx: list[list[float]]
        Pzu: list[list[float]]
        Pvx: list[list[float]]
        Pvu: list[list[float]]
        cz: list[float] | None = None
        cv: list[float] | None = None

    @staticmethod
    def create(params: GenericLinearProjection.Params, source: Model, target: Model
               ) -> LinearProjection:
        """Build the projection between ``source`` and ``target``."""
        return LinearProjection(f"{source.name}->{target.name}", source, target, params.Pzx,
                                params.Pzu, params.Pvx, params.Pvu, params.cz, params.cv)


def select_projection(name: str, source: Model, target: Model, z: list[str], v: list[str]
                      ) -> LinearProjection:
    """A projection that picks named states/inputs of ``source`` for each of ``target``'s.

    ``z[i]`` (and ``v[i]``) name a state or an input of ``source``; the i-th coarse state (input)
    is that value.
    """
    if len(z) != target.nx or len(v) != target.nu:
        raise ConfigError(
            f"projection '{name}': expected {target.nx} names for z {list(target.states)} and "
            f"{target.nu} for v {list(target.inputs)}, found {len(z)} and {len(v)}."
        )
    def blocks(names: list[str]) -> tuple[np.ndarray, np.ndarray]:
        Px, Pu = np.zeros((len(names), source.nx)), np.zeros((len(names), source.nu))
        for r, n in enumerate(names):
            if n in source.states:
                Px[r, source.states.index(n)] = 1.0
            elif n in source.inputs:
                Pu[r, source.inputs.index(n)] = 1.0
            else:
                raise ConfigError(
                    f"projection '{name}': '{n}' is neither a state {list(source.states)} nor an "
                    f"input {list(source.inputs)} of model '{source.name}'."
                )
        return Px, Pu

    Pzx, Pzu = blocks(z)
    Pvx, Pvu = blocks(v)
    return LinearProjection(name, source, target, Pzx, Pzu, Pvx, Pvu)


class SelectProjection:
    """Pick coarse states and inputs by name from the finer model (plugin ``projection:select``)."""

    class Params(BaseModel):
        """Names, in the coarse model's order."""

        model_config = ConfigDict(extra="forbid")
        z: list[str]
        v: list[str]

    @staticmethod
    def create(params: SelectProjection.Params, source: Model, target: Model) -> LinearProjection:
        """Build the selection."""
        return select_projection(f"{source.name}->{target.name}", source, target,
                                 params.z, params.v)
