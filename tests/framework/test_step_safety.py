"""The control loop never applies an input it cannot stand behind (verification, measurements,
determinism, interrupts, messages)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mgmpc.build import BuiltProblem, load
from mgmpc.campaign import realisation_box
from mgmpc.controller import Controller
from mgmpc.errors import (
    ConfigError,
    ControlStepError,
    DimensionError,
    InitialStateError,
    InputLimitError,
    MeasurementError,
    MgmpcError,
    SolverError,
)
from mgmpc.interrupts import interrupt_guard
from mgmpc.verification import check_solution

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BACKENDS = [("casadi", {}), ("qp", {"solver": "osqp"}), ("qp", {"solver": "daqp"}),
            ("qp", {"solver": "piqp"})]
BACKEND_IDS = ["casadi", "qp-osqp", "qp-daqp", "qp-piqp"]


# the examples as every test file of a worker shares them (tests/conftest.py): these tests build
# controllers on them and step those, and change neither the problems nor their transcriptions
@pytest.fixture(scope="module")
def robot(example_problem) -> BuiltProblem:  # noqa: ANN001
    return example_problem("robot.toml")


@pytest.fixture(scope="module")
def tube(example_problem) -> BuiltProblem:  # noqa: ANN001
    return example_problem("robot_tube_first.toml")


@pytest.fixture(scope="module")
def tree(example_problem) -> BuiltProblem:  # noqa: ANN001
    return example_problem("robot_scenario.toml")


@pytest.fixture(scope="module")
def fresh() -> dict[str, BuiltProblem]:
    """``file -> BuiltProblem``: the file loaded again, once per module, for the controllers that
    stand for "freshly built": they share no transcription and no built solver with the
    controllers under test (those of one problem share them, mgmpc.controller)."""
    return {}


def _fresh(fresh: dict[str, BuiltProblem], file: str) -> BuiltProblem:
    if file not in fresh:
        fresh[file] = load(EXAMPLES / file)
    return fresh[file]


@pytest.fixture(scope="module")
def fresh_first_input() -> dict:
    """``(file, back end) -> u``: a freshly built controller's first input from the file's x0,
    computed once per module (the determinism tests below show it is the same every time)."""
    return {}


def _stressed_loop(ctrl: Controller, built: BuiltProblem, half: np.ndarray, seed: int,
                   steps: int) -> tuple[list, ControlStepError | None, list]:
    """Closed loop with uniform plant disturbances in ``[-half, half]``; returns the steps, the
    error that stopped it (if any) and ``(x, t)`` per step."""
    rng = np.random.default_rng(seed)
    ctrl.reset()
    x, t = built.x0.copy(), 0.0
    out, states = [], []
    for _ in range(steps):
        try:
            r = ctrl.step(x, t)
        except ControlStepError as exc:
            return out, exc, states
        out.append(r)
        states.append((x.copy(), t))
        x = ctrl.problem.first_model.f(x, r.u) + rng.uniform(-half, half)
        t += ctrl.problem.first_model.dt
    return out, None, states


# ------------------------------------------------------------------ 1. verified solutions
@pytest.mark.slow
@pytest.mark.parametrize(("backend", "opts"), BACKENDS, ids=BACKEND_IDS)
def test_tree_with_disturbances_past_its_realisations(tree: BuiltProblem, backend: str,
                                                      opts: dict) -> None:
    """1.2x the realisations: every applied input is in U and every applied decision vector
    satisfies the OCP's rows at the tolerance; a run either stays within limits or stops with a
    ControlStepError (before the verification, OSQP's and DAQP's answers broke rows by up to 8.6).

    15 steps a run: on every back end seed 2 stops at step 14 and seeds 0 and 5 at steps 25 and
    5 (measured over 30 steps, where the other seeds ran through); a stop costs a cold retry, the
    fallback and the elastic phase-1 solve, most of the test's time."""
    ctrl = tree.controller(backend, **opts)
    half = 1.2 * realisation_box(tree)
    U = tree.problem.stages[0].input_set
    stopped = 0
    runs = 6 if opts.get("solver") in ("osqp", "daqp") else 3
    for seed in range(runs):
        steps, err, states = _stressed_loop(ctrl, tree, half, seed, 15)
        stopped += err is not None
        for r, (x, t) in zip(steps, states, strict=True):
            assert U.violation(r.u) <= 1e-6 * 3.0
            chk = check_solution(ctrl.transcription, r.w, x, t, ctrl.feas_tol)
            assert chk.ok, chk.reason
            assert r.max_violation == pytest.approx(chk.max_violation, abs=1e-12)
        if err is not None:
            assert "infeasible" in str(err) or "could not be solved" in str(err)
    assert stopped >= 1  # the disturbances break the tree's assumption: some runs must stop


