"""Stages, transitions and the N-stage :class:`Problem` (the paper's OCP (4), generalised).

Stage 1 starts at the measured state; stage ``i+1`` starts where the projection of stage ``i``'s
last state and switch input lands (constraint (4d)); the last stage ends in the terminal set (4f).
N = 1 is plain MPC, the paper has N = 2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mgmpc.cost import NormBound, QuadraticCost
from mgmpc.errors import DimensionError, InitialStateError, ModelError
from mgmpc.graph import PredictionGraph
from mgmpc.graph_build import build_graph
from mgmpc.model import Model
from mgmpc.projection import Projection
from mgmpc.scheme import Scheme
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
    _derived: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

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
        """The prediction graph, built once by :func:`mgmpc.graph_build.build_graph` (cached).

        Returns
        -------
        PredictionGraph
            Each stage's scheme applied and the results chained, robustness carried along the
            chain (docs/schemes.md, "Robustness along the chain").
        """
        if self._graph is None:
            self._graph = build_graph(self)
        return self._graph

    def derived(self) -> dict[str, Any]:
        """The cache of objects built from this problem alone, by name (the phase problems of a
        multi-rate chain, the checker's controllers and set-ups): it lives and dies with the
        problem, and the same dict is returned on every call.

        Returns
        -------
        dict
            Empty at first; callers keep their entries under their own keys.
        """
        return self._derived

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

