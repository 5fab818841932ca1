"""Continuous-time models (mgmpc.ode): the four discretisations against closed forms and each other."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import mgmpc
from mgmpc.errors import ConfigError, DimensionError, ModelError
from mgmpc.model import LinearModel, Model
from mgmpc.ode import ODE, Discretisation

DOUBLE_INTEGRATOR = ODE("double-integrator", ("p", "v"), ("a",), lambda x, u, p: ca.vertcat(x[1], u[0]))


def lag(K: float = 2.0, tau: float = 3.0, d: float = 0.5) -> ODE:
    """``tau dy/dt = K u - y + d``: a first-order lag with an additive load ``d``."""
    return ODE("lag", ("y",), ("u",), lambda x, u, p: (p["K"] * u[0] - x[0] + p["d"]) / p["tau"],
               parameters={"K": K, "tau": tau, "d": d})


def pendulum() -> ODE:
    return ODE("pendulum", ("theta", "omega"), ("torque",),
               lambda x, u, p: ca.vertcat(x[1], -p["g"] * ca.sin(x[0]) - 0.1 * x[1] + u[0]),
               parameters={"g": 9.81})


OSCILLATOR = ODE("oscillator", ("q", "qd"), ("f",), lambda x, u, p: ca.vertcat(x[1], -4.0 * x[0] + u[0]))


@pytest.mark.parametrize("dt", [0.1, 0.5, 2.0])
def test_zoh_double_integrator_is_the_closed_form(dt: float) -> None:
    m = DOUBLE_INTEGRATOR.discretise(dt)
    assert isinstance(m, LinearModel)
    np.testing.assert_allclose(m.A, [[1.0, dt], [0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(m.B, [[dt**2 / 2], [dt]], atol=1e-12)
    np.testing.assert_allclose(m.c, [0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("dt", [0.3, 1.0, 10.0])
def test_zoh_first_order_lag_is_the_closed_form(dt: float) -> None:
    m = lag().discretise(dt, {"method": "zoh"})
    e = np.exp(-dt / 3.0)
    np.testing.assert_allclose(m.A, [[e]], rtol=1e-12)
    np.testing.assert_allclose(m.B, [[2.0 * (1 - e)]], rtol=1e-12)
    np.testing.assert_allclose(m.c, [0.5 * (1 - e)], rtol=1e-12)
    # the load's gain: d enters additively, so Gamma dk/dd = (1 - e) exactly
    np.testing.assert_allclose(lag().parameter_gain(dt, "d"), [1 - e], rtol=1e-12)


def test_stages_with_different_dt_share_one_ode() -> None:
    """The ZOH semigroup: one step of 2 dt is two steps of dt (same ODE, two models)."""
    ode = lag()
    m1, m2 = ode.discretise(0.7), ode.discretise(1.4)
    assert (m1.dt, m2.dt) == (0.7, 1.4)
    np.testing.assert_allclose(m2.A, m1.A @ m1.A, rtol=1e-12)
    np.testing.assert_allclose(m2.B, m1.A @ m1.B + m1.B, rtol=1e-12)
    np.testing.assert_allclose(m2.c, m1.A @ m1.c + m1.c, rtol=1e-12)
    assert ode.discretise(0.7) is not m1  # a copy with its own sets, from the cached model
    np.testing.assert_array_equal(ode.discretise(0.7).A, m1.A)


def test_rk4_error_order_is_four() -> None:
    """Halving the RK4 step cuts the one-step error by about 2^4 = 16 (exact reference: ZOH)."""
    dt, x0, u0 = 1.0, np.array([1.0, 0.0]), np.array([0.5])
    exact = OSCILLATOR.discretise(dt).f(x0, u0)
    errs = [np.linalg.norm(OSCILLATOR.discretise(dt, {"method": "rk4", "substeps": n}).f(x0, u0) - exact)
            for n in (4, 8, 16, 32)]
    ratios = [a / b for a, b in zip(errs, errs[1:], strict=False)]
    assert all(14.0 < r < 18.5 for r in ratios), ratios


def test_rk4_error_order_on_a_nonlinear_ode() -> None:
    ode, dt = pendulum(), 0.5
    x0, u0 = np.array([1.0, 0.0]), np.array([0.3])
    ref = ode.discretise(dt, {"method": "integrator", "tol": 1e-12}).f(x0, u0)
    errs = [np.linalg.norm(ode.discretise(dt, {"method": "rk4", "substeps": n}).f(x0, u0) - ref)
            for n in (4, 8, 16)]
    ratios = [a / b for a, b in zip(errs, errs[1:], strict=False)]
    assert all(13.0 < r < 25.0 for r in ratios), ratios


@pytest.mark.parametrize("method", [{"method": "collocation", "substeps": 8},
                                    {"method": "collocation", "substeps": 4, "degree": 4, "points": "legendre"},
                                    {"method": "integrator"}])
def test_collocation_and_integrator_agree_with_rk4(method: dict) -> None:
    ode, dt = pendulum(), 0.5
    rk4 = ode.discretise(dt, {"method": "rk4", "substeps": 64})
    other = ode.discretise(dt, method)
    assert type(other) is Model and not other.is_linear
    for x0, u0 in [([1.0, 0.0], [0.3]), ([-0.5, 2.0], [-1.0]), ([2.5, -1.0], [0.0])]:
        np.testing.assert_allclose(other.f(x0, u0), rk4.f(x0, u0), atol=1e-6)


@pytest.mark.parametrize("method", [{"method": "rk4", "substeps": 10}, {"method": "collocation"},
                                    {"method": "integrator"}])
def test_every_method_gives_a_linear_model_for_a_linear_ode(method: dict) -> None:
    m = OSCILLATOR.discretise(0.2, method)
    exact = OSCILLATOR.discretise(0.2)
    assert isinstance(m, LinearModel)
    np.testing.assert_allclose(m.A, exact.A, atol=1e-5)
    np.testing.assert_allclose(m.B, exact.B, atol=1e-5)


@pytest.mark.parametrize("method", ["rk4", "collocation", "integrator"])
def test_nonlinear_models_embed_in_a_casadi_nlp(method: str) -> None:
    """The transcription evaluates dynamics on SX symbols: integrator calls embed, with derivatives."""
    m = pendulum().discretise(0.5, {"method": method})
    w = ca.SX.sym("w", 3)
    xn = m.casadi_function()(w[:2], w[2])
    S = ca.nlpsol("S", "ipopt", {"x": w, "f": ca.sumsqr(xn - ca.DM([0.5, 0.0])), "g": w[2]},
                  {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"})
    r = S(x0=[1.0, 0.0, 0.0], lbg=-2.0, ubg=2.0)
    assert S.stats()["success"]
    np.testing.assert_allclose(m.f(np.asarray(r["x"])[:2, 0], np.asarray(r["x"])[2]), [0.5, 0.0], atol=1e-5)


def test_parameter_gain_matches_across_methods() -> None:
    g_zoh = lag().parameter_gain(1.0, "d")
    g_rk4 = lag().parameter_gain(1.0, "d", {"method": "rk4", "substeps": 20})
    np.testing.assert_allclose(g_rk4, g_zoh, rtol=1e-8)


def test_discretised_model_records_where_it_came_from() -> None:
    m = lag().discretise(1.0, {"method": "rk4", "substeps": 3})
    assert m.parameters["ode"] == "lag" and m.parameters["dt"] == 1.0
    assert m.parameters["discretisation"]["method"] == "rk4"
    assert m.parameters["discretisation"]["substeps"] == 3
    assert m.parameters["K"] == 2.0


# ------------------------------------------------------------------------------ bad input
def test_zoh_refuses_a_nonlinear_ode() -> None:
    with pytest.raises(ModelError, match="zoh.*affine.*use method 'rk4'"):
        pendulum().discretise(0.5, {"method": "zoh"})
    with pytest.raises(ModelError, match="not affine"):
        pendulum().matrices()


def test_nonlinear_default_is_rk4_and_linear_default_is_zoh() -> None:
    assert pendulum().discretise(0.5).parameters["discretisation"]["method"] == "rk4"
    assert lag().discretise(0.5).parameters["discretisation"]["method"] == "zoh"


@pytest.mark.parametrize(("bad", "match"), [
    ({"method": "euler"}, "method"),
    ({"method": "rk4", "substeps": 0}, "substeps"),
    ({"method": "rk4", "substeps": 10_000}, "substeps"),
    ({"method": "rk4", "substeps": 2.5}, "substeps"),
    ({"method": "zoh", "substeps": 4}, "does not read \\['substeps'\\]"),
    ({"method": "rk4", "degree": 3}, "does not read \\['degree'\\]"),
    ({"method": "rk4", "tol": 1e-8}, "does not read \\['tol'\\]"),
    ({"method": "collocation", "points": "gauss"}, "points"),
    ({"method": "collocation", "degree": 12}, "degree"),
    ({"method": "integrator", "tol": 0.0}, "tol"),
    ({"method": "integrator", "tol": float("nan")}, "tol"),
    ({"method": "rk4", "step": 4}, "step"),
])
def test_bad_discretisation_is_a_config_error(bad: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        lag().discretise(1.0, bad)


@pytest.mark.parametrize("dt", [0.0, -1.0, float("nan"), float("inf"), "1"])
def test_bad_dt(dt: object) -> None:
    with pytest.raises(ModelError, match="dt must be a positive number"):
        lag().discretise(dt)  # type: ignore[arg-type]


def test_bad_rhs_and_parameters() -> None:
    with pytest.raises(DimensionError, match="must return 2 values"):
        ODE("short", ("a", "b"), ("u",), lambda x, u, p: x[0])
    with pytest.raises(ModelError, match="must accept CasADi SX symbols"):
        ODE("strings", ("a",), ("u",), lambda x, u, p: x + "a")
    with pytest.raises(ModelError, match="not finite"):
        ODE("numbers", ("a",), ("u",), lambda x, u, p: [float(x[0])])  # float(SX) is nan
    with pytest.raises(ModelError, match="parameter 'k' must be a finite number"):
        ODE("p", ("a",), ("u",), lambda x, u, p: -x[0], parameters={"k": float("inf")})
    with pytest.raises(ModelError, match="no parameter 'K'"):
        pendulum().parameter_gain(0.5, "K")
    with pytest.raises(ModelError, match="multiplies a state or an input"):
        lag().parameter_gain(1.0, "K")


# ------------------------------------------------------------------- the model:linear-ode plugin
LINEAR_ODE_FILE = """
name = "lag-ode"
initial = {{ y = 0.0 }}
[[stages]]
model.plugin = "linear-ode"
model.params = {{ states = ["y"], inputs = ["u"], dt = 1.0, A = [[-0.5]], B = [[1.0]], {disc} }}
steps = 5
constraints.inputs = {{ u = [-1.0, 1.0] }}
cost = {{ Q = [1.0], R = [0.1], x_ref = {{ y = 1.0 }} }}
[[stages]]
model = {{ plugin = "linear-ode", params = {{ states = ["y"], inputs = ["u"], dt = 2.0, A = [[-0.5]], B = [[1.0]] }} }}
steps = 3
constraints.inputs = {{ u = [-1.0, 1.0] }}
cost = {{ Q = [1.0], R = [0.1], x_ref = {{ y = 1.0 }} }}
[[transitions]]
projection = {{ plugin = "select", params = {{ z = ["y"], v = ["u"] }} }}
[simulation]
steps = 10
[backend]
plugin = "qp"
"""


def test_linear_ode_plugin_stages_with_two_dt(tmp_path: Path) -> None:
    f = tmp_path / "lag.toml"
    f.write_text(LINEAR_ODE_FILE.format(disc='discretisation = { method = "rk4", substeps = 8 }'))
    built = mgmpc.load(f)
    m1, m2 = (s.model for s in built.problem.stages)
    assert isinstance(m1, LinearModel) and isinstance(m2, LinearModel)
    np.testing.assert_allclose(m1.A, [[np.exp(-0.5)]], rtol=1e-6)  # rk4, 8 substeps
    np.testing.assert_allclose(m2.A, [[np.exp(-1.0)]], rtol=1e-14)  # zoh (default)
    res = built.simulate()
    assert res.failure is None
    assert res.states[0, -1] > 0.4  # driven towards y = 1 with |u| <= 1 (steady state 2 u)


@pytest.mark.parametrize(("disc", "key"), [
    ('discretisation = { method = "rk5" }', "stages[0].model.params.discretisation.method"),
    ('discretisation = { method = "zoh", substeps = 2 }', "stages[0].model.params.discretisation"),
    ('discretisation = { method = "rk4", substeps = -1 }', "stages[0].model.params.discretisation.substeps"),
    ('discretisation = { methd = "rk4" }', "stages[0].model.params.discretisation.methd"),
])
def test_bad_discretisation_in_a_problem_file(tmp_path: Path, disc: str, key: str) -> None:
    f = tmp_path / "lag.toml"
    f.write_text(LINEAR_ODE_FILE.format(disc=disc))
    with pytest.raises(ConfigError) as info:
        mgmpc.load(f)
    assert key in str(info.value)


def test_discretisation_defaults() -> None:
    d = Discretisation()
    assert (d.method, d.substeps, d.degree, d.points) == ("zoh", 1, 3, "radau")
