"""The acados back end (plugins/backends/acados_backend.py), an optional extra.

Always run: the plugin registers without acados, the missing extra is named, every problem that is
not a full one is refused with the feature named, bad options are refused, a clobbered casadi is
detected. With the extra installed (``pip install 'mgmpc[acados]'``): the closed loops of the full
robot and vehicle problems follow IPOPT's, warm steps take one SQP-RTI iteration, the generated
code is built once and loaded from the build directory afterwards.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import mgmpc
from mgmpc.errors import BackendError, ConfigError, UnsupportedProblemError
from mgmpc.plugins.backends import acados_backend
from mgmpc.plugins.backends.acados_backend import EXTRA, AcadosBackend, build_root
from mgmpc.registry import registry

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
FULL = "robot_full.toml"


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    """robot_full.toml with ``old`` replaced by ``new`` (one stage still)."""
    text = (EXAMPLES / FULL).read_text()
    assert old in text
    out = tmp_path / "variant.toml"
    out.write_text(text.replace(old, new, 1))
    return out


_INPUTS = "constraints.inputs = { Fx = [-3.0, 3.0], Fy = [-3.0, 3.0] }"
_COST = ("cost = { Q = [1.0, 0.0, 10.0, 0.0], R = [0.1, 0.1], x_ref = { px = 30.0 }, "
         "u_ref = [0.0, 0.0] }")


# --------------------------------------------------------------------------- always run
def test_registered_through_the_entry_point_without_importing_acados() -> None:
    assert registry.get("backend", "acados") is AcadosBackend
    assert AcadosBackend.name == "acados" and not AcadosBackend.supports_trees


def test_missing_extra_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "acados", None)  # import acados -> ImportError
    monkeypatch.setitem(sys.modules, "acados.acados_template", None)
    built = mgmpc.load(EXAMPLES / FULL)
    with pytest.raises(BackendError) as exc:
        built.controller("acados")
    msg = str(exc.value)
    assert EXTRA in msg and "pip install 'mgmpc[acados]'" in msg
    assert "'sqp'" in msg and "'casadi'" in msg


@pytest.mark.parametrize("example, words", [
    ("robot.toml", ["full problems only", "segments"]),
    ("vehicle.toml", ["full problems only", "segments"]),
    ("building_tube_full.toml", ["initial tube", "scheme 'tube'"]),
])
def test_problems_that_are_not_full_are_refused(example: str, words: list[str]) -> None:
    built = mgmpc.load(EXAMPLES / example)
    with pytest.raises(UnsupportedProblemError) as exc:
        built.controller("acados")
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))
    assert "use back end 'sqp' or 'casadi'" in str(exc.value)


def test_scenario_trees_are_refused() -> None:
    built = mgmpc.load(EXAMPLES / "robot_scenario.toml")
    with pytest.raises(UnsupportedProblemError, match="chains of stages"):
        built.controller("acados")


def test_a_general_row_is_refused_naming_it(tmp_path: Path) -> None:
    path = _variant(tmp_path, _INPUTS, _INPUTS + "\nconstraints.state_rows = "
                    "[{ coeffs = { vx = 1.0, vy = 1.0 }, le = 4.0 }]")
    with pytest.raises(UnsupportedProblemError) as exc:
        mgmpc.load(path).controller("acados")
    msg = str(exc.value)
    assert "is not a bound on one state or input" in msg
    assert "vx + 1*vy <= 4" in msg and "stage 1 ('detailed'), step 1" in msg


@pytest.mark.parametrize("extra, what", [
    ("constraints.soft = { weight = 1000.0, norm = \"l1\" }", "soft constraints"),
    ("constraints.norms = [{ inputs = [\"Fx\", \"Fy\"], max = 3.0 }]", "Euclidean norm bounds"),
])
def test_features_are_refused_naming_them(tmp_path: Path, extra: str, what: str) -> None:
    path = _variant(tmp_path, _INPUTS, _INPUTS + "\n" + extra)
    with pytest.raises(ConfigError, match=rf"back end 'acados' cannot take {what}"):
        mgmpc.load(path).controller("acados")


def test_references_by_time_are_refused(tmp_path: Path) -> None:
    path = _variant(tmp_path, _COST, "cost = { Q = [1.0, 0.0, 10.0, 0.0], R = [0.1, 0.1], "
                    "x_ref_table = { t = [0.0, 8.0], states = { px = [0.0, 24.0] } } }")
    with pytest.raises(UnsupportedProblemError, match="references by time"):
        mgmpc.load(path).controller("acados")


@pytest.mark.parametrize("options, words", [
    ({"mode": "fast"}, ["'mode'", "'rti'", "'sqp'"]),
    ({"hessian": "bfgs"}, ["'hessian'", "gauss-newton"]),
    ({"max_iter": 0}, ["'max_iter'", "positive integer"]),
    ({"max_iter": 2.5}, ["'max_iter'", "positive integer"]),
    ({"tol": -1.0}, ["'tol'", "positive finite number"]),
    ({"defect_tol": float("nan")}, ["'defect_tol'", "positive finite number"]),
    ({"solver": "osqp"}, ["osqp", "hpipm", "qpoases"]),
    ({"options": {"qp_solver_iter_max": 0}}, ["qp_solver_iter_max"]),
    ({"options": {"nlp_solver_type": "SQP"}}, ["nlp_solver_type"]),
    ({"options": {"hpipm_mode": "FAST"}}, ["hpipm_mode", "SPEED_ABS"]),
    ({"step": 1}, ["unknown option", "step", "accepted"]),
])
def test_bad_options_are_refused_naming_the_option(options: dict[str, object],
                                                   words: list[str]) -> None:
    built = mgmpc.load(EXAMPLES / FULL)
    with pytest.raises(ConfigError) as exc:
        built.controller("acados", **options)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_a_clobbered_casadi_is_detected(monkeypatch: pytest.MonkeyPatch) -> None:
    from importlib import metadata

    real = metadata.version
    monkeypatch.setattr(metadata, "version",
                        lambda name: "9.9.9" if name == "casadi" else real(name))
    with pytest.raises(BackendError) as exc:
        acados_backend._check_casadi()
    msg = str(exc.value)
    assert "installed casadi package is 9.9.9" in msg
    assert "pip install --force-reinstall --no-deps casadi==9.9.9" in msg
    monkeypatch.setattr(metadata, "version", real)
    acados_backend._check_casadi()  # the real installation is consistent


def test_build_root_follows_the_environment(monkeypatch: pytest.MonkeyPatch,
                                            tmp_path: Path) -> None:
    monkeypatch.setenv("MGMPC_ACADOS_DIR", str(tmp_path))
    assert build_root() == tmp_path
    monkeypatch.delenv("MGMPC_ACADOS_DIR")
    assert build_root() == Path.home() / ".cache" / "mgmpc" / "acados"


# --------------------------------------------------------------------------- with the extra
@pytest.fixture(scope="module")
def acados_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """acados installed (else skip) and one build directory for the module's controllers."""
    pytest.importorskip("acados.acados_template")
    return tmp_path_factory.mktemp("acados_build")