def test_solution_breaking_a_row_is_rejected_and_the_fallback_answers(robot: BuiltProblem,
                                                                     monkeypatch) -> None:
    """A solver that claims "optimal" for a solution that breaks the rows is treated as failed:
    the status names the violated row and the amount, and the fallback solver answers."""
    ctrl = robot.controller("qp", solver="osqp")
    real = ctrl.backend.solve

    def lying(x0, t, w0=None, lam=None):  # noqa: ANN001, ANN202
        res = real(x0, t, w0, lam)
        res.w = res.w.copy()
        res.w[ctrl.transcription.layouts[0].U[0, 0]] = 7.0  # Fx = 7 > 3, claimed optimal
        res.g = None
        return res

    monkeypatch.setattr(ctrl.backend, "solve", lying)
    r = ctrl.step(robot.x0, 0.0)
    assert r.outcome == "fallback solver" and r.success
    assert r.status.startswith("daqp: optimal (fallback solver) [rejected: osqp: solved: ")
    # Fx = 7 breaks the input row by 4 and the dynamics row it enters (dt / m = 1) by 4 as well;
    # the first of the worst rows is named, with the amount
    assert r.rejected == ["osqp: solved: stage 1 ('detailed'), step 1, t=0.5 s: dynamics equality "
                          "on vx violated by 4 (scaled 4, tolerance 1e-06)"]
    assert abs(r.u[0]) <= 3.0 + 1e-9


def test_no_fallback_solver_and_a_lying_solver_raises(robot: BuiltProblem, monkeypatch) -> None:
    ctrl = robot.controller("qp", solver="osqp", fallback=None)
    real = ctrl.backend.solve

    def lying(x0, t, w0=None, lam=None):  # noqa: ANN001, ANN202
        res = real(x0, t, w0, lam)
        res.w = np.full_like(res.w, np.nan)
        return res

    monkeypatch.setattr(ctrl.backend, "solve", lying)
    with pytest.raises(SolverError, match="non-finite value"):
        ctrl.step(robot.x0, 0.0)


def test_input_outside_the_input_set_raises_instead_of_being_applied(tube: BuiltProblem) -> None:
    """A tube's ancillary law driven far outside its tube: the input would leave U."""
    ctrl = tube.controller("qp", solver="daqp")
    r = ctrl.step(tube.x0, 0.0)
    x1 = ctrl.problem.first_model.f(tube.x0, r.u)
    # with the tube's own gain a verified solution cannot leave U; a gain 1000 times too strong
    # (a wrong tube certificate) does, and the guard must catch it
    ctrl._K = 1000 * ctrl._K  # noqa: SLF001
    with pytest.raises(InputLimitError, match="outside the input set of stage 1") as info:
        ctrl.step(x1, 0.5)  # vx(1) is past the tightened bound: x - z != 0
    assert "ancillary law" in str(info.value) and "Nothing was applied" in str(info.value)


