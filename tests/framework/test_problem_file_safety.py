"""Problem files are data: no file writes or code loading from options, outputs stay inside the
named directory, clear errors for bad bytes and sizes, nothing lost on Ctrl-C."""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import load
from mgmpc.config import MAX_NESTING, MAX_SIMULATION_STEPS, load_problem_file
from mgmpc.errors import ConfigError, DimensionError
from mgmpc.outputs import (
    check_output_dir,
    check_output_file,
    output_file,
    slug,
    strict_json,
    write_json,
    write_text_atomic,
)
from mgmpc.plotting import figure_paths
from mgmpc.simulation import Interrupted, simulate

EXE = str(Path(sys.executable).with_name("mgmpc"))
ENV = {"COLUMNS": "160", "PATH": "/usr/bin:/bin"}  # the SIGINT subprocesses
CLI_ENV = {"COLUMNS": "160"}  # the in-process CLI calls (mgmpc_cli in tests/conftest.py)
BACKEND = '[backend]\nplugin = "casadi"'


def with_options(tmp_path: Path, examples_dir: Path, options: str) -> Path:
    return variant(tmp_path, examples_dir, BACKEND, f"{BACKEND}\n{options}")


def refusal(f: Path) -> str:
    with pytest.raises(ConfigError) as exc:
        load(f).controller()
    return str(exc.value)


# ------------------------------------------------------------------ unsafe back-end options

UNSAFE = [
    ('options = { options = { "ipopt.output_file" = "{out}" } }', "ipopt.output_file", "file"),
    ('options = { options = { ipopt = { output_file = "{out}" } } }', "ipopt.output_file", "file"),
    ('options = { options = { "ipopt.option_file_name" = "{out}" } }', "ipopt.option_file_name",
     "options file"),
    ('options = { options = { jit = true, compiler = "shell", jit_options = { compiler = '
     '"touch {out}" } } }', "jit", "compil"),
    ('options = { options = { compiler = "shell" } }', "compiler", "shell command"),
    ('options = { options = { jit_options = { compiler = "touch {out}" } } }', "jit_options",
     "compil"),
    ('options = { options = { "ipopt.hsllib" = "{out}" } }', "ipopt.hsllib", "library"),
    ('options = { options = { dump = true, dump_dir = "{out}" } }', "dump", "files"),
    ('options = { solver = "../../{out}" }', "solver", "shared library"),
    ('options = { solver = "/usr/lib/libx.so" }', "solver", "shared library"),
]


@pytest.mark.parametrize(("options", "key", "why"), UNSAFE, ids=[u[1] + str(i) for i, u in
                                                                 enumerate(UNSAFE)])
def test_unsafe_option_is_refused_and_names_the_escape_hatch(tmp_path, examples_dir, options,
                                                             key, why) -> None:
    out = tmp_path / "written_by_the_file"
    f = with_options(tmp_path, examples_dir, options.replace("{out}", str(out)))
    msg = refusal(f)
    assert str(f) in msg and "backend.options" in msg and f"['{key}']" in msg
    assert why in msg
    assert "--allow-unsafe-options" in msg and "allow_unsafe=True" in msg
    assert not out.exists()  # nothing was written, compiled or run


def test_escape_hatch_lets_a_trusted_file_write_its_solver_log(tmp_path, examples_dir) -> None:
    out = tmp_path / "ipopt.log"
    f = with_options(tmp_path, examples_dir,
                     f'options = {{ options = {{ "ipopt.output_file" = "{out}" }} }}')
    built = load(f, allow_unsafe=True)
    simulate(built.controller(), built.x0, 1, record_predictions=False)
    assert out.exists()  # IPOPT opened its log where the trusted file said
    # the API switch per controller overrides load()'s default
    with pytest.raises(ConfigError, match="allow-unsafe-options"):
        built.controller(allow_unsafe=False)


def test_file_cannot_set_the_escape_hatch(tmp_path, examples_dir) -> None:
    f = with_options(tmp_path, examples_dir, "options = { allow_unsafe = true }")
    with pytest.raises(ConfigError, match="'allow_unsafe' cannot be set by a problem file"):
        load(f)


