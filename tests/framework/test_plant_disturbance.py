"""The plant API of simulate: disturbance sequences, seeded samplers, functions, another plant."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from mgmpc.build import load
from mgmpc.disturbances import (
    SequenceDisturbance,
    UniformDisturbance,
    VertexDisturbance,
    disturbance_from_name,
)
from mgmpc.errors import ConfigError, DimensionError, ModelError
from mgmpc.model import LinearModel
from mgmpc.plugins.robot.models import coarse_model, detailed_model, drag_model
from mgmpc.sets import Box, Polytope
from mgmpc.simulation import simulate

STEPS = 6


@pytest.fixture(scope="module")
def tube():
    built = load("robot_tube_first")
    return built, built.controller()


def run(tube, **kw):
    built, ctrl = tube
    return simulate(ctrl, built.x0, STEPS, record_predictions=False, **kw)


def test_sequence_is_applied_and_recorded(tube):
    D = np.tile([0.01, -0.01, 0.005, 0.0], (STEPS, 1))
    r = run(tube, disturbance=D)
    np.testing.assert_array_equal(r.disturbances, D)
    # the successor is the model's plus the recorded disturbance
    m = tube[1].problem.first_model
    for k in range(STEPS):
        np.testing.assert_allclose(r.states[:, k + 1], m.f(r.states[:, k], r.inputs[:, k]) + D[k])
    js = r.to_json()
    assert js["disturbances"]["px"] == pytest.approx([0.01] * STEPS)
    assert js["plant"] == m.name


def test_no_disturbance_records_zeros(tube):
    r = run(tube)
    assert r.disturbances.shape == (STEPS, 4) and not r.disturbances.any()


def test_function_of_k_and_x_still_works(tube):
    seen = []

    def d(k, x):
        seen.append((k, x.shape))
        return np.full(4, 0.001 * k)

    r = run(tube, disturbance=d)
    assert [k for k, _ in seen] == list(range(STEPS))
    assert r.disturbances[3].tolist() == pytest.approx([0.003] * 4)


@pytest.mark.parametrize("cls", [UniformDisturbance, VertexDisturbance])
def test_sampler_is_seeded_reproducible_and_inside(tube, cls):
    s = cls([0.02] * 4, seed=7)
    a = run(tube, disturbance=s).disturbances
    b = run(tube, disturbance=pickle.loads(pickle.dumps(s))).disturbances
    np.testing.assert_array_equal(a, b)  # reset from the seed at every run, also after pickling
    assert np.all(np.abs(a) <= 0.02 + 1e-15)
    if cls is VertexDisturbance:
        assert np.all(np.isclose(np.abs(a), 0.02))
    c = run(tube, disturbance=cls([0.02] * 4, seed=8)).disturbances
    assert not np.array_equal(a, c)


def test_scaled_sampler_leaves_the_set():
    s = disturbance_from_name("scaled:1.2", [0.02] * 4, seed=1)
    w = np.array([s(k, np.zeros(4)) for k in range(500)])
    assert np.abs(w).max() > 0.02 and np.abs(w).max() <= 0.024 + 1e-15
    assert disturbance_from_name("vertices", [1.0], seed=0).describe() == "vertices"


def test_uniform_in_a_polytope_stays_inside():
    tri = Polytope.from_vertices([[0, 0], [1, 0], [0, 1]])
    s = UniformDisturbance(tri, seed=2)
    w = np.array([s(k, np.zeros(2)) for k in range(200)])
    assert tri.contains_points(w).all()
    v = VertexDisturbance(tri, seed=2)
    pts = {tuple(np.round(v(k, np.zeros(2)), 9)) for k in range(100)}
    assert pts == {(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)}


def test_plant_with_another_mass_differs(tube):
    heavy = detailed_model(0.6, 0.5)
    r0, r1 = run(tube), run(tube, plant=heavy)
    assert r1.plant_name == heavy.name
    assert not np.allclose(r0.states, r1.states)
    for k in range(STEPS):
        np.testing.assert_allclose(r1.states[:, k + 1], heavy.f(r1.states[:, k], r1.inputs[:, k]))


def test_nonlinear_plant_under_linear_controller(tube):
    plant = drag_model(0.5, 0.5, 0.05)
    r = run(tube, plant=plant)
    assert isinstance(tube[1].problem.first_model, LinearModel) and not isinstance(plant, LinearModel)
    np.testing.assert_allclose(r.states[:, 1], plant.f(r.states[:, 0], r.inputs[:, 0]))


# ---------------------------------------------------------------- bad input, one test each
def test_plant_with_other_states(tube):
    with pytest.raises(ModelError, match="states"):
        run(tube, plant=coarse_model(0.5))


def test_plant_with_other_dt(tube):
    with pytest.raises(ModelError, match="dt = 0.25"):
        run(tube, plant=detailed_model(0.5, 0.25))


def test_plant_not_a_model(tube):
    with pytest.raises(ModelError, match="found str"):
        run(tube, plant="robot-detailed")


def test_sequence_too_short(tube):
    with pytest.raises(DimensionError, match=r"\(>= 6, 4\).*\(3, 4\)"):
        run(tube, disturbance=np.zeros((3, 4)))


def test_sequence_wrong_width(tube):
    with pytest.raises(DimensionError, match=r"\(6, 2\)"):
        run(tube, disturbance=np.zeros((6, 2)))


def test_sequence_not_finite():
    with pytest.raises(ConfigError, match="step 2, component 1"):
        SequenceDisturbance([[0, 0], [0, 0], [0, np.nan]])


def test_function_returns_wrong_shape(tube):
    with pytest.raises(DimensionError, match="step 0 must have shape \\(4,\\)"):
        run(tube, disturbance=lambda k, x: np.zeros(3))


def test_function_returns_nan(tube):
    with pytest.raises(ConfigError, match=r"step 1 must be finite.*\['vx'\]"):
        run(tube, disturbance=lambda k, x: np.array([0, np.nan if k == 1 else 0, 0, 0]))


def test_function_returns_text(tube):
    with pytest.raises(DimensionError, match="step 0 must be a vector"):
        run(tube, disturbance=lambda k, x: "abc")


def test_disturbance_not_usable(tube):
    with pytest.raises(ConfigError, match="found int"):
        run(tube, disturbance=3)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_nonfinite_plant_successor(tube):
    bad = LinearModel("bad", ("px", "vx", "py", "vy"), ("Fx", "Fy"), 0.5,
                      np.eye(4) * np.inf, np.zeros((4, 2)))
    with pytest.raises(ModelError, match="not finite"):
        run(tube, plant=bad)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1"])
def test_sampler_bad_seed(bad):
    with pytest.raises(ConfigError, match="seed"):
        UniformDisturbance([0.1], seed=bad)


@pytest.mark.parametrize("bad", [0, -1.0, np.inf, "x"])
def test_sampler_bad_scale(bad):
    with pytest.raises(ConfigError, match="scale"):
        VertexDisturbance([0.1], seed=1, scale=bad)


@pytest.mark.parametrize("bad", [[np.inf], [-0.1], [[0.1]]])
def test_sampler_bad_half_widths(bad):
    with pytest.raises((ConfigError, DimensionError), match="half-widths"):
        UniformDisturbance(bad, seed=1)


def test_sampler_unbounded_set():
    with pytest.raises(ConfigError, match="bounded"):
        UniformDisturbance(Box([-np.inf], [1.0]), seed=1)


@pytest.mark.parametrize("name", ["gauss", "scaled:", "scaled:-1", "scaled:nan"])
def test_unknown_disturbance_name(name):
    with pytest.raises(ConfigError, match="disturbance"):
        disturbance_from_name(name, [0.1], seed=1)
