"""The vehicle plugin: bicycle, point mass and single integrator ODEs, the projection, the example."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mgmpc
from mgmpc.conformance import check_model_plugin, check_projection
from mgmpc.errors import ModelError
from mgmpc.model import LinearModel
from mgmpc.plugins.vehicle.models import Bicycle, PointMass, SingleIntegrator
from mgmpc.plugins.vehicle.projection import BicycleToPointMass
from mgmpc.registry import registry

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_bicycle_straight_line_is_exact() -> None:
    """delta = 0, constant a: px = v t + a t^2 / 2 (a quadratic, which RK4 integrates exactly)."""
    m = Bicycle.create(Bicycle.Params(dt=0.5))
    x = m.f([0.0, 1.0, 0.0, 10.0, 0.0], [2.0, 0.0])
    np.testing.assert_allclose(x, [10.0 * 0.5 + 0.25, 1.0, 0.0, 11.0, 0.0], atol=1e-12)


def test_bicycle_circle() -> None:
    """Constant steering, a = 0: a circle of radius L / tan(delta), heading rate v / R."""
    L, delta, v, t = 2.7, 0.2, 8.0, 1.0
    m = Bicycle.create(Bicycle.Params.model_validate(
        {"dt": t, "discretisation": {"method": "rk4", "substeps": 20}}))
    R = L / np.tan(delta)
    psi = v * t / R
    np.testing.assert_allclose(m.f([0, 0, 0, v, delta], [0, 0]),
                               [R * np.sin(psi), R * (1 - np.cos(psi)), psi, v, delta], atol=1e-6)
    ref = Bicycle.create(Bicycle.Params.model_validate({"dt": t, "discretisation": {"method": "integrator"}}))
    np.testing.assert_allclose(m.f([0, 0, 0, v, delta], [0.5, 0.1]), ref.f([0, 0, 0, v, delta], [0.5, 0.1]),
                               atol=1e-6)


def test_linear_vehicle_models_are_the_closed_forms() -> None:
    pm = PointMass.create(PointMass.Params(dt=0.2))
    si = SingleIntegrator.create(SingleIntegrator.Params(dt=0.4))
    assert isinstance(pm, LinearModel) and isinstance(si, LinearModel)
    np.testing.assert_allclose(pm.A, [[1, 0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]], atol=1e-14)
    np.testing.assert_allclose(pm.B, [[0.02, 0], [0.2, 0], [0, 0.02], [0, 0.2]], atol=1e-14)
    np.testing.assert_allclose(si.B, 0.4 * np.eye(2), atol=1e-14)


@pytest.mark.parametrize("name", ["vehicle-bicycle", "vehicle-point-mass", "vehicle-single-integrator"])
def test_model_plugins_conform(name: str) -> None:
    check_model_plugin(registry.get("model", name))


def test_projection_is_the_velocity_and_acceleration_vector() -> None:
    b, pm = Bicycle.create(Bicycle.Params()), PointMass.create(PointMass.Params())
    P = BicycleToPointMass.create(BicycleToPointMass.Params(), b, pm)
    check_projection(P)  # numbers == symbols, and the lift is a right inverse
    x, u = np.array([3.0, 1.0, 0.3, 10.0, 0.1]), np.array([1.0, 0.2])
    z, v = P(x, u)
    np.testing.assert_allclose(z, [3.0, 10 * np.cos(0.3), 1.0, 10 * np.sin(0.3)])
    # (ax, ay) is the time derivative of the velocity vector: compare with a short RK4 step
    h = 1e-5
    step = Bicycle.create(Bicycle.Params.model_validate({"dt": h, "discretisation": {"method": "rk4"}}))
    xn = step.f(x, u)
    np.testing.assert_allclose(v, [(xn[3] * np.cos(xn[2]) - z[1]) / h, (xn[3] * np.sin(xn[2]) - z[3]) / h],
                               rtol=1e-3)
    with pytest.raises(ModelError, match="needs v > 0"):
        P.lift(np.zeros(4), np.zeros(2))


def test_projection_refuses_other_models() -> None:
    with pytest.raises(ModelError, match="must have the states"):
        BicycleToPointMass.create(BicycleToPointMass.Params(), PointMass.create(PointMass.Params()),
                                  PointMass.create(PointMass.Params()))


def test_zoh_of_the_bicycle_is_refused(tmp_path: Path) -> None:
    text = (EXAMPLES / "vehicle.toml").read_text()
    f = tmp_path / "v.toml"
    f.write_text(text.replace('discretisation = { method = "rk4", substeps = 2 }',
                              'discretisation = { method = "zoh" }', 1))
    with pytest.raises(ModelError, match="method 'zoh'.*nonlinear"):
        mgmpc.load(f)


@pytest.fixture(scope="module")
def runs(closed_loop) -> tuple[mgmpc.Result, mgmpc.Result]:  # noqa: ANN001
    return closed_loop("vehicle.toml"), closed_loop("vehicle_full.toml")


@pytest.mark.slow
def test_vehicle_reaches_the_goal_around_the_lane_closures(runs: tuple[mgmpc.Result, mgmpc.Result]) -> None:
    res, _ = runs
    assert res.failure is None
    t, py = res.time, res.states[1]
    closed_right = (t >= 3.0) & (t <= 6.0)
    closed_left = (t >= 9.0) & (t <= 11.0)
    assert py[closed_right].min() >= 4.5 - 1e-5  # in the left lane while the right one is closed
    assert py[closed_left].max() <= 2.5 + 1e-5
    assert py[:10].max() < 4.5 and py[t >= 8.0].max() < 2.0  # it really changed lanes twice
    assert res.steps_to_target() == 50  # px = 100 +- 1 in the right lane at t = 10 s
    np.testing.assert_allclose(res.states[[1, 2, 3], -1], [1.75, 0.0, 10.0], atol=0.01)
    assert res.states[3].min() > 9.9 and res.states[3].max() < 10.2  # speed held near 10 m/s


@pytest.mark.slow
def test_vehicle_cost_against_full_mpc(runs: tuple[mgmpc.Result, mgmpc.Result]) -> None:
    """Same goal step; the MG closed loop costs 0.09 % more than full bicycle MPC (147.433 against
    147.294; 0.22 % with the earlier 7 s problem)."""
    res, full = runs
    assert full.failure is None and full.steps_to_target() == 50
    ratio = res.closed_loop_cost() / full.closed_loop_cost()
    assert 1.0 <= ratio < 1.005, ratio


def test_the_baseline_is_the_bicycle_over_the_same_24_s(example_problem) -> None:  # noqa: ANN001
    """The MG problem and its baseline predict over the same time: 2.4 s bicycle + 0.6 s point mass
    + 21 s single integrator (1 s steps) against 120 bicycle steps; MG has 0.24x the variables."""
    mg, full = example_problem("vehicle.toml"), example_problem("vehicle_full.toml")
    assert [(s.model.dt, s.steps) for s in mg.problem.stages] == [(0.2, 12), (0.2, 3), (1.0, 21)]
    assert [(s.model.dt, s.steps) for s in full.problem.stages] == [(0.2, 120)]
    horizon = [sum(s.model.dt * s.steps for s in b.problem.stages) for b in (mg, full)]
    np.testing.assert_allclose(horizon, [24.0, 24.0], atol=1e-12)
    sizes = [b.controller("casadi").transcription.sizes()["variables"] for b in (mg, full)]
    assert sizes == [201, 845]
