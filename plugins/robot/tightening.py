"""The paper's constraint tightening for the coarse robot model: a thin use of scheme
``consistency`` (:mod:`mgmpc.plugins.schemes.consistency`).

Velocity bound (Section IV-B). The coarse model treats the velocity as an input that can jump
between steps; the detailed model can change a velocity component by at most
``Delta = dt * F_max / m`` per step. Uniform model consistency (the detailed model hands over from
every coarse velocity v to every next one v') needs ``|v' - v| <= Delta``, i.e. ``b = Delta / 2``:
``0.5 * 3 / 0.5 / 2 = 1.5 m/s`` for the paper's numbers. The bound is computed, not typed: the
generic computation (:func:`mgmpc.consistency.consistent_input_set`) scales the declared coarse
input set down to the largest uniformly consistent one, from the finer stage's linear model and its
sets as its optimiser sees them (a tube's tightened input set included), over ``r`` fine steps when
``dt_coarse = r dt_fine``. The computation reads the coarse states and inputs by name in the finer
model (px, py and vx, vy), not through the transition's projection, so that a broken or nonlinear
projection still gives the paper's bound and is left to the checker; scheme ``consistency`` uses
the transition's projection.

Obstacle margin. The obstacles (time windows) are enlarged by ``obstacle_margin`` in the coarse
part only; window rows that coincide with the base set (the outer wall ``py <= 1``) stay as they
are (:meth:`mgmpc.sets.TimeVaryingSet.tighten_windows`).

A nonlinear finer model (``robot-drag``) needs the bound given explicitly
(``params.velocity_bound``); the checker then verifies it by sampling.
"""

from __future__ import annotations

from typing import Annotated, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.errors import MgmpcError, SchemeError
from mgmpc.graph import Segment
from mgmpc.plugins.linear import select_projection
from mgmpc.plugins.schemes.consistency import ConsistencyScheme, consistent_stage_inputs
from mgmpc.problem import Stage
from mgmpc.scheme import SchemeContext
from mgmpc.sets import Box

__all__ = ["RobotGranularityScheme"]


class RobotGranularityScheme(ConsistencyScheme):
    """Plugin ``scheme:robot-granularity`` (later stages only)."""

    name: ClassVar[str] = "robot-granularity"
    requires_linear: ClassVar[bool] = True  # the coarse stage; the finer one may be nonlinear
    allowed_positions: ClassVar[tuple[str, ...]] = ("later",)

    class Params(BaseModel):  # type: ignore[assignment]
        """The obstacle enlargement in metres (the paper: 0.1 m)."""

        model_config = ConfigDict(extra="forbid")
        obstacle_margin: float = Field(default=0.1, ge=0)
        velocity_bound: dict[str, Annotated[float, Field(gt=0, allow_inf_nan=False)]] | None = Field(
            default=None, description="explicit bounds by coarse input name; needed when the finer "
            "model is nonlinear (then the checker verifies them by sampling)")

    def __init__(self, obstacle_margin: float = 0.1,
                 velocity_bound: dict[str, float] | None = None) -> None:
        super().__init__(window_margin=obstacle_margin)
        self.obstacle_margin = float(obstacle_margin)
        self.explicit = dict(velocity_bound) if velocity_bound else None
        self.derived: dict[str, float] = {}

    @classmethod
    def create(cls, params: RobotGranularityScheme.Params) -> RobotGranularityScheme:  # type: ignore[override]
        """The scheme object."""
        return cls(params.obstacle_margin, params.velocity_bound)

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """Compute (or take) the coarse velocity bound and enlarge the obstacles."""
        self.check(stage, ctx)
        assert ctx.previous is not None  # guaranteed by allowed_positions
        if self.explicit is not None:
            unknown = set(self.explicit) - set(stage.model.inputs)
            if unknown:
                raise SchemeError(
                    f"scheme 'robot-granularity': velocity_bound names {sorted(unknown)} are not "
                    f"inputs of '{stage.model.name}' {list(stage.model.inputs)}."
                )
            bounds = dict(self.explicit)
            b = np.array([bounds.get(n, np.inf) for n in stage.model.inputs])
            V_n = stage.input_set.intersect(Box(-b, b))
            Z_base = None
        else:
            fine = ctx.previous_segment.model if ctx.previous_segment is not None else \
                ctx.previous.model
            if not fine.is_linear:
                raise SchemeError(
                    f"scheme 'robot-granularity' computes the coarse velocity bound from the finer "
                    f"model's linear dynamics, but '{fine.name}' is not linear; give the bound "
                    f"explicitly with params.velocity_bound = {{ vx = ..., vy = ... }}."
                )
            try:
                by_name = select_projection(f"{fine.name}->{stage.model.name} (by name)", fine,
                                            stage.model, list(stage.model.states),
                                            list(stage.model.inputs))
            except MgmpcError as exc:
                raise SchemeError(
                    f"scheme 'robot-granularity' computes the coarse velocity bound through the "
                    f"coarse states and inputs named like states or inputs of the finer model "
                    f"'{fine.name}' {list(fine.states)}, but: {exc} Give the bound explicitly "
                    "with params.velocity_bound, or use scheme 'consistency', which uses the "
                    "transition's projection."
                ) from exc
            res = consistent_stage_inputs(stage, ctx, self.name, projection=by_name)
            V_n, Z_base = res.input_set, res.state_set
            ub = V_n.bounding_box().ub
            bounds = {n: float(ub[i]) for i, n in enumerate(stage.model.inputs)}
            self.computed = {"scale": res.scale, "time_s": res.time_s,
                             "hidden_state_bounds": {fine.states[i]: [lo, hi]
                                                     for i, (lo, hi) in res.hidden.items()},
                             "state_set_tightened": res.state_set is not None}
        self.derived = bounds
        return [self._segment(stage, ctx, V_n, Z_base)]

    def describe(self) -> dict[str, object]:
        """Derived numbers for reports."""
        return {"scheme": self.name, **self.computed, "velocity_bound": dict(self.derived),
                "obstacle_margin": self.obstacle_margin}
