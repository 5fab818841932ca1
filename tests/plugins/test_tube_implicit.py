"""The tube scheme on slow and larger models: implicit tubes (no Omega built for tightening)."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc import QuadraticCost, Stage
from mgmpc.errors import SetError
from mgmpc.examples.linear_models import MASS_CHAIN_DISTURBANCE, THERMAL_DISTURBANCE, mass_chain_model, thermal_model
from mgmpc.gains import spectral_radius
from mgmpc.invariant import ImplicitTube
from mgmpc.plugins.schemes.tube import TubeScheme
from mgmpc.scheme import SchemeContext
from mgmpc.sets import TimeVaryingSet

CASES = {"thermal": (thermal_model, THERMAL_DISTURBANCE),
         "mass-chain": (mass_chain_model, MASS_CHAIN_DISTURBANCE)}


def _stage(name: str) -> Stage:
    make, dist = CASES[name]
    m = make()
    cost = QuadraticCost.build(m.nx, m.nu, [1.0] * m.nx, [1.0] * m.nu)
    return Stage(m, 10, cost, state_set=TimeVaryingSet(m.state_set, name="X"),
                 scheme=TubeScheme(dist, "lqr"))


def _ctx(first: bool) -> SchemeContext:
    if first:
        return SchemeContext(index=0, n_stages=1, previous=None, transition=None, t_offset=0.0)
    return SchemeContext(index=1, n_stages=2, previous=None, transition=None, t_offset=5.0)


def _hand_support(AK: np.ndarray, half: np.ndarray, alpha: float, s: int,
                  a: np.ndarray) -> float:
    """(1 - alpha)^-1 sum_i sum_k |(a^T A_K^i)_k| half_k, term by term with matrix powers."""
    return sum(float(np.abs(a @ np.linalg.matrix_power(AK, i)) @ half)
               for i in range(s)) / (1.0 - alpha)


@pytest.mark.parametrize("name", list(CASES))
def test_later_stage_tube_is_implicit_and_tightens_by_its_support(name: str) -> None:
    stage = _stage(name)
    seg = stage.scheme.expand(stage, _ctx(first=False))[0]
    meta = seg.tube
    assert meta is not None and seg.tightening is not None and seg.initial_tube is None
    tube = meta.tube
    assert isinstance(tube, ImplicitTube) and not tube.is_built  # nothing enumerated
    AK = stage.model.A + stage.model.B @ meta.K
    half = meta.D.ub
    X, U = stage.model.state_set, stage.model.input_set
    n = stage.model.nx
    for j in range(n):  # X_n = X ⊖ Omega, coordinate by coordinate, by hand
        e = np.eye(n)[j]
        hj = _hand_support(AK, half, meta.alpha, meta.s, e)
        assert seg.state_set.base.ub[j] == pytest.approx(X.ub[j] - hj, rel=1e-10)
        assert seg.state_set.base.lb[j] == pytest.approx(X.lb[j] + hj, rel=1e-10)
    for j in range(stage.model.nu):  # U_n = U ⊖ K Omega
        hj = _hand_support(AK, half, meta.alpha, meta.s, meta.K[j])
        assert seg.input_set.ub[j] == pytest.approx(U.ub[j] - hj, rel=1e-10)
    assert tube.certificate().holds  # A_K^s D ⊆ alpha D: RPI without building Omega
    assert not tube.is_built


def test_thermal_model_is_slow_and_needs_many_terms() -> None:
    stage = _stage("thermal")
    seg = stage.scheme.expand(stage, _ctx(first=False))[0]
    AK = stage.model.A + stage.model.B @ seg.tube.K
    assert spectral_radius(AK) == pytest.approx(0.977, abs=5e-4)
    assert seg.tube.s > 100 and seg.tube.alpha <= 0.05  # the default max_s reaches it


def test_first_stage_tube_too_large_to_enumerate_becomes_a_few_row_rpi_set() -> None:
    stage = _stage("thermal")
    seg = stage.scheme.expand(stage, _ctx(first=True))[0]
    meta = seg.tube
    assert meta is not None and seg.tightening is not None
    T = meta.tube
    assert seg.initial_tube is not None and seg.initial_tube.set is T
    assert not isinstance(T, ImplicitTube) and T.n_constraints <= 12  # rows for the OCP
    AK = stage.model.A + stage.model.B @ meta.K
    F, w = T.finite_rows()
    assert np.all(T.support_many(F @ AK) + meta.D.support_many(F) <= w + 1e-9)  # RPI
    lazy = ImplicitTube(AK, meta.D, meta.alpha, meta.s)
    assert np.all(lazy.support_many(F) <= w + 1e-9)  # it contains F(alpha, s)
    X = stage.model.state_set
    np.testing.assert_allclose(seg.state_set.base.ub, X.ub - T.support_many(np.eye(3)),
                               rtol=1e-10)
    # F(alpha, s) itself cannot be enumerated: its rows are refused at once, with the fix
    with pytest.raises(SetError, match="later stage"):
        _ = lazy.H


def test_thermal_tube_on_the_first_stage_runs_a_disturbed_closed_loop() -> None:
    from mgmpc import Controller, Problem
    from mgmpc.plugins.backends.qp import QPBackend
    from mgmpc.simulation import simulate

    m = thermal_model()
    stage = Stage(m, 12, QuadraticCost.build(3, 1, [1.0] * 3, [0.1]),
                  state_set=TimeVaryingSet(m.state_set, name="X"),
                  scheme=TubeScheme(THERMAL_DISTURBANCE))
    ctrl = Controller(Problem([stage]), QPBackend)
    half = np.array([THERMAL_DISTURBANCE[n] for n in m.states])
    dist = np.random.default_rng(0).choice([-1.0, 1.0], size=(25, 3)) * half  # vertices of D
    res = simulate(ctrl, np.array([2.0, 1.5, 1.0]), 25, disturbance=lambda k, x: dist[k])
    assert all(s["success"] and not s["fallback"] for s in res.steps)
    assert max(res.constraint_violations().values()) <= 1e-6
    T = ctrl.graph.root.tube.tube
    for k, pred in enumerate(res.predictions):  # the plant stays in the nominal's tube
        assert T.violation(res.states[:, k] - pred[0][0][:, 0]) <= 1e-6
    assert abs(res.states[0, -1]) < 0.5  # the air temperature is regulated


def _room_file(tmp_path) -> object:  # noqa: ANN001
    m = thermal_model()
    mat = lambda M: "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]"  # noqa: E731
                                    for r in M) + "]"
    dist = ", ".join(f"{k} = {v}" for k, v in THERMAL_DISTURBANCE.items())
    box = ", ".join(f"{n} = [-3.0, 3.0]" for n in m.states)
    term = ", ".join(f"{n} = [-1.9, 1.9]" for n in m.states)
    params = (f'name = "room", states = {list(m.states)!r}, inputs = ["q"], dt = {m.dt}, '
              f"A = {mat(m.A)}, B = {mat(m.B)}").replace("'", '"')
    text = f"""name = "room-tube"
