"""The building plugin: 3R3C and lumped models from their ODEs, the air projection, the examples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import mgmpc
from mgmpc.conformance import check_model_plugin, check_projection
from mgmpc.errors import ConfigError, ModelError
from mgmpc.plugins.building.models import DEFAULTS, Building3R3C, BuildingLumped, outdoor_gain
from mgmpc.plugins.building.projection import BuildingAirProjection
from mgmpc.plugins.successor import successor_projection
from mgmpc.proofs import check_problem
from mgmpc.registry import registry

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DT = 1800.0


def hand_matrices(p: dict[str, float] = DEFAULTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 3R3C matrices written out from the circuit (independently of the ODE code)."""
    Ca, Cw, Cs = p["C_air"], p["C_wall"], p["C_slab"]
    gaw, gwo, gas, gao = 1 / p["R_aw"], 1 / p["R_wo"], 1 / p["R_as"], 1 / p["R_ao"]
    A = np.array([[-(gaw + gas + gao) / Ca, gaw / Ca, gas / Ca],
                  [gaw / Cw, -(gaw + gwo) / Cw, 0.0],
                  [gas / Cs, 0.0, -gas / Cs]])
    B = np.array([[1 / Ca], [0.0], [0.0]])
    E = np.array([gao / Ca, gwo / Cw, 0.0])  # the outdoor temperature's column
    return A, B, E


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return M[:n, :n], M[:n, n:]


def uniform_heat_bound(lo: np.ndarray, hi: np.ndarray, q_lo: float, q_hi: float) -> tuple[float, float]:
    """The heat Q every 3R3C state in the box [lo, hi] realises with some q in [q_lo, q_hi].

    The successor projection gives Q = a . x + g q + o (affine, g > 0); Q is realisable from x iff
    a . x + g q_lo + o <= Q <= a . x + g q_hi + o. For every x in the box: max over the box of the
    left end, min of the right end, each a sum over the components of the worse box end.
    """
    P = successor_projection("p", Building3R3C.create(Building3R3C.Params()),
                             BuildingLumped.create(BuildingLumped.Params()), ["T_air"])
    a, g, o = P.Pvx[0], P.Pvu[0, 0], P.cv[0]
    assert g > 0
    left = o + np.maximum(a * lo, a * hi).sum() + g * q_lo
    right = o + np.minimum(a * lo, a * hi).sum() + g * q_hi
    return float(left), float(right)


