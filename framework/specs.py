"""The plugin specifications: one :class:`typing.Protocol` per plugin kind.

These are the contracts a plugin implements (as pluggy's hook specifications are): the registry
derives the parameter names it validates ``create`` against from them
(:data:`mgmpc.registry.CREATE_SPEC`), and a plugin author can type-check a plugin against them::

    from mgmpc.specs import ModelPlugin
    plugin: ModelPlugin = MyModelPlugin  # mypy checks Params and create(params)

Back ends subclass :class:`mgmpc.backend.Backend`; examples are objects with ``path`` and
``description`` (see :mod:`mgmpc.registry`).
"""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

if TYPE_CHECKING:
    from pydantic import BaseModel

    from mgmpc.model import Model
    from mgmpc.projection import Projection
    from mgmpc.scheme import Scheme

__all__ = ["ModelPlugin", "ProjectionPlugin", "SchemePlugin", "SPECS", "create_parameters"]


@runtime_checkable
class ModelPlugin(Protocol):
    """A model plugin: ``Params`` and ``create(params) -> Model``."""

    Params: ClassVar[type[BaseModel]]

    @staticmethod
    def create(params: BaseModel) -> Model:
        """Build the model from its validated parameters."""
        ...


@runtime_checkable
class ProjectionPlugin(Protocol):
    """A projection plugin: ``Params`` and ``create(params, source, target) -> Projection``."""

    Params: ClassVar[type[BaseModel]]

    @staticmethod
    def create(params: BaseModel, source: Model, target: Model) -> Projection:
        """Build the projection from the finer ``source`` model to the coarser ``target``."""
        ...


@runtime_checkable
class SchemePlugin(Protocol):
    """A scheme plugin: ``Params`` and ``create(params) -> Scheme``."""

    Params: ClassVar[type[BaseModel]]

    @staticmethod
    def create(params: BaseModel) -> Scheme:
        """Build the scheme from its validated parameters."""
        ...


#: The specification of each plugin kind that has a ``create``.
SPECS: dict[str, type] = {"model": ModelPlugin, "projection": ProjectionPlugin,
                          "scheme": SchemePlugin}


def create_parameters(kind: str) -> tuple[str, ...]:
    """The parameter names of ``create`` in the specification of ``kind``.

    Parameters
    ----------
    kind : str
        ``"model"``, ``"projection"`` or ``"scheme"``.

    Returns
    -------
    tuple of str
        In the specification's order.
    """
    return tuple(inspect.signature(SPECS[kind].create).parameters)  # type: ignore[attr-defined]