initial = {{ T_air = 2.0, T_wall = 1.5, T_slab = 1.0 }}

[[stages]]
name = "room (tube)"
model = {{ plugin = "linear", params = {{ {params} }} }}
steps = 12
constraints.states = {{ {box} }}
constraints.inputs = {{ q = [-5.0, 5.0] }}
cost = {{ Q = [1.0, 1.0, 1.0], R = [0.1] }}
scheme = {{ plugin = "tube", params = {{ disturbance = {{ {dist} }} }} }}

[terminal]
states = {{ {term} }}

[simulation]
steps = 20
disturbance = {{ states = {{ {dist} }}, seed = 1 }}

[backend]
plugin = "qp"
"""
    path = tmp_path / "room_tube.toml"
    path.write_text(text)
    return path


def test_checker_on_the_room_model_with_a_first_stage_tube(tmp_path) -> None:  # noqa: ANN001
    """The tube, the terminal set and the first OCP are certified exactly. Recursive feasibility
    is *not* certified: the affine candidate families miss the typed terminal box by 1.6e-4 (the
    last input's hold law), and the exact check says so without claiming a counterexample to
    recursive feasibility itself (no state with an infeasible next OCP)."""
    from mgmpc.proofs import check_file

    verdicts = {v.obligation: v for v in check_file(_room_file(tmp_path), examples=8, seed=0)}
    for name in ("tube-feasible", "terminal-invariance", "initial-feasibility"):
        assert verdicts[name].status == "holds" and verdicts[name].kind == "exact", name
    rf = verdicts["recursive-feasibility"]
    assert rf.kind == "exact"
    assert rf.message.startswith("not certified for every feasible state and every t >= 0")
    assert "terminal constraint T_air <= 1.9" in rf.message
    assert "not a proof that recursive feasibility fails" in rf.message
