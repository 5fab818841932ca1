"""The paper's constraint tightening for the coarse robot model, derived from the parameters.

Velocity bound (Section IV-B). The coarse model treats the velocity as an input that can jump
between steps; the detailed model can change a velocity component by at most
``Delta = dt * F_max / m`` per step (``dt/m`` is the entry of ``B``, ``F_max`` the force bound).
Any two consecutive coarse velocities in ``[-b, b]`` differ by at most ``2 b``, so the detailed
model can follow every coarse velocity sequence when ``b = Delta / 2``:
``b = 0.5 * 3 / 0.5 / 2 = 1.5 m/s`` for the paper's numbers. This is computed from the *previous*
stage's linear model and input set (``Delta_i = min(h_U(B_i), h_U(-B_i))`` with ``h_U`` the support
function), for every coarse input that is named like a state of the finer model.

Obstacle margin. The obstacles (time windows) are enlarged by ``obstacle_margin`` in the coarse
part only; window rows that coincide with the base set (the outer wall ``py <= 1``) stay as they
are (:meth:`mgmpc.sets.TimeVaryingSet.tighten_windows`).
"""

from __future__ import annotations

from typing import Annotated, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc.errors import SchemeError
from mgmpc.graph import Segment
from mgmpc.problem import Stage
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Box

__all__ = ["RobotGranularityScheme", "velocity_bounds"]


def velocity_bounds(previous: Stage, coarse_inputs: tuple[str, ...]) -> dict[str, float]:
    """``b_i = Delta_i / 2`` per coarse input named like a state of the finer (linear) model."""
    m = previous.model
    if not m.is_linear:
        raise SchemeError(
            f"scheme 'robot-granularity' derives the coarse velocity bound from the finer model's "
            f"B matrix, but '{m.name}' is not linear; give the bound explicitly with "
            f"params.velocity_bound = {{ vx = ..., vy = ... }}."
        )
    A, B = m.A, m.B  # type: ignore[attr-defined]
    out: dict[str, float] = {}
    for name in coarse_inputs:
        if name not in m.states:
            continue
        i = m.states.index(name)
        if not np.array_equal(A[i], np.eye(m.nx)[i]):
            raise SchemeError(
                f"scheme 'robot-granularity': the derivation b = dt F_max / (2 m) needs '{name}' to be "
                f"a pure integrator in '{m.name}' ({name}+ = {name} + B u), but its row of A is "
                f"{A[i].tolist()}; give the bound explicitly with params.velocity_bound."
            )
        row = B[i]
        delta = min(previous.input_set.support(row), previous.input_set.support(-row))
        if not np.isfinite(delta):
            raise SchemeError(
                f"scheme 'robot-granularity': the input set of stage '{previous.name}' is unbounded "
                f"in the direction that drives '{name}', so no velocity bound can be derived; bound "
                f"the inputs {list(m.inputs)}."
            )
        out[name] = float(delta) / 2.0
    if not out:
        raise SchemeError(
            f"scheme 'robot-granularity': none of the coarse inputs {list(coarse_inputs)} is a state "
            f"of the finer model '{m.name}' {list(m.states)}; nothing to derive a bound from."
        )
    return out


class RobotGranularityScheme(Scheme):
    """Plugin ``scheme:robot-granularity`` (later stages only)."""

    name: ClassVar[str] = "robot-granularity"
    requires_linear: ClassVar[bool] = True  # the coarse stage; the finer one may be nonlinear
    allowed_positions: ClassVar[tuple[str, ...]] = ("later",)

    class Params(BaseModel):
        """The obstacle enlargement in metres (the paper: 0.1 m)."""

        model_config = ConfigDict(extra="forbid")
        obstacle_margin: float = Field(default=0.1, ge=0)
        velocity_bound: dict[str, Annotated[float, Field(gt=0, allow_inf_nan=False)]] | None = Field(
            default=None, description="explicit bounds by coarse input name; needed when the finer "
            "model is nonlinear (then the checker verifies them by sampling)")

    def __init__(self, obstacle_margin: float = 0.1,
                 velocity_bound: dict[str, float] | None = None) -> None:
        self.obstacle_margin = float(obstacle_margin)
        self.explicit = dict(velocity_bound) if velocity_bound else None
        self.derived: dict[str, float] = {}

    @classmethod
    def create(cls, params: RobotGranularityScheme.Params) -> RobotGranularityScheme:
        """The scheme object."""
        return cls(params.obstacle_margin, params.velocity_bound)

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """Tighten the coarse input set and enlarge the obstacles."""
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
        else:
            if abs(ctx.previous.model.dt - stage.model.dt) > 1e-12:
                raise SchemeError(
                    f"scheme 'robot-granularity': the derived bound assumes one sampling time, but "
                    f"stage '{ctx.previous.name}' has dt = {ctx.previous.model.dt:g} s and stage "
                    f"'{stage.name}' dt = {stage.model.dt:g} s; use equal dt or give "
                    f"params.velocity_bound explicitly."
                )
            bounds = velocity_bounds(ctx.previous, stage.model.inputs)
        self.derived = bounds
        b = np.array([bounds.get(n, np.inf) for n in stage.model.inputs])
        V_n = stage.input_set.intersect(Box(-b, b))
        Z_n = stage.state_set.tighten_windows(self.obstacle_margin)
        return [self.tightened_segment(stage, ctx, Z_n, V_n)]

    def describe(self) -> dict[str, object]:
        """Derived numbers for reports."""
        return {"scheme": self.name, "velocity_bound": dict(self.derived),
                "obstacle_margin": self.obstacle_margin}
