"""Robustness along the chain (issue 8, deliverable 5): a later stage sees the previous stage as
expanded, its sets are clipped to the projection of the previous stage's tightened sets, and
schemes compose (``mgmpc.scheme.ComposedScheme``, ``scheme = [ {...}, {...} ]``)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import load
from mgmpc.chain import clip_to_projection, clip_to_set, image_support
from mgmpc.conformance import check_scheme
from mgmpc.cost import QuadraticCost
from mgmpc.errors import ConfigError, EmptySetError, SchemeError
from mgmpc.graph import Segment
from mgmpc.plugins.linear import select_projection
from mgmpc.plugins.robot.models import coarse_model, detailed_model
from mgmpc.plugins.robot.tightening import RobotGranularityScheme
from mgmpc.plugins.schemes.scenario_tree import ScenarioTreeScheme
from mgmpc.plugins.schemes.tube import TubeScheme
from mgmpc.problem import Problem, Stage, Transition
from mgmpc.proofs import check_problem
from mgmpc.scheme import ComposedScheme, Scheme, SchemeContext
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow

TUBE_FIRST = "robot_tube_first.toml"


# --------------------------------------------------------------------------------------------
# the hand derivation of the robot's numbers (independent of mgmpc.invariant)
# --------------------------------------------------------------------------------------------


def _hand_tube() -> dict[str, float]:
    """Per axis: A_K = A + B K with K = [-0.5, -1] (LQR, Q_K = R_K = I), D = |d| <= 0.02.

    For a box D, ``h_D(a) = 0.02 |a|_1``, so ``alpha(s) = max_j |row_j(A_K^s)|_1`` and
    ``h_Omega(c) = (1 - alpha)^-1 sum_{i<s} 0.02 |c A_K^i|_1``.
    """
    A_K = np.array([[1.0, 0.5], [0.0, 1.0]]) + np.array([[0.0], [1.0]]) @ np.array([[-0.5, -1.0]])
    K = np.array([-0.5, -1.0])
    s, P = 0, np.eye(2)
    while True:
        s, P = s + 1, P @ A_K
        alpha = float(np.abs(P).sum(axis=1).max())
        if alpha <= 0.05:
            break
    powers = [np.linalg.matrix_power(A_K, i) for i in range(s)]

    def h(c: np.ndarray) -> float:
        return sum(0.02 * float(np.abs(c @ Pi).sum()) for Pi in powers) / (1 - alpha)

    e_p = h(np.array([1.0, 0.0]))
    e_F = h(K)
    F_max = 3.0 - e_F
    return {"s": s, "alpha": alpha, "e_p": e_p, "e_v": h(np.array([0.0, 1.0])), "e_F": e_F,
            "F_max": F_max, "b": 0.5 * F_max / 0.5 / 2}


def test_hand_derivation_gives_the_documented_numbers() -> None:
    hand = _hand_tube()
    assert hand["s"] == 9 and hand["alpha"] == pytest.approx(0.0371, abs=1e-4)
    assert hand["e_p"] == pytest.approx(0.1229, abs=1e-4)
    assert hand["F_max"] == pytest.approx(2.949, abs=1e-3)
    assert hand["b"] == pytest.approx(1.4744, abs=1e-4)


def test_robot_tube_first_derives_the_coarse_sets_from_the_tube(examples_dir: Path) -> None:
    hand = _hand_tube()
    built = load(examples_dir / TUBE_FIRST)
    g = built.problem.graph()
    first, coarse = g.segments
    assert first.tube is not None and first.tube.s == hand["s"]
    np.testing.assert_allclose(first.tube.K, [[-0.5, -1, 0, 0], [0, 0, -0.5, -1]], atol=1e-9)
    # the coarse stage declares the physical sets: [0, 30] x [-1, 1], |v| <= 3, real obstacles
    decl = built.problem.stages[1]
    assert isinstance(decl.state_set.base, Box) and isinstance(decl.input_set, Box)
    np.testing.assert_allclose(decl.state_set.base.ub, [30.0, 1.0])
    np.testing.assert_allclose(decl.input_set.ub, [3.0, 3.0])
    e = hand["e_p"]
    Z = coarse.state_set
    # a box (the consistency scheme's cut to Proj(X_n) may state it with more rows)
    zb = Z.base.bounding_box()
    assert Z.base.equals(zb)
    np.testing.assert_allclose(zb.lb, [e, -1 + e], atol=1e-9)
    np.testing.assert_allclose(zb.ub, [30 - e, 1 - e], atol=1e-9)
    # the obstacles grow by the projected tube: py >= 0.4 + e in [3, 3.5], py <= -0.3 - e in [7, 7.5]
    (w1, w2) = Z.windows
    assert (w1.t_start, w1.t_end, w2.t_start, w2.t_end) == (3.0, 3.5, 7.0, 7.5)
    assert w1.set.support(np.array([0.0, -1.0])) == pytest.approx(-(0.4 + e), abs=1e-9)
    assert w2.set.support(np.array([0.0, 1.0])) == pytest.approx(-0.3 - e, abs=1e-9)
    # the velocity rule sees U_n: b = dt * (3 - h_{K Omega}) / m / 2
    vb = coarse.input_set.bounding_box()
    assert coarse.input_set.equals(vb)
    np.testing.assert_allclose(vb.ub, [hand["b"]] * 2, atol=1e-9)
    assert coarse.report["velocity_bound"]["vx"] == pytest.approx(hand["b"], abs=1e-12)
    # the declared sets stay on record for the checker; the terminal set is clipped likewise
    assert coarse.tightening is not None and coarse.tightening.state_set is decl.state_set
    Zf = coarse.terminal_set
    assert Zf is not None and Zf.equals(Zf.bounding_box())
    np.testing.assert_allclose(Zf.bounding_box().lb, [e, -1 + e], atol=1e-9)
    np.testing.assert_allclose(Zf.bounding_box().ub, [30 - e, 1 - e], atol=1e-9)
    assert built.problem.terminal_set is not None
    np.testing.assert_allclose(built.problem.terminal_set.ub, [30.0, 1.0])  # as declared


def test_a_later_scheme_sees_the_previous_stage_as_expanded() -> None:
    seen: list[SchemeContext] = []

    class Spy(Scheme):
        name = "spy"

        def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
            seen.append(ctx)
            return super().expand(stage, ctx)

    d = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    c = coarse_model().with_sets(Box([0, -1], [30, 1]), Box([-3, -3], [3, 3]))
    tube = TubeScheme({"px": 0.02, "vx": 0.02, "py": 0.02, "vy": 0.02})
    prob = Problem([Stage(d, 5, QuadraticCost.build(4, 2, [1, 0, 1, 0], [1, 1]), scheme=tube),
                    Stage(c, 5, QuadraticCost.build(2, 2, [1, 1], [1, 1]), scheme=Spy())],
                   [Transition(select_projection("p", d, c, ["px", "py"], ["vx", "vy"]))])
    prob.graph()
    (ctx,) = seen
    assert ctx.previous is not None and ctx.previous_declared is prob.stages[0]
    hand = _hand_tube()
    assert ctx.previous.input_set.support(np.array([1.0, 0.0])) == pytest.approx(hand["F_max"])
    assert ctx.previous_declared.input_set.support(np.array([1.0, 0.0])) == pytest.approx(3.0)
    assert ctx.previous.state_set.base.support(np.eye(4)[0]) == pytest.approx(30 - hand["e_p"])


# --------------------------------------------------------------------------------------------
# clipping to the projection (Assumption 2.3 with the tightened sets)
# --------------------------------------------------------------------------------------------


def _proj() -> object:
    return select_projection("p", detailed_model(), coarse_model(), ["px", "py"], ["vx", "vy"])


def test_unchanged_sets_stay_the_same_objects() -> None:
    X = TimeVaryingSet(Box([0, -3, -1, -3], [30, 3, 1, 3]))
    U = Box([-3, -3], [3, 3])
    Z, V = TimeVaryingSet(Box([1, -1], [29, 1])), Box([-2, -2], [2, 2])
    Zn, Vn = clip_to_projection(_proj(), X, U, Z, V, "stage 2")  # type: ignore[arg-type]
    assert Zn is Z and Vn is V


def test_only_the_previous_stage_s_tightening_is_carried() -> None:
    # declared X: px in [0, 30], py in [-1, 1]; expanded X_n: px in [0.1, 29.9] (py as declared).
    # The later Z declares py in [-2, 2], beyond the declared image: that mismatch is left for
    # the checker's constraint-projection; the tightening of px is carried
    Xd = TimeVaryingSet(Box([0, -3, -1, -3], [30, 3, 1, 3]))
    Xn = TimeVaryingSet(Box([0.1, -3, -1, -3], [29.9, 3, 1, 3]))
    U = Box([-3, -3], [3, 3])
    Z = TimeVaryingSet(Box([0, -2], [30, 2]))
    Zn, Vn = clip_to_projection(_proj(), Xn, U, Z, U, "stage 2", declared=(Xd, U))  # type: ignore[arg-type]
    assert isinstance(Zn.base, Box) and Vn is U
    np.testing.assert_allclose(Zn.base.lb, [0.1, -2.0])
    np.testing.assert_allclose(Zn.base.ub, [29.9, 2.0])
    # without a tightening upstream nothing is clipped, whatever the later stage declares
    Zs, _ = clip_to_projection(_proj(), Xd, U, Z, U, "stage 2", declared=(Xd, U))  # type: ignore[arg-type]
    assert Zs is Z
    # without `declared` the plain image clips py too
    Zp, _ = clip_to_projection(_proj(), Xn, U, Z, U, "stage 2")  # type: ignore[arg-type]
    np.testing.assert_allclose(Zp.base.ub, [29.9, 1.0])  # type: ignore[attr-defined]
    # the terminal set likewise: clipped where the last state set is tighter than declared
    Zf = Box([0, -1.5], [30, 1.5])
    out = clip_to_set(Zf, Box([0.1, -1], [29.9, 1]), reference=Box([0, -1], [30, 1]))
    np.testing.assert_allclose(out.ub, [29.9, 1.5])  # type: ignore[attr-defined]


def test_a_window_of_the_previous_stage_becomes_a_window_of_the_later_one() -> None:
    # the finer stage has an obstacle (py >= 0.5 for t in [2, 3]) and a velocity window; the
    # coarse stage declares neither: it gets the obstacle, and V the smallest velocity image
    win = TimeWindow(2.0, 3.0, Box([-np.inf, -np.inf, 0.5, -1.0], [np.inf, np.inf, np.inf, 1.0]))
    X = TimeVaryingSet(Box([0, -3, -1, -3], [30, 3, 1, 3]), [win])
    U = Box([-3, -3], [3, 3])
    Z, V = TimeVaryingSet(Box([0, -1], [30, 1])), Box([-3, -3], [3, 3])
    Zn, Vn = clip_to_projection(_proj(), X, U, Z, V, "stage 2")  # type: ignore[arg-type]
    assert Zn.base is Z.base
    (w,) = Zn.windows
    assert (w.t_start, w.t_end) == (2.0, 3.0)
    assert Zn.at(2.5).support(np.array([0.0, -1.0])) == pytest.approx(-0.5)
    assert Zn.at(1.0).support(np.array([0.0, -1.0])) == pytest.approx(1.0)
    # V holds at all times: the vy image is [-1, 1] during the window
    assert isinstance(Vn, Box)
    np.testing.assert_allclose(Vn.ub, [3.0, 1.0])
    # the image support the clipping used, directly
    G = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(image_support(_proj(), X.at(2.5), U, G), [-0.5, 1.0])  # type: ignore[arg-type]


def _obstacle_in(t0: float, t1: float) -> TimeVaryingSet:
    """The coarse set with its obstacle py >= 0.4 in [3, 3.5], clipped to the image of a finer
    set whose obstacle py >= 0.6 holds in [t0, t1]."""
    obstacle = Box([-np.inf, -np.inf, 0.6, -np.inf], [np.inf, np.inf, np.inf, np.inf])
    X = TimeVaryingSet(Box([0, -3, -1, -3], [30, 3, 1, 3]), [TimeWindow(t0, t1, obstacle)])
    Z = TimeVaryingSet(Box([0, -1], [30, 1]),
                       [TimeWindow(3.0, 3.5, Box([-np.inf, 0.4], [np.inf, 1.0]))])
    Zn, _ = clip_to_projection(_proj(), X, Box([-3, -3], [3, 3]), Z, Box([-3, -3], [3, 3]),
                               "stage 2")  # type: ignore[arg-type]
    return Zn


def test_a_declared_window_is_merged_not_duplicated() -> None:
    Zn = _obstacle_in(3.0, 3.5)
    (w,) = Zn.windows
    assert isinstance(w.set, Box)
    np.testing.assert_allclose(w.set.lb[1], 0.6)
    np.testing.assert_allclose(w.set.ub[1], 1.0)  # the row py <= 1 cut nothing: left alone


def test_a_window_row_gets_the_smallest_bound_over_its_interval() -> None:
    # the finer obstacle covers only part of the coarse window: the coarse row is bounded by
    # the smaller image (conservative, so Z_n(t) lies inside the image at every t)
    Zn = _obstacle_in(3.2, 3.3)
    assert len(Zn.windows) == 1
    for t in (3.0, 3.25, 3.5):
        assert Zn.at(t).support(np.array([0.0, -1.0])) == pytest.approx(-0.6)
    assert Zn.at(2.0).support(np.array([0.0, -1.0])) == pytest.approx(1.0)


def test_a_general_polytope_is_clipped_by_rows() -> None:
    X = TimeVaryingSet(Box([0, -3, -1, -3], [10, 3, 1, 3]))
    tri = Polytope([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], [20.0, 0.0, 1.0])  # px + py <= 20
    Zn, _ = clip_to_projection(_proj(), X, Box([-3, -3], [3, 3]), TimeVaryingSet(tri),
                               Box([-3, -3], [3, 3]), "stage 2")  # type: ignore[arg-type]
    S = Zn.base
    assert S.support(np.array([1.0, 1.0])) == pytest.approx(11.0)   # its own row: 10 + 1
    assert S.support(np.array([1.0, 0.0])) == pytest.approx(10.0)   # an added axis row
    assert S.support(np.array([0.0, 1.0])) == pytest.approx(1.0)


def test_a_later_stage_outside_the_image_is_refused_by_name() -> None:
    X = TimeVaryingSet(Box([0, -3, -1, -3], [29.8, 3, 1, 3]))
    Z = TimeVaryingSet(Box([29.9, -1], [30, 1]))
    with pytest.raises(EmptySetError, match=r"stage 2 \('coarse'\): its state set does not meet"):
        clip_to_projection(_proj(), X, Box([-3, -3], [3, 3]), Z, Box([-3, -3], [3, 3]),
                           "stage 2 ('coarse')")  # type: ignore[arg-type]
    win = TimeWindow(1.0, 2.0, Box([-np.inf, 0.95], [np.inf, 1.0]))
    Xw = TimeVaryingSet(Box([0, -3, -0.9, -3], [30, 3, 0.9, 3]))
    with pytest.raises(EmptySetError, match=r"during the time window \[1, 2\] s"):
        clip_to_projection(_proj(), Xw, Box([-3, -3], [3, 3]), TimeVaryingSet(Box([0, -1], [30, 1]), [win]),
                           Box([-3, -3], [3, 3]), "stage 2")  # type: ignore[arg-type]


def test_terminal_set_is_clipped_and_refused_when_disjoint(tmp_path: Path, examples_dir: Path) -> None:
    S = Box([0.1, -0.9], [29.9, 0.9])
    assert clip_to_set(S, Box([0, -1], [30, 1])) is S
    out = clip_to_set(Box([0, -1], [30, 1]), S)
    assert isinstance(out, Box)
    np.testing.assert_allclose(out.lb, [0.1, -0.9])
    f = variant(tmp_path, examples_dir, 'states = { px = [0.0, 30.0], py = [-1.0, 1.0] }\n\n[simulation]',
                'states = { px = [29.95, 30.0], py = [-1.0, 1.0] }\n\n[simulation]', name=TUBE_FIRST)
    with pytest.raises(EmptySetError, match="the terminal set does not meet the state set"):
        load(f).problem.graph()


def test_chains_without_tightening_upstream_are_unchanged(examples_dir: Path) -> None:
    # robot.toml and robot_three_stage.toml: the later stages already lie in the image
    for name in ("robot.toml", "robot_three_stage.toml"):
        prob = load(examples_dir / name).problem
        g = prob.graph()
        assert all(s.terminal_set is prob.terminal_set for s in g.segments[-1:])
        for i, seg in enumerate(g.segments[1:], start=1):
            stage = prob.stages[i]
            prev = g.segments[i - 1]  # a path: the previous stage's root segment, as expanded
            seen = dataclasses.replace(prob.stages[i - 1], state_set=prev.state_set,
                                       input_set=prev.input_set)
            ctx = SchemeContext(i, prob.n_stages, seen, prob.transitions[i - 1], 0.0,
                                previous_declared=prob.stages[i - 1], previous_segment=prev)
            (alone,) = stage.scheme.expand(stage, ctx)
            H1, h1, _ = seg.state_set.stacked()
            H2, h2, _ = alone.state_set.stacked()
            np.testing.assert_array_equal(H1, H2)
            np.testing.assert_array_equal(h1, h2)
            np.testing.assert_array_equal(seg.input_set.h, alone.input_set.h)


def test_a_nonlinear_projection_is_left_to_the_checker() -> None:
    from mgmpc.projection import Projection

    d = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    c = coarse_model().with_sets(Box([0, -1], [30, 1]), Box([-3, -3], [3, 3]))
    lin = select_projection("p", d, c, ["px", "py"], ["vx", "vy"])
    P = Projection("same map, not linear", d, c, lin._fn)
    tube = TubeScheme({"px": 0.02, "vx": 0.02, "py": 0.02, "vy": 0.02})
    prob = Problem([Stage(d, 3, QuadraticCost.build(4, 2, [1, 0, 1, 0], [1, 1]), scheme=tube),
                    Stage(c, 3, QuadraticCost.build(2, 2, [1, 1], [1, 1]))], [Transition(P)])
    seg = prob.graph().segments[1]
    assert seg.state_set is prob.stages[1].state_set and seg.tightening is None


# --------------------------------------------------------------------------------------------
# ComposedScheme
# --------------------------------------------------------------------------------------------


def _coarse_stage(scheme: Scheme | None = None) -> Stage:
    X = Box([0.0, -1.0], [30.0, 1.0])
    m = coarse_model().with_sets(X, Box([-3.0, -3.0], [3.0, 3.0]))
    win = TimeWindow(3.0, 3.5, Box([-np.inf, 0.4], [np.inf, 1.0]))
    return Stage(m, 5, QuadraticCost.build(2, 2, [1, 1], [1, 1], x_ref=[30, 0]),
                 state_set=TimeVaryingSet(X, [win], name="Z"), scheme=scheme or Scheme())


def _later_ctx() -> SchemeContext:
    d = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    prev = Stage(d, 5, QuadraticCost.build(4, 2, [1, 0, 1, 0], [1, 1]))
    P = select_projection("p", d, coarse_model(), ["px", "py"], ["vx", "vy"])
    return SchemeContext(1, 2, prev, Transition(P), 2.5, previous_declared=prev)


def test_tube_then_granularity_composes_and_conforms() -> None:
    tube = TubeScheme({"px": 0.05, "py": 0.05}, K="deadbeat")
    gran = RobotGranularityScheme(obstacle_margin=0.1)
    comp = ComposedScheme([tube, gran])
    stage = _coarse_stage(comp)
    (seg,) = check_scheme(comp, stage, _later_ctx())
    assert seg.scheme == "tube+robot-granularity"
    assert seg.tube is not None and seg.tube.D.support(np.array([1.0, 0.0])) == pytest.approx(0.05)
    assert seg.tightening is not None and seg.tightening.state_set is stage.state_set
    assert seg.tightening.input_set is stage.input_set
    assert [p["scheme"] for p in seg.report["parts"]] == ["tube", "robot-granularity"]
    # the sets are the parts applied in order: tube (dead-beat: Omega = D, |e| <= 0.05,
    # K Omega: |v| <= 0.1), then the velocity bound 1.5 and the obstacle grown by 0.1
    (t_seg,) = tube.expand(stage, _later_ctx())
    step2 = Stage(stage.model, stage.steps, stage.cost, t_seg.state_set, t_seg.input_set)
    (g_seg,) = gran.expand(step2, _later_ctx())
    np.testing.assert_array_equal(seg.state_set.stacked()[1], g_seg.state_set.stacked()[1])
    np.testing.assert_array_equal(seg.input_set.h, g_seg.input_set.h)
    assert seg.state_set.base.support(np.array([1.0, 0.0])) == pytest.approx(29.95)
    assert seg.state_set.at(3.2).support(np.array([0.0, -1.0])) == pytest.approx(-0.55)
    assert seg.input_set.support(np.array([1.0, 0.0])) == pytest.approx(1.5)
    # in the other order the tube tightens the granularity's sets: 1.5 - 0.1
    (seg2,) = check_scheme(ComposedScheme([gran, tube]), stage, _later_ctx())
    assert seg2.input_set.support(np.array([1.0, 0.0])) == pytest.approx(1.4)
    assert seg2.tube is not None


def test_a_tube_first_stage_keeps_its_initial_tube_when_composed() -> None:
    d = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    stage = Stage(d, 3, QuadraticCost.build(4, 2, [1, 0, 1, 0], [1, 1]))
    comp = ComposedScheme([TubeScheme({"px": 0.02, "vx": 0.02, "py": 0.02, "vy": 0.02}), Scheme()])
    (seg,) = check_scheme(comp, stage)
    assert seg.initial_tube is not None and seg.tube is not None
    assert seg.initial_tube.set is seg.tube.tube
    assert seg.scheme == "tube+nominal"


def test_incompatible_compositions_are_refused_by_name() -> None:
    tube = TubeScheme({"px": 0.05, "py": 0.05})
    with pytest.raises(SchemeError, match=r"schemes 'tube' and 'tube' of 'tube\+tube' both build a tube"):
        ComposedScheme([tube, TubeScheme({"px": 0.01, "py": 0.01})]).expand(_coarse_stage(), _later_ctx())
    tree = ScenarioTreeScheme([{}, {"px": 0.05}])
    with pytest.raises(SchemeError, match="expands a stage into a tree of segments, which cannot "
                                          "be composed"):
        ComposedScheme([tube, tree])
    with pytest.raises(SchemeError, match="at least one part"):
        ComposedScheme([])
    with pytest.raises(SchemeError, match="part 2 is a str"):
        ComposedScheme([tube, "nominal"])  # type: ignore[list-item]
    # a part that only allows later stages refuses the first stage, by its own check
    first = SchemeContext(0, 2, None, None, 0.0)
    with pytest.raises(SchemeError, match="'robot-granularity' cannot be used on stage 1"):
        ComposedScheme([tube, RobotGranularityScheme()]).expand(_coarse_stage(), first)
    # a lone tree is fine (nothing to compose), and nesting flattens
    assert ComposedScheme([tree]).parts == (tree,)
    assert ComposedScheme([ComposedScheme([tube, Scheme()]), Scheme()]).label == "tube+nominal+nominal"

    class TwoSegments(Scheme):
        name = "two"

        def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
            return [self.segment(stage, ctx), self.segment(stage, ctx)]

    with pytest.raises(SchemeError, match=r"scheme 'two' \(part 2 of 'nominal\+two'\) gave 2 segments"):
        ComposedScheme([Scheme(), TwoSegments()]).expand(_coarse_stage(), _later_ctx())


# --------------------------------------------------------------------------------------------
# the problem-file syntax: scheme = [ {...}, {...} ]
# --------------------------------------------------------------------------------------------

GRAN = 'scheme = { plugin = "robot-granularity", params = { obstacle_margin = 0.0 } }'


def _with_scheme(tmp_path: Path, examples_dir: Path, text: str) -> Path:
    return variant(tmp_path, examples_dir, GRAN, text, name=TUBE_FIRST)


def test_a_scheme_list_in_a_problem_file_composes(tmp_path: Path, examples_dir: Path) -> None:
    f = _with_scheme(tmp_path, examples_dir, 'scheme = [{ plugin = "tube", params = { disturbance = '
                     '{ px = 0.01, py = 0.01 }, K = "deadbeat" } }, ' + GRAN[9:] + ']')
    built = load(f)
    seg = built.problem.graph().segments[1]
    assert seg.scheme == "tube+robot-granularity" and seg.tube is not None
    e = _hand_tube()["e_p"]
    # the coarse tube's margin (0.01) is inside the projected first-stage tube's (0.1229)
    assert seg.state_set.base.support(np.array([1.0, 0.0])) == pytest.approx(30 - e)
    # U ⊖ K Omega = 3 - 0.02, then the velocity rule's 1.4744 from the first stage's U_n
    assert seg.input_set.support(np.array([1.0, 0.0])) == pytest.approx(_hand_tube()["b"])
    # the checker reads the composed segment's typed fields: the coarse tube is verified against
    # the declared sets, and the clipped sets lie in the projection of the tightened detailed ones
    vs = {v.obligation: v for v in check_problem(built, only=["tube-feasible",
                                                              "constraint-projection"])}
    assert vs["tube-feasible"].status == "holds", vs["tube-feasible"].message
    assert "stage 2 ('coarse'): tube RPI and X_n ⊕ Omega ⊆ X" in vs["tube-feasible"].message
    assert vs["constraint-projection"].status == "holds", vs["constraint-projection"].message
    one = load(_with_scheme(tmp_path, examples_dir, "scheme = [" + GRAN[9:] + "]"))
    assert isinstance(one.problem.stages[1].scheme, RobotGranularityScheme)


@pytest.mark.parametrize(("text", "message"), [
    ("scheme = []", "stages[1].scheme: List should have at least 1 item"),
    ('scheme = [{ plugn = "nominal" }]', "stages[1].scheme[0].plugn: unknown key 'plugn'; did you mean 'plugin'?"),
    ('scheme = "tube"', "stages[1].scheme: expected a table { plugin = \"...\", params = { ... } } or a "
                        "list of such tables"),
    ('scheme = [{ plugin = "nominal" }, { plugin = "robot-granularity", params = { margin = 1 } }]',
     "stages[1].scheme[1].params.margin: unknown key 'margin'; did you mean 'obstacle_margin'?"),
    ('scheme = [{ plugin = "nominal" }, { plugin = "tubbe" }]', "tubbe"),
    ('scheme = [{ plugin = "nominal" }, { plugin = "scenario-tree", params = { realisations = '
     '[{}, { px = 0.01 }] } }]', "stages[1].scheme: scheme 'scenario-tree' (part 2 of "
                                 "['nominal', 'scenario-tree']) expands a stage into a tree"),
])
def test_bad_scheme_lists_are_refused_with_the_key_path(tmp_path: Path, examples_dir: Path, text: str,
                                                        message: str) -> None:
    f = _with_scheme(tmp_path, examples_dir, text)
    with pytest.raises(Exception) as info:
        load(f)
    assert isinstance(info.value, (ConfigError, LookupError)), info.value
    assert message in str(info.value), str(info.value)


def test_two_tubes_in_a_problem_file_are_refused_when_the_graph_is_built(tmp_path: Path,
                                                                         examples_dir: Path) -> None:
    tube = '{ plugin = "tube", params = { disturbance = { px = 0.01, py = 0.01 } } }'
    f = _with_scheme(tmp_path, examples_dir, f"scheme = [{tube}, {tube}]")
    with pytest.raises(SchemeError, match=re.escape("stage 2 ('coarse'): schemes 'tube' and 'tube'")):
        load(f).problem.graph()
