"""Broken schemes for the checker's tests (hand-built segments with the typed scheme contract)."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from mgmpc.graph import Segment, TubeCertificate
from mgmpc.problem import Problem, Stage
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow


class LooseningScheme(Scheme):
    """Obstacles 'tightened' in the wrong direction: every window row moved outward by 0.1 m."""

    name: ClassVar[str] = "loosening"

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        S = stage.state_set
        wins = []
        for w in S.windows:
            cuts = w.set.h < S.base.support_many(w.set.H) - 1e-9
            h = np.where(cuts, w.set.h + 0.1, w.set.h)  # margin -0.1 m
            wins.append(TimeWindow(w.t_start, w.t_end, Polytope(w.set.H, h)))
        return [self.tightened_segment(stage, ctx, TimeVaryingSet(S.base, wins), stage.input_set)]


class ThinTubeScheme(Scheme):
    """A dead-beat tube for the single integrator computed for D/2 while D is declared.

    With ``K = -I / dt`` the error dynamics are ``e+ = d``, so the mRPI set is D itself; the
    scheme uses ``Omega = D / 2`` (too thin) and tightens by it.
    """

    name: ClassVar[str] = "thin-tube"  # a third-party name: the checker reads segment.tube only

    def __init__(self, half_width: float = 0.1, factor: float = 0.5) -> None:
        self.w, self.factor = half_width, factor

    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        m = stage.model
        D = Box(-self.w * np.ones(m.nx), self.w * np.ones(m.nx))
        K = -np.eye(m.nu) / m.dt
        Omega = D.scaled(self.factor)
        Zn = stage.state_set.pontryagin_difference(Omega)
        Vn = stage.input_set.pontryagin_difference(Omega.linear_image(K))
        return [self.tightened_segment(stage, ctx, Zn, Vn,
                                       tube=TubeCertificate(D, K, Omega, alpha=0.0, s=1))]


def with_coarse_scheme(problem: Problem, scheme: Scheme) -> Problem:
    """The same problem with another scheme on stage 2."""
    st = list(problem.stages)
    s2 = st[1]
    st[1] = Stage(s2.model, s2.steps, s2.cost, s2.state_set, s2.input_set, scheme, s2.name)
    return Problem(st, problem.transitions, problem.terminal_set, name=problem.name + "-broken")


HERE = Path(__file__).resolve().parent
BROKEN = HERE / "broken"
ROOT = HERE.parents[1]