def test_unknown_option_names_the_closest_allowed(tmp_path, examples_dir) -> None:
    f = with_options(tmp_path, examples_dir, 'options = { options = { "ipopt.tl" = 1e-8 } }')
    msg = refusal(f)
    assert "['ipopt.tl'] is not an allowed option" in msg and "'ipopt.tol'" in msg
    assert "--allow-unsafe-options" in msg


@pytest.mark.parametrize(("option", "expected"), [
    ('"ipopt.max_iter" = "many"', "expected an integer >= 0, found 'many'"),
    ('"ipopt.max_iter" = 10.5', "expected an integer >= 0, found 10.5"),
    ('"ipopt.tol" = nan', "expected a finite number >= 0, found nan"),
    ('"ipopt.print_level" = 99', "expected an integer >= 0 and <= 12, found 99"),
    ('"ipopt.linear_solver" = "/tmp/libevil.so"', "expected one of 'mumps'"),
    ('"ipopt.warm_start_init_point" = true', "expected 'yes' or 'no', found True"),
])
def test_allowed_option_with_a_bad_value(tmp_path, examples_dir, option, expected) -> None:
    f = with_options(tmp_path, examples_dir, f"options = {{ options = {{ {option} }} }}")
    assert expected in refusal(f)


def test_allowed_options_pass_flat_and_grouped(tmp_path, examples_dir) -> None:
    f = with_options(tmp_path, examples_dir,
                     'options = { options = { "ipopt.tol" = 1e-8, ipopt = { max_iter = 200, '
                     'mu_strategy = "adaptive", print_level = 0 }, print_time = false } }')
    built = load(f)
    res = simulate(built.controller(), built.x0, 2, record_predictions=False)
    assert all(s["success"] for s in res.steps)


def test_qp_settings_are_checked_per_solver(examples_dir) -> None:
    built = load(examples_dir / "robot.toml")
    ctrl = built.controller("qp", solver="osqp", options={"eps_abs": 1e-6, "max_iter": 500})
    assert ctrl.backend.solver_name == "osqp"
    with pytest.raises(ConfigError, match="closest allowed: 'eps_abs'"):
        built.controller("qp", solver="osqp", options={"eps_abss": 1e-6})
    with pytest.raises(ConfigError, match="iter_limit"):  # a DAQP name offered to OSQP
        built.controller("qp", solver="daqp", options={"max_iter": 5})
    with pytest.raises(ConfigError, match="shared library"):
        built.controller("qp", solver="../osqp")


def test_every_allowed_option_is_documented(examples_dir) -> None:
    from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
    from mgmpc.plugins.backends.cvxpy_backend import CvxpyBackend
    from mgmpc.plugins.backends.qp import QPBackend

    doc = (examples_dir.parent / "docs" / "problem-files.md").read_text()
    missing = [k for cls in (CasadiBackend, QPBackend, CvxpyBackend) for opts in cls.allowed_options.values()
               for k in opts if f"`{k}`" not in doc]
    assert missing == []


def test_cli_refuses_unsafe_option_and_accepts_it_with_the_flag(tmp_path, examples_dir, mgmpc_cli) -> None:
    log = tmp_path / "ipopt.log"
    f = with_options(tmp_path, examples_dir,
                     f'options = {{ options = {{ "ipopt.output_file" = "{log}" }} }}')
    r = mgmpc_cli("run", f, "--steps", "1", env=CLI_ENV)
    assert r.returncode == 2 and "--allow-unsafe-options" in r.stderr and not log.exists()
    r = mgmpc_cli("run", f, "--steps", "1", "--allow-unsafe-options", env=CLI_ENV)
    assert r.returncode == 0, r.stderr
    assert log.exists()


def test_check_takes_the_flag_to_its_controllers(tmp_path, examples_dir, mgmpc_cli) -> None:
    from mgmpc.proofs._common import CheckContext

    f = with_options(tmp_path, examples_dir,
                     f'options = {{ options = {{ "ipopt.output_file" = "{tmp_path / "l"}" }} }}')
    with pytest.raises(ConfigError, match="allow-unsafe-options"):
        CheckContext.from_built(load(f)).controller()
    assert CheckContext.from_built(load(f, allow_unsafe=True)).controller() is not None
    r = mgmpc_cli("check", "--help", env=CLI_ENV)
    assert "--allow-unsafe-options" in r.stdout


