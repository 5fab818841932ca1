"""Bad input gets a clear error from the project's own exception tree (one test per input kind)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mgmpc.build import load
from mgmpc.errors import (
    ConfigError,
    DimensionError,
    InfeasibleError,
    InitialStateError,
    MgmpcError,
    UnknownPluginError,
)


def variant(tmp_path: Path, examples_dir: Path, old: str, new: str, name: str = "robot.toml",
            suffix: str = ".toml") -> Path:
    text = (examples_dir / name).read_text()
    assert old in text, f"fixture text {old!r} not found in {name}"
    out = tmp_path / f"variant{suffix}"
    out.write_text(text.replace(old, new, 1))
    return out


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


def test_cli_exit_status_2_on_bad_input(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, "[simulation]", "[simulaton]")
    exe = Path(sys.executable).with_name("mgmpc")
    r = subprocess.run([str(exe), "run", str(f)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "did you mean 'simulation'" in r.stderr
    assert "Traceback" not in r.stderr


def test_all_errors_share_one_root() -> None:
    import mgmpc.errors as errors_mod

    for name in errors_mod.__all__:
        assert issubclass(getattr(errors_mod, name), MgmpcError)
