"""Stages, transitions and the N-stage :class:`Problem` (the paper's OCP (4), generalised).

Stage 1 starts at the measured state; stage ``i+1`` starts where the projection of stage ``i``'s
last state and switch input lands (constraint (4d)); the last stage ends in the terminal set (4f).
N = 1 is plain MPC, the paper has N = 2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from mgmpc.chain import clip_to_projection, clip_to_set
from mgmpc.cost import NormBound, QuadraticCost
from mgmpc.errors import DimensionError, EmptySetError, InitialStateError, ModelError
from mgmpc.graph import PredictionGraph, Segment, Tightening
from mgmpc.model import Model
from mgmpc.projection import LinearProjection, Projection
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Polytope, TimeVaryingSet
from mgmpc.tolerances import TOLERANCES

__all__ = ["Stage", "Transition", "Problem"]


@dataclass
class Stage:
    """A model over a number of steps with its cost, constraints and robust scheme.

    Parameters
    ----------
    model : Model
        The stage's prediction model.
    steps : int
        Number of prediction steps of this stage (>= 1).
    cost : QuadraticCost
        Stage and terminal cost.
    state_set : TimeVaryingSet or Polytope, optional
        Default: the model's state set.
    input_set : Polytope, optional
        Default: the model's input set.
    scheme : Scheme, optional
        Default: nominal.
    name : str, optional
        Default: the model name.
    """

    model: Model
    steps: int
    cost: QuadraticCost
    state_set: TimeVaryingSet = None  # type: ignore[assignment]
    input_set: Polytope = None  # type: ignore[assignment]
    scheme: Scheme = field(default_factory=Scheme)
    name: str = ""

    def __post_init__(self) -> None:
        self.name = self.name or self.model.name
        if not isinstance(self.steps, (int, np.integer)) or self.steps < 1:
            raise ModelError(f"stage '{self.name}': steps must be an integer >= 1, found {self.steps!r}.")
        if self.state_set is None:
            self.state_set = TimeVaryingSet(self.model.state_set)
        elif isinstance(self.state_set, Polytope):
            self.state_set = TimeVaryingSet(self.state_set)
        if self.input_set is None:
            self.input_set = self.model.input_set
        if self.state_set.dim != self.model.nx:
            raise DimensionError(
                f"stage '{self.name}': state set has dimension {self.state_set.dim}, expected "
                f"{self.model.nx} (the states {list(self.model.states)})."
            )
        if self.input_set.dim != self.model.nu:
            raise DimensionError(
                f"stage '{self.name}': input set has dimension {self.input_set.dim}, expected "
                f"{self.model.nu} (the inputs {list(self.model.inputs)})."
            )


@dataclass
class Transition:
    """The link from stage i to stage i+1.

    Parameters
    ----------
    projection : Projection
        ``Proj`` of Assumption 2.1 from the finer to the coarser model.
    exact_shift : bool
        Also require that the finer model's successor of the switch state, under the switch input,
        projects onto the coarser model's second node with some admissible input. This makes the
        shift in the proof of Proposition 3.2 exact (see docs/proof.md).
    aligned : bool
        Pin the coarser stage's nodes to absolute-time multiples of its own sampling time: the
        finer stage's length then cycles with the phase of ``t`` (:mod:`mgmpc.multirate`; docs/proof.md,
        "Multi-rate chains").
    """

    projection: Projection
    exact_shift: bool = False
    aligned: bool = False


@dataclass
class Problem:
    """An N-stage multi-granularity OCP.

    Parameters
    ----------
    stages : sequence of Stage
        Finest first.
    transitions : sequence of Transition
        ``len(stages) - 1`` links.
    terminal_set : Polytope, optional
        ``Z_f`` for the last stage's final state (4f).
    name : str
        For reports.
    terminal_norms : sequence of NormBound, optional
        Euclidean balls on the last stage's states that ``Z_f`` is also inside (second-order
        cones on the last node of every leaf).
    """

    stages: Sequence[Stage]
    transitions: Sequence[Transition] = ()
    terminal_set: Polytope | None = None
    name: str = "problem"
    terminal_norms: Sequence[NormBound] = ()
    _graph: PredictionGraph | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.stages = list(self.stages)
        self.transitions = list(self.transitions)
        if not self.stages:
            raise ModelError(f"problem '{self.name}': at least one stage is needed, found none.")
        if len(self.transitions) != len(self.stages) - 1:
            raise ModelError(
                f"problem '{self.name}': {len(self.stages)} stages need "
                f"{len(self.stages) - 1} transitions, found {len(self.transitions)}."
            )
        for i, tr in enumerate(self.transitions):
            a, b = self.stages[i].model, self.stages[i + 1].model
            p = tr.projection
            if (p.source.nx, p.source.nu, p.target.nx, p.target.nu) != (a.nx, a.nu, b.nx, b.nu):
                raise DimensionError(
                    f"problem '{self.name}': transition {i + 1} projection '{p.name}' maps "
                    f"R^{p.source.nx}xR^{p.source.nu} -> R^{p.target.nx}xR^{p.target.nu}, but the "
                    f"stages need R^{a.nx}xR^{a.nu} ('{a.name}') -> R^{b.nx}xR^{b.nu} ('{b.name}')."
                )
            if tr.exact_shift and self.stages[i + 1].steps < 2:
                raise ModelError(
                    f"problem '{self.name}': transition {i + 1} has exact_shift, which needs the "
                    f"next stage to have at least 2 steps; found {self.stages[i + 1].steps}."
                )
        last = self.stages[-1].model
        if self.terminal_set is not None and self.terminal_set.dim != last.nx:
            raise DimensionError(
                f"problem '{self.name}': terminal set has dimension {self.terminal_set.dim}, "
                f"expected {last.nx} (the states of '{last.name}')."
            )
        self.terminal_norms = tuple(self.terminal_norms)
        for nb in self.terminal_norms:
            if nb.on != "states" or not all(0 <= k < last.nx for k in nb.index):
                raise DimensionError(
                    f"problem '{self.name}': the terminal norm bound {nb.describe()} must be on "
                    f"states 0..{last.nx - 1} of '{last.name}', found {nb.on} {list(nb.index)}.")

    @property
    def n_stages(self) -> int:
        """Number of stages N."""
        return len(self.stages)

    @property
    def first_model(self) -> Model:
        """The model of stage 1 (also the plant model in simulation)."""
        return self.stages[0].model

    @property
    def dt(self) -> float:
        """Controller sampling time: the first stage's dt."""
        return self.first_model.dt

    def graph(self) -> PredictionGraph:
        """Apply each stage's scheme and chain the results (cached).

        Robustness is carried along the chain (docs/schemes.md, "Robustness along the chain"):

        * a later stage's scheme sees the previous stage *as expanded*: ``ctx.previous`` is the
          previous stage with the sets of its root segment (tightened by its scheme), and
          ``ctx.previous_declared`` the stage as declared;
        * after the scheme, a later segment's sets are clipped to the projection of the previous
          stage's expanded sets when the projection is linear (Assumption 2.3 with ``X_n``,
          ``U_n``; :func:`mgmpc.chain.clip_to_projection`, windows included), in the directions
          where the previous stage's expansion made that projection smaller than the projection
          of its declared sets; the declared sets are kept in ``segment.tightening``;
        * the terminal set is clipped to the last segments' state set where that is tighter than
          the last stage's declared one (:func:`mgmpc.chain.clip_to_set`).
        """
        if self._graph is not None:
            return self._graph
        segments: list[Segment] = []
        frontier: list[int | None] = [None]
        t_offset = 0.0
        previous: Stage | None = None
        prev_root: Segment | None = None
        for i, stage in enumerate(self.stages):
            transition = self.transitions[i - 1] if i else None
            ctx = SchemeContext(
                index=i, n_stages=self.n_stages, previous=previous, transition=transition,
                t_offset=t_offset, previous_declared=self.stages[i - 1] if i else None,
                previous_segment=prev_root,
            )
            new_frontier: list[int | None] = []
            start = len(segments)
            cache: dict[tuple[int, int], tuple[TimeVaryingSet, Polytope]] = {}
            for parent in frontier:
                base = len(segments)
                local = stage.scheme.expand(stage, ctx)
                if previous is not None and transition is not None:
                    _carry(local, stage, previous, self.stages[i - 1], transition, cache,
                           f"stage {i + 1} ('{stage.name}')")
                for k, seg in enumerate(local):
                    if k == 0:
                        seg.parent = parent
                    elif seg.parent is not None:
                        seg.parent = base + seg.parent
                    segments.append(seg)
                kids = {s.parent for s in segments[base:]}
                new_frontier.extend(j for j in range(base, len(segments)) if j not in kids)
            root = segments[start]
            prev_root = root
            previous = replace(stage, state_set=root.state_set, input_set=root.input_set)
            frontier = new_frontier
            t_offset += stage.steps * stage.model.dt
        clipped: dict[int, Polytope] = {}
        for j in frontier:
            if j is not None:
                segments[j].terminal_norms = tuple(self.terminal_norms)
            if j is not None and self.terminal_set is not None:
                S = segments[j].state_set.base
                if id(S) not in clipped:
                    clipped[id(S)] = clip_to_set(self.terminal_set, S,
                                                 reference=self.stages[-1].state_set.base)
                    if clipped[id(S)].is_empty():
                        raise EmptySetError(
                            f"problem '{self.name}': the terminal set does not meet the state set "
                            f"of the last stage ('{self.stages[-1].name}') as the optimiser sees it "
                            f"(after its scheme and the projection of the previous stage's "
                            f"tightened sets), so no final state can satisfy both; enlarge the "
                            f"terminal set or move it inside the stage's state bounds.")
                segments[j].terminal_set = clipped[id(S)]
        self._graph = PredictionGraph(segments)
        return self._graph

    def check_initial_state(self, x0: np.ndarray, t: float = 0.0,
                            tol: float = TOLERANCES.equality) -> None:
        """Raise :class:`InitialStateError` when ``x0`` is outside the first stage's state set."""
        stage = self.stages[0]
        x0 = np.asarray(x0, float)
        if x0.shape != (stage.model.nx,):
            raise DimensionError(
                f"initial state: expected {stage.model.nx} values {list(stage.model.states)}, "
                f"found shape {x0.shape}."
            )
        S = stage.state_set.at(t)
        if self.graph().segments[0].initial_tube is not None:
            return  # with a tube the nominal x(0) is free; feasibility is the OCP's business
        if stage.cost.soft_states is not None or any(stage.cost.soft_windows):
            return  # soft state constraints: a start outside them is the slacks' business
        if not S.contains(x0, tol):
            bad = [
                f"{stage.model.states[k]}={x0[k]:g}"
                for k in range(stage.model.nx)
                if np.any((S.H[:, k] != 0) & (S.H @ x0 - S.h > tol))
            ]
            raise InitialStateError(
                f"initial state {dict(zip(stage.model.states, x0.tolist(), strict=True))} lies outside the state "
                f"set of stage 1 ('{stage.name}') at t={t:g} s (violation {S.violation(x0):.3g}; "
                f"offending components: {', '.join(bad) or 'see the set'}); choose x0 inside the "
                f"state bounds."
            )