# ------------------------------------------------------------------ output paths


@pytest.mark.parametrize(("name", "expected"), [
    ("../escaped", "escaped"), ("/etc/passwd", "etc_passwd"), ("..", "problem"), ("", "problem"),
    ("a/../../b", "a_b"), ("C:\\win\\x", "C_win_x"), ("robot v2", "robot_v2"),
    (".hidden", "hidden"), ("ünï💥", "uni"), ("CON", "_CON"), ("x" * 300, "x" * 80),
])
def test_slug_has_no_separators_dots_or_absolute_paths(name, expected) -> None:
    s = slug(name)
    assert s == expected
    assert "/" not in s and "\\" not in s and ".." not in s and not s.startswith(".")


@pytest.mark.parametrize("name", ["../escaped", "/tmp/absolute_name", "../../x/../y", "..", "a/b"])
def test_figure_paths_stay_inside_the_plot_directory(tmp_path, name) -> None:
    d = tmp_path / "plots"
    d.mkdir()
    for p in figure_paths(d, name):
        assert p.resolve().parent == d.resolve()


def test_output_file_refuses_names_with_a_directory(tmp_path) -> None:
    for bad in ("../x.json", "a/b.json", "..", "/abs.json"):
        with pytest.raises(ConfigError, match="slug"):
            output_file(tmp_path, bad)
    assert output_file(tmp_path, "ok.json") == tmp_path / "ok.json"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["../escaped", "/tmp/mgmpc_absolute_escape"])
def test_run_plot_keeps_figures_inside_the_directory(tmp_path, examples_dir, name, mgmpc_cli) -> None:
    f = variant(tmp_path, examples_dir, 'name = "robot"', f'name = "{name}"')
    plots = tmp_path / "plots"
    r = mgmpc_cli("run", f, "--steps", "4", "--plot", plots, env=CLI_ENV)
    assert r.returncode == 0, r.stderr
    stem = slug(name)
    assert sorted(p.name for p in plots.iterdir()) == [f"{stem}_closed_loop.png",
                                                       f"{stem}_predictions.png"]
    assert not list(tmp_path.glob("escaped*")) and not Path(f"{name}_predictions.png").exists()


def test_names_are_shown_literally_not_as_markup(tmp_path, examples_dir, mgmpc_cli) -> None:
    f = variant(tmp_path, examples_dir, 'name = "robot"', 'name = "[/oops] [bold]x"')
    out = tmp_path / "[bold]j"
    out.mkdir()
    r = mgmpc_cli("run", f, "--steps", "2", "--json", out / "r.json", env=CLI_ENV)
    assert r.returncode == 0, r.stderr
    assert "[/oops] [bold]x (casadi)" in r.stdout and "[bold]j/r.json" in r.stdout


def test_output_directory_checked_before_any_work(tmp_path, examples_dir, mgmpc_cli) -> None:
    missing = tmp_path / "no" / "such" / "run.json"
    r = mgmpc_cli("run", examples_dir / "robot.toml", "--json", missing, env=CLI_ENV)
    assert r.returncode == 2 and "does not exist" in r.stderr and "MPC steps" not in r.stdout
    assert "Traceback" not in r.stderr
    a_file = tmp_path / "file"
    a_file.write_text("x")
    r = mgmpc_cli("run", examples_dir / "robot.toml", "--plot", a_file, env=CLI_ENV)
    assert r.returncode == 2 and "expected a directory, found a file" in r.stderr


@pytest.mark.parametrize("command", ["check", "bench"])
def test_check_and_bench_json_locations_checked_before_any_work(tmp_path, examples_dir,
                                                               command, mgmpc_cli) -> None:
    f = str(examples_dir / "robot.toml")
    extra = ["--baseline", str(examples_dir / "robot_full.toml")] if command == "bench" else []
    r = mgmpc_cli(command, f, *extra, "--json", tmp_path / "no" / "x" / "o.json", env=CLI_ENV)
    assert r.returncode == 2 and "--json" in r.stderr and "does not exist" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "no").exists()