# ------------------------------------------------------------------ 2. measurements
@pytest.mark.slow
@pytest.mark.parametrize(("backend", "opts"), BACKENDS, ids=BACKEND_IDS)
@pytest.mark.parametrize("file", ["robot.toml", "robot_tube_first.toml"])
@pytest.mark.parametrize("later", [False, True], ids=["first-step", "later-step"])
def test_bad_measurements_raise(file: str, backend: str, opts: dict, later: bool,
                                robot: BuiltProblem, tube: BuiltProblem,
                                fresh: dict[str, BuiltProblem], fresh_first_input: dict) -> None:
    built = {"robot.toml": robot, "robot_tube_first.toml": tube}[file]
    ctrl = built.controller(backend, **opts)
    x, t = built.x0.copy(), 0.0
    if later:
        r = ctrl.step(x, t)
        x, t = ctrl.problem.first_model.f(x, r.u), 0.5
    for bad, err in [(np.nan, MeasurementError), (np.inf, MeasurementError),
                     (-np.inf, MeasurementError), (1e300, MgmpcError)]:
        xb = x.copy()
        xb[1] = bad
        with pytest.raises(err) as info:
            ctrl.step(xb, t)
        if bad == 1e300:  # finite but absurd: outside the state set, or no usable answer
            assert isinstance(info.value, (InitialStateError, SolverError)), info.value
            if later:
                assert "outside the state set of stage 1" in str(info.value)
    with pytest.raises(DimensionError, match=r"shape \(4,\).*found shape \(3,\)"):
        ctrl.step(x[:3], t)
    with pytest.raises(MeasurementError, match="time must be a finite number"):
        ctrl.step(x, float("nan"))
    # the controller is still usable afterwards and gives the same answer as a fresh one
    key = (file, backend, opts.get("solver"))
    if key not in fresh_first_input:
        fresh_first_input[key] = _fresh(fresh, file).controller(backend, **opts).step(built.x0,
                                                                                     0.0).u
    if later:
        ctrl.reset()
    np.testing.assert_array_equal(ctrl.step(built.x0, 0.0).u, fresh_first_input[key])


def test_nan_in_a_candidate_is_a_violation_not_zero(robot: BuiltProblem) -> None:
    tr = robot.controller("qp").transcription
    w = tr.initial_guess(robot.x0)
    w[0] = np.nan
    assert np.isinf(tr.violation(w, robot.x0, 0.0)).any()


# ------------------------------------------------------------------ 3. determinism
@pytest.mark.parametrize(("backend", "opts"), BACKENDS, ids=BACKEND_IDS)
def test_reused_controller_repeats_a_fresh_one_bit_for_bit(tube: BuiltProblem, backend: str,
                                                           opts: dict,
                                                           fresh: dict[str, BuiltProblem]) -> None:
    """Three loops in a row on one controller equal a fresh controller's loop exactly (one of
    the file loaded again: no transcription or built solver shared with the reused one)."""
    half = np.array([0.0, 0.02, 0.0, 0.02])  # inside the tube example's D

    def loop(ctrl: Controller) -> np.ndarray:
        steps, err, _ = _stressed_loop(ctrl, tube, half, seed=3, steps=12)
        assert err is None
        return np.array([r.u for r in steps])

    reused = tube.controller(backend, **opts)
    other = [loop(reused) for _ in range(3)]
    # a loop with other disturbances in between leaves warm starts behind unless reset clears them
    _stressed_loop(reused, tube, 2 * half, seed=11, steps=7)
    again = loop(reused)
    ref = loop(_fresh(fresh, "robot_tube_first.toml").controller(backend, **opts))
    for u in [*other, again]:
        np.testing.assert_array_equal(u, ref)


