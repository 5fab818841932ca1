"""Robust schemes (a plugin kind): what turns a stage into the segments the optimiser sees.

A scheme declares its capabilities as class attributes (the way CVXPY solvers do) and
:meth:`Scheme.check` refuses a stage it cannot handle with a sentence saying which requirement
failed. :meth:`Scheme.expand` returns the stage's segments (one for nominal and tube schemes, a
sub-tree for a scenario tree); the first returned segment is the stage's root.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, ClassVar

from mgmpc.errors import SchemeError
from mgmpc.graph import Segment, Tightening

if TYPE_CHECKING:
    from mgmpc.problem import Stage, Transition
    from mgmpc.sets import Polytope, TimeVaryingSet

__all__ = ["Scheme", "SchemeContext", "ComposedScheme"]


@dataclass(frozen=True)
class SchemeContext:
    """Where in the chain the stage sits.

    Attributes
    ----------
    index : int
        The stage's position (0 for the first).
    n_stages : int
        Number of stages.
    previous : Stage or None
        The previous stage *as expanded*: its ``state_set`` / ``input_set`` are those of its root
        segment (tightened by its scheme), so a tightening of the previous stage (a tube) reaches
        this stage's scheme.
    transition : Transition or None
        The link from the previous stage.
    t_offset : float
        Time of the stage's first node relative to the OCP's.
    previous_declared : Stage or None
        The previous stage as declared (its sets before its scheme).
    previous_segment : Segment or None
        The previous stage's root segment as its scheme made it (its sets tightened, its typed
        fields), for schemes that derive their sets from what the finer stage's optimiser sees.
    """

    index: int
    n_stages: int
    previous: Stage | None
    transition: Transition | None
    t_offset: float
    previous_declared: Stage | None = None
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


class ComposedScheme(Scheme):
    """Several schemes applied in order on one stage (``scheme = [ {...}, {...} ]``).

    Each part expands the stage with the sets the part before it produced; the segment is the
    last part's, with the typed fields merged:

    * ``tightening`` keeps the stage's *declared* sets (the checker proves the final sets lie
      inside them, and a tube's ``X_n ⊕ Omega ⊆ X`` against them);
    * ``tube`` and ``initial_tube``: the one part that built them (two are refused: one segment
      carries one tube certificate);
    * ``scheme`` is the parts' names joined by ``+``; ``report`` holds every part's ``describe()``.

    A part that expands a stage into more than one segment (a scenario tree) cannot be composed.

    Parameters
    ----------
    parts : sequence of Scheme
        At least one scheme; nested compositions are flattened.

    Raises
    ------
    SchemeError
        No parts, a part that is not a Scheme, or a part that branches (a scenario tree).
    """

    name: ClassVar[str] = "composed"

    def __init__(self, parts: Sequence[Scheme]) -> None:
        flat: list[Scheme] = []
        for k, p in enumerate(parts):
            if isinstance(p, ComposedScheme):
                flat.extend(p.parts)
            elif isinstance(p, Scheme):
                flat.append(p)
            else:
                raise SchemeError(f"a composed scheme: part {k + 1} is a {type(p).__name__}, "
                                  f"expected a mgmpc.scheme.Scheme.")
        if not flat:
            raise SchemeError("a composed scheme needs at least one part, found none; give a "
                              "list of one or more schemes.")
        for k, p in enumerate(flat):
            if len(flat) > 1 and p.branches(1) != 1:
                raise SchemeError(
                    f"scheme '{p.name}' (part {k + 1} of {[q.name for q in flat]}) expands a "
                    f"stage into a tree of segments, which cannot be composed with other schemes "
                    f"(each part must give one segment that the next part tightens further); use "
                    f"'{p.name}' alone on its stage.")
        self.parts: tuple[Scheme, ...] = tuple(flat)
        self.label = "+".join(p.name for p in flat)

    def check(self, stage: Stage, ctx: SchemeContext) -> None:
        """Each part's own check (the first that fails raises)."""
        for p in self.parts:
            p.check(stage, ctx)

    def branches(self, steps: int) -> int:
        """The product over the parts (1: the parts do not branch)."""
        out = 1
        for p in self.parts:
            out *= p.branches(steps)
        return out

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """Apply the parts in order; one segment with the merged typed fields."""
        self.check(stage, ctx)
        where = f"stage {ctx.index + 1} ('{stage.name}')"
        current, seg = stage, None
        tube_from: tuple[str, object] | None = None
        initial: object = None
        for k, p in enumerate(self.parts):
            segs = p.expand(current, ctx)
            if len(segs) != 1 or segs[0].tree is not None:
                raise SchemeError(
                    f"{where}: scheme '{p.name}' (part {k + 1} of '{self.label}') gave "
                    f"{len(segs)} segments; a composed scheme needs one segment per part (a "
                    f"scenario tree cannot be composed).")
            seg = segs[0]
            if seg.tube is not None:
                if tube_from is not None and seg.tube is not tube_from[1]:
                    raise SchemeError(
                        f"{where}: schemes '{tube_from[0]}' and '{p.name}' of '{self.label}' "
                        f"both build a tube (segment.tube); one segment carries one tube "
                        f"certificate. Keep one tube-building scheme and give it the whole "
                        f"disturbance set.")
                tube_from = (p.name, seg.tube)
            initial = seg.initial_tube if seg.initial_tube is not None else initial
            current = replace(stage, state_set=seg.state_set, input_set=seg.input_set)
        assert seg is not None  # at least one part
        seg.tube = None if tube_from is None else tube_from[1]  # type: ignore[assignment]
        seg.initial_tube = initial  # type: ignore[assignment]
        if seg.state_set is not stage.state_set or seg.input_set is not stage.input_set:
            seg.tightening = Tightening(stage.state_set, stage.input_set)
        else:
            seg.tightening = None
        seg.scheme = self.label
        seg.report = self.describe()
        return [seg]

    def describe(self) -> dict[str, object]:
        """The composed name and every part's numbers."""
        return {"scheme": self.label, "parts": [p.describe() for p in self.parts]}