# ------------------------------------------------------------------------------------ models
def test_3r3c_from_its_ode_is_the_zoh_of_the_circuit() -> None:
    m = Building3R3C.create(Building3R3C.Params())
    A, B, E = hand_matrices()
    Ad, Bd = zoh(A, np.column_stack([B, E]), DT)
    np.testing.assert_allclose(m.A, Ad, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(m.B, Bd[:, :1], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(m.c, Bd[:, 1] * DEFAULTS["T_out"], rtol=1e-10)
    gains = outdoor_gain(DT)
    np.testing.assert_allclose([gains[n] for n in ("T_air", "T_wall", "T_slab")], Bd[:, 1], rtol=1e-10)
    assert m.input_set.support(np.array([1.0])) == 10.0 and m.input_set.support(np.array([-1.0])) == 0.0


def test_equilibrium_is_the_resistor_network() -> None:
    """With q = 5 kW and T_out = 5 degC: the air and slab at 5 + 5 * (R_ao || (R_aw + R_wo))."""
    m = Building3R3C.create(Building3R3C.Params())
    x = np.linalg.solve(np.eye(3) - m.A, m.B[:, 0] * 5.0 + m.c)
    R = 1 / (1 / 4.0 + 1 / 14.0)
    np.testing.assert_allclose(x[0], 5 + 5 * R, rtol=1e-9)
    np.testing.assert_allclose(x[2], x[0], rtol=1e-9)
    np.testing.assert_allclose(x[1], 5 + (x[0] - 5) * 4.0 / 14.0, rtol=1e-9)


def test_stages_with_different_dt_share_the_ode() -> None:
    m1 = Building3R3C.create(Building3R3C.Params(dt=900.0))
    m2 = Building3R3C.create(Building3R3C.Params(dt=1800.0))
    np.testing.assert_allclose(m2.A, m1.A @ m1.A, rtol=1e-10)
    np.testing.assert_allclose(m2.B, m1.A @ m1.B + m1.B, rtol=1e-10)


def test_rk4_and_collocation_of_the_building_approach_zoh() -> None:
    exact = Building3R3C.create(Building3R3C.Params())
    for disc in ({"method": "rk4", "substeps": 8}, {"method": "collocation", "substeps": 2}):
        m = Building3R3C.create(Building3R3C.Params.model_validate({"discretisation": disc}))
        assert m.is_linear
        np.testing.assert_allclose(m.A, exact.A, atol=1e-6)
        np.testing.assert_allclose(m.B, exact.B, atol=1e-6)


def test_lumped_model_is_the_closed_form() -> None:
    m = BuildingLumped.create(BuildingLumped.Params())
    R = 1 / (1 / 4.0 + 1 / 14.0)
    e = np.exp(-DT / (2.0e3 * R))
    np.testing.assert_allclose(m.A, [[e]], rtol=1e-12)
    np.testing.assert_allclose(m.B, [[R * (1 - e)]], rtol=1e-12)
    np.testing.assert_allclose(m.c, [5.0 * (1 - e)], rtol=1e-12)


@pytest.mark.parametrize("name", ["building-3r3c", "building-lumped"])
def test_model_plugins_conform(name: str) -> None:
    check_model_plugin(registry.get("model", name))


def test_air_projection_reproduces_the_detailed_air_step() -> None:
    d = Building3R3C.create(Building3R3C.Params())
    c = BuildingLumped.create(BuildingLumped.Params())
    P = BuildingAirProjection.create(BuildingAirProjection.Params(), d, c)
    check_projection(P)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, u = rng.uniform(5, 30, 3), rng.uniform(0, 10, 1)
        z, v = P(x, u)
        assert z[0] == x[0]
        np.testing.assert_allclose(c.f(z, v), d.f(x, u)[:1], rtol=1e-12)


def test_projection_refuses_what_it_cannot_do() -> None:
    d = Building3R3C.create(Building3R3C.Params())
    with pytest.raises(ModelError, match="one sampling time"):
        successor_projection("p", d, BuildingLumped.create(BuildingLumped.Params(dt=3600.0)), ["T_air"])
    with pytest.raises(ModelError, match="not states of"):
        successor_projection("p", d, BuildingLumped.create(BuildingLumped.Params()), ["T_room"])
    with pytest.raises(ModelError, match="one finer state per coarse state"):
        successor_projection("p", d, BuildingLumped.create(BuildingLumped.Params()), ["T_air", "T_wall"])
    nonlinear = Building3R3C.create(Building3R3C.Params())
    nonlinear.is_linear = False  # type: ignore[misc]
    with pytest.raises(ModelError, match="is not linear"):
        successor_projection("p", nonlinear, BuildingLumped.create(BuildingLumped.Params()), ["T_air"])


@pytest.mark.parametrize(("key", "value"), [
    ("P_max", "0.0"), ("R_aw", "-1.0"), ("C_air", "inf"), ("dt", "0.0"), ("T_out", "nan"),
    ("discretisation", '{ method = "zoh", substeps = 2 }'), ("discretisation", '{ method = "euler" }'),
    ("heater", "5.0"),
])
def test_bad_3r3c_params(tmp_path: Path, key: str, value: str) -> None:
    text = (EXAMPLES / "building.toml").read_text()
    old = 'params = { dt = 1800.0, T_out = 5.0, P_max = 10.0, discretisation = { method = "zoh" } }'
    assert old in text
    f = tmp_path / "b.toml"
    f.write_text(text.replace(old, f"params = {{ {key} = {value} }}", 1))
    with pytest.raises(ConfigError, match=rf"stages\[0\]\.model\.params\.{key}"):
        mgmpc.load(f)


def test_lumped_model_has_no_heater_bound_key(tmp_path: Path) -> None:
    text = (EXAMPLES / "building.toml").read_text()
    old = 'plugin = "building-lumped", params = { dt = 1800.0,'
    f = tmp_path / "b.toml"
    f.write_text(text.replace(old, 'plugin = "building-lumped", params = { P_max = 3.0, dt = 1800.0,', 1))
    with pytest.raises(ConfigError, match=r"stages\[1\]\.model\.params\.P_max"):
        mgmpc.load(f)


def test_windows_key_names_itself_in_errors(tmp_path: Path) -> None:
    text = (EXAMPLES / "building.toml").read_text()
    f = tmp_path / "b.toml"
    f.write_text(text.replace('states = { T_air = [20.0, 24.0] }', 'states = { T_room = [20.0, 24.0] }', 1))
    with pytest.raises(ConfigError, match=r"windows\[0\]\.states: \['T_room'\] is not a state"):
        mgmpc.load(f)
    f.write_text(text.replace('states = { T_air = [20.0, 24.0] }', 'states = { T_air = [27.0, 28.0] }', 1))
    with pytest.raises(ConfigError, match=r"windows\[0\]\.states: .* does not intersect"):
        mgmpc.load(f)


# ------------------------------------------------------------------------ the heat bounds
def test_typed_heat_bound_of_the_nominal_files_is_the_derived_one_rounded_inwards() -> None:
    lo, hi = uniform_heat_bound(np.array([16.0, 5.0, 10.0]), np.array([26.0, 30.0, 30.0]), 0.0, 10.0)
    assert (round(lo, 3), round(hi, 3)) == (3.551, 7.758)
    for name in ("building.toml", "building_scenario.toml"):
        U = mgmpc.load(EXAMPLES / name).problem.stages[1].input_set
        q_lo, q_hi = -U.support(np.array([-1.0])), U.support(np.array([1.0]))
        assert lo <= q_lo and q_hi <= hi and (q_lo - lo, hi - q_hi) < (0.1, 0.1), name


def test_tube_file_bounds_lie_inside_the_tightened_detailed_sets() -> None:
    graph = mgmpc.load(EXAMPLES / "building_tube.toml").problem.graph()
    d, c = graph.segments[0], graph.segments[1]
    e = np.eye(3)
    lo = np.array([-d.state_set.base.support(-r) for r in e])
    hi = np.array([d.state_set.base.support(r) for r in e])
    q_lo, q_hi = -d.input_set.support(np.array([-1.0])), d.input_set.support(np.array([1.0]))
    np.testing.assert_allclose([lo[0], hi[0], q_lo, q_hi], [16.824, 25.176, 0.756, 9.244], atol=1e-3)
    v_lo, v_hi = uniform_heat_bound(lo, hi, q_lo, q_hi)
    Vn_lo, Vn_hi = -c.input_set.support(np.array([-1.0])), c.input_set.support(np.array([1.0]))
    assert v_lo <= Vn_lo and Vn_hi <= v_hi
    # the lumped stage's own tube is at least the 3R3C one along T_air (Assumption 2.3 with X_n)
    z_lo, z_hi = -c.state_set.base.support(np.array([-1.0])), c.state_set.base.support(np.array([1.0]))
    assert lo[0] <= z_lo and z_hi <= hi[0]


# ------------------------------------------------------------------------------ closed loops
def _comfort_excess(res: mgmpc.Result) -> float:
    """Largest excursion of T_air out of 20-24 degC while a comfort window is active (day 1)."""
    day = (res.time >= 25200.0) & (res.time <= 79200.0)
    T = res.states[0, day]
    return float(max(np.max(20.0 - T), np.max(T - 24.0), 0.0))


def test_building_closed_loop_keeps_comfort_and_sets_back_at_night(closed_loop) -> None:  # noqa: ANN001
    res, full = closed_loop("building.toml"), closed_loop("building_full.toml")
    for r in (res, full):
        assert r.failure is None and r.states.shape == (3, 49)
        assert _comfort_excess(r) < 1e-5
        assert r.steps_to_target() == 14  # 7:00: back at 20 degC when the comfort band begins
        assert r.states[0, 8] < 16.1  # 4:00: the setback is used
        assert np.all(r.inputs >= -1e-6) and np.all(r.inputs <= 10 + 1e-6)
    energy, energy_full = (0.5 * r.inputs.sum() for r in (res, full))  # kWh, dt = 0.5 h
    assert 90.0 < energy < 110.0
    assert abs(energy - energy_full) / energy_full < 1e-3
    assert abs(res.closed_loop_cost() - full.closed_loop_cost()) / full.closed_loop_cost() < 1e-3


def test_building_tube_closed_loop_keeps_comfort_under_the_outdoor_disturbance(closed_loop) -> None:  # noqa: ANN001
    res = closed_loop("building_tube.toml")
    assert res.failure is None
    assert np.abs(res.realised_disturbances()).max() > 0.1  # the plant really was disturbed
    assert _comfort_excess(res) == 0.0
    assert res.states[0].min() >= 16.0
    assert res.steps_to_target() is not None


@pytest.mark.slow
def test_building_scenario_closed_loop_keeps_comfort(closed_loop) -> None:  # noqa: ANN001
    res = closed_loop("building_scenario.toml")
    assert res.failure is None
    assert np.abs(res.realised_disturbances()).max() > 0.1
    assert _comfort_excess(res) < 1e-5
    assert res.states[0].min() >= 16.0 - 1e-5


# ------------------------------------------------------------------------------- the checker
@pytest.mark.slow
def test_building_is_certified_exactly() -> None:
    vs = check_problem(mgmpc.load(EXAMPLES / "building.toml"), examples=5)
    status = {v.obligation: v.status for v in vs}
    assert status.pop("tube-feasible") == "not-applicable"
    assert set(status.values()) == {"holds"}, status
    rf = next(v for v in vs if v.obligation == "recursive-feasibility")
    assert rf.method.startswith("exact") and "'proof'" in rf.method


@pytest.mark.slow
def test_a_heat_bound_above_the_derived_one_is_not_certified(tmp_path: Path) -> None:
    """Q <= 8.6 kW (derived 7.758): cold wall and slab with warm air need q > 10 kW."""
    text = (EXAMPLES / "building.toml").read_text()
    f = tmp_path / "loose.toml"
    f.write_text(text.replace("Q = [3.6, 7.7]", "Q = [3.6, 8.6]", 1))
    vs = check_problem(mgmpc.load(f), only=["recursive-feasibility"], examples=3)
    assert vs[0].status == "violated"
    assert "exact-shift constraint q <= 10" in vs[0].message