def _carry(local: list[Segment], stage: Stage, previous: Stage, declared: Stage,
           transition: Transition, cache: dict[tuple[int, int], tuple[TimeVaryingSet, Polytope]],
           where: str) -> None:
    """Clip the segments of a later stage to the projection of the previous stage's sets.

    Only what the previous stage's expansion removed from the projection of its ``declared``
    sets is carried; a later stage that does not fit the declared projection is the checker's
    to explain. Only for a linear projection (a nonlinear one is the checker's business, by
    sampling).
    A segment whose sets change keeps the declared ones in ``segment.tightening``; ``cache``
    (per stage) holds the clipped sets by the identity of the segment's sets.
    """
    P = transition.projection
    if not isinstance(P, LinearProjection):
        return
    done = cache
    for seg in local:
        key = (id(seg.state_set), id(seg.input_set))
        if key not in done:
            done[key] = clip_to_projection(P, previous.state_set, previous.input_set,
                                           seg.state_set, seg.input_set, where,
                                           declared=(declared.state_set, declared.input_set))
        Z, V = done[key]
        if Z is seg.state_set and V is seg.input_set:
            continue
        seg.state_set, seg.input_set = Z, V
        if seg.tightening is None:
            seg.tightening = Tightening(stage.state_set, stage.input_set)
