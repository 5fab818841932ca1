"""Robust schemes (a plugin kind): what turns a stage into the segments the optimiser sees.

A scheme declares its capabilities as class attributes (the way CVXPY solvers do) and
:meth:`Scheme.check` refuses a stage it cannot handle with a sentence saying which requirement
failed. :meth:`Scheme.expand` returns the stage's segments (one for nominal and tube schemes, a
sub-tree for a scenario tree); the first returned segment is the stage's root.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from mgmpc.errors import SchemeError
from mgmpc.graph import Segment, Tightening

if TYPE_CHECKING:
    from mgmpc.problem import Stage, Transition
    from mgmpc.sets import Polytope, TimeVaryingSet

__all__ = ["Scheme", "SchemeContext"]


@dataclass(frozen=True)
class SchemeContext:
    """Where in the chain the stage sits.

    ``previous_segment`` is the previous stage's root segment as its scheme made it (its sets
    tightened), for schemes that derive their sets from what the finer stage's optimiser sees.
    """

    index: int
    n_stages: int
    previous: Stage | None
    transition: Transition | None
    t_offset: float
    previous_segment: Segment | None = None

    @property
    def is_first(self) -> bool:
        """The stage starts at the measured state."""
        return self.index == 0

    @property
    def is_last(self) -> bool:
        """The stage ends in the terminal set."""
        return self.index == self.n_stages - 1


class Scheme:
    """Base class: the nominal behaviour (the stage's own sets, one segment).

    Class attributes
    ----------------
    name : str
        Registry name.
    requires_linear : bool
        Only linear models are accepted.
    allowed_positions : tuple of str
        Subset of ``("first", "later")``.
    """

    name: ClassVar[str] = "nominal"
    requires_linear: ClassVar[bool] = False
    allowed_positions: ClassVar[tuple[str, ...]] = ("first", "later")

    def check(self, stage: Stage, ctx: SchemeContext) -> None:
        """Raise :class:`SchemeError` when this scheme cannot handle ``stage`` at ``ctx``."""
        where = "first" if ctx.is_first else "later"
        if where not in self.allowed_positions:
            raise SchemeError(
                f"scheme '{self.name}' cannot be used on stage {ctx.index + 1} ('{stage.name}'): "
                f"it only supports the {' / '.join(self.allowed_positions)} stage position(s)."
            )
        if self.requires_linear and not stage.model.is_linear:
            raise SchemeError(
                f"scheme '{self.name}' requires a linear model, but stage {ctx.index + 1} uses "
                f"'{stage.model.name}', which is nonlinear; use scheme 'nominal' or "
                f"'scenario-tree' for it, or give a linear model."
            )

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """Return the stage's segments (nominal: its own sets, one segment)."""
        self.check(stage, ctx)
        return [self.segment(stage, ctx)]

    def branches(self, steps: int) -> int:
        """How many leaves one path entering a stage of ``steps`` steps fans out to (1: no tree).

        Used to check the size of the prediction graph before it is built.
        """
        return 1

    def segment(self, stage: Stage, ctx: SchemeContext, **overrides: object) -> Segment:
        """A segment with the stage's data; keyword arguments replace fields.

        A scheme that replaces the stage's sets should use :meth:`tightened_segment`, which also
        records the declared sets for the checker.
        """
        fields: dict[str, object] = dict(
            stage=ctx.index,
            model=stage.model,
            steps=stage.steps,
            state_set=stage.state_set,
            input_set=stage.input_set,
            cost=stage.cost,
            link="initial" if ctx.is_first else "project",
            projection=None if ctx.transition is None else ctx.transition.projection,
            exact_shift=False if ctx.transition is None else ctx.transition.exact_shift,
            t_offset=ctx.t_offset,
            label=stage.name,
            scheme=self.name,
        )
        unknown = set(overrides) - set(fields) - {"disturbance", "weight", "initial_tube",
                                                  "terminal_set", "tightening", "tube", "tree",
                                                  "report"}
        if unknown:
            raise SchemeError(f"scheme '{self.name}': unknown segment fields {sorted(unknown)}.")
        fields.update(overrides)
        return Segment(**fields)  # type: ignore[arg-type]

    def tightened_segment(self, stage: Stage, ctx: SchemeContext, state_set: TimeVaryingSet,
                          input_set: Polytope, **overrides: object) -> Segment:
        """A segment with tightened sets, the declared ones recorded in ``segment.tightening``.

        Parameters
        ----------
        stage : Stage
            The stage being expanded.
        ctx : SchemeContext
            Where it sits in the chain.
        state_set : TimeVaryingSet
            The tightened state set.
        input_set : Polytope
            The tightened input set.
        **overrides : object
            Further fields (``tube``, ``initial_tube``, ...), as in :meth:`segment`.

        Returns
        -------
        Segment
            ``report`` holds :meth:`describe`.
        """
        return self.segment(stage, ctx, state_set=state_set, input_set=input_set,
                            tightening=Tightening(stage.state_set, stage.input_set),
                            report=self.describe(), **overrides)

    def describe(self) -> dict[str, object]:
        """Parameters for reports (override to add the derived sets)."""
        return {"scheme": self.name}
