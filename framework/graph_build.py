"""Build the :class:`~mgmpc.graph.PredictionGraph` of a :class:`~mgmpc.problem.Problem`.

Each stage's scheme returns a *local* sub-tree (its first segment is the root, later ones carry
parent indices local to the sub-tree). The builder is the only code that places those sub-trees in
the graph: it sets every segment's global ``parent``, replicates a later stage below every leaf of
the previous one, clips a later stage's sets to the projection of the previous stage's expanded
sets (:func:`mgmpc.chain.clip_to_projection`) and gives the leaves the terminal set
(:func:`mgmpc.chain.clip_to_set`) and the terminal norm bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from mgmpc.chain import clip_to_projection, clip_to_set
from mgmpc.errors import EmptySetError
from mgmpc.graph import PredictionGraph, Segment, Tightening
from mgmpc.projection import LinearProjection
from mgmpc.scheme import SchemeContext
from mgmpc.sets import Polytope, TimeVaryingSet

if TYPE_CHECKING:
    from mgmpc.problem import Problem, Stage, Transition

__all__ = ["build_graph", "attach_terminal"]

#: clipped (state set, input set) of a stage's segments, by the identity of their sets
_ClipCache = dict[tuple[int, int], tuple[TimeVaryingSet, Polytope]]


@dataclass
class _Chain:
    """What the builder carries from one stage to the next."""

    segments: list[Segment]
    frontier: list[int | None]  # leaves the next stage hangs from (None: the measured state)
    t_offset: float = 0.0
    previous: Stage | None = None  # the previous stage with its root segment's (expanded) sets
    previous_root: Segment | None = None


def build_graph(problem: Problem) -> PredictionGraph:
    """Apply each stage's scheme and chain the results (what :meth:`Problem.graph` caches).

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

    Parameters
    ----------
    problem : Problem
        The stages, transitions and terminal ingredients to chain.

    Returns
    -------
    PredictionGraph
        A new graph (not cached here).

    Raises
    ------
    EmptySetError
        When the terminal set does not meet the last stage's state set as the optimiser sees it.
    """
    chain = _Chain(segments=[], frontier=[None])
    for i in range(problem.n_stages):
        _add_stage(problem, i, chain)
    _attach_terminal(problem, chain.segments, chain.frontier)
    return PredictionGraph(chain.segments)


def _add_stage(problem: Problem, i: int, chain: _Chain) -> None:
    """Expand stage ``i`` below every leaf of ``chain`` and advance the chain past it."""
    stage = problem.stages[i]
    transition = problem.transitions[i - 1] if i else None
    declared = problem.stages[i - 1] if i else None
    ctx = SchemeContext(
        index=i, n_stages=problem.n_stages, previous=chain.previous, transition=transition,
        t_offset=chain.t_offset, previous_declared=declared,
        previous_segment=chain.previous_root,
    )
    segments = chain.segments
    new_frontier: list[int | None] = []
    start = len(segments)
    cache: _ClipCache = {}
    for parent in chain.frontier:
        base = len(segments)
        local = stage.scheme.expand(stage, ctx)
        if chain.previous is not None and transition is not None and declared is not None:
            _carry(local, stage, chain.previous, declared, transition, cache,
                   f"stage {i + 1} ('{stage.name}')")
        _place(local, parent, segments)
        kids = {s.parent for s in segments[base:]}
        new_frontier.extend(j for j in range(base, len(segments)) if j not in kids)
    root = segments[start]
    chain.previous_root = root
    chain.previous = replace(stage, state_set=root.state_set, input_set=root.input_set)
    chain.frontier = new_frontier
    chain.t_offset += stage.steps * stage.model.dt


def _place(local: list[Segment], parent: int | None, segments: list[Segment]) -> None:
    """Append a scheme's local sub-tree to ``segments``: its root hangs from ``parent``, the
    local parent indices of the others are rebased."""
    base = len(segments)
    for k, seg in enumerate(local):
        if k == 0:
            seg.parent = parent
        elif seg.parent is not None:
            seg.parent = base + seg.parent
        segments.append(seg)


def attach_terminal(problem: Problem, graph: PredictionGraph) -> PredictionGraph:
    """Give an already-built graph's leaves the problem's (new) terminal set and norm bounds.

    For a terminal set computed from the graph itself (``[terminal] compute``): the graph is
    built once, without it, and then receives it, instead of being built again.

    Parameters
    ----------
    problem : Problem
        Its ``terminal_set`` and ``terminal_norms`` are attached.
    graph : PredictionGraph
        The problem's graph; its leaves are modified in place.

    Returns
    -------
    PredictionGraph
        ``graph``.
    """
    _attach_terminal(problem, graph.segments, list(graph.leaves()))
    return graph


def _attach_terminal(problem: Problem, segments: list[Segment], leaves: list[int | None]) -> None:
    """Give the leaves the terminal norm bounds and the terminal set, clipped to each leaf's
    state set once per distinct set."""
    clipped: dict[int, Polytope] = {}
    for j in leaves:
        if j is None:
            continue
        segments[j].terminal_norms = tuple(problem.terminal_norms)
        if problem.terminal_set is None:
            continue
        S = segments[j].state_set.base
        if id(S) not in clipped:
            clipped[id(S)] = clip_to_set(problem.terminal_set, S,
                                         reference=problem.stages[-1].state_set.base)
            if clipped[id(S)].is_empty():
                raise EmptySetError(
                    f"problem '{problem.name}': the terminal set does not meet the state set "
                    f"of the last stage ('{problem.stages[-1].name}') as the optimiser sees it "
                    f"(after its scheme and the projection of the previous stage's "
                    f"tightened sets), so no final state can satisfy both; enlarge the "
                    f"terminal set or move it inside the stage's state bounds.")
        segments[j].terminal_set = clipped[id(S)]


def _carry(local: list[Segment], stage: Stage, previous: Stage, declared: Stage,
           transition: Transition, cache: _ClipCache, where: str) -> None:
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
    for seg in local:
        key = (id(seg.state_set), id(seg.input_set))
        if key not in cache:
            cache[key] = clip_to_projection(P, previous.state_set, previous.input_set,
                                            seg.state_set, seg.input_set, where,
                                            declared=(declared.state_set, declared.input_set))
        Z, V = cache[key]
        if Z is seg.state_set and V is seg.input_set:
            continue
        seg.state_set, seg.input_set = Z, V
        if seg.tightening is None:
            seg.tightening = Tightening(stage.state_set, stage.input_set)
