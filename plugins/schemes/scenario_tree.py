"""Scheme ``scenario-tree``: branch a stage over discrete disturbance realisations (multi-stage MPC).

The stage's prediction is expanded into a tree of :class:`~mgmpc.graph.Segment` s. With ``r``
realisations ``d_1 .. d_r`` (additive, on the stage's states) and a robust horizon ``R``:

* the root segment has ``steps = 0``: it holds ``x(0)`` and the shared first input ``u(0)`` (its
  switch input). Every tree node owns one input, so non-anticipativity is structural: the
  inputs of two branches are the same variable until they branch;
* each of the first ``R`` steps branches ``r`` ways: a child segment with ``link = "continue"``,
  ``disturbance = d_j`` and ``weight`` = the product of the branch weights along its path, so
  ``x_c(0) = f(x_p(N), u_p(N)) + d_j``;
* levels ``1 .. R-1`` have ``steps = 0`` (one state and one input each); the level-``R`` nodes
  (the leaves) carry the remaining ``N - R`` steps, along which the realisation is held
  (``x(k+1) = f(x(k), u(k)) + d_j``), the usual robust-horizon assumption.

A tree has ``1 + r + ... + r^R`` segments and ``r^R`` leaves; the weights of each level sum to 1
so the objective is the expected cost. Later stages are replicated below every leaf by
:meth:`mgmpc.problem.Problem.graph` (their segments' costs are scaled by the leaf's weight in
the transcription). Any model works, linear or not: only ``f`` is used.

Every segment of the tree carries ``segment.tree``, a :class:`~mgmpc.graph.TreeNode` (level,
branch of realisation indices from the root, the realisation entering it, its probability, and
the tree's realisations, weights and robust horizon); the shifted candidate and the checker read
the tree from it, never from the scheme's name.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.errors import SchemeError, did_you_mean
from mgmpc.graph import Segment, TreeNode
from mgmpc.model import Model
from mgmpc.problem import Stage
from mgmpc.scheme import Scheme, SchemeContext

__all__ = ["ScenarioTreeScheme", "realisation_vectors"]


def realisation_vectors(realisations: list[dict[str, float]], model: Model,
                        where: str = "scheme 'scenario-tree'") -> np.ndarray:
    """The realisations as an array ``(r, nx)`` (states not named are 0).

    Parameters
    ----------
    realisations : list of dict of str to float
        Additive disturbance per state name, one dict per realisation.
    model : Model
        The stage's model.
    where : str
        Context for messages.

    Returns
    -------
    numpy.ndarray, shape (r, nx)

    Raises
    ------
    SchemeError
        If a name is not a state of the model or a value is not finite.
    """
    names = model.states
    out = np.zeros((len(realisations), model.nx))
    for j, real in enumerate(realisations):
        for k, v in real.items():
            if k not in names:
                raise SchemeError(
                    f"{where}: realisations[{j}] names '{k}', which is not a state of "
                    f"'{model.name}'; {did_you_mean(k, names)}expected names from {list(names)}."
                )
            if not np.isfinite(v):
                raise SchemeError(
                    f"{where}: realisations[{j}].{k} must be a finite number, found {v}."
                )
            out[j, names.index(k)] = v
    return out


class ScenarioTreeScheme(Scheme):
    """Plugin ``scheme:scenario-tree`` (any model; first and later positions).

    Parameters
    ----------
    realisations : list of dict of str to float
        Additive disturbance realisations by state name.
    weights : list of float, optional
        Branch probabilities (positive; normalised to sum 1). Default uniform.
    robust_horizon : int
        Number of steps that branch (default 1); at most the stage's steps.
    """

    name: ClassVar[str] = "scenario-tree"
    requires_linear: ClassVar[bool] = False
    allowed_positions: ClassVar[tuple[str, ...]] = ("first", "later")

    class Params(BaseModel):
        """Parameters of ``scheme = { plugin = "scenario-tree", params = {...} }``."""

        model_config = ConfigDict(extra="forbid")
        realisations: list[dict[str, float]] = Field(min_length=1)
        weights: list[float] | None = None
        robust_horizon: int = Field(default=1, ge=1, le=20)

    def __init__(self, realisations: list[dict[str, float]], weights: list[float] | None = None,
                 robust_horizon: int = 1) -> None:
        if not realisations:
            raise SchemeError("scheme 'scenario-tree': expected at least one realisation, found "
                              "none; give e.g. realisations = [{vx = 0.1}, {vx = -0.1}].")
        n = len(realisations)
        w = np.full(n, 1.0 / n) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (n,):
            raise SchemeError(
                f"scheme 'scenario-tree': expected one weight per realisation ({n}), found "
                f"{w.size}; give as many weights as realisations or leave weights out (uniform)."
            )
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise SchemeError(
                f"scheme 'scenario-tree': weights must be positive and finite, found "
                f"{w.tolist()}; drop a realisation instead of giving it weight 0."
            )
        if robust_horizon < 1:
            raise SchemeError(f"scheme 'scenario-tree': robust_horizon must be >= 1, found "
                              f"{robust_horizon}.")
        self.realisations = [dict(r) for r in realisations]
        self.weights = w / w.sum()
        self.robust_horizon = int(robust_horizon)

    @classmethod
    def create(cls, params: ScenarioTreeScheme.Params) -> ScenarioTreeScheme:
        """The scheme object from validated parameters."""
        return cls(params.realisations, params.weights, params.robust_horizon)

    def branches(self, steps: int) -> int:
        """``realisations ** robust_horizon`` leaves per path entering the stage."""
        return len(self.realisations) ** min(self.robust_horizon, steps)

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """The stage as a tree: root (steps 0, shared ``u(0)``), ``robust_horizon`` branching levels.

        Returns
        -------
        list of Segment
            Parents before children; ``parent`` indices are local to the list (the first
            segment is the root).
        """
        self.check(stage, ctx)
        where = f"scheme 'scenario-tree' on stage {ctx.index + 1} ('{stage.name}')"
        R = self.robust_horizon
        if stage.steps < R:
            raise SchemeError(
                f"{where}: robust_horizon = {R} exceeds the stage's {stage.steps} steps; expected "
                f"robust_horizon <= steps; lower it or lengthen the stage."
            )
        if not ctx.is_first and ctx.transition is not None and ctx.transition.exact_shift:
            raise SchemeError(
                f"{where}: the transition into this stage has exact_shift = true, which ties the "
                f"stage's second node to the previous stage, but a scenario tree's second node "
                f"depends on the branch; expected exact_shift = false for this transition."
            )
        D = realisation_vectors(self.realisations, stage.model, where)
        dt = stage.model.dt
        W = self.weights.copy()

        def node(level: int, branch: tuple[int, ...], real: np.ndarray | None,
                 prob: float) -> TreeNode:
            return TreeNode(level, branch, real, prob, D, W, R)

        root = self.segment(stage, ctx, steps=0, tree=node(0, (), None, 1.0),
                            report=self.describe())
        segs = [root]
        frontier: list[tuple[int, tuple[int, ...], float]] = [(0, (), 1.0)]
        for level in range(1, R + 1):
            steps = stage.steps - R if level == R else 0
            nxt: list[tuple[int, tuple[int, ...], float]] = []
            for parent, branch, prob in frontier:
                for j in range(D.shape[0]):
                    p = prob * float(self.weights[j])
                    b = (*branch, j)
                    seg = self.segment(
                        stage, ctx, steps=steps, link="continue", projection=None,
                        exact_shift=False, t_offset=ctx.t_offset + level * dt,
                        disturbance=D[j].copy(), weight=p,
                        label=f"{stage.name} [{'.'.join(str(k) for k in b)}]",
                        tree=node(level, b, D[j].copy(), p),
                    )
                    seg.parent = parent
                    segs.append(seg)
                    nxt.append((len(segs) - 1, b, p))
            frontier = nxt
        return segs

    def describe(self) -> dict[str, object]:
        """Parameters for reports."""
        return {"scheme": self.name, "realisations": self.realisations,
                "weights": self.weights.tolist(), "robust_horizon": self.robust_horizon}
