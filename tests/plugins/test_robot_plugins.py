"""The robot plugins: derived tightening, projection choice, the nonlinear variant."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc.build import load
from mgmpc.errors import SchemeError


def _variant(tmp_path, examples_dir, old: str, new: str, name: str = "robot.toml"):
    text = (examples_dir / name).read_text()
    assert old in text
    f = tmp_path / "v.toml"
    f.write_text(text.replace(old, new))
    return f


@pytest.mark.parametrize(("m", "dt", "fmax", "bound"), [
    (0.5, 0.5, 3.0, 1.5),   # the paper: 0.5 * 3 / 0.5 / 2
    (1.0, 0.5, 3.0, 0.75),
    (0.5, 0.25, 3.0, 0.75),
    (0.5, 0.5, 2.0, 1.0),
])
def test_velocity_bound_is_derived_from_parameters(tmp_path, examples_dir, m, dt, fmax, bound) -> None:
    f = _variant(tmp_path, examples_dir, "params = { m = 0.5, dt = 0.5 }", f"params = {{ m = {m}, dt = {dt} }}")
    text = f.read_text().replace("Fx = [-3.0, 3.0], Fy = [-3.0, 3.0]",
                                 f"Fx = [-{fmax}, {fmax}], Fy = [-{fmax}, {fmax}]")
    text = text.replace('model = { plugin = "robot-coarse", params = { dt = 0.5 } }',
                        f'model = {{ plugin = "robot-coarse", params = {{ dt = {dt} }} }}')
    f.write_text(text)
    seg = load(f).problem.graph().segments[1]
    bb = seg.input_set.bounding_box()
    np.testing.assert_allclose(bb.ub, [bound, bound])
    assert seg.report["velocity_bound"] == {"vx": pytest.approx(bound), "vy": pytest.approx(bound)}


def test_obstacle_margin_moves_only_cutting_rows(examples_dir) -> None:
    seg = load(examples_dir / "robot.toml").problem.graph().segments[1]
    S = seg.state_set
    bb1 = S.at(3.2).bounding_box()
    bb2 = S.at(7.2).bounding_box()
    np.testing.assert_allclose([bb1.lb[1], bb1.ub[1]], [0.5, 1.0])
    np.testing.assert_allclose([bb2.lb[1], bb2.ub[1]], [-1.0, -0.4])
    # the detailed stage keeps the real obstacles
    d = load(examples_dir / "robot.toml").problem.stages[0].state_set.at(3.2).bounding_box()
    np.testing.assert_allclose([d.lb[2], d.ub[2]], [0.4, 1.0])


def test_projection_matches_first_coarse_step(examples_dir) -> None:
    """v(ks) = velocity at ks: the first coarse position step equals the detailed one, for any u."""
    prob = load(examples_dir / "robot.toml").problem
    proj = prob.transitions[0].projection
    d, c = prob.stages[0].model, prob.stages[1].model
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, u = rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 2)
        z, v = proj(x, u)
        np.testing.assert_allclose(c.f(z, v), d.f(x, u)[[0, 2]], atol=1e-12)


def test_scheme_refuses_first_position_and_nonlinear_finer_model(tmp_path, examples_dir) -> None:
    f = _variant(tmp_path, examples_dir, 'cost = { Q = [1.0, 0.0, 10.0, 0.0]',
                 'scheme = { plugin = "robot-granularity" }\ncost = { Q = [1.0, 0.0, 10.0, 0.0]')
    with pytest.raises(SchemeError, match="only supports the later stage position"):
        load(f).problem.graph()
    g = _variant(tmp_path, examples_dir, 'plugin = "robot-detailed", params = { m = 0.5, dt = 0.5 }',
                 'plugin = "robot-drag", params = { m = 0.5, dt = 0.5 }')
    with pytest.raises(SchemeError, match="give the bound explicitly"):
        load(g).problem.graph()


def test_nonlinear_detailed_model_closed_loop(closed_loop) -> None:
    res = closed_loop("robot_drag.toml")
    assert not res.controller.problem.first_model.is_linear
    assert all(s["success"] for s in res.steps)
    k = res.steps_to_target()
    assert k is not None and k <= 40
    assert max(res.constraint_violations().values()) <= 1e-6
    assert max(res.prediction_violations().values()) <= 1e-6
