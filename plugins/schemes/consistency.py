"""Scheme ``consistency``: the coarse input set computed from uniform model consistency.

A later stage whose model, and the finer stage's model, are linear, joined by an affine
projection: the scheme replaces the declared coarse input set ``V`` by the largest scaling
``V_n = c + lam (V - c)`` (``c``: the Chebyshev centre of ``V`` unless given) for which the finer
model realises every coarse step from every switch state and hands over to every next coarse
input, inside the finer stage's sets as its optimiser sees them (tightened by its own scheme), over
``r`` fine steps when ``dt_coarse = r dt_fine`` (:func:`mgmpc.consistency.consistent_input_set`).
When the declared state set reaches outside the coarse states the finer stage can stand for
(``Proj_z(X x U)``, e.g. a tube's tightened ``X``), its base is intersected with them first
(``state_set_tightened`` in the meta).
Optionally the time windows of the stage's state set are enlarged by ``window_margin``
(:meth:`mgmpc.sets.TimeVaryingSet.tighten_windows`). The computed numbers are in ``segment.report``:
``input_bounds`` (the bounding box of ``V_n`` by input name), ``scale``, ``hidden_state_bounds``
(the range of every fine state the projection hides, over the switch states) and ``time_s``.
"""

from __future__ import annotations

from typing import Annotated, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from mgmpc.consistency import ConsistencyResult, LinearTransition, consistent_input_set
from mgmpc.errors import MgmpcError, SchemeError
from mgmpc.graph import Segment
from mgmpc.problem import Stage
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Polytope

__all__ = ["ConsistencyScheme", "consistent_stage_inputs", "consistency_meta"]


def consistent_stage_inputs(stage: Stage, ctx: SchemeContext, scheme: str, reach: bool = True,
                            centre: dict[str, float] | None = None,
                            projection: object | None = None) -> ConsistencyResult:
    """The uniformly consistent input set of a later stage (:func:`consistent_input_set`).

    Parameters
    ----------
    stage : Stage
        The coarse stage.
    ctx : SchemeContext
        Its place in the chain (the finer stage's segment, the transition).
    scheme : str
        The scheme asking (named in errors).
    reach : bool
        Restrict the switch states to the one-step image of the finer state set.
    centre : dict, optional
        The centre of the scaling by coarse input name (missing names: the Chebyshev centre).
    projection : LinearProjection, optional
        The projection the computation uses (default: the transition's).

    Returns
    -------
    ConsistencyResult

    Raises
    ------
    SchemeError
        When a model is nonlinear, the projection not affine, the sampling times not integer
        multiples, or no scaling is consistent.
    """
    if ctx.previous is None or ctx.transition is None:
        raise SchemeError(f"scheme '{scheme}' needs a finer stage before stage {ctx.index + 1}.")
    fine = ctx.previous_segment
    fine_model = fine.model if fine is not None else ctx.previous.model
    X = fine.state_set if fine is not None else ctx.previous.state_set
    U = fine.input_set if fine is not None else ctx.previous.input_set
    where = (f"scheme '{scheme}' on stage {ctx.index + 1} ('{stage.name}'), transition "
             f"{ctx.index} from stage '{ctx.previous.name}'")
    c = None
    if centre:
        unknown = sorted(set(centre) - set(stage.model.inputs))
        if unknown:
            raise SchemeError(f"{where}: centre names {unknown} are not inputs of "
                              f"'{stage.model.name}' {list(stage.model.inputs)}.")
        c = stage.input_set.chebyshev_center()[0].copy()
        for i, name in enumerate(stage.model.inputs):
            if name in centre:
                c[i] = float(centre[name])
    try:
        proj = ctx.transition.projection if projection is None else projection
        tr = LinearTransition.from_models(fine_model, stage.model, proj, where)
        return consistent_input_set(tr, X, U, stage.state_set, stage.input_set, reach=reach,
                                    lookahead=stage.steps >= 2, centre=c, where=where)
    except SchemeError:
        raise
    except MgmpcError as exc:
        raise SchemeError(str(exc)) from exc


def consistency_meta(stage: Stage, res: ConsistencyResult, fine_states: tuple[str, ...]
                     ) -> dict[str, object]:
    """The computed numbers of a :class:`ConsistencyResult` for ``segment.report``.

    Parameters
    ----------
    stage : Stage
        The coarse stage (input names).
    res : ConsistencyResult
        The computation.
    fine_states : tuple of str
        The finer model's state names (for the hidden states).

    Returns
    -------
    dict
    """
    bb = res.input_set.bounding_box()
    return {"input_bounds": {n: [float(lo), float(hi)]
                             for n, lo, hi in zip(stage.model.inputs, bb.lb, bb.ub, strict=True)},
            "scale": res.scale,
            "hidden_state_bounds": {fine_states[i]: [lo, hi] for i, (lo, hi) in res.hidden.items()},
            "time_s": res.time_s, "certificate": res.method,
            "state_set_tightened": res.state_set is not None}


class ConsistencyScheme(Scheme):
    """Plugin ``scheme:consistency`` (later stages only)."""

    name: ClassVar[str] = "consistency"
    requires_linear: ClassVar[bool] = True
    allowed_positions: ClassVar[tuple[str, ...]] = ("later",)

    class Params(BaseModel):
        """Switch-state set, scaling centre and window enlargement."""

        model_config = ConfigDict(extra="forbid")
        reach: bool = Field(default=True, description="restrict the switch states to the one-step "
                            "image of the finer state set (False: the whole finer state set)")
        centre: dict[str, Annotated[float, Field(allow_inf_nan=False)]] | None = Field(
            default=None, description="centre of the scaling by coarse input name (default: "
            "the Chebyshev centre of the declared input set)")
        window_margin: float = Field(default=0.0, ge=0, description="enlarge the time windows "
                                     "of the stage's state set by this much")

    def __init__(self, reach: bool = True, centre: dict[str, float] | None = None,
                 window_margin: float = 0.0) -> None:
        self.reach = bool(reach)
        self.centre = dict(centre) if centre else None
        self.window_margin = float(window_margin)
        self.computed: dict[str, object] = {}

    @classmethod
    def create(cls, params: ConsistencyScheme.Params) -> ConsistencyScheme:
        """The scheme object."""
        return cls(params.reach, params.centre, params.window_margin)

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """Replace the input set by the computed one (and enlarge the windows)."""
        self.check(stage, ctx)
        res = consistent_stage_inputs(stage, ctx, self.name, self.reach, self.centre)
        fine = ctx.previous_segment.model if ctx.previous_segment is not None else \
            ctx.previous.model  # type: ignore[union-attr]
        self.computed = consistency_meta(stage, res, fine.states)
        return [self._segment(stage, ctx, res.input_set, res.state_set)]

    def _segment(self, stage: Stage, ctx: SchemeContext, V_n: object,
                 Z_base: Polytope | None = None) -> Segment:
        Z = stage.state_set if Z_base is None else stage.state_set.intersect_base(Z_base)
        Z_n = Z.tighten_windows(self.window_margin) if self.window_margin > 0 else Z
        return self.tightened_segment(stage, ctx, Z_n, V_n)  # type: ignore[arg-type]

    def describe(self) -> dict[str, object]:
        """Computed numbers for reports."""
        return {"scheme": self.name, **self.computed, "window_margin": self.window_margin}

