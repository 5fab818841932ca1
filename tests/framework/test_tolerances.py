"""One tolerance table: the checker, the controller and the sets take their defaults from it."""

from __future__ import annotations

import inspect

from mgmpc.controller import Controller
from mgmpc.problem import Problem
from mgmpc.proofs._common import TOLERANCES as CHECKER_TOLERANCES
from mgmpc.proofs._common import CheckContext
from mgmpc.sets import Polytope, TimeVaryingSet
from mgmpc.tolerances import TOLERANCES, Tolerances


def _default(fn: object, name: str) -> object:
    return inspect.signature(fn).parameters[name].default  # type: ignore[arg-type]


def test_every_layer_reads_the_one_table() -> None:
    assert CHECKER_TOLERANCES is TOLERANCES
    assert _default(Controller.__init__, "feas_tol") == TOLERANCES.feasibility
    assert _default(Problem.check_initial_state, "tol") == TOLERANCES.equality
    assert _default(Polytope.contains, "tol") == TOLERANCES.equality
    assert _default(TimeVaryingSet.contains, "tol") == TOLERANCES.equality
    assert _default(Polytope.equals, "tol") == TOLERANCES.lp
    assert CheckContext.__dataclass_fields__["tol"].default is TOLERANCES
    assert (TOLERANCES.feasibility, TOLERANCES.equality, TOLERANCES.lp) == (1e-6, 1e-9, 1e-7)
    assert Tolerances(feasibility=1e-4).lp == TOLERANCES.lp
