"""The condensed QP form is kept per QP (plugins/backends/qp_solvers/base.py): a controller built
again reuses it, with the same arrays bit for bit, read-only, and DAQP gets its own copies."""

from __future__ import annotations

import numpy as np
import pytest

import mgmpc.plugins.backends.qp_solvers.base as base

NAME = "building_scenario.toml"  # equalities (the dynamics) and affine bounds: DAQP, condensed


def _solver(built):  # noqa: ANN001, ANN202
    ctrl = built.controller()
    return ctrl, ctrl.backend._solver


def test_a_rebuilt_condensed_form_is_the_same_bits(example_problem) -> None:  # noqa: ANN001
    built = example_problem(NAME)
    base._CONDENSED.clear()
    base._ELIMINATIONS.clear()
    _, cold = _solver(built)
    assert isinstance(cold, base.CondensedQPSolver) and cold.qp.affine
    names = ("Z", "Wp", "H", "_ZPWp", "_Zq0", "C", "_AinWp", "_S")
    arrays = {k: np.array(getattr(cold, k)) for k in names}
    _, warm = _solver(built)  # from the cache
    assert all(getattr(warm, k) is getattr(cold, k) for k in names)
    base._CONDENSED.clear()
    base._ELIMINATIONS.clear()
    _, again = _solver(built)  # computed again from nothing
    for k in names:
        assert getattr(again, k) is not getattr(cold, k)
        assert getattr(again, k).tobytes() == arrays[k].tobytes(), k
        assert not getattr(again, k).flags.writeable, k
    with pytest.raises(ValueError, match="read-only"):
        again.H[0, 0] = 1.0


def test_the_cached_form_solves_like_a_fresh_one(example_problem) -> None:  # noqa: ANN001
    built = example_problem(NAME)
    base._CONDENSED.clear()
    base._ELIMINATIONS.clear()
    results = []
    for _ in range(2):  # cold, then from the cache
        ctrl, _ = _solver(built)
        res = built.simulate(ctrl)
        results.append(np.concatenate([res.states.ravel(), res.inputs.ravel()]))
    assert results[0].tobytes() == results[1].tobytes()
