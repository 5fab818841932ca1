"""Scheme ``nominal``: the stage's own sets, one segment."""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict

from mgmpc.scheme import Scheme

__all__ = ["NominalScheme"]


class NominalScheme(Scheme):
    """No robustification (plugin ``scheme:nominal``)."""

    name: ClassVar[str] = "nominal"

    class Params(BaseModel):
        """No parameters."""

        model_config = ConfigDict(extra="forbid")

    @classmethod
    def create(cls, params: NominalScheme.Params) -> NominalScheme:
        """The scheme object."""
        return cls()
