"""The SQP back end's condensed QP (plugins/backends/sqp_condensing.py) and its buffered CasADi
evaluations (framework/casadi_buffer.py): the condensed QP gives the uncondensed QP's step and
multipliers; the pivots make J_D lower triangular with a constant diagonal at every point; no
elimination where the structure is absent; buffered outputs equal the Function's."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import mgmpc
from mgmpc.casadi_buffer import BufferedFunction
from mgmpc.plugins.backends.sqp_condensing import Elimination


def _warm_point(built: mgmpc.build.BuiltProblem, steps: int
                ) -> tuple[object, np.ndarray, np.ndarray, tuple]:
    """The back end of a new controller of ``built`` (an example as the worker's tests share it,
    tests/conftest.py) and a warm start of its closed loop after ``steps`` steps."""
    c = built.controller("sqp:daqp:rti")
    m = built.problem.first_model
    x = np.array(built.x0, float)
    for k in range(steps):
        x = m.f(x, c.step(x, k * m.dt).u)
    be = c.backends[0]
    w0 = be._last_w0 if be._last_w0 is not None else be.transcription.initial_guess(x)
    return be, w0, x, be._bounds(steps * m.dt)


@pytest.mark.parametrize("name, steps", [("vehicle.toml", 12), ("quadrotor.toml", 8)])
def test_the_condensed_qp_gives_the_uncondensed_step_and_multipliers(name: str, steps: int,
                                                                    example_problem) -> None:  # noqa: ANN001
    be, w0, x, bnd = _warm_point(example_problem(name), steps)
    el = be._elim
    assert el is not None and el.D.size == int(be._eq_r.sum())
    got = be._qp(w0, x, bnd, None)[0]
    be._elim = None
    ref = be._qp(w0, x, bnd, None)[0]
    be._elim = el
    assert got.normalised == ref.normalised == "optimal"
    # the same optimal value, both steps feasible; the steps themselves are compared where
    # the QP's minimiser is unique (the long-horizon vehicle's Gauss-Newton Hessian is flat,
    # 2e-10, along 43 directions of its coarse stages: the minimiser is not unique there)
    H = np.asarray(be._H_daqp.toarray() if hasattr(be._H_daqp, "toarray") else be._H_daqp)
    _, grad, g, Anz = be._lin(w0, x)
    J = be._jacobian(Anz)
    lo = np.concatenate([bnd[0] - w0, bnd[2] - g])
    hi = np.concatenate([bnd[1] - w0, bnd[3] - g])
    values = []
    for step in (got, ref):
        a = np.concatenate([step.dw, J @ step.dw])
        assert max(float(np.max(lo - a)), float(np.max(a - hi))) <= 1e-8
        values.append(0.5 * step.dw @ H @ step.dw + grad @ step.dw)
    assert abs(values[0] - values[1]) <= 1e-7 * (1.0 + abs(values[1]))
    flat = np.linalg.eigvalsh(H) < 1e-8
    scale = 1.0 + float(np.max(np.abs(ref.dw)))
    if name == "quadrotor.toml":
        assert int(flat.sum()) <= 2
        np.testing.assert_allclose(got.dw, ref.dw, atol=1e-6 * scale)
    # the multipliers of rows that say the same thing (a bound and a link) need not be
    # unique: both sets make the QP's Lagrangian stationary, and vanish on inactive bounds
    Adw = np.concatenate([got.dw, J @ got.dw])
    for step in (got, ref):
        stat = be._H_daqp @ step.dw + grad + step.y[:be.transcription.nw] + J.T @ step.y[
            be.transcription.nw:]
        assert np.max(np.abs(stat)) <= 1e-6 * (1.0 + np.max(np.abs(step.y)))
    inactive = (Adw > lo + 1e-6) & (Adw < hi - 1e-6)
    assert np.max(np.abs(got.y[inactive]), initial=0.0) <= 1e-7 * (1 + np.max(np.abs(got.y)))


def test_no_elimination_when_exact_shift_rows_define_a_node_twice(example_problem) -> None:  # noqa: ANN001
    # robot_drag's exact-shift rows fix the coarse stage's node 1, which its dynamics also
    # defines: no matching gives every equality row its own constant pivot, so its QPs are
    # solved uncondensed (test_sqp.py runs its closed loops)
    built = example_problem("robot_drag.toml")
    assert built.controller("sqp:daqp:rti").backend._elim is None


@pytest.mark.parametrize("name", ["vehicle.toml", "quadrotor.toml"])
def test_the_pivots_make_the_equality_jacobian_triangular_at_any_point(name: str,
        example_problem) -> None:  # noqa: ANN001
    built = example_problem(name)
    be = built.controller("sqp:daqp:rti").backend
    el = be._elim
    assert el is not None
    rng = np.random.default_rng(3)
    nw = be.transcription.nw
    for _ in range(3):
        w = rng.normal(0.0, 1.0, nw)
        Anz = be._jac_fn(w, rng.normal(0.0, 1.0, be.transcription.nx0))[0]
        J = be._jacobian(Anz).copy()
        JD = J[np.ix_(el.rows, el.D)]
        assert np.all(np.triu(JD, 1) == 0.0)
        assert np.all(np.abs(np.diag(JD)) > 1e-12)
        qp = el.condense(Anz, np.eye(nw), np.zeros(nw), np.full(nw + be.nr, -1.0),
                         np.full(nw + be.nr, 1.0), 1e30)
        Z = np.zeros((nw, el.I.size))
        Z[el.D], Z[el.I] = qp.T, np.eye(el.I.size)
        # the condensed directions keep every equality row: J_eq Z = 0
        assert np.max(np.abs(J[el.rows] @ Z)) <= 1e-9 * (1.0 + np.max(np.abs(J)))


def _find(jr: list[int], jc: list[int], constant: list[bool], values: list[float],
          is_eq: list[bool], nw: int) -> Elimination | None:
    k = np.arange(len(jr))
    return Elimination.find(nw, len(is_eq), np.array(jr), np.array(jc), k, np.array(constant),
                            np.array(values, float), np.array(is_eq))


def test_no_elimination_where_the_structure_is_absent() -> None:
    # a chain x1 = x0 + u0, x2 = x1 + u1 (variables x0 x1 x2 u0 u1): found, x's the pivots
    el = _find([0, 0, 0, 1, 1, 1], [1, 0, 3, 2, 1, 4], [True] * 6, [1, -1, -0.5, 1, -1, -0.5],
               [True, True], 5)
    assert el is not None and sorted(el.D.tolist()) == [1, 2] and sorted(el.I.tolist()) == [0, 3, 4]
    # no equality rows
    assert _find([0, 0], [0, 1], [True, True], [1.0, 1.0], [False], 2) is None
    # an equality row whose coefficients all depend on the point (no constant pivot)
    assert _find([0, 0], [0, 1], [False, False], [1.0, 2.0], [True], 3) is None
    # two equality rows with one candidate pivot between them
    assert _find([0, 1, 1], [0, 0, 1], [True, True, False], [1.0, 1.0, 1.0],
                 [True, True], 3) is None
    # as many equality rows as variables: nothing left to condense into
    assert _find([0, 1], [0, 1], [True, True], [1.0, 1.0], [True, True], 2) is None


def test_buffered_outputs_equal_the_functions_and_are_not_overwritten() -> None:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 1)
    fn = ca.Function("f", [x, p], [ca.densify(ca.vertcat(x[0] * p, ca.sin(x[1]), 0)),
                                   ca.densify(ca.sum1(x)), ca.SX(0, 1)])
    bf = BufferedFunction(fn)
    a = bf(np.array([1.0, 2.0, 3.0]), np.array([2.0]))
    np.testing.assert_allclose(a[0], [2.0, np.sin(2.0), 0.0])
    assert a[1].tolist() == [6.0] and a[2].size == 0
    b = bf(np.array([0.0, 0.0, 1.0]), np.array([5.0]))
    assert b[1].tolist() == [1.0]
    assert a[1].tolist() == [6.0]  # the first answer is a copy, not the buffer


def test_buffered_arguments_of_another_size_go_to_the_function_and_it_pickles() -> None:
    import pickle

    x = ca.SX.sym("x", 2)
    bf = BufferedFunction(ca.Function("f", [x], [ca.densify(2 * x)]))
    assert bf(np.array([1.0, 2.0]))[0].tolist() == [2.0, 4.0]
    with pytest.raises(RuntimeError):  # CasADi's own error for a wrong length
        bf(np.array([1.0, 2.0, 3.0]))
    again = pickle.loads(pickle.dumps(bf))
    assert again(np.array([3.0, 1.0]))[0].tolist() == [6.0, 2.0]


@pytest.mark.parametrize("name, steps", [("vehicle.toml", 12), ("quadrotor.toml", 8)])
def test_the_pivot_correction_removes_the_equality_residual_to_first_order(name: str, steps: int,
                                                                          example_problem) -> None:  # noqa: ANN001
    be, w0, x, bnd = _warm_point(example_problem(name), steps)
    el = be._elim
    eq = el.rows
    step = be._qp(w0, x, bnd, None)[0]
    w, _k, residual, _f = be._restore_eq(w0 + step.dw, x, bnd)  # on the rows to 1e-11
    assert residual <= 1e-11
    rng = np.random.default_rng(0)
    w[el.D] += 1e-4 * rng.standard_normal(el.D.size)
    res = be._merit_fn(w, x)[1][eq] - bnd[2][eq]
    assert float(np.max(np.abs(res))) > 1e-6
    Anz = be._jac_fn(w, x)[0]
    none = np.zeros(el.D.size, bool)
    movable = np.ones(el.I.size, bool)
    movable[::3] = False
    held = none.copy()
    held[el.D.size // 3::el.D.size // 3] = True  # pivots inside the chain, not its last one
    for keep in (none, held):
        got = el.pivot_correction(Anz, res, keep, movable)
        assert got is not None
        w1 = w.copy()
        w1[el.D] += got[0]
        w1[el.I] += got[1]
        res1 = be._merit_fn(w1, x)[1][eq] - bnd[2][eq]
        # Newton: the linearised residual removed, the residual cut to second order; the held
        # pivots and the variables not movable unmoved, the independent ones too when no
        # pivot is held
        lin = res + be._jacobian(Anz)[eq] @ (w1 - w)
        assert float(np.max(np.abs(lin))) <= 1e-12 * (1.0 + float(np.max(np.abs(w1 - w))))
        assert float(np.max(np.abs(res1))) <= 1e-2 * float(np.max(np.abs(res)))
        assert np.array_equal(w1[el.D[keep]], w[el.D[keep]])
        assert np.array_equal(w1[el.I[~movable]], w[el.I[~movable]])
        assert keep.any() or np.array_equal(w1[el.I], w[el.I])
        assert not keep.any() or float(np.max(np.abs(got[1]))) > 0.0


def test_the_pivot_restoration_meets_the_projections_test_or_hands_over(example_problem) -> None:  # noqa: ANN001
    # (at step 31 of the closed loop no pivot variable is at a bound and no row is active)
    be, w0, x, bnd = _warm_point(example_problem("vehicle.toml"), 31)
    el = be._elim
    step = be._qp(w0, x, bnd, None)[0]
    w = np.clip(w0 + step.dw, bnd[0], bnd[1])
    D = el.D
    inside = (w[D] > bnd[0][D]) & (w[D] < bnd[1][D])
    wr, k, residual, _f, done = be._restore_pivots(w, x, bnd)
    assert done and k >= 1 and residual == be._eq_defect(wr, x, bnd)[5] <= 1e-11
    assert np.all(wr >= bnd[0]) and np.all(wr <= bnd[1])
    assert np.array_equal(wr[el.I], w[el.I])
    # a pivot variable at its bound where the correction would move it: held there, the
    # independent variables keep it; with none of them free, handed over to the projections
    # at the point reached (here the start: the first step cannot keep it)
    j = int(np.flatnonzero(inside)[-1])  # (the first ones: initial states, which no input moves)
    lo = bnd[0].copy()
    lo[D[j]] = w[D[j]] + 1e-4
    w2 = w.copy()
    w2[D[j]] = lo[D[j]]
    tight = (lo, bnd[1], bnd[2], bnd[3])
    wr, _k, residual, _f, done = be._restore_pivots(w2, x, tight)
    assert done and residual == be._eq_defect(wr, x, tight)[5] <= 1e-11 and wr[D[j]] == lo[D[j]]
    assert np.all(wr >= lo) and np.all(wr <= bnd[1]) and not np.array_equal(wr[el.I], w2[el.I])
    fixed = (lo.copy(), bnd[1].copy(), bnd[2], bnd[3])
    fixed[0][el.I] = fixed[1][el.I] = w2[el.I]
    wr, k, residual, _f, done = be._restore_pivots(w2, x, fixed)
    assert not done and k == 0 and residual > 1e-11 and np.array_equal(wr, w2)
    # (the projections then move the free pivots: inside the bounds, the held one kept)
    wr = be._restore_eq(w2, x, fixed)[0]
    assert np.all(wr >= fixed[0]) and np.all(wr <= fixed[1]) and wr[D[j]] == lo[D[j]]


@pytest.mark.parametrize("name, steps", [("vehicle.toml", 12), ("vehicle.toml", 40),
                                         ("vehicle.toml", 50), ("quadrotor.toml", 8)])
def test_the_constraints_left_out_of_the_condensed_qp_change_nothing(name: str, steps: int,
                                                                     example_problem) -> None:  # noqa: ANN001
    # the condensed QP in u = R dI with the likely active constraints only (added while the
    # answer violates one) gives DAQP's answer on the whole QP in dI: the same step, the
    # same multipliers (0 on the ones left out); from the closed loop's hint, from no hint,
    # from hints of the wrong length and from nothing kept
    import daqp

    be, w0, x, bnd = _warm_point(example_problem(name), steps)
    el = be._elim
    H = be._H_daqp
    _, grad, g, Anz = be._lin(w0, x)
    lo = np.concatenate([bnd[0] - w0, bnd[2] - g])
    hi = np.concatenate([bnd[1] - w0, bnd[3] - g])
    qp = el.condense(Anz, H, grad, lo, hi, 1e30)
    n = qp.f.size
    nc = qp.lower.size  # simple bounds, then the rows
    ref_x, _fval, ref_flag, ref = daqp.solve(qp.H, qp.f, qp.A, qp.upper, qp.lower,
                                             np.zeros(nc, np.int32), **be.settings)
    np.testing.assert_allclose(qp.times(ref_x), qp.A @ ref_x, rtol=0,
                               atol=1e-12 * (1 + float(np.max(np.abs(qp.A)))))
    active = ref["lam"] != 0.0

    def value(z: np.ndarray) -> float:
        return float(0.5 * z @ qp.H @ z + qp.f @ z)

    starts = [be._daqp_last, (None, None), (np.zeros(nc + 1, bool), np.zeros(n + 1)),
              (np.zeros(nc, bool), np.zeros(n))]
    resolves = {}
    for i, start in enumerate(starts):
        be._daqp_last = start
        solves = be.daqp_solves
        got_x, flag, got = be._daqp_screened(qp, be.settings)
        assert flag == ref_flag == 1
        # (the condensed Hessian is flat, 1e-10, along directions without cost: the steps
        # agree to 1e-6 there, the values to 1e-9, as in the comparison above)
        np.testing.assert_allclose(got_x, ref_x, atol=1e-6 * (1.0 + np.max(np.abs(ref_x))))
        assert abs(value(got_x) - value(ref_x)) <= 1e-9 * (1.0 + abs(value(ref_x)))
        np.testing.assert_allclose(got["lam"], ref["lam"],
                                   atol=1e-7 * (1.0 + np.max(np.abs(ref["lam"]))))
        resolves[i] = be.daqp_solves - solves - 1
        assert resolves[i] >= 0
        assert np.array_equal(be._daqp_last[0], got["lam"] != 0.0)
        assert np.all(got_x >= qp.lower[:n]) and np.all(got_x <= qp.upper[:n])
    # from no hint the zero step's active constraints are kept; an active one it does not
    # show is found by solving again
    keep = qp.likely_rows(None, None)
    near = 1e-6 * (1 + np.minimum(abs(qp.lower), abs(qp.upper)))
    assert np.array_equal(keep, (qp.upper <= near) | (qp.lower >= -near))
    assert np.all(qp.likely_rows(active, None) >= active)
    assert not qp.violated(ref_x, 1e-8).any()
    assert (resolves[3] >= 1) == bool((active & ~keep).any())
    if name == "vehicle.toml" and steps == 12:
        assert resolves[3] >= 1
    if name == "vehicle.toml" and steps == 50:  # nothing active: DAQP gets no row at all
        assert not keep.any() and not active.any() and resolves[3] == 0
    # all constraints kept (the screening off): one solve
    be._screen = False
    solves = be.daqp_solves
    got_x = be._daqp_screened(qp, be.settings)[0]
    assert be.daqp_solves - solves == 1
    np.testing.assert_allclose(got_x, ref_x, atol=1e-6 * (1.0 + np.max(np.abs(ref_x))))
    # no Cholesky factor: "nonconvex", as DAQP calls it
    bad = el.condense(Anz, -np.eye(be.transcription.nw), grad, lo, hi, 1e30)
    assert be._daqp_screened(bad, be.settings)[1] == -5


@pytest.mark.parametrize("name, varying", [("vehicle.toml", 25), ("quadrotor.toml", 22)])
def test_the_constant_columns_of_the_condensing_are_those_of_a_fresh_one(name: str, varying: int,
                                                                        example_problem) -> None:  # noqa: ANN001
    # the inputs of the linear stages (and the quadrotor's after its nonlinear part) have
    # columns of T made of constant Jacobian entries only: computed once, the same at every
    # point as an elimination that computes every column each time
    built = example_problem(name)
    be = built.controller("sqp:daqp:rti").backend
    el = be._elim
    assert el is not None and el.n_varying == varying < el.I.size
    full = Elimination(el.nw, el.nr, be._jr, be._jc, be._jk, el.rows, el.D, None)
    assert full.n_varying == full.I.size
    order = np.argsort(full.I)[np.searchsorted(np.sort(full.I), el.I)]  # el.I in full.I's terms
    assert np.array_equal(full.I[order], el.I)
    nw, nr = be.transcription.nw, be.nr
    rng = np.random.default_rng(5)
    H = np.diag(rng.uniform(0.5, 2.0, nw))
    el.use_diagonal_hessian(H)
    full.use_diagonal_hessian(H)
    for _ in range(3):
        w = rng.normal(0.0, 1.0, nw)
        Anz = be._jac_fn(w, rng.normal(0.0, 1.0, be.transcription.nx0))[0]
        g = rng.normal(0.0, 1.0, nw)
        lo, hi = -rng.uniform(0.5, 1.0, nw + nr), rng.uniform(0.5, 1.0, nw + nr)
        lo[nw + el.rows] = hi[nw + el.rows]
        a, b = el.condense(Anz, H, g, lo, hi, 1e30), full.condense(Anz, H, g, lo, hi, 1e30)
        tol = 1e-9 * (1.0 + float(np.max(np.abs(b.H))))
        np.testing.assert_allclose(a.t, b.t, atol=tol)
        np.testing.assert_allclose(a.T, b.T[:, order], atol=tol)
        np.testing.assert_allclose(a.H, b.H[np.ix_(order, order)], atol=tol)
        np.testing.assert_allclose(a.f, b.f[order], atol=tol)
        np.testing.assert_allclose(a.A, b.A[:, order], atol=tol)


@pytest.mark.parametrize("name, steps", [("vehicle.toml", 31), ("quadrotor.toml", 20)])
def test_the_rollout_gives_the_newton_steps_limit(name: str, steps: int,
                                               example_problem) -> None:  # noqa: ANN001
    # with no pivot variable at a bound the Newton steps keep dI = 0 and converge to the
    # pivots that solve the equality rows: the roll-out gives that point in one evaluation
    be, w0, x, bnd = _warm_point(example_problem(name), steps)
    el = be._elim
    step = be._qp(w0, x, bnd, None)[0]
    w = np.clip(w0 + step.dw, bnd[0], bnd[1])
    D = el.D
    assert np.all((w[D] > bnd[0][D]) & (w[D] < bnd[1][D]))
    b = bnd[2][el.rows]
    wd = be._rollout(w, x, b)[0]
    wr = w.copy()
    wr[D] = wd
    res = be._merit_fn(wr, x)[1][el.rows] - b
    assert float(np.max(np.abs(res))) <= 1e-12 * (1.0 + float(np.max(np.abs(b))))
    assert float(np.max(np.abs(be._merit_fn(w, x)[1][el.rows] - b))) > 1e-9  # (it had work)
    before = be.rollouts
    got, k, residual, _f, done = be._restore_pivots(w, x, bnd)
    assert done and k == 1 and residual <= 1e-11 and be.rollouts == before + 1
    assert np.array_equal(got, wr)
    # the Newton steps alone (the roll-out switched off) reach the same point
    be._rollout = None
    newton, k2, _r, _f, done2 = be._restore_pivots(w, x, bnd)
    assert done2 and k2 >= 1
    assert float(np.max(np.abs(newton - wr))) <= 1e-9 * (1.0 + float(np.max(np.abs(wr))))
    assert np.array_equal(newton[el.I], w[el.I])
