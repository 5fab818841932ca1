"""The shift's small NLPs are built once per (model, projection, set shapes), the numbers of a
call being parameters: reuse gives the answers a fresh build gives."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from mgmpc import shift
from mgmpc.build import load
from mgmpc.projection import Projection
from mgmpc.sets import Polytope


@pytest.fixture(scope="module")
def drag(examples_dir):  # type: ignore[no-untyped-def]
    return load(examples_dir / "robot_drag.toml")


def _box(lo: list[float], hi: list[float]) -> Polytope:
    return Polytope.from_box(np.array(lo), np.array(hi))


def _kinds() -> list[object]:
    return [k[0] for k in shift._NLPS]


def test_find_input_builds_once_and_answers_each_call(drag) -> None:  # type: ignore[no-untyped-def]
    shift._NLPS.clear()
    m = drag.problem.stages[0].model
    assert not m.is_linear
    U = _box([-3, -3], [3, 3])
    answers = []
    for px in (1.0, 2.0):
        x = np.array([px, 0.5, 0.0, -0.2])
        T = _box([px + 0.2, 0.0, -0.5, -1.0], [px + 0.6, 3.0, 0.5, 1.0])
        u, res = shift.find_input(m, x, U, T)
        assert res < 1e-7
        assert T.violation(m.f(x, u)) < 1e-6 and U.violation(u) < 1e-9
        answers.append(u)
    assert _kinds() == ["find_input"]  # one NLP for both calls
    # a fresh build gives the same answer as the cached one
    shift._NLPS.clear()
    u2, _ = shift.find_input(m, np.array([2.0, 0.5, 0.0, -0.2]), U,
                             _box([2.2, 0.0, -0.5, -1.0], [2.6, 3.0, 0.5, 1.0]))
    assert np.max(np.abs(u2 - answers[1])) < 1e-9
    # an unreachable target: the residual is the violation, not zero
    far = _box([20.0, 0.0, -0.5, -1.0], [21.0, 3.0, 0.5, 1.0])
    _, res = shift.find_input(m, np.array([1.0, 0.5, 0.0, -0.2]), U, far)
    assert res > 10.0


def test_other_set_shapes_build_another_nlp(drag) -> None:  # type: ignore[no-untyped-def]
    shift._NLPS.clear()
    m = drag.problem.stages[0].model
    x = np.array([1.0, 0.5, 0.0, -0.2])
    T = _box([1.2, 0.0, -0.5, -1.0], [1.6, 3.0, 0.5, 1.0])
    shift.find_input(m, x, _box([-3, -3], [3, 3]), T)
    tri = Polytope(np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]), np.array([3.0, 3.0, 3.0]))
    u, res = shift.find_input(m, x, tri, T)
    assert res < 1e-7 and tri.violation(u) < 1e-9
    assert len(shift._NLPS) == 2


def test_lift_input_nonlinear_projection_reuses_its_nlp(drag) -> None:  # type: ignore[no-untyped-def]
    shift._NLPS.clear()
    fine, coarse = drag.problem.stages[0].model, drag.problem.stages[1].model

    def fn(x, u):  # type: ignore[no-untyped-def]
        v0 = x[1] + 0.1 * u[0] + 0.05 * u[0] ** 2
        if isinstance(x, ca.SX) or isinstance(u, ca.SX):
            return ca.vertcat(x[0], x[2]), ca.vertcat(v0, x[3] + 0.1 * u[1])
        return np.array([x[0], x[2]]), np.array([v0, x[3] + 0.1 * u[1]])

    P = Projection("cubic", fine, coarse, fn)
    U = _box([-3, -3], [3, 3])
    x = np.array([1.0, 0.5, 0.2, -0.2])
    for v_target in ([0.6, -0.1], [0.46, 0.0]):
        u, res = shift.lift_input(P, x, np.array([1.0, 0.2]), np.array(v_target), U)
        assert res < 1e-6
        assert np.allclose(fn(x, u)[1], v_target, atol=1e-6)
    assert _kinds() == ["lift"]
    _, res = shift.lift_input(P, x, np.array([5.0, 0.2]), np.array([0.6, -0.1]), U)
    assert res == pytest.approx(4.0, abs=1e-6)  # z is not reachable: the residual says by how much


def test_closed_loop_shift_builds_each_nlp_once(drag) -> None:  # type: ignore[no-untyped-def]
    shift._NLPS.clear()
    ctrl = drag.controller()
    r = ctrl.step(drag.x0, 0.0)
    tr = ctrl.transcription
    x1 = tr.graph.segments[0].model.f(drag.x0, r.u)
    first = shift.shifted_candidate(tr, r.w, 0.0, x_meas=x1)
    built = dict(shift._NLPS)
    again = shift.shifted_candidate(tr, r.w, 0.0, x_meas=x1)
    assert _kinds() == ["lift_exact"]  # the nonlinear detailed model's exact-shift lift
    assert all(shift._NLPS[k][1] is built[k][1] for k in built)
    assert np.array_equal(first.w, again.w) and first.failures == again.failures
    shift._NLPS.clear()  # a fresh build: the same candidate
    fresh = shift.shifted_candidate(tr, r.w, 0.0, x_meas=x1)
    assert np.max(np.abs(fresh.w - first.w)) < 1e-9