def _loop(built: mgmpc.build.BuiltProblem, backend: str, **options: object
          ) -> tuple[np.ndarray, list[object], float]:
    """Closed loop of the file's length: ``(inputs, step results, closed-loop cost)``."""
    c = built.controller(backend, **options)
    m, sim = built.problem.first_model, built.spec.simulation
    x = np.array(built.x0, float)
    us, rs, cost = [], [], 0.0
    stage = c.transcription.graph.segments[0].cost.stage
    for k in range(sim.steps):
        r = c.step(x, sim.t0 + k * m.dt)
        rs.append(r)
        us.append(r.u)
        cost += float(stage(x, r.u))
        x = m.f(x, r.u)
    return np.array(us), rs, cost


# measured: 1.1e-4 (robot, HPIPM's default tolerance; IPOPT itself is 1.8e-5 from DAQP's exact
# active-set answer) and 2.1e-4 (vehicle)
@pytest.mark.parametrize("example, du_tol", [("robot_full.toml", 5e-4),
                                             ("vehicle_full.toml", 1e-3)])
def test_closed_loop_follows_ipopt(acados_cache: Path, monkeypatch: pytest.MonkeyPatch,
                                   example: str, du_tol: float) -> None:
    monkeypatch.setenv("MGMPC_ACADOS_DIR", str(acados_cache))
    built = mgmpc.load(EXAMPLES / example)
    ua, ra, ca_ = _loop(built, "acados")
    ui, ri, ci = _loop(built, "casadi")
    assert ca_ == pytest.approx(ci, rel=1e-6)
    assert all(r.outcome == "solved" for r in ra), [r.status for r in ra if r.outcome != "solved"]
    assert float(np.max(np.abs(ua - ui))) < du_tol
    assert max(r.max_violation for r in ra) <= 1e-6
    warm = [r.iterations for r in ra[1:]]
    if example == "robot_full.toml":  # a linear model: one SQP-RTI iteration is the QP's solution
        assert set(warm) == {1}
    else:  # the bicycle: mostly one; up to four (measured) in the first steps, while the
        # dynamics defect after one is above defect_tol
        assert np.median(warm) == 1 and max(warm) <= 6


