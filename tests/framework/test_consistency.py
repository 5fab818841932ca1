"""mgmpc.consistency: uniform model consistency computed and checked, against hand derivations."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc.consistency import (
    LinearTransition,
    TransitionSets,
    affine_residual,
    check_uniform,
    consistent_input_set,
    hidden_bounds,
    hidden_components,
    rate_ratio,
    representable_states,
    switch_states,
)
from mgmpc.errors import ModelError, SetError
from mgmpc.examples.linear_models import RC_AIR_HEAT_BOUND
from mgmpc.model import LinearModel
from mgmpc.plugins.robot.models import RobotDrag
from mgmpc.projection import LinearProjection
from mgmpc.sets import Box


# ---------------------------------------------------------------------------- models
def _robot(m: float = 0.5, dt: float = 0.5, fmax: float = 3.0, dt_coarse: float | None = None
           ) -> tuple[LinearTransition, LinearModel, LinearModel]:
    """The paper's double integrator (px, vx, py, vy; F/m) and the coarse single integrator."""
    a = np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[0.0], [dt / m]])
    A = np.kron(np.eye(2), a)
    B = np.kron(np.eye(2), b)
    fine = LinearModel("di", ("px", "vx", "py", "vy"), ("Fx", "Fy"), dt, A, B,
                       state_set=Box([0, -3, -1, -3], [30, 3, 1, 3]),
                       input_set=Box([-fmax] * 2, [fmax] * 2))
    dtc = dt if dt_coarse is None else dt_coarse
    coarse = LinearModel("si", ("px", "py"), ("vx", "vy"), dtc, np.eye(2), dtc * np.eye(2),
                         state_set=Box([0, -1], [30, 1]), input_set=Box([-3] * 2, [3] * 2))
    sel = np.zeros((2, 4))
    sel[0, 0] = sel[1, 2] = 1.0
    vel = np.zeros((2, 4))
    vel[0, 1] = vel[1, 3] = 1.0
    P = LinearProjection("robot", fine, coarse, sel, np.zeros((2, 2)), vel, np.zeros((2, 2)))
    return LinearTransition.from_models(fine, coarse, P), fine, coarse


def _rc() -> tuple[LinearTransition, LinearModel, LinearModel]:
    """The RC chain of mgmpc.examples.linear_models.rc_air_chain_toml."""
    A = np.array([[0.85, 0.1, 0.05], [0.05, 0.95, 0.0], [0.02, 0.0, 0.98]])
    fine = LinearModel("rc3", ("Ta", "Tw", "Ts"), ("q",), 1.0, A, np.array([[0.5], [0.0], [0.0]]),
                       state_set=Box([18.0] * 3, [22.0] * 3), input_set=Box([-5.0], [5.0]))
    air = LinearModel("air", ("Ta",), ("h",), 1.0, np.eye(1), np.eye(1),
                      state_set=Box([18.0], [22.0]), input_set=Box([-5.0], [5.0]))
    P = LinearProjection("heat", fine, air, [[1.0, 0.0, 0.0]], [[0.0]], [[-0.15, 0.1, 0.05]],
                         [[0.5]])
    return LinearTransition.from_models(fine, air, P), fine, air


def _compute(tr, fine, coarse, **kw):  # type: ignore[no-untyped-def]
    return consistent_input_set(tr, fine.state_set, fine.input_set, coarse.state_set,
                                coarse.input_set, **kw)


def _sets(tr, fine, coarse, bound):  # type: ignore[no-untyped-def]
    V = Box([-bound] * coarse.nu, [bound] * coarse.nu)
    return TransitionSets([fine.state_set] * (tr.r + 1), fine.input_set, [coarse.state_set] * 3, V,
                          X_before=fine.state_set)


# ---------------------------------------------------------------------------- the robot
@pytest.mark.parametrize(("m", "dt", "fmax"), [(0.5, 0.5, 3.0), (1.0, 0.5, 3.0), (0.5, 0.25, 3.0),
                                               (0.5, 0.5, 2.0)])