# ------------------------------------------------------------------ 4. interrupts
def _long_nlp() -> ca.Function:
    """An NLP that IPOPT needs many seconds for (limited-memory Rosenbrock, no termination)."""
    n = 2000
    x = ca.SX.sym("x", n)
    f = 100 * ca.sum1((x[1:] - x[:-1] ** 2) ** 2) + ca.sum1((1 - x) ** 2)
    return ca.nlpsol("long", "ipopt", {"x": x, "f": f},
                     {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                      "ipopt.max_iter": 10 ** 7, "ipopt.tol": 1e-300,
                      "ipopt.hessian_approximation": "limited-memory"})


def _sigint_after(seconds: float) -> threading.Timer:
    timer = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    return timer


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signals reach the main thread only")
def test_ctrl_c_inside_ipopt_becomes_keyboard_interrupt() -> None:
    """Without the guard CasADi swallows Ctrl-C (status NonIpopt_Exception_Thrown)."""
    solver = _long_nlp()
    t0 = time.perf_counter()
    timer = _sigint_after(0.5)
    try:
        with pytest.raises(KeyboardInterrupt), interrupt_guard():
            solver(x0=np.full(2000, -1.2))
    finally:
        timer.cancel()
    assert time.perf_counter() - t0 < 30
    assert solver.stats()["return_status"] == "NonIpopt_Exception_Thrown"  # what it swallowed
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_interrupt_during_a_step_is_not_retried(robot: BuiltProblem, monkeypatch) -> None:
    ctrl = robot.controller("casadi")
    r = ctrl.step(robot.x0, 0.0)
    calls = []

    def interrupted(*a, **k):  # noqa: ANN002, ANN003, ANN202
        calls.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(ctrl.backend, "solve", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ctrl.step(ctrl.problem.first_model.f(robot.x0, r.u), 0.5)
    assert calls == [1]  # no cold retry, no fallback


# ------------------------------------------------------------------ 6. messages
def test_iteration_limit_says_so_and_names_the_option(robot: BuiltProblem) -> None:
    ctrl = robot.controller("casadi", options={"ipopt.max_iter": 2})
    with pytest.raises(SolverError) as info:
        ctrl.step(robot.x0, 0.0)
    msg = str(info.value)
    assert "Maximum_Iterations_Exceeded" in msg
    assert "iteration limit: raise backend option 'ipopt.max_iter' (now 2)" in msg
    assert "so the OCP is feasible" in msg
    assert "Relax these bounds" not in msg


def test_infeasibility_advice_only_when_phase_1_confirms(robot: BuiltProblem) -> None:
    from mgmpc.errors import InfeasibleError

    ctrl = robot.controller("qp")
    r = ctrl.step(robot.x0, 0.0)
    x = ctrl.problem.first_model.f(robot.x0, r.u)
    x[0] = 29.9
    x[1] = 3.0  # px near its upper bound at full speed: no input stops it in time
    with pytest.raises(InfeasibleError, match="Relax these bounds") as info:
        ctrl.step(x, 0.5)
    assert "needs relaxing by" in str(info.value)


def test_invalid_option_value_is_a_config_error(robot: BuiltProblem) -> None:
    # the allow-list names the option and the values it takes
    with pytest.raises(ConfigError, match=r"options\['ipopt.mu_strategy'\]: expected one of "
                       r"'monotone', 'adaptive', found 'bogus'"):
        robot.controller("casadi", options={"ipopt.mu_strategy": "bogus"})
    # past the allow-list (a trusted file), IPOPT's own refusals are ConfigErrors too: an unknown
    # name at build time, naming it; a value it rejects at the first solve, with the options given
    with pytest.raises(ConfigError, match="No such IPOPT option: nonexistent_option"):
        robot.controller("casadi", options={"ipopt.nonexistent_option": 1.0}, allow_unsafe=True)
    ctrl = robot.controller("casadi", options={"ipopt.linear_solver": "ma57"}, allow_unsafe=True)
    with pytest.raises(ConfigError, match=r"rejected an option at its first solve \(status "
                       r"Invalid_Option\); the options were \{'ipopt.linear_solver': 'ma57'\}"):
        ctrl.step(robot.x0, 0.0)
