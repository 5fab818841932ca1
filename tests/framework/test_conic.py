"""Euclidean norm bounds (second-order cones), norm and linear costs, ellipsoids: what runs where,
what is refused, and the exact set checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import load
from mgmpc.errors import ConfigError, SetError
from mgmpc.sets import Box, Ellipsoid, Polytope

NORMS = 'constraints.norms = [{ inputs = ["vx", "vy"], max = 1.5 }]'


@pytest.fixture(scope="module")
def norm_runs(example_problem, closed_loop):  # noqa: ANN001, ANN201
    return example_problem("robot_norm.toml"), {b: closed_loop("robot_norm.toml", b)
                                                for b in ("cvxpy", "casadi")}


def test_norm_bound_holds_and_binds_on_the_coarse_stage(norm_runs, closed_loop) -> None:  # noqa: ANN001
    built, runs = norm_runs
    res = runs["cvxpy"]
    assert res.failure is None and res.steps_to_target() == 22
    speeds = np.concatenate([np.linalg.norm(pred[1][1], axis=0) for pred in res.predictions])
    assert speeds.max() <= 1.5 + 1e-6  # interior point: within its feasibility tolerance
    # binding: the plan cruises on the cone, where the box version plans faster diagonals
    assert speeds.max() >= 1.5 - 1e-6
    box = closed_loop("robot.toml")  # the same file without the norm bound
    box_speeds = np.concatenate([np.linalg.norm(p[1][1], axis=0) for p in box.predictions])
    assert box_speeds.max() > 1.6


def test_norm_bound_runs_on_casadi_like_on_cvxpy(norm_runs) -> None:  # noqa: ANN001
    _, runs = norm_runs
    assert runs["casadi"].failure is None
    assert np.abs(runs["casadi"].states - runs["cvxpy"].states).max() <= 1e-3


def test_qp_refuses_norm_bounds_naming_feature_stage_and_back_ends(examples_dir: Path) -> None:
    built = load(examples_dir / "robot_norm.toml")
    with pytest.raises(ConfigError, match=r"back end 'qp' cannot take Euclidean norm bounds .*"
                                          r"stage 2 \('coarse'\); back ends that can: 'cvxpy', 'casadi'"):
        built.controller("qp")


def test_norm_bound_rows_are_labelled_and_recorded(examples_dir: Path) -> None:
    tr = load(examples_dir / "robot_norm.toml").controller("cvxpy").transcription
    assert len(tr.cones) == 15  # one per coarse input node
    assert tr.features() == {"norm-bound": ["stage 2 ('coarse')"]}
    assert "norm bound ||(vx, vy)||_2 <= 1.5" in tr.label(tr.cones[0].row, 0.0)


def test_norm_cost_runs_on_cvxpy_and_is_refused_elsewhere(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, "u_ref = [0.0, 0.0] }\n",
                   'u_ref = [0.0, 0.0], norms = [{ inputs = ["Fx", "Fy"], p = 1, weight = 0.5 }] }\n')
    built = load(path)
    be = built.controller("cvxpy").backend
    r = be.solve(built.x0, 0.0)
    assert r.success
    tr = be.transcription
    assert len(tr.norm_terms) == 5
    # the reported objective includes the 1-norm terms the smooth f leaves out
    U = tr.unpack(r.w)[0][1]
    l1 = 0.5 * np.abs(U[:, :5]).sum()
    assert r.objective == pytest.approx(tr.objective(r.w, built.x0) + l1, rel=1e-6)
    for other in ("qp", "casadi"):
        with pytest.raises(ConfigError, match=rf"back end '{other}' cannot take 1- and inf-norm "
                                              r"cost terms .*stage 1 \('detailed'\); back ends that "
                                              r"can: 'cvxpy'"):
            built.controller(other)


def test_inf_norm_cost_and_linear_terms(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, "u_ref = [0.0, 0.0] }\n",
                   'u_ref = [0.0, 0.0], q = { py = 5.0 }, '
                   'norms = [{ states = ["px", "py"], p = "inf", weight = 2.0, ref = { px = 30.0 } }] }\n')
    built = load(path)
    cost = built.problem.stages[0].cost
    assert cost.q is not None and cost.q.tolist() == [0.0, 0.0, 5.0, 0.0]
    assert cost.norm_costs[0].p == np.inf and cost.norm_costs[0].ref == (30.0, 0.0)
    # the linear term enters the smooth cost: every back end takes it
    x, u = np.array([1.0, 0.0, 0.2, 0.0]), np.zeros(2)
    assert cost.stage(x, u) == pytest.approx((1 - 30) ** 2 + 10 * 0.2 ** 2 + 5 * 0.2)
    assert built.controller("cvxpy").backend.solve(built.x0, 0.0).success
    q_only = variant(tmp_path, examples_dir, "u_ref = [0.0, 0.0] }\n",
                     'u_ref = [0.0, 0.0], q = { py = 5.0 } }\n')
    b2 = load(q_only)
    r_qp = b2.controller("qp").step(b2.x0, 0.0)
    r_cv = b2.controller("cvxpy").step(b2.x0, 0.0)
    assert np.abs(r_qp.u - r_cv.u).max() <= 1e-5
    assert r_qp.objective == pytest.approx(r_cv.objective, rel=1e-6)


@pytest.mark.parametrize(("new", "message"), [
    ('constraints.norms = [{ max = 1.5 }]', r"norms\[0\]: give exactly one of 'states' or 'inputs'"),
    ('constraints.norms = [{ inputs = ["vx"], states = ["px"], max = 1.5 }]',
     r"give exactly one of 'states' or 'inputs'"),
    ('constraints.norms = [{ inputs = ["vz"], max = 1.5 }]',
     r"stages\[1\]\.constraints\.norms\[0\]\.inputs: unknown name 'vz'; did you mean 'vy'"),
    ('constraints.norms = [{ inputs = ["vx", "vy"], max = 0.0 }]', r"max: Input should be greater than 0"),
    ('constraints.norms = [{ inputs = ["vx", "vy"], max = inf }]', r"norms\[0\]\.max"),
    ('constraints.norms = [{ inputs = ["vx", "vx"], max = 1.5 }]', r"names repeat in \['vx', 'vx'\]"),
    ('constraints.norms = [{ inputs = [], max = 1.5 }]', r"norms\[0\]\.inputs"),
    ('constraints.norms = [{ inputs = ["vx", "vy"], max = 1.5, center = { px = 1.0 } }]',
     r"center: 'px' is not one of the names \['vx', 'vy'\]"),
    ('constraints.norms = [{ inputs = ["vx", "vy"], maks = 1.5 }]', r"unknown key 'maks'; did you mean 'max'"),
])
def test_bad_norm_bound_input(tmp_path: Path, examples_dir: Path, new: str, message: str) -> None:
    path = variant(tmp_path, examples_dir, NORMS, new, name="robot_norm.toml")
    with pytest.raises(ConfigError, match=message):
        load(path)


@pytest.mark.parametrize(("new", "message"), [
    ('norms = [{ inputs = ["Fx"], p = 2, weight = 1.0 }]', r"norms\[0\]\.p: Input should be 1 or 'inf'"),
    ('norms = [{ inputs = ["Fx"], p = 1, weight = -1.0 }]', r"weight: Input should be greater than 0"),
    ('norms = [{ inputs = ["Fz"], p = 1, weight = 1.0 }]', r"norms\[0\]\.inputs: unknown name 'Fz'"),
    ('norms = [{ p = 1, weight = 1.0 }]', r"give exactly one of 'states' or 'inputs'"),
    ('norms = [{ inputs = ["Fx"], p = 1, weight = 1.0, ref = { Fy = 1.0 } }]',
     r"ref: 'Fy' is not one of the names \['Fx'\]"),
    ('q = { pz = 1.0 }', r"cost\.q: unknown name 'pz'"),
    ('r = [1.0]', r"cost\.r: expected 2 values"),
    ('q = { px = nan }', r"cost\.q\.px: expected a finite number"),
])
def test_bad_cost_input(tmp_path: Path, examples_dir: Path, new: str, message: str) -> None:
    path = variant(tmp_path, examples_dir, "u_ref = [0.0, 0.0] }\n", f"u_ref = [0.0, 0.0], {new} }}\n")
    with pytest.raises(ConfigError, match=message):
        load(path)


# ------------------------------------------------------------------ ellipsoids
def test_ellipsoid_exact_checks() -> None:
    E = Ellipsoid.ball([0.0, 0.0], 1.5, name="speed")
    assert E.support([1.0, 1.0]) == pytest.approx(1.5 * np.sqrt(2))
    assert E.support_many(np.eye(2)).tolist() == pytest.approx([1.5, 1.5])
    assert E.contains([1.06, 1.06]) and not E.contains([1.07, 1.07])
    assert E.inside(Box([-1.5, -1.5], [1.5, 1.5])) and not E.inside(Box([-1.4, -2.0], [2.0, 2.0]))
    assert E.contains_polytope(E.inner_box())
    assert not E.contains_polytope(Box([-1.5, -1.5], [1.5, 1.5]))
    assert E.intersects(Box([1.0, 1.0], [2.0, 2.0]))
    assert not E.intersects(Box([1.1, 1.1], [2.0, 2.0]))  # 1.1 * sqrt(2) > 1.5
    flat = Ellipsoid([1.0, 0.0], [[1.0], [0.0]])  # a segment on the x axis
    assert flat.contains([1.5, 0.0]) and not flat.contains([1.5, 0.1])
    assert flat.inner_box().contains([1.0, 0.0]) and not flat.inner_box().contains([1.1, 0.0])
    tri = Polytope(np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]]), np.array([0.0, 0.0, 1.0]))
    assert E.contains_polytope(tri)


@pytest.mark.parametrize(("args", "message"), [
    (([0.0, 0.0], [[1.0, 0.0]]), r"L must be a matrix with 2 rows"),
    (([0.0, np.nan], np.eye(2)), r"must be finite"),
])
def test_bad_ellipsoid_input(args, message: str) -> None:  # noqa: ANN001
    with pytest.raises(SetError, match=message):
        Ellipsoid(*args)
    with pytest.raises(SetError, match=r"radius must be a finite number >= 0"):
        Ellipsoid.ball([0.0], -1.0)