def test_robot_velocity_bound_is_dt_fmax_over_2m(m: float, dt: float, fmax: float) -> None:
    """Positions agree for any input (z+ = p + dt v = p + dt vx); the hand-over from the coarse
    velocity v (the detailed vx at the switch) to every next v' needs v' = v + dt F / m with
    |F| <= F_max, i.e. |v' - v| <= dt F_max / m for all v, v' in [-b, b]: 2 b <= dt F_max / m.
    The paper's numbers: 0.5 * 3 / 0.5 / 2 = 1.5 m/s. Nothing is hidden."""
    tr, fine, coarse = _robot(m, dt, fmax)
    res = _compute(tr, fine, coarse)
    b = dt * fmax / m / 2
    np.testing.assert_allclose(res.input_set.bounding_box().ub, [b, b], rtol=1e-7)
    np.testing.assert_allclose(res.input_set.bounding_box().lb, [-b, -b], rtol=1e-7)
    assert res.scale == pytest.approx(b / 3.0, rel=1e-7)
    assert res.hidden == {}
    assert res.residual <= 1e-9
    # the exact vertex check agrees: b holds, 1 % more fails by the velocity jump's excess 2 * 0.01 b
    assert check_uniform(tr, _sets(tr, fine, coarse, b)).residual <= 1e-7
    bad = check_uniform(tr, _sets(tr, fine, coarse, 1.01 * b))
    assert bad.residual == pytest.approx(0.02 * b, rel=1e-6)
    assert abs(bad.worst["v_next"][0] - bad.worst["v"][0]) == pytest.approx(2.02 * b) or \
        abs(bad.worst["v_next"][1] - bad.worst["v"][1]) == pytest.approx(2.02 * b)


def test_robot_paper_numbers_exactly_1_5() -> None:
    tr, fine, coarse = _robot()
    res = _compute(tr, fine, coarse)
    assert res.input_set.bounding_box().ub.tolist() == [1.5, 1.5]  # snapped, not 1.4999999
    assert res.n_lp <= 10  # secant steps on a piecewise-linear excess, not a bisection


def test_multi_rate_robot_first_fine_step_cannot_accelerate() -> None:
    """dt_coarse = 1.0 = 2 x 0.5 (r = 2): from (p, v) the two fine steps give
    p2 = p + 0.5 v + 0.5 (v + a1) = p + v + 0.5 a1 with a1 = dt F1 / m, and the coarse step is
    p + 1.0 v, so a1 = 0; then v2 = v + a2 = v' needs |v' - v| <= dt F_max / m: again
    b = dt F_max / (2 m) (1.5 for m = 0.5, 0.75 for m = 1)."""
    for m, b in ((0.5, 1.5), (1.0, 0.75)):
        tr, fine, coarse = _robot(m=m, dt_coarse=1.0)
        assert tr.r == 2
        res = _compute(tr, fine, coarse)
        np.testing.assert_allclose(res.input_set.bounding_box().ub, [b, b], rtol=1e-7)
        assert check_uniform(tr, _sets(tr, fine, coarse, b)).residual <= 1e-7
        assert check_uniform(tr, _sets(tr, fine, coarse, 1.05 * b)).residual > 1e-3


# ---------------------------------------------------------------------------- hidden states
def test_rc_heat_bound_matches_its_closed_form() -> None:
    """Closed form, by hand. x = (Ta, Tw, Ts), z = Ta, v = h = hm(x) + 0.5 q with
    hm(x) = -0.15 Ta + 0.1 Tw + 0.05 Ts, and Ta+ = 0.85 Ta + 0.1 Tw + 0.05 Ts + 0.5 q = Ta + h:
    the air model's step is exact whenever the detailed input realises h. Wall and slab are
    hidden. Tw+ = 0.05 Ta + 0.95 Tw and Ts+ = 0.02 Ta + 0.98 Ts are convex combinations, so they
    stay in [18, 22], and the one-step image of X covers X: X_switch = X, hidden range [18, 22].

    At the switch, q = w (fixed by the coarse node); the hand-over to v' = h' from the next state
    x+ needs q' = 2 (h' - hm(x+)) in [-5, 5], i.e. h' - 2.5 <= hm(x+) <= h' + 2.5, for every x+
    the coarse OCP can use with h': Ta+ in [18, 22 - h'] (its successor Ta+ + h' <= 22), Tw+, Ts+
    anywhere in [18, 22]. For h' = b > 0 the smallest hm(x+) is at Ta+ = 22 - b, Tw+ = Ts+ = 18:
    hm = -0.15 (22 - b) + 0.15 * 18 = -0.15 (4 - b). So -0.15 (4 - b) >= b - 2.5, i.e.
    1.9 >= 0.85 b: b = 1.9 / 0.85 = 2.2353 (symmetric for h' < 0). That corner is reachable:
    x = (18, 18, 18), h = 4 - b (q = 2 h <= 5), gives x+ = (22 - b, 18, 18)."""
    tr, fine, air = _rc()
    assert hidden_components(tr) == [1, 2]
    for reach in (True, False):
        res = _compute(tr, fine, air, reach=reach)
        assert res.input_set.bounding_box().ub[0] == pytest.approx(1.9 / 0.85, abs=1e-6)
        assert res.input_set.bounding_box().ub[0] == pytest.approx(RC_AIR_HEAT_BOUND, abs=1e-6)
        assert res.hidden == {1: (pytest.approx(18.0), pytest.approx(22.0)),
                              2: (pytest.approx(18.0), pytest.approx(22.0))}
    assert check_uniform(tr, _sets(tr, fine, air, RC_AIR_HEAT_BOUND)).residual <= 1e-7
    bad = check_uniform(tr, _sets(tr, fine, air, 2.3))
    assert bad.residual > 1e-3
    assert bad.worst["v_next"] == [pytest.approx(-2.3)]  # the symmetric corner, h' = -b
    assert bad.worst["x"][1:] == [pytest.approx(22.0), pytest.approx(22.0)]  # hidden at the top


