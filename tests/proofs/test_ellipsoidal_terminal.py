"""Euclidean ball terminal sets (terminal.norms): problem files, cone rows on the last node, the
back ends that take them, and the checker's exact ellipsoidal certificate of (4f)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from proofs_helpers import ROOT

from mgmpc.build import load
from mgmpc.cost import NormBound
from mgmpc.errors import ConfigError
from mgmpc.proofs import check_problem
from mgmpc.proofs.terminal import ellipsoid_certificate, max_over_ellipsoid
from mgmpc.sets import Box, Ellipsoid

EXAMPLE = ROOT / "examples" / "robot_norm_terminal.toml"
BALL = 'norms = [{ states = ["px", "py"], max = 0.5, center = { px = 30.0 } }]'


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = EXAMPLE.read_text()
    assert old in text, old
    f = tmp_path / "variant.toml"
    f.write_text(text.replace(old, new, 1))
    return f


# ------------------------------------------------------------------ problem files and rows
def test_terminal_ball_is_one_cone_row_on_the_last_node() -> None:
    built = load(EXAMPLE)
    tr = built.controller("cvxpy").transcription
    last = tr.graph.segments[-1]
    assert last.terminal_norms[0].describe() == "||(px - 30, py)||_2 <= 0.5"
    term = [c for c in tr.cones if "terminal" in tr.label(c.row, 0.0)]
    assert len(term) == 1
    assert list(term[0].cols) == list(tr.layouts[-1].X[:, -1])  # (px, py) of the last node
    assert np.allclose(term[0].m, [-30.0, 0.0]) and term[0].radius == 0.5
    assert tr.label(term[0].row, 0.0) == ("stage 2 ('coarse'), step 35, t=20 s: norm bound "
                                          "terminal ||(px - 30, py)||_2 <= 0.5")
    # the polytopic part: the last stage's state set (bounded), not R^2
    assert np.allclose(last.terminal_set.bounding_box().ub, [30.0, 1.0])
    # 35 input cones of the stage + 1 terminal cone
    assert len(tr.cones) == 36


def test_terminal_ball_binds_on_cvxpy_and_casadi_and_qp_refuses_it(tmp_path: Path) -> None:
    built = load(EXAMPLE)
    for b in ("cvxpy", "casadi"):
        res = built.simulate(built.controller(b), record_predictions=True)
        assert res.failure is None and res.steps_to_target() == 22
        ends = np.array([p[-1][0][:, -1] for p in res.predictions])
        dist = np.linalg.norm(ends - [30.0, 0.0], axis=1)
        assert dist.max() <= 0.5 + 1e-5
    with pytest.raises(ConfigError, match=r"back end 'qp' cannot take Euclidean norm bounds "
                                          r"\(second-order cones, constraints.norms, terminal.norms\)"):
        built.controller("qp")
    # the ball is a real constraint: a ball away from the target changes the first plan's end
    moved = load(_variant(tmp_path, "center = { px = 30.0 } }", "center = { px = 25.0 } }"))
    ctrl = moved.controller("cvxpy")
    sol = ctrl.backend.solve(moved.x0, 0.0)
    X = ctrl.transcription.unpack(sol.w)[-1][0]
    assert np.linalg.norm(X[:, -1] - [25.0, 0.0]) == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize(("new", "message"), [
    ('norms = [{ inputs = ["vx", "vy"], max = 0.5 }]',
     r"terminal\.norms\[0\] is over inputs \['vx', 'vy'\]; a terminal set bounds the final state"),
    ('norms = [{ states = ["px", "pz"], max = 0.5 }]',
     r"terminal\.norms\[0\]\.states: unknown name 'pz'; did you mean 'py'"),
    ('norms = [{ states = ["px", "py"], max = 0.0 }]', r"max: Input should be greater than 0"),
    ('norms = [{ states = ["px", "py"], max = inf }]', r"terminal\.norms\[0\]\.max"),
    ('norms = [{ states = ["px", "px"], max = 0.5 }]', r"names repeat in \['px', 'px'\]"),
    ('norms = [{ states = [], max = 0.5 }]', r"terminal\.norms\[0\]\.states"),
    ('norms = [{ max = 0.5 }]', r"give exactly one of 'states' or 'inputs'"),
    ('norms = [{ states = ["px", "py"], max = 0.5, center = { vx = 1.0 } }]',
     r"terminal\.norms\[0\]\.center: 'vx' is not one of the names \['px', 'py'\]"),
    ('norms = [{ states = ["px", "py"], max = 0.5, center = { px = nan } }]',
     r"terminal\.norms\[0\]\.center\.px"),
    ('norms = [{ states = ["px", "py"], maks = 0.5 }]', r"unknown key 'maks'; did you mean 'max'"),
])
def test_bad_terminal_norm_input(tmp_path: Path, new: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load(_variant(tmp_path, BALL, new))


def test_terminal_ball_with_box_bounds(tmp_path: Path) -> None:
    f = _variant(tmp_path, BALL, BALL + "\nstates = { py = [-0.2, 0.2] }")
    seg = load(f).problem.graph().segments[-1]
    box = seg.terminal_set.bounding_box()
    assert np.allclose(box.ub, [30.0, 0.2]) and np.allclose(box.lb, [0.0, -0.2])
    assert len(seg.terminal_norms) == 1
    tr = load(f).controller("cvxpy").transcription
    assert [b.size for b in tr.blocks if b.kind == "terminal"] != []  # the box rows stay
    assert sum("terminal" in tr.label(c.row, 0.0) for c in tr.cones) == 1


# ------------------------------------------------------------------ the checker
@pytest.mark.slow
def test_example_is_certified_with_the_ellipsoidal_certificate() -> None:
    verdicts = {v.obligation: v for v in check_problem(load(EXAMPLE), examples=4)}
    assert {k: v.status for k, v in verdicts.items()} == {
        "projection-surjective": "holds", "constraint-projection": "holds",
        "tube-feasible": "not-applicable", "model-consistency": "holds",
        "uniform-consistency": "holds", "terminal-invariance": "holds",
        "initial-feasibility": "holds", "recursive-feasibility": "holds"}
    ti = verdicts["terminal-invariance"]
    assert ti.method.startswith("exact: ellipsoidal certificate")
    rho = 1.0 - 0.5 * K_LQR  # A + B K = (1 - 0.5 k) I
    assert f"||A + B K||_2 = {rho:.6g}" in ti.message
    assert verdicts["recursive-feasibility"].kind == "exact"


# the LQR gain of Q = R = I for z+ = z + 0.5 v: K = -k I, P = (1 + sqrt(17)) / 2 of the Riccati
P_RIC = (1 + np.sqrt(17.0)) / 2
K_LQR = 0.5 * P_RIC / (1 + 0.25 * P_RIC)


def test_a_ball_leaving_a_window_of_the_state_set_is_not_certified(tmp_path: Path) -> None:
    # window 2 (py in [-1, -0.3], tightened by the scheme's 0.1 to py <= -0.4) held over the
    # terminal node: the ball about (30, 0) of radius 0.5 reaches py = 0.5 there
    f = _variant(tmp_path, "t = [7.0, 7.5]", "t = [7.0, 400.0]")
    v = check_problem(load(f), only=["terminal-invariance"])[0]
    assert v.status == "unchecked" and v.reason == "not certified: Z_f ⊆ Z_n (t=20 s)"
    ce = v.counterexample
    assert ce["max"] == pytest.approx(0.5, abs=1e-6) and ce["bound"] == pytest.approx(-0.4)
    assert np.allclose(ce["row"], [0.0, 1.0])  # py <= -0.4
    assert "not certified" in v.message and "max=0.5," in v.message


def test_a_ball_too_large_for_the_inputs_is_not_certified_with_its_numbers(tmp_path: Path) -> None:
    # radius 2.5: the feedback's largest speed on the half ball is k * 2.5 > 1.5
    f = _variant(tmp_path, "max = 0.5, center", "max = 2.5, center")
    v = check_problem(load(f), only=["terminal-invariance"])[0]
    assert v.status == "unchecked" and v.reason == "not certified: K Z_f + v_e ⊆ V_n"
    assert v.counterexample["max"] == pytest.approx(K_LQR * 2.5, abs=1e-6)
    assert v.counterexample["bound"] == pytest.approx(1.5)
    # radius 1.5 still fits: k * 1.5 = 1.17 <= 1.5 (the state set cuts the ball; still invariant)
    ok = _variant(tmp_path, "max = 0.5, center", "max = 1.5, center")
    assert check_problem(load(ok), only=["terminal-invariance"])[0].status == "holds"


def test_a_ball_not_centred_on_an_equilibrium_is_not_certified() -> None:
    E = Ellipsoid.ball([1.0, 0.0], 0.5)
    A, B = np.eye(2), 0.5 * np.eye(2)
    res = ellipsoid_certificate(A, B, np.array([0.2, 0.0]), E, None, -np.eye(2), Box([-9, -9], [9, 9]),
                                [], tol=1e-9)
    assert res.ok  # c0 is in the range of B: v_e = (-0.4, 0)
    assert np.allclose(res.v_e, [-0.4, 0.0])
    A2, B2 = np.eye(2), np.array([[0.5], [0.0]])
    res2 = ellipsoid_certificate(A2, B2, np.array([0.0, 0.2]), E, None, np.array([[-1.0, 0.0]]),
                                 Box([-9], [9]), [], tol=1e-9)
    assert not res2.ok and res2.part == "equilibrium"
    assert res2.numbers["residual"] == pytest.approx(0.2)


def test_an_expanding_gain_is_rejected_with_its_contraction_factor() -> None:
    A, B = np.eye(2), 0.5 * np.eye(2)
    E = Ellipsoid.ball([30.0, 0.0], 0.5)
    V = Box([-1.5, -1.5], [1.5, 1.5])
    Z = [("base", Box([0.0, -1.0], [31.0, 1.0]))]
    good = ellipsoid_certificate(A, B, np.zeros(2), E, None, -np.eye(2), V, Z)
    assert good.ok and good.contraction == pytest.approx(0.5)
    bad = ellipsoid_certificate(A, B, np.zeros(2), E, None, 0.5 * np.eye(2), V, Z)
    assert not bad.ok and bad.part == "(A + B K) E ⊆ E"
    assert bad.contraction == pytest.approx(1.25)  # 1 + 0.5 * 0.5
    # a gain that contracts but needs inputs outside V: 3.5 * 0.5 = 1.75 > 1.5
    big = ellipsoid_certificate(A, B, np.zeros(2), E, None, -3.5 * np.eye(2), V, Z)
    assert not big.ok and big.part == "K Z_f + v_e ⊆ V_n"
    assert big.numbers["max"] == pytest.approx(1.75) and big.numbers["bound"] == 1.5
    # the same through an input norm bound ||v||_2 <= 1.5 (1.75 > 1.5) and a contracting one
    nb = NormBound("inputs", (0, 1), 1.5, ("v1", "v2"))
    res = ellipsoid_certificate(A, B, np.zeros(2), E, None, -3.5 * np.eye(2),
                                Box([-9, -9], [9, 9]), Z, input_norms=(nb,))
    assert not res.ok and res.numbers["max"] == pytest.approx(1.75)
    assert ellipsoid_certificate(A, B, np.zeros(2), E, None, -np.eye(2),
                                 Box([-9, -9], [9, 9]), Z, input_norms=(nb,)).ok


def test_the_polytopic_part_must_stay_invariant_too() -> None:
    # rotation by 90 degrees keeps the ball (||M|| = 1) but maps the half ball px <= 30 out
    A = np.array([[0.0, -1.0], [1.0, 0.0]])
    B = np.eye(2)
    E = Ellipsoid.ball([30.0, 0.0], 0.5)
    half = Box([-np.inf, -np.inf], [30.0, np.inf])
    c0 = np.array([30.0, 0.0]) - A @ np.array([30.0, 0.0])  # the centre is an equilibrium
    res = ellipsoid_certificate(A, B, c0, E, half, np.zeros((2, 2)), Box([-9, -9], [9, 9]), [])
    assert not res.ok and res.part == "successor in P"
    assert res.numbers["max"] == pytest.approx(30.5, abs=1e-6)  # the point (30, -0.5) -> (30.5, 0)
    assert res.socps >= 1  # the closed form over the whole ball (30.5) was not enough to accept


def test_socp_maximum_agrees_with_the_closed_form_support() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        L = rng.standard_normal((3, 3)) + 2 * np.eye(3)
        E = Ellipsoid(rng.standard_normal(3), L)
        d = rng.standard_normal(3)
        assert max_over_ellipsoid(E, d) == pytest.approx(E.support(d), abs=1e-6)
    # with a cut: max px over the half ball px <= 30 is 30, below the closed form 30.5
    E = Ellipsoid.ball([30.0, 0.0], 0.5)
    half = Box([-np.inf, -np.inf], [30.0, np.inf])
    assert max_over_ellipsoid(E, np.array([1.0, 0.0]), half) == pytest.approx(30.0, abs=1e-6)
    assert max_over_ellipsoid(E, np.array([0.0, 1.0]), half) == pytest.approx(0.5, abs=1e-6)