def test_check_output_dir_cases(tmp_path) -> None:
    with pytest.raises(ConfigError, match="neither does its parent"):
        check_output_dir(tmp_path / "a" / "b", "--plot")
    assert check_output_dir(tmp_path / "new", "--plot").is_dir()  # one level is created
    with pytest.raises(ConfigError, match="expected a file name, found a directory"):
        check_output_file(tmp_path, "--json")
    if sys.platform.startswith("linux"):  # a directory no one may create files in, even root
        with pytest.raises(ConfigError, match="cannot write into the directory"):
            check_output_dir("/proc", "--plot")
        with pytest.raises(ConfigError, match="cannot be created"):
            check_output_dir("/proc/mgmpc-out", "--plot")
    assert list(tmp_path.iterdir()) == [tmp_path / "new"]  # no probe file left


def test_strict_json_maps_non_finite_to_null(tmp_path) -> None:
    data = {"a": float("nan"), "b": [np.inf, -np.inf, 1.5], "c": np.float64(2.0),
            "d": np.arange(2), "e": (np.int64(3), None, True)}
    assert strict_json(data) == {"a": None, "b": [None, None, 1.5], "c": 2.0, "d": [0, 1],
                                 "e": [3, None, True]}
    p = write_json(tmp_path / "x.json", data)

    def refuse(c: str) -> None:
        raise AssertionError(f"bare {c} in JSON")

    assert json.loads(p.read_text(), parse_constant=refuse)["a"] is None
    with pytest.raises(TypeError, match="cannot serialise"):
        strict_json({"x": object()})


def test_atomic_write_keeps_the_old_file_when_interrupted(tmp_path, monkeypatch) -> None:
    p = tmp_path / "run.json"
    p.write_text("old")

    def interrupted(*a: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_text_atomic(p, "new")
    assert p.read_text() == "old" and list(tmp_path.iterdir()) == [p]


# ------------------------------------------------------------------ bad bytes


def test_latin1_file_names_the_encoding_and_byte_offset(tmp_path, examples_dir) -> None:
    text = (examples_dir / "robot.toml").read_text().replace('description = "Mobile',
                                                             'description = "Mobilé')
    f = tmp_path / "latin1.toml"
    f.write_bytes(text.encode("latin-1"))
    offset = text.encode("latin-1").index(b"\xe9")
    with pytest.raises(ConfigError) as exc:
        load(f)
    assert "not valid UTF-8" in str(exc.value) and f"byte 0xe9 at byte offset {offset}" in str(exc.value)


@pytest.mark.parametrize("suffix", [".toml", ".yaml"])
def test_stray_ff_in_a_comment_and_utf16(tmp_path, examples_dir, suffix) -> None:
    raw = b"# comment \xff\nname = 'x'\n" if suffix == ".toml" else b"# comment \xff\nname: x\n"
    f = tmp_path / f"ff{suffix}"
    f.write_bytes(raw)
    with pytest.raises(ConfigError, match="byte 0xff at byte offset 10 \\(line 1\\)"):
        load_problem_file(f)
    f.write_bytes((examples_dir / "robot.toml").read_text().encode("utf-16"))
    with pytest.raises(ConfigError, match="encoded as UTF-16.*expected UTF-8"):
        load_problem_file(f)


def test_utf8_bom_is_accepted(tmp_path, examples_dir) -> None:
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + (examples_dir / "robot.toml").read_bytes())
    assert load_problem_file(f).name == "robot"


@pytest.mark.parametrize(("suffix", "text"), [
    (".toml", "deep = " + "[" * 5000 + "1" + "]" * 5000),
    (".toml", "deep = " + "{a = " * 3000 + "1" + "}" * 3000),
    (".toml", "deep = " + "[" * 40 + "1" + "]" * 40),
    (".toml", "deep." + ".".join(["a"] * 400) + " = 1"),
    (".yaml", "deep: " + "[" * 5000 + "1" + "]" * 5000),
    (".yaml", "deep: " + "{a: " * 3000 + "1" + "}" * 3000),
    (".yaml", "deep: &x [*x]"),
    # block style, 2000 levels: past libyaml's own depth limit (its error is mapped to ours)
    (".yaml", "".join("  " * i + "a:\n" for i in range(2000)) + "  " * 2000 + "1"),
])
def test_deep_nesting_names_the_limit(tmp_path, suffix, text) -> None:
    f = tmp_path / f"deep{suffix}"
    f.write_text(text + "\n")
    with pytest.raises(ConfigError) as exc:
        load_problem_file(f)
    assert f"nested deeper than the limit of {MAX_NESTING} levels" in str(exc.value)


