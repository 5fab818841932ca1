"""The planar quadrotor plugin: the ODE, the projection to a point mass, the example's closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mgmpc
from mgmpc.conformance import check_model_plugin, check_projection
from mgmpc.errors import ModelError
from mgmpc.plugins.quadrotor.models import PlanarQuadrotor, QuadrotorToPointMass
from mgmpc.registry import registry

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
HOVER = 0.5 * 9.81 / 2


def _point_mass() -> mgmpc.Model:
    plugin = registry.get("model", "linear-ode")
    return plugin.create(plugin.Params.model_validate({
        "states": ["x", "vx", "z", "vz"], "inputs": ["ax", "az"], "dt": 0.1,
        "A": [[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]],
        "B": [[0, 0], [1, 0], [0, 0], [0, 1]]}))


def test_hover_is_an_equilibrium_and_free_fall_is_exact() -> None:
    m = PlanarQuadrotor.create(PlanarQuadrotor.Params())
    x = np.array([1.0, 2.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(m.f(x, [HOVER, HOVER]), x, atol=1e-12)
    # no thrust, level: z falls by g t^2 / 2 (a quadratic: RK4 is exact)
    np.testing.assert_allclose(m.f(x, [0.0, 0.0]), [1.0, 2.0 - 9.81 * 0.01 / 2, 0, 0, -0.981, 0], atol=1e-12)


def test_rk4_agrees_with_cvodes_on_a_tilted_manoeuvre() -> None:
    x, u = np.array([0.0, 1.0, 0.3, 1.0, 0.0, 0.5]), np.array([2.0, 3.0])
    rk4 = PlanarQuadrotor.create(PlanarQuadrotor.Params.model_validate(
        {"discretisation": {"method": "rk4", "substeps": 8}}))
    cv = PlanarQuadrotor.create(PlanarQuadrotor.Params.model_validate({"discretisation": {"method": "integrator"}}))
    np.testing.assert_allclose(rk4.f(x, u), cv.f(x, u), atol=1e-7)


def test_plugins_conform() -> None:
    check_model_plugin(registry.get("model", "planar-quadrotor"))
    P = QuadrotorToPointMass.create(QuadrotorToPointMass.Params(),
                                    PlanarQuadrotor.create(PlanarQuadrotor.Params()), _point_mass())
    check_projection(P)  # numbers == symbols, the lift is a right inverse
    z, v = P(np.array([1.0, 2.0, 0.0, 0.5, -0.5, 0.0]), np.array([HOVER, HOVER]))
    np.testing.assert_allclose(z, [1.0, 0.5, 2.0, -0.5])
    np.testing.assert_allclose(v, [0.0, 0.0], atol=1e-12)  # hover thrust: no acceleration


def test_projection_refuses_other_models() -> None:
    with pytest.raises(ModelError, match="expected the states"):
        QuadrotorToPointMass.create(QuadrotorToPointMass.Params(), _point_mass(), _point_mass())


@pytest.mark.slow
def test_quadrotor_climbs_over_the_wall_and_hovers_at_the_goal(closed_loop) -> None:  # noqa: ANN001
    res, full = closed_loop("quadrotor.toml"), closed_loop("quadrotor_full.toml")
    for r in (res, full):
        assert r.failure is None
        wall = (r.time >= 1.0) & (r.time <= 2.0)
        assert r.states[1, wall].min() >= 2.0 - 1e-5  # above the wall while it is there
        assert r.steps_to_target() == 36
        np.testing.assert_allclose(r.states[:, -1], [5.0, 1.0, 0, 0, 0, 0], atol=1e-3)
        assert np.all(r.inputs >= -1e-6) and np.all(r.inputs <= 5.0 + 1e-6)
    assert abs(res.closed_loop_cost() / full.closed_loop_cost() - 1.0) < 1e-3


def test_the_baseline_is_the_quadrotor_over_the_same_12_s(example_problem) -> None:  # noqa: ANN001
    """1 s of quadrotor (0.1 s steps) + 11 s of point mass (1 s steps) against 120 quadrotor steps."""
    mg, full = example_problem("quadrotor.toml"), example_problem("quadrotor_full.toml")
    assert [(s.model.dt, s.steps) for s in mg.problem.stages] == [(0.1, 10), (1.0, 11)]
    assert [(s.model.dt, s.steps) for s in full.problem.stages] == [(0.1, 120)]
    horizon = [sum(s.model.dt * s.steps for s in b.problem.stages) for b in (mg, full)]
    np.testing.assert_allclose(horizon, [12.0, 12.0], atol=1e-12)
    sizes = [b.controller("casadi").transcription.sizes()["variables"] for b in (mg, full)]
    assert sizes == [158, 966]
