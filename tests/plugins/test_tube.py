"""Scheme ``tube``: the invariant tube, the tightened sets, the robust first stage."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mgmpc import Box, Problem, QuadraticCost, Stage
from mgmpc.build import load
from mgmpc.errors import EmptySetError, SchemeError
from mgmpc.model import Model
from mgmpc.plugins.robot.models import detailed_model
from mgmpc.plugins.schemes.tube import TubeScheme, mrpi_outer, omega_support
from mgmpc.scheme import SchemeContext
from mgmpc.sets import Polytope, TimeVaryingSet, TimeWindow

HALF = {"px": 0.02, "vx": 0.02, "py": 0.02, "vy": 0.02}


def _stage(scheme: TubeScheme, *, wide: bool = False) -> Stage:
    lim = 5.0 if wide else 1.0
    X = Box([0, -3, -lim, -3], [30, 3, lim, 3])
    m = detailed_model().with_sets(X, Box([-3, -3], [3, 3]))
    windows = [] if wide else [
        TimeWindow(3.0, 3.5, Box([-np.inf, -np.inf, 0.4, -np.inf], [np.inf, np.inf, 1, np.inf])),
        TimeWindow(7.0, 7.5, Box([-np.inf, -np.inf, -1, -np.inf], [np.inf, np.inf, -0.3, np.inf])),
    ]
    cost = QuadraticCost.build(4, 2, [1, 0, 10, 0], [0.1, 0.1], x_ref=[30, 0, 0, 0])
    return Stage(m, 5, cost, state_set=TimeVaryingSet(X, windows, name="X"), scheme=scheme)


def _first() -> SchemeContext:
    return SchemeContext(index=0, n_stages=1, previous=None, transition=None, t_offset=0.0)


@pytest.fixture(scope="module", params=["lqr", "deadbeat", "explicit"])
def expanded(request: pytest.FixtureRequest) -> tuple[Stage, object]:
    K = [[-0.3, -0.8, 0.0, 0.0], [0.0, 0.0, -0.3, -0.8]] if request.param == "explicit" \
        else request.param
    stage = _stage(TubeScheme(HALF, K))
    seg = stage.scheme.expand(stage, _first())[0]
    return stage, seg


def _closed_loop(seg: object) -> np.ndarray:
    m = seg.model  # type: ignore[attr-defined]
    return m.A + m.B @ seg.tube.K  # type: ignore[attr-defined]


def test_typed_tube_fields_and_initial_tube(expanded: tuple[Stage, object]) -> None:
    stage, seg = expanded
    assert seg.tube is not None and seg.tightening is not None and seg.scheme == "tube"
    meta = seg.tube  # type: ignore[attr-defined]
    assert meta is not None
    assert seg.scheme == "tube" and isinstance(meta.tube, Polytope)
    assert meta.K.shape == (2, 4) and isinstance(meta.s, int) and 0 <= meta.alpha <= 0.05
    assert seg.tightening.state_set is stage.state_set
    assert seg.tightening.input_set is stage.input_set
    it = seg.initial_tube  # type: ignore[attr-defined]
    assert it is not None and it.set is meta.tube and np.array_equal(it.K, meta.K)


def _worst_successor(P: Polytope, AK: np.ndarray, Dv: np.ndarray, chunk: int = 4096) -> float:
    """``max (H (A_K e + d) - h)`` over every vertex ``e`` of ``P`` and ``d`` of ``Dv``: every pair
    evaluated as one row of ``succ @ H.T``, ``chunk`` rows at a time (all of them at once made a
    matrix of 2704 * 16 * 104 numbers, whose fresh pages cost more than the products)."""
    succ = ((P.vertices() @ AK.T)[:, None, :] + Dv[None, :, :]).reshape(-1, AK.shape[0])
    return max(float(np.max(succ[i:i + chunk] @ P.H.T - P.h)) for i in range(0, len(succ), chunk))


def test_tube_is_robust_positively_invariant(expanded: tuple[Stage, object]) -> None:
    _, seg = expanded
    Om, D = seg.tube.tube, seg.tube.D  # type: ignore[attr-defined]
    Dv = D.vertices()
    worst = _worst_successor(Om, _closed_loop(seg), Dv)
    assert worst <= 1e-9, f"A_K e + d leaves Omega by {worst}"
    assert Om.contains_set(D, tol=1e-12)
    # the check has teeth: a tube 10 % too thin is not invariant
    thin = Om.scaled(0.9)
    assert _worst_successor(thin, _closed_loop(seg), Dv) > 1e-4
    # and exactly: support of A_K Omega ⊕ D below that of Omega on Omega's rows
    lhs = Om.support_many(Om.H @ _closed_loop(seg)) + D.support_many(Om.H)
    assert np.all(lhs <= Om.h + 1e-9)


def test_alpha_and_s_as_in_rakovic(expanded: tuple[Stage, object]) -> None:
    _, seg = expanded
    meta = seg.tube  # type: ignore[attr-defined]
    assert meta is not None
    AK, D, s, a = _closed_loop(seg), meta.D, meta.s, meta.alpha
    F = D.H
    ratio = lambda k: float(np.max(D.support_many(F @ np.linalg.matrix_power(AK, k)) / D.h))  # noqa: E731
    assert ratio(s) == pytest.approx(a, abs=1e-12) and a <= 0.05
    assert s == 1 or ratio(s - 1) > 0.05  # the smallest such s
    # Omega is the scaled sum itself: its support equals the analytic sum of supports
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(40, 4))
    np.testing.assert_allclose(meta.tube.support_many(dirs),
                               omega_support(AK, D, a, s, dirs), rtol=1e-9, atol=1e-12)


def test_tightened_sets_plus_tube_inside_originals(expanded: tuple[Stage, object]) -> None:
    stage, seg = expanded
    Om, K = seg.tube.tube, seg.tube.K  # type: ignore[attr-defined]
    Xn, X = seg.state_set, stage.state_set  # type: ignore[attr-defined]
    pairs = [(Xn.base, X.base)] + [(a.set, b.set) for a, b in zip(Xn.windows, X.windows,
                                                                    strict=True)]
    for tight, orig in pairs:
        H, h = orig.H[np.isfinite(orig.h)], orig.h[np.isfinite(orig.h)]
        total = tight.support_many(H) + Om.support_many(H)  # support of tight ⊕ Omega
        assert np.all(total <= h + 1e-9)
        np.testing.assert_allclose(total, h, atol=1e-9)  # and no tighter than needed (boxes)
    Un, U = seg.input_set, stage.input_set  # type: ignore[attr-defined]
    total = Un.support_many(U.H) + Om.support_many(U.H @ K)
    assert np.all(total <= U.h + 1e-9)
    assert np.all(Un.support_many(U.H) < U.h)  # really tightened


def test_later_stage_gets_sets_but_no_initial_tube() -> None:
    stage = _stage(TubeScheme(HALF))
    ctx = SchemeContext(index=1, n_stages=2, previous=stage, transition=None, t_offset=2.5)
    seg = stage.scheme.expand(stage, ctx)[0]
    assert seg.initial_tube is None and seg.link == "project"
    assert seg.tube is not None and seg.tightening is not None and seg.scheme == "tube"
    assert seg.state_set.base.support(np.array([1.0, 0, 0, 0])) < 30.0 - 0.1


def test_too_large_disturbance_names_the_state_set() -> None:
    stage = _stage(TubeScheme({**HALF, "py": 0.3}))
    with pytest.raises(EmptySetError, match=r"state set.*\(X\)"):
        stage.scheme.expand(stage, _first())


def test_obstacle_window_emptied_is_named() -> None:
    stage = _stage(TubeScheme({**HALF, "py": 0.08}))  # Omega_py ~ 0.38: base fits, window 0 not
    with pytest.raises(EmptySetError, match=r"time window 0 \(\[3, 3.5\] s\)"):
        stage.scheme.expand(stage, _first())


def test_too_large_disturbance_names_the_input_set() -> None:
    stage = _stage(TubeScheme({k: 0.45 for k in HALF}, "deadbeat"), wide=True)
    with pytest.raises(EmptySetError, match=r"input set U ⊖ K Omega"):
        stage.scheme.expand(stage, _first())


def test_nonlinear_model_is_refused_by_name() -> None:
    pend = Model("pendulum", ("th", "om"), ("tau",), 0.1,
                 lambda x, u: ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * (ca.sin(x[0]) + u[0])))
    stage = Stage(pend, 5, QuadraticCost.build(2, 1, [1, 1], [1]),
                  scheme=TubeScheme({"th": 0.01, "om": 0.01}))
    with pytest.raises(SchemeError, match="pendulum.*nonlinear"):
        Problem([stage]).graph()


def test_unstable_gain_and_bad_names_are_refused() -> None:
    stage = _stage(TubeScheme(HALF, [[0.5, 0.5, 0, 0], [0, 0, 0.5, 0.5]]))
    with pytest.raises(SchemeError, match="Schur stable"):
        stage.scheme.expand(stage, _first())
    stage = _stage(TubeScheme({"pxx": 0.02}))
    with pytest.raises(SchemeError, match="did you mean 'px'"):
        stage.scheme.expand(stage, _first())
    with pytest.raises(SchemeError, match="interior"):  # zero half-widths: 0 not interior
        mrpi_outer(np.eye(2) * 0.5, Box([0, -1], [0, 1]))


# -------------------------------------------------------------------------- closed loop

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "robot_tube_first.toml"


@pytest.fixture(scope="module")
def tube_loop() -> tuple[object, object]:
    built = load(EXAMPLE)
    return built, built.controller()


@settings(max_examples=5, deadline=None)
@given(seq=st.lists(st.lists(st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]), min_size=4,
                             max_size=4), min_size=10, max_size=10))
def test_tube_first_stage_never_violates_the_original_constraints(
        tube_loop: tuple[object, object], seq: list[list[float]]) -> None:
    built, ctrl = tube_loop
    half = np.array([HALF[n] for n in ("px", "vx", "py", "vy")])
    dist = np.asarray(seq) * half  # admissible: inside D (vertices included)
    from mgmpc.simulation import simulate

    res = simulate(ctrl, built.x0, 10,  # type: ignore[attr-defined]
                   disturbance=lambda k, x: dist[k], record_predictions=True)
    assert all(s["success"] and not s["fallback"] for s in res.steps)
    worst = max(res.constraint_violations().values())
    assert worst <= 1e-6, f"original constraints violated by {worst}"
    seg = ctrl.graph.root  # type: ignore[attr-defined]
    Om = seg.tube.tube
    for k, pred in enumerate(res.predictions):  # the plant state stays in the nominal's tube
        assert Om.violation(res.states[:, k] - pred[0][0][:, 0]) <= 1e-6


def test_a_repeated_explicit_tube_has_the_same_rows_and_reports_again() -> None:
    """The explicit tube's rows are kept by their inputs (mgmpc.invariant._TUBES): a second
    build in the process is a new polytope with the same rows bit for bit, and a progress hook
    attached to it sees the same reports as the first build's."""
    import mgmpc.invariant as inv
    from mgmpc.progress import progress_hook

    stage = _stage(TubeScheme(HALF, "lqr"))
    seg = stage.scheme.expand(stage, _first())[0]
    meta = seg.tube  # type: ignore[attr-defined]
    args = (_closed_loop(seg), meta.D, meta.alpha, meta.s)
    inv._TUBES.clear()
    runs = []
    for _ in range(2):
        seen: list[tuple[str, int, int | None]] = []
        with progress_hook(lambda task, done, total, seen=seen: seen.append((task, done, total))):
            P = inv.ImplicitTube(*args, where="demo").explicit()
        runs.append((P, seen))
    (P1, seen1), (P2, seen2) = runs
    assert P1 is not P2 and P1.H.tobytes() == P2.H.tobytes() and P1.h.tobytes() == P2.h.tobytes()
    assert seen1 == seen2 and {t for _, _, t in seen1} == {meta.s}  # 2 .. s per coupled block
    assert [d for _, d, _ in seen1].count(meta.s) >= 1
    inv._TUBES.clear()  # and built again from nothing: the same rows
    P3 = inv.ImplicitTube(*args, where="demo").explicit()
    assert P3.H.tobytes() == P1.H.tobytes() and P3.h.tobytes() == P1.h.tobytes()
