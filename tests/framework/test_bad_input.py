"""Bad input gets a clear error from the project's own exception tree (one test per input kind)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import load
from mgmpc.errors import (
    ConfigError,
    DimensionError,
    InfeasibleError,
    InitialStateError,
    MgmpcError,
    UnknownPluginError,
)


def load_error(tmp_path: Path, examples_dir: Path, old: str, new: str,
               kind: type[Exception] = ConfigError) -> tuple[Path, Exception]:
    """Load the :func:`variant` of robot.toml, expecting ``kind``; the file and the error."""
    f = variant(tmp_path, examples_dir, old, new)
    with pytest.raises(kind) as exc:
        load(f)
    return f, exc.value


def test_misspelt_top_level_key_names_the_closest(tmp_path, examples_dir) -> None:
    f, err = load_error(tmp_path, examples_dir, "[simulation]", "[simulaton]")
    msg = str(err)
    assert str(f) in msg and "simulaton" in msg and "did you mean 'simulation'" in msg


def test_misspelt_nested_key_gives_key_path(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "steps = 15", "stpes = 15")
    msg = str(err)
    assert "stages[1].stpes" in msg and "did you mean 'steps'" in msg
    assert "stages[1].steps: required key is missing" in msg


def test_misspelt_plugin_parameter_names_the_closest(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "params = { m = 0.5, dt = 0.5 }",
                        "params = { mass = 0.5, dt = 0.5 }")
    msg = str(err)
    assert "stages[0].model.params.mass" in msg and "unknown key 'mass'" in msg


def test_wrong_weight_dimension_says_expected_and_found(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "Q = [1.0, 0.0, 10.0, 0.0]", "Q = [1.0, 0.0, 10.0]")
    msg = str(err)
    assert "stages[0].cost.Q" in msg and "expected 4 diagonal entries or a (4, 4) matrix" in msg
    assert "found 3 entries" in msg
    g = variant(tmp_path, examples_dir, "Q = [1.0, 0.0, 10.0, 0.0]", "Q = [[1.0, 0.0], [0.0, 1.0]]")
    with pytest.raises(ConfigError, match=r"stages\[0\].cost.Q: expected \(4, 4\) but found \(2, 2\)"):
        load(g)


def test_wrong_reference_length(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, "u_ref = [0.0, 0.0] }", "u_ref = [0.0, 0.0, 0.0] }")
    with pytest.raises(ConfigError, match=r"expected 2 values \['Fx', 'Fy'\], found 3"):
        load(f)


def test_unknown_state_name_in_bounds(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "vx = [-3.0, 3.0], py", "vxx = [-3.0, 3.0], py")
    assert "unknown name 'vxx'" in str(err) and "did you mean 'vx'" in str(err)


def test_unknown_plugin_lists_closest_matches(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, 'plugin = "robot-coarse"', 'plugin = "robot-corse"',
                        UnknownPluginError)
    msg = str(err)
    assert "no model plugin named 'robot-corse'" in msg and "'robot-coarse'" in msg
    assert isinstance(err, LookupError)


def test_missing_transition(tmp_path, examples_dir) -> None:
    text = (examples_dir / "robot.toml").read_text()
    start = text.index("[[transitions]]")
    end = text.index("[[obstacles]]")
    f = tmp_path / "p.toml"
    f.write_text(text[:start] + text[end:])
    with pytest.raises(ConfigError, match="2 stages need 1 \\[\\[transitions\\]\\] entries, found 0"):
        load(f)


def test_initial_state_outside_state_set(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, "initial = { px = 0.0, vx = 0.0, py = 0.0, vy = 0.0 }",
                "initial = { px = 0.0, vx = 0.0, py = 1.5, vy = 0.0 }")
    built = load(f)
    with pytest.raises(InitialStateError) as exc:
        built.simulate()
    msg = str(exc.value)
    assert "py=1.5" in msg and "outside the state set of stage 1" in msg
    assert isinstance(exc.value, ValueError)


def test_infeasible_first_ocp_names_constraints(tmp_path, examples_dir) -> None:
    # inside X, but heading up at full speed next to the wall: no force can stop it in time
    f = variant(tmp_path, examples_dir, "initial = { px = 0.0, vx = 0.0, py = 0.0, vy = 0.0 }",
                "initial = { px = 0.0, vx = 0.0, py = 0.9, vy = 3.0 }")
    built = load(f)
    with pytest.raises(InfeasibleError) as exc:
        built.simulate()
    msg = str(exc.value)
    assert "first OCP at t=0 s" in msg
    # names the conflict by stage, step and constraint name
    assert "stage 1 ('detailed'), step 1" in msg
    assert "py <= 1" in msg


def test_incomplete_initial_state(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, "initial = { px = 0.0, vx = 0.0, py = 0.0, vy = 0.0 }",
                "initial = { px = 0.0, vx = 0.0, py = 0.0 }")
    with pytest.raises(ConfigError, match=r"missing value\(s\) for \['vy'\]"):
        load(f)


def test_yaml_problem_file_loads_the_same(tmp_path, examples_dir) -> None:
    import tomllib
    import yaml

    data = tomllib.loads((examples_dir / "robot.toml").read_text())
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(data))
    a, b = load(f), load(examples_dir / "robot.toml")
    np.testing.assert_array_equal(a.x0, b.x0)
    assert a.problem.stages[1].steps == b.problem.stages[1].steps == 15
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load(bad)


def test_unknown_suffix_and_missing_file(tmp_path) -> None:
    f = tmp_path / "p.json"
    f.write_text("{}")
    with pytest.raises(ConfigError, match="unknown file type '.json'"):
        load(f)
    with pytest.raises(ConfigError, match="no such problem file"):
        load(tmp_path / "nope.toml")


def test_backend_rejects_unknown_option(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, 'plugin = "casadi"', 'plugin = "casadi"\noptions = { slover = "x" }')
    # options table belongs to [backend]: unknown option is reported by the back end
    built = load(f)
    with pytest.raises(ConfigError, match="unknown option\\(s\\) \\['slover'\\]"):
        built.controller()


def test_dimension_error_from_python_api() -> None:
    from mgmpc.model import LinearModel

    with pytest.raises(DimensionError) as exc:
        LinearModel("m", ["a", "b"], ["u"], 0.1, np.eye(2), np.ones((3, 1)))
    assert "expected (2, 1) but found (3, 1)" in str(exc.value)


def test_cli_exit_status_2_on_bad_input(tmp_path, examples_dir, mgmpc_cli) -> None:
    f = variant(tmp_path, examples_dir, "[simulation]", "[simulaton]")
    r = mgmpc_cli("run", f)
    assert r.returncode == 2
    assert "did you mean 'simulation'" in r.stderr
    assert "Traceback" not in r.stderr


def test_all_errors_share_one_root() -> None:
    import mgmpc.errors as errors_mod

    for name in errors_mod.__all__:
        assert issubclass(getattr(errors_mod, name), MgmpcError)


# ---------------------------------------------------------------- found in review

def test_obstacle_on_unknown_state_is_an_error(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "states = { py = [0.4, 1.0] }",
                        "states = { pyy = [0.4, 1.0] }")
    assert "obstacles[0].states" in str(err) and "'pyy'" in str(err)
    assert "did you mean 'py'" in str(err)


def test_obstacle_outside_the_state_set(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "states = { py = [0.4, 1.0] }",
                        "states = { py = [1.5, 2.0] }")
    assert "obstacles[0].states" in str(err) and "does not intersect the state set of stages[0]" in str(err)


@pytest.mark.parametrize(("window", "what"), [("t = [3.5, 3.0]", "t_start <= t_end"),
                                              ("t = [nan, 3.5]", "finite numbers of seconds")])
def test_bad_obstacle_window_times(tmp_path, examples_dir, window, what) -> None:
    _, err = load_error(tmp_path, examples_dir, "t = [3.0, 3.5]", window)
    assert "obstacles[0].t" in str(err) and what in str(err)


def test_nan_bound_and_nan_initial_state(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "px = [0.0, 30.0], vx", "px = [nan, 30.0], vx")
    assert "stages[0].constraints.states.px: bounds must be numbers" in str(err)
    _, err = load_error(tmp_path, examples_dir, "initial = { px = 0.0,", "initial = { px = nan,")
    assert "initial.px: expected a finite number, found nan" in str(err)


def test_ragged_weight_matrix(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "R = [0.1, 0.1]", "R = [[0.1, 0.0], [0.1]]")
    assert "stages[0].cost.R" in str(err) and "row lengths [2, 1]" in str(err)
    _, err = load_error(tmp_path, examples_dir, "Q = [1.0, 0.0, 10.0, 0.0]", "Q = [nan, 0.0, 10.0, 0.0]")
    assert "stages[0].cost.Q must contain finite numbers" in str(err)


def test_disturbance_half_widths_must_be_finite_and_nonnegative(tmp_path, examples_dir) -> None:
    _, err = load_error(tmp_path, examples_dir, "[simulation]\nsteps = 40",
                        "[simulation]\nsteps = 40\ndisturbance = { states = { px = -0.1 } }")
    assert "simulation.disturbance.states.px" in str(err) and "greater than or equal to 0" in str(err)


def test_missing_transitions_message_is_clean(tmp_path, examples_dir) -> None:
    text = (examples_dir / "robot.toml").read_text()
    f = tmp_path / "p.toml"
    f.write_text(text[: text.index("[[transitions]]")] + text[text.index("[[obstacles]]"):])
    with pytest.raises(ConfigError) as exc:
        load(f)
    msg = str(exc.value)
    assert "top level: 2 stages need 1 [[transitions]] entries" in msg
    assert "Value error" not in msg and "found a table" not in msg


def test_unknown_backend_option_names_file_and_key(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, 'plugin = "casadi"', 'plugin = "casadi"\noptions = { foo = 1 }')
    with pytest.raises(ConfigError) as exc:
        load(f).controller()
    assert str(f) in str(exc.value) and "backend.options" in str(exc.value) and "'foo'" in str(exc.value)


def test_different_sampling_times_refused_by_robot_projection_and_scheme(tmp_path, examples_dir) -> None:
    from mgmpc.errors import ModelError

    f = variant(tmp_path, examples_dir, 'model = { plugin = "robot-coarse", params = { dt = 0.5 } }',
                'model = { plugin = "robot-coarse", params = { dt = 0.25 } }')
    with pytest.raises((ModelError, MgmpcError)) as exc:
        load(f).problem.graph()
    assert "same dt" in str(exc.value) or "one sampling time" in str(exc.value)


def test_velocity_bound_is_computed_for_a_damped_velocity(tmp_path, examples_dir) -> None:
    """No integrator needed any more: with vx+ = 0.9 vx + Fx, |F| <= 3, the hand-over from every
    coarse v to every next v' needs |v' - 0.9 v| <= 3, worst at v' = b, v = -b: 1.9 b <= 3."""
    damped = ('model = { plugin = "linear", params = { name = "damped", states = ["px", "vx", "py", "vy"], '
              'inputs = ["Fx", "Fy"], dt = 0.5, A = [[1, 0.5, 0, 0], [0, 0.9, 0, 0], [0, 0, 1, 0.5], '
              '[0, 0, 0, 0.9]], B = [[0, 0], [1, 0], [0, 0], [0, 1]] } }')
    f = variant(tmp_path, examples_dir, 'model = { plugin = "robot-detailed", params = { m = 0.5, dt = 0.5 } }',
                damped)
    text = f.read_text().replace('projection = { plugin = "robot" }',
                                 'projection = { plugin = "select", params = { z = ["px", "py"], v = ["vx", "vy"] } }')
    f.write_text(text)
    seg = load(f).problem.graph().segments[1]
    np.testing.assert_allclose(seg.input_set.bounding_box().ub, [3 / 1.9] * 2, rtol=1e-7)


def test_run_steps_must_be_positive_and_partial_run_exits_1(tmp_path, examples_dir, mgmpc_cli) -> None:
    r = mgmpc_cli("run", examples_dir / "robot.toml", "--steps", "0")
    assert r.returncode == 2 and "--steps" in r.stderr
    # a disturbance the nominal controller cannot absorb: infeasible part-way, summary + exit 1
    f = variant(tmp_path, examples_dir, "[simulation]\nsteps = 40",
                "[simulation]\nsteps = 40\ndisturbance = { states = { py = 0.3, vy = 0.3 }, seed = 0 }")
    js = tmp_path / "partial.json"
    r = mgmpc_cli("run", f, "--json", js, env={"COLUMNS": "160"})
    assert r.returncode == 1, r.stderr
    assert "the run stopped at step" in r.stderr and "Traceback" not in r.stderr
    assert "MPC steps" in r.stdout
    import json

    data = json.loads(js.read_text())
    k = data["summary"]["failure"]["k"]
    assert 0 < k < 40 and len(data["steps"]) == k and len(data["time"]) == k + 1