def test_the_affine_certificate_is_sound_and_exact_here() -> None:
    """Whenever the affine certificate holds the vertex check does; for these models the
    realising inputs are affine in (x, w, v'), so both agree on either side of the bound."""
    for (tr, fine, coarse), b in ((_rc(), RC_AIR_HEAT_BOUND), (_robot(), 1.5)):
        for f, ok in ((0.98, True), (1.02, False)):
            S = _sets(tr, fine, coarse, f * b)
            assert (affine_residual(tr, S) <= 1e-9) == ok
            assert (check_uniform(tr, S).residual <= 1e-7) == ok


def test_the_affine_certificate_lp_is_the_same_dense_and_sparse(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Small LPs are built as dense arrays (no scipy at load), large ones sparse: one LP."""
    import mgmpc.consistency as consistency

    tr, fine, coarse = _robot()
    for f in (0.98, 1.02):
        S = _sets(tr, fine, coarse, f * 1.5)
        dense = affine_residual(tr, S)
        monkeypatch.setattr(consistency, "_DENSE_LP_ENTRIES", 0)
        sparse = affine_residual(tr, S)
        monkeypatch.undo()
        assert dense == sparse
        assert (dense <= 1e-9) == (f < 1.0)


def test_switch_states_are_the_reachable_part_of_x() -> None:
    """A 1-D x+ = 0.5 x + u with X = [-4, 4], U = [-1, 1]: the switch states are [-3, 3]."""
    fine = LinearModel("lag", ("x",), ("u",), 1.0, [[0.5]], [[1.0]],
                       state_set=Box([-4.0], [4.0]), input_set=Box([-1.0], [1.0]))
    coarse = LinearModel("c", ("y",), ("w",), 1.0, [[1.0]], [[1.0]],
                         state_set=Box([-9.0], [9.0]), input_set=Box([-1.0], [1.0]))
    P = LinearProjection("p", fine, coarse, [[0.0]], [[0.0]], [[0.0]], [[1.0]])  # (0, u)
    tr = LinearTransition.from_models(fine, coarse, P)
    Xs = switch_states(tr, fine.state_set, fine.input_set, fine.state_set)
    bb = Xs.bounding_box()
    np.testing.assert_allclose([bb.lb[0], bb.ub[0]], [-3.0, 3.0])
    assert hidden_components(tr) == [0]  # (z, v) = (0, u): the state is hidden
    assert hidden_bounds(tr, Xs) == {0: (pytest.approx(-3.0), pytest.approx(3.0))}


def test_a_coarse_state_set_wider_than_the_fine_one_is_cut_to_its_projection() -> None:
    """RC: Ta in [17, 23] declared for the air model while the detailed Ta is in [18, 22]."""
    tr, fine, air = _rc()
    assert representable_states(tr, fine.state_set, fine.input_set, air.state_set) is None
    wide = Box([17.0], [23.0])
    cut = representable_states(tr, fine.state_set, fine.input_set, wide)
    assert cut is not None and cut.equals(Box([18.0], [22.0]))
    res = consistent_input_set(tr, fine.state_set, fine.input_set, wide, air.input_set)
    assert res.state_set is not None and res.state_set.equals(Box([18.0], [22.0]))
    assert res.input_set.bounding_box().ub[0] == pytest.approx(RC_AIR_HEAT_BOUND, abs=1e-6)
    off = consistent_input_set(tr, fine.state_set, fine.input_set, wide, air.input_set,
                               states=False)
    assert off.state_set is None and off.input_set.bounding_box().ub[0] == pytest.approx(0.0)


# ---------------------------------------------------------------------------- bad input
def test_rate_ratio_must_be_a_positive_integer() -> None:
    assert rate_ratio(0.5, 1.0) == 2 and rate_ratio(0.5, 0.5) == 1
    for dtc in (0.25, 0.75):
        with pytest.raises(ModelError, match="integer multiple"):
            rate_ratio(0.5, dtc, "transition 1")


def test_nonlinear_model_and_non_affine_projection_are_refused() -> None:
    tr, fine, coarse = _robot()
    drag = RobotDrag.create(RobotDrag.Params())
    P = LinearProjection("robot", fine, coarse, tr.Px[:2], tr.Pu[:2], tr.Px[2:], tr.Pu[2:])
    with pytest.raises(ModelError, match="is not linear"):
        LinearTransition.from_models(drag, coarse, P, "transition 1")
    with pytest.raises(ModelError, match="is not affine"):
        LinearTransition.from_models(fine, coarse, object(), "transition 1")


def test_unbounded_v_bad_centre_and_no_consistent_scaling_are_errors() -> None:
    tr, fine, coarse = _robot()
    with pytest.raises(SetError, match="coarse input set V is unbounded"):
        consistent_input_set(tr, fine.state_set, fine.input_set, coarse.state_set,
                             Box([-np.inf, -3.0], [np.inf, 3.0]))
    with pytest.raises(SetError, match="lies outside the coarse input set V"):
        _compute(tr, fine, coarse, centre=np.array([5.0, 0.0]))
    # a centre at the wall: v = (3, 3) cannot be held (the velocity would have to stay 3 while
    # the next coarse input is the same 3: fine), but moving off it needs |v' - v| <= 3 for all
    # v, v' in the scaled set, which a scaling about (3, 3) meets up to lam = 0.5: still a set
    res = _compute(tr, fine, coarse, centre=np.array([3.0, 3.0]))
    np.testing.assert_allclose(res.input_set.bounding_box().lb, [0.0, 0.0], atol=1e-6)
    # a coarse model that drifts (z+ = z + dt v + 1): no scaling is consistent
    drift = LinearModel("si", ("px", "py"), ("vx", "vy"), 0.5, np.eye(2), 0.5 * np.eye(2),
                        c=[1.0, 0.0], state_set=coarse.state_set, input_set=coarse.input_set)
    tr2 = LinearTransition(tr.A, tr.B, tr.c, drift.A, drift.B, drift.c, tr.Px, tr.Pu, tr.p0)
    with pytest.raises(SetError, match="no scaling of the coarse input set"):
        consistent_input_set(tr2, fine.state_set, fine.input_set, drift.state_set,
                             drift.input_set)


def test_unbounded_q_is_an_error_in_the_check() -> None:
    """Positions without bounds in both stages: Q is unbounded along px."""
    tr, fine, coarse = _robot()
    X = Box([-np.inf, -3, -1, -3], [np.inf, 3, 1, 3])
    Z = Box([-np.inf, -1], [np.inf, 1])
    S = TransitionSets([X] * 2, fine.input_set, [Z] * 3, coarse.input_set)
    with pytest.raises(SetError, match="unbounded"):
        check_uniform(tr, S)


def test_the_same_computation_is_answered_from_the_cache() -> None:
    """A file loaded twice (or a sweep's repeats) reuses the result; any change recomputes."""
    tr, fine, coarse = _robot()
    a = _compute(tr, fine, coarse)
    assert _compute(tr, fine, coarse) is a
    b = _compute(tr, fine, coarse, reach=False)
    assert b is not a and b.input_set.bounding_box().ub.tolist() == [1.5, 1.5]
    tr2, fine2, coarse2 = _robot(fmax=2.0)
    assert _compute(tr2, fine2, coarse2).input_set.bounding_box().ub[0] == pytest.approx(1.0)
