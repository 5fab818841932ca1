"""A projection whose first coarse step reproduces the finer model's step (plugin ``projection:successor``).

For linear models ``x+ = A x + B u + c`` (finer) and ``z+ = A_g z + B_g v + c_g`` (coarser, ``B_g``
square and invertible) and a selection ``S`` of the finer states that the coarse states stand for:

    z = S x,    v = B_g^{-1} (S (A x + B u + c) - A_g S x - c_g)

so ``g(Proj_z(x, u), Proj_v(x, u)) = S f(x, u)``: the coarse successor of the switch node is the
kept part of the finer successor, whatever the hidden (unselected) states are. The coarse input is
the input that makes the coarse model take the finer model's step; it depends on ``u`` and on the
hidden states, so a bound on it (the coarse input set) is a statement about both. Both models must
share one sampling time (the first coarse step is one finer step).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.errors import ModelError
from mgmpc.model import Model
from mgmpc.projection import LinearProjection

__all__ = ["SuccessorProjection", "successor_projection"]


def successor_projection(name: str, source: Model, target: Model, keep: list[str]) -> LinearProjection:
    """The projection of the module docstring.

    Parameters
    ----------
    name : str
        Identifier used in messages.
    source, target : Model
        The finer and the coarser model, both linear, one sampling time.
    keep : list of str
        States of ``source``, one per state of ``target`` in its order.

    Returns
    -------
    LinearProjection

    Raises
    ------
    ModelError
        A model is not linear, the sampling times differ, a name is unknown, or ``B_g`` is not
        square and invertible.
    """
    for m in (source, target):
        if not m.is_linear:
            raise ModelError(f"projection '{name}': model '{m.name}' is not linear; the successor "
                             f"projection needs (A, B, c) of both models.")
    if abs(source.dt - target.dt) > 1e-12 * max(1.0, source.dt):
        raise ModelError(
            f"projection '{name}': the first coarse step must be one step of '{source.name}', but "
            f"dt = {source.dt:g} s there and {target.dt:g} s in '{target.name}'; give both models "
            f"one sampling time."
        )
    if len(keep) != target.nx:
        raise ModelError(f"projection '{name}': keep names {len(keep)} states but '{target.name}' has "
                         f"{target.nx} {list(target.states)}; name one finer state per coarse state.")
    unknown = [k for k in keep if k not in source.states]
    if unknown:
        raise ModelError(f"projection '{name}': {unknown} are not states of '{source.name}' "
                         f"{list(source.states)}.")
    A, B, c = source.A, source.B, source.c  # type: ignore[attr-defined]
    Ag, Bg, cg = target.A, target.B, target.c  # type: ignore[attr-defined]
    if Bg.shape[0] != Bg.shape[1] or np.linalg.matrix_rank(Bg) < Bg.shape[0]:
        raise ModelError(
            f"projection '{name}': the coarse input matrix B of '{target.name}' must be square and "
            f"invertible (one coarse input per coarse state), found shape {Bg.shape} and rank "
            f"{np.linalg.matrix_rank(Bg)}."
        )
    S = np.zeros((target.nx, source.nx))
    for r, k in enumerate(keep):
        S[r, source.states.index(k)] = 1.0
    Bi = np.linalg.inv(Bg)
    return LinearProjection(name, source, target, S, np.zeros((target.nx, source.nu)),
                            Bi @ (S @ A - Ag @ S), Bi @ S @ B, None, Bi @ (S @ c - cg))


class SuccessorProjection:
    """Plugin ``projection:successor``: keep named states, coarse input = the finer step."""

    class Params(BaseModel):
        """The finer states the coarse states stand for, in the coarse model's order."""

        model_config = ConfigDict(extra="forbid")
        keep: list[str] = Field(min_length=1)

    @staticmethod
    def create(params: SuccessorProjection.Params, source: Model, target: Model) -> LinearProjection:
        """Build the projection between ``source`` and ``target``."""
        return successor_projection(f"{source.name}->{target.name}", source, target, params.keep)