def test_qpoases_gives_the_exact_active_set_answer_of_daqp(
        acados_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """On the linear full problem one SQP-RTI iteration is the QP's solution: with an active-set
    QP solver it is DAQP's (back end 'qp') along the whole closed loop."""
    monkeypatch.setenv("MGMPC_ACADOS_DIR", str(acados_cache))
    built = mgmpc.load(EXAMPLES / FULL)
    ua, ra, cost_a = _loop(built, "acados", solver="qpoases")
    uq, _, cost_q = _loop(built, "qp:daqp")
    assert float(np.max(np.abs(ua - uq))) < 1e-8
    assert cost_a == pytest.approx(cost_q, rel=1e-10)


def test_generated_once_and_loaded_from_the_build_directory(
        acados_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MGMPC_ACADOS_DIR", str(acados_cache))
    built = mgmpc.load(EXAMPLES / FULL)
    a = built.controller("acados").backend
    b = built.controller("acados").backend
    assert isinstance(a, AcadosBackend) and isinstance(b, AcadosBackend)
    assert a.build_dir == b.build_dir and a.build_dir.parent == acados_cache
    assert not b.built_now
    c = built.controller("acados", solver="hpipm-full").backend  # other code: its own directory
    assert isinstance(c, AcadosBackend) and c.build_dir != a.build_dir
    x0 = np.array(built.x0, float)
    ra, rc = a.solve(x0, 0.0), c.solve(x0, 0.0)
    assert ra.success and rc.success
    assert ra.objective == pytest.approx(rc.objective, rel=1e-7)


def test_sqp_mode_converges_and_matches_ipopt_on_the_first_step(
        acados_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MGMPC_ACADOS_DIR", str(acados_cache))
    built = mgmpc.load(EXAMPLES / "vehicle_full.toml")
    be = built.controller("acados", mode="sqp").backend
    x0 = np.array(built.x0, float)
    r = be.solve(x0, 0.0)
    ref = built.controller("casadi").backend.solve(x0, 0.0)
    assert r.success and r.normalised == "optimal" and r.iterations > 1
    assert r.objective == pytest.approx(ref.objective, rel=1e-6)
    # acados' own cost is the transcription's (it scales stage costs by the time step unless
    # told not to: then the terminal cost weighs 1/dt too much and the optimum moves)
    assert isinstance(be, AcadosBackend)
    assert be._solver.get_cost() == pytest.approx(r.objective, rel=1e-12)


def test_contradicting_windows_are_an_infeasible_answer(
        acados_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MGMPC_ACADOS_DIR", str(acados_cache))
    built = mgmpc.load(EXAMPLES / FULL)
    be = built.controller("acados").backend
    assert isinstance(be, AcadosBackend)
    tr = be.transcription
    ubg = tr.ubg.copy()
    lbg = tr.lbg.copy()
    row = next(b.start for b in tr.blocks if b.kind == "state")
    lbg[row], ubg[row] = 2.0, 1.0  # a bound row whose lower bound is above its upper
    monkeypatch.setattr(tr, "bounds", lambda t: (lbg, ubg))
    be._key = None
    r = be.solve(np.array(built.x0, float), 0.0)
    assert not r.success and r.normalised == "infeasible" and r.kind == "infeasible"
