"""The prediction graph: the one internal form every chain of stages and every scheme compiles to.

A nominal or tube problem is a path of :class:`Segment` s; a scenario tree is a tree. Back ends
read only this structure.

Conventions (``N`` = ``segment.steps``):

* a segment has states ``x(0..N)`` and inputs ``u(0..N-1)``; when it has children it also has a
  *switch input* ``u(N)`` (the paper's ``u(k_s)``) that the children's link uses;
* ``link == "initial"``: ``x(0)`` is the measured state (or, with a tube on the first stage,
  ``x0 - x(0)`` lies in the tube cross-section);
* ``link == "project"``: ``(x_c(0), u_c(0)) = Proj(x_p(N), u_p(N))`` (constraint (4d));
* ``link == "continue"``: ``x_c(0) = f(x_p(N), u_p(N)) + d_c`` (a branch of a scenario tree);
* ``weight`` is relative to the segment's own stage (the product of the branch weights from the
  stage's root); the transcription multiplies it by the weight of the segment the stage hangs
  from, so a later stage replicated below a scenario-tree leaf is weighted by that leaf;
* node ``j`` of a segment is at time ``t + t_offset + j * dt`` (absolute time of the OCP plus offset).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from mgmpc.cost import NormBound, QuadraticCost
from mgmpc.model import Model
from mgmpc.projection import Projection
from mgmpc.sets import Polytope, TimeVaryingSet

__all__ = ["Segment", "InitialTube", "Tightening", "TubeCertificate", "TreeNode", "PredictionGraph"]

Link = Literal["initial", "project", "continue"]


@dataclass(frozen=True)
class InitialTube:
    """Tube on the first stage (Section V, robust first stage).

    The nominal initial state ``x(0)`` is a decision variable with ``x0 - x(0)`` in ``set``, and the
    plant receives ``u(0) + K (x0 - x(0))``.
    """

    set: Polytope
    K: np.ndarray


# --------------------------------------------------------------------------------------------
# the typed contract between schemes and the checker: what a scheme did to a segment
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tightening:
    """The sets a scheme replaced: the stage's own sets before tightening.

    A scheme that gives a segment sets other than the stage's declared ones records the declared
    ones here; the checker's ``constraint-tightening`` obligation then proves the segment's sets lie
    inside them (and ``constraint-projection`` compares projections against the declared sets).

    Attributes
    ----------
    state_set : TimeVaryingSet
        The stage's declared state set.
    input_set : Polytope
        The stage's declared input set.
    """

    state_set: TimeVaryingSet
    input_set: Polytope


@dataclass(frozen=True)
class TubeCertificate:
    """A tube around the nominal prediction (Assumption 2.4), stated by the scheme that built it.

    Any scheme that fills this field gets the checker's tube obligations (``tube-feasible``,
    the tube's part of ``constraint-tightening``, the disturbance of recursive feasibility), whatever
    its name.

    Attributes
    ----------
    D : Polytope
        The additive disturbance set of the segment's model (``x+ = A x + B u + d``, ``d`` in ``D``).
    K : numpy.ndarray, shape (nu, nx)
        The ancillary gain (``u_applied = u + K (x_real - x_nominal)``).
    tube : Polytope
        ``Omega``, robust positively invariant for ``x+ = (A + B K) x + d`` (an
        :class:`~mgmpc.invariant.ImplicitTube` is one, known by its support function).
    alpha : float
        The achieved outer-approximation factor (``nan`` when the scheme did not use one).
    s : int
        The number of terms of the Minkowski sum (``-1`` when not applicable).
    """

    D: Polytope
    K: np.ndarray
    tube: Polytope
    alpha: float = float("nan")
    s: int = -1


@dataclass(frozen=True)
class TreeNode:
    """Where a segment sits in a scenario tree.

    Attributes
    ----------
    level : int
        Depth below the stage's root (0 for the root).
    branch : tuple of int
        Realisation indices from the root.
    realisation : numpy.ndarray or None
        The disturbance realised on entering this segment (``None`` for the root).
    probability : float
        Product of the branch weights from the root.
    realisations : numpy.ndarray, shape (r, nx)
        All realisations of the tree (the same on every node of one tree).
    weights : numpy.ndarray, shape (r,)
        Their weights.
    robust_horizon : int
        Number of branching levels.
    """

    level: int
    branch: tuple[int, ...]
    realisation: np.ndarray | None
    probability: float
    realisations: np.ndarray
    weights: np.ndarray
    robust_horizon: int


@dataclass
class Segment:
    """One piece of the prediction: a model over a number of steps with its sets and cost.

    ``scheme`` (the registry name of the scheme that built the segment) and ``report`` (the numbers
    it derived) are for reports only: the framework and the checker read what a scheme did from
    the typed fields ``tightening``, ``tube``, ``tree`` and ``initial_tube``, never from names.
    """

    stage: int
    model: Model
    steps: int
    state_set: TimeVaryingSet
    input_set: Polytope
    cost: QuadraticCost
    parent: int | None = None
    link: Link = "initial"
    projection: Projection | None = None
    exact_shift: bool = False
    t_offset: float = 0.0
    weight: float = 1.0
    disturbance: np.ndarray | None = None
    terminal_set: Polytope | None = None
    terminal_norms: tuple[NormBound, ...] = ()
    initial_tube: InitialTube | None = None
    label: str = ""
    scheme: str = "nominal"
    tightening: Tightening | None = None
    tube: TubeCertificate | None = None
    tree: TreeNode | None = None
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        """Sampling time of this segment's model."""
        return self.model.dt

    def node_times(self) -> np.ndarray:
        """Offsets (relative to the OCP's time) of the nodes ``0..N``."""
        return self.t_offset + self.dt * np.arange(self.steps + 1)


@dataclass
class PredictionGraph:
    """Segments in topological order (parents before children)."""

    segments: list[Segment]

    def children(self, i: int) -> list[int]:
        """Indices of the segments whose parent is ``i``."""
        return [j for j, s in enumerate(self.segments) if s.parent == i]

    def has_switch_input(self, i: int) -> bool:
        """Whether segment ``i`` carries the extra input ``u(N)`` used by its children."""
        return bool(self.children(i))

    def leaves(self) -> list[int]:
        """Segments without children (they end in the terminal set)."""
        return [i for i in range(len(self.segments)) if not self.children(i)]

    @property
    def is_path(self) -> bool:
        """True when no segment has more than one child (nominal and tube chains)."""
        return all(len(self.children(i)) <= 1 for i in range(len(self.segments)))

    @property
    def root(self) -> Segment:
        """The first segment (starts at the measured state)."""
        return self.segments[0]

    def path_to_leaf(self) -> list[int]:
        """The first root-to-leaf path (the whole graph when it is a path)."""
        path, i = [0], 0
        while kids := self.children(i):
            i = kids[0]
            path.append(i)
        return path

    @property
    def horizon_steps(self) -> int:
        """Number of steps along the first root-to-leaf path (the paper's ``k_f``)."""
        segs = [self.segments[i] for i in self.path_to_leaf()]
        total = sum(s.steps for s in segs)
        # a 'continue' link adds one transition (the parent's switch input is a real step)
        total += sum(1 for s in segs if s.link == "continue")
        return total