def test_shared_yaml_aliases_count_at_each_use(tmp_path) -> None:
    """Nine levels of nine aliases: 9**9 values if expanded; refused, counted without expanding."""
    lines = ["a0: &a0 [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    f = tmp_path / "laughs.yaml"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match="more than 1000000 values \\(MAX_VALUES"):
        load_problem_file(f)
    f.write_text("\n".join(lines[:4]) + "\n")  # 9**4 values: within the limit, unknown keys
    with pytest.raises(ConfigError, match="unknown key 'a0'") as exc:
        load_problem_file(f)
    assert len(str(exc.value)) < 2000


# ------------------------------------------------------------------ numbers and sizes


def test_negative_seed_is_refused(tmp_path, examples_dir) -> None:
    f = variant(tmp_path, examples_dir, "[simulation]\nsteps = 40",
                "[simulation]\nsteps = 40\ndisturbance = { states = { py = 0.01 }, seed = -1 }")
    with pytest.raises(ConfigError, match="simulation.disturbance.seed: Input should be greater "
                                          "than or equal to 0"):
        load(f)


@pytest.mark.parametrize(("half", "what"), [("1e308", "exceeds the extent 2 of the state set "
                                                      "along 'py'"),
                                            ("inf", "finite number"),
                                            ("nan", "finite number")])
def test_disturbance_must_be_finite_and_within_the_state_set(tmp_path, examples_dir, half,
                                                              what) -> None:
    f = variant(tmp_path, examples_dir, "[simulation]\nsteps = 40",
                f"[simulation]\nsteps = 40\ndisturbance = {{ states = {{ py = {half} }} }}")
    with pytest.raises(ConfigError) as exc:
        load(f)
    assert "simulation.disturbance.states.py" in str(exc.value) and what in str(exc.value)


@pytest.mark.parametrize(("old", "new", "what"), [
    ("[simulation]\nsteps = 40", "[simulation]\nsteps = 1e9",
     "simulation.steps: 1000000000 closed-loop steps exceed the limit of 100000"),
    ("steps = 15 ", "steps = 1e9 ", "stages[1].steps: 1000000000 prediction steps in one stage "
                                    "exceed the limit of 10000"),
    ("steps = 15 ", "steps = 9999 ", "10004 prediction steps in the chain"),
])
def test_huge_sizes_are_refused_before_building(tmp_path, examples_dir, monkeypatch, old, new,
                                                what) -> None:
    import mgmpc.build

    def no_build(*a: object, **k: object) -> None:
        raise AssertionError("the problem was built")

    f = variant(tmp_path, examples_dir, old, new)
    monkeypatch.setattr(mgmpc.build, "build_problem", no_build)
    with pytest.raises(ConfigError) as exc:
        mgmpc.build.load(f)
    assert what in str(exc.value) and "docs/problem-files.md" in str(exc.value)


def test_stage_count_limit(tmp_path, examples_dir) -> None:
    text = (examples_dir / "robot_full.toml").read_text()
    i, j = text.index("[[stages]]"), text.index("[terminal]")
    stage = text[i:j]
    f = tmp_path / "many.toml"
    f.write_text(text[:i] + stage * 17 + text[j:])
    with pytest.raises(ConfigError, match="17 stages exceed the limit of 16"):
        load_problem_file(f)


def test_tree_size_is_refused_before_the_tree_is_built(tmp_path, examples_dir, monkeypatch) -> None:
    from mgmpc.plugins.schemes.scenario_tree import ScenarioTreeScheme

    text = (examples_dir / "robot_scenario.toml").read_text()
    f = tmp_path / "tree.toml"

    def no_expand(*a: object, **k: object) -> None:
        raise AssertionError("the tree was built")

    monkeypatch.setattr(ScenarioTreeScheme, "expand", no_expand)
    for horizon, what in ((20, "would have 3486784401 scenarios"),
                          (8, "would have 242757 nodes")):
        f.write_text(text.replace("steps = 5\n", "steps = 20\n", 1)
                     .replace("robust_horizon = 2", f"robust_horizon = {horizon}"))
        with pytest.raises(ConfigError) as exc:
            load(f)
        assert what in str(exc.value) and "docs/problem-files.md" in str(exc.value)


def test_cli_huge_steps_exit_2(examples_dir, mgmpc_cli) -> None:
    r = mgmpc_cli("run", examples_dir / "robot.toml", "--steps", "1000000000", env=CLI_ENV)
    assert r.returncode == 2 and f"limit of {MAX_SIMULATION_STEPS}" in r.stderr


# ------------------------------------------------------------------ measured state and time


@pytest.mark.parametrize(("old", "new", "what"), [
    ("[simulation]\nsteps = 40", "[simulation]\nsteps = 40\nt0 = nan", "simulation.t0"),
    ("[simulation]\nsteps = 40", "[simulation]\nsteps = 40\nt0 = inf", "simulation.t0"),
    ("target = { states = { px = 30.0, vx = 0.0, vy = 0.0 }, tol = 0.05 }",
     "target = { states = {}, tol = 0.05 }", "simulation.target.states"),
    ("target = { states = { px = 30.0, vx = 0.0, vy = 0.0 }, tol = 0.05 }",
     "target = { states = { px = nan }, tol = 0.05 }", "simulation.target.states.px"),
    ("target = { states = { px = 30.0, vx = 0.0, vy = 0.0 }, tol = 0.05 }",
     "target = { states = { px = 30.0 }, tol = inf }", "simulation.target.tol"),
])
def test_bad_time_and_target_in_the_file(tmp_path, examples_dir, old, new, what) -> None:
    f = variant(tmp_path, examples_dir, old, new)
    with pytest.raises(ConfigError, match=what.replace(".", "\\.")):
        load(f)


@pytest.fixture(scope="module")
def robot(examples_dir):  # noqa: ANN201
    built = load(examples_dir / "robot.toml")
    return built, built.controller()


@pytest.mark.parametrize(("x0", "kind", "what"), [
    ([0.0, 0.0, 0.0], DimensionError, "shape (4,)"),
    ([[0.0] * 4], DimensionError, "found shape (1, 4)"),
    ([0.0, np.nan, 0.0, 0.0], ConfigError, "not finite: ['vx']"),
    ([0.0, 0.0, np.inf, 0.0], ConfigError, "not finite: ['py']"),
    (["a", 0.0, 0.0, 0.0], DimensionError, "vector of 4 numbers"),
])
def test_simulate_checks_x0(robot, x0, kind, what) -> None:
    built, ctrl = robot
    with pytest.raises(kind) as exc:
        simulate(ctrl, x0, 2)
    assert what in str(exc.value)


@pytest.mark.parametrize("t0", [float("nan"), float("inf"), "0", True])
def test_simulate_checks_t0(robot, t0) -> None:
    built, ctrl = robot
    with pytest.raises(ConfigError, match="t0 must be a finite number"):
        simulate(ctrl, built.x0, 2, t0=t0)


def test_simulate_steps_limit_and_modes(robot) -> None:
    built, ctrl = robot
    with pytest.raises(ConfigError, match="exceed the limit"):
        simulate(ctrl, built.x0, MAX_SIMULATION_STEPS + 1)
    with pytest.raises(ConfigError, match="on_interrupt must be 'raise' or 'stop'"):
        simulate(ctrl, built.x0, 2, on_interrupt="ignore")


# ------------------------------------------------------------------ interrupts


def _interrupt_at(n: int):  # noqa: ANN202
    def on_step(k: int, r: object) -> None:
        if k == n:
            raise KeyboardInterrupt

    return on_step


def test_ctrl_c_keeps_the_partial_run(robot) -> None:
    built, ctrl = robot
    res = simulate(ctrl, built.x0, 10, on_step=_interrupt_at(3), on_interrupt="stop")
    assert res.interrupted and len(res.steps) == 4 and res.states.shape == (4, 5)
    assert len(res.predictions) == 4 and res.inputs.shape == (2, 4)
    assert res.to_json()["interrupted"] is True and res.summary()["steps"] == 4
    with pytest.raises(Interrupted) as exc:
        simulate(ctrl, built.x0, 10, on_step=_interrupt_at(1))
    assert isinstance(exc.value, KeyboardInterrupt) and len(exc.value.result.steps) == 2


def test_ctrl_c_inside_a_solve_keeps_the_steps_before(robot, monkeypatch) -> None:
    built, ctrl = robot
    calls = {"n": 0}
    real = ctrl.step

    def step(x: np.ndarray, t: float):  # noqa: ANN202
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(x, t)

    monkeypatch.setattr(ctrl, "step", step)
    res = simulate(ctrl, built.x0, 10, on_interrupt="stop")
    assert res.interrupted and len(res.steps) == 2 and res.states.shape[1] == 3


#: The progress bars drawn as on a terminal (rich), so that the subprocess shows when its work
#: has started: the SIGINT tests wait for that instead of for a time.
TTY_ENV = {**ENV, "TTY_COMPATIBLE": "1", "TTY_INTERACTIVE": "1"}


def _wait_for_output(p: subprocess.Popen, ready: Callable[[bytes], bool],
                     timeout: float = 300.0) -> bytes:
    """What ``p`` wrote to stdout until ``ready`` of it holds, ``p`` closed it, or ``timeout``
    seconds passed (waiting on the pipe, no polling)."""
    assert p.stdout is not None
    fd = p.stdout.fileno()
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    deadline = time.monotonic() + timeout
    seen = b""
    while not ready(seen):
        left = deadline - time.monotonic()
        if left <= 0 or not poller.poll(left * 1000):
            break
        chunk = os.read(fd, 65536)
        if not chunk:  # the process closed its stdout (ended)
            break
        seen += chunk
    return seen


def _sigint_json(args: list[str], out: Path,
                 ready: Callable[[bytes], bool]) -> tuple[int, dict | None, str, bytes]:
    """Run ``args``, SIGINT once its stdout shows ``ready``; the exit status, the JSON written
    (or None), stderr, and the stdout seen before the signal."""
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=TTY_ENV)
    try:
        seen = _wait_for_output(p, ready)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()

    def refuse(c: str) -> None:
        raise AssertionError(f"bare {c} in the JSON")

    data = json.loads(out.read_text(), parse_constant=refuse) if out.exists() else None
    return p.returncode, data, err.decode(), seen


def _steps_done(seen: bytes) -> int:
    """The largest step count the run's progress bar has drawn (``12/100000``), 0 before any."""
    return max((int(n) for n in re.findall(rb"(\d+)/%d" % MAX_SIMULATION_STEPS, seen)), default=0)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "check"])
def test_sigint_leaves_valid_json_marked_interrupted(tmp_path, examples_dir, command) -> None:
    out = tmp_path / "out.json"
    args = ([EXE, "run", str(examples_dir / "robot.toml"), "--steps", str(MAX_SIMULATION_STEPS)]
            if command == "run" else
            [EXE, "check", str(examples_dir / "robot.toml"), "--examples", "100000"])
    # the signal once the work has started: the run's bar has counted a step; the check's bars
    # are on (rich hides the cursor), which is after the check defers Ctrl-C to its next example
    ready = ((lambda seen: _steps_done(seen) >= 1) if command == "run" else
             (lambda seen: b"\x1b[?25l" in seen))
    code, data, err, seen = _sigint_json([*args, "--json", str(out)], out, ready)
    assert ready(seen), (seen[-500:], err)  # the signal came after the work had started
    assert code == 130, err
    assert "Traceback" not in err
    assert data is not None and data["interrupted"] is True
    if command == "run":
        n = len(data["steps"])
        assert 0 < n < MAX_SIMULATION_STEPS and len(data["time"]) == n + 1
        assert len(data["states"]["px"]) == n + 1 and data["summary"]["interrupted"] is True
    else:
        assert isinstance(data["verdicts"], list)
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]  # no temporary file left

