"""``Transcription.variable_bounds`` / ``box_bounds``: the OCP as a solver with variable bounds sees
it says exactly what the rows say (every row kept in the transcription)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mgmpc.build import load
from mgmpc.transcription import RowGroups, Transcription

FILES = ["robot.toml", "robot_full.toml", "robot_drag.toml", "robot_tube_first.toml",
         "robot_three_stage.toml"]


_TRANSCRIPTIONS: dict[str, Transcription] = {}


def _transcription(examples_dir: Path, name: str) -> Transcription:
    """The example's transcription, built once per module: the tests here only read it."""
    if name not in _TRANSCRIPTIONS:
        _TRANSCRIPTIONS[name] = Transcription(load(examples_dir / name).problem.graph())
    return _TRANSCRIPTIONS[name]


def _members(G: RowGroups) -> list[tuple[int, np.ndarray]]:
    ends = np.r_[G.starts[1:], G.rows.size]
    return [(int(G.targets[j]), G.rows[G.starts[j]:ends[j]]) for j in range(G.starts.size)]


@pytest.mark.parametrize("name", FILES)
def test_every_row_is_a_bound_or_a_solver_row_once(examples_dir: Path, name: str) -> None:
    tr = _transcription(examples_dir, name)
    vb = tr.variable_bounds()
    assert np.array_equal(np.sort(np.r_[vb.bounds.rows, vb.rest.rows]), np.arange(tr.ng))
    assert np.all(vb.bounds.scale != 0)
    assert set(vb.rest_rows.tolist()) <= set(vb.rest.rows.tolist())


def test_robot_sizes(examples_dir: Path) -> None:
    # multi-granularity: 354 rows, of which initial 4 + dynamics 20 + link 4 + exact shift 4
    # + the detailed successor's box as 4 two-sided rows + coarse dynamics 30 = 66 remain rows;
    # full: 412 rows, initial 4 + dynamics 80 remain (every state, input, terminal and obstacle
    # row bounds one variable)
    mg, full = (_transcription(examples_dir, f) for f in ("robot.toml", "robot_full.toml"))
    assert (mg.ng, mg.variable_bounds().rest_rows.size) == (354, 66)
    assert (full.ng, full.variable_bounds().rest_rows.size) == (412, 84)
    assert full.variable_bounds().bounds.rows.size == 328


def test_nonlinear_rows_are_never_bounds(examples_dir: Path) -> None:
    tr = _transcription(examples_dir, "robot_drag.toml")
    vb = tr.variable_bounds()
    J = ca.jacobian(tr.g, tr.w)
    nonlinear = [r for r in range(tr.ng) if ca.depends_on(J[r, :], tr.w)]
    assert nonlinear and not set(nonlinear) & set(vb.bounds.rows.tolist())
    # and a nonlinear row is handed over as it is (never merged)
    assert set(nonlinear) <= set(vb.rest_rows.tolist())


@pytest.mark.parametrize("name", FILES)
@pytest.mark.parametrize("t", [0.0, 3.0, 3.5, 5.0, 7.2])
def test_a_row_is_violated_iff_its_bound_or_solver_row_is(examples_dir: Path, name: str,
                                                            t: float) -> None:
    tr = _transcription(examples_dir, name)
    vb = tr.variable_bounds()
    g = tr.g[vb.rest_rows.tolist()] / ca.DM(vb.rest_scale)
    G = ca.Function("solver_rows", [tr.w, tr.p], [g])
    lbg, ubg = tr.bounds(t)
    lbw, ubw, lbr, ubr = tr.box_bounds(lbg, ubg)
    rng = np.random.default_rng(7)
    unbounded = np.setdiff1d(np.arange(tr.nw), vb.bounds.targets)
    assert np.all(np.isinf(lbw[unbounded])) and np.all(np.isinf(ubw[unbounded]))
    for _ in range(30):
        w = rng.uniform(-4.0, 32.0, tr.nw) * rng.uniform(0.0, 1.0)
        x0 = rng.uniform(-1.0, 1.0, tr.nx0)
        viol = tr.violation(w, x0, t) > 1e-9
        gs = np.asarray(G(w, x0), float).reshape(-1)
        out_w = (w < lbw - 1e-9) | (w > ubw + 1e-9)
        out_r = (gs < lbr - 1e-9) | (gs > ubr + 1e-9)
        for k, rows in _members(vb.bounds):
            assert out_w[k] == viol[rows].any()
        for k, rows in _members(vb.rest):
            assert out_r[k] == viol[rows].any()


def test_window_bounds_follow_the_time(examples_dir: Path) -> None:
    # the first obstacle (t in [3, 3.5]) keeps py >= 0.4 at the nodes inside it only, the second
    # (t in [7, 7.5]) py <= -0.3
    tr = _transcription(examples_dir, "robot_full.toml")
    py = tr.layouts[0].X[2]
    for t in (0.0, 2.5, 3.0):
        lbw, ubw, _, _ = tr.box_bounds(*tr.bounds(t))
        times = t + 0.5 * np.arange(py.size)
        inside = (times >= 3.0 - 1e-9) & (times <= 3.5 + 1e-9)
        inside[0] = False  # node 0 is the measurement, an equality row
        assert np.all(lbw[py[inside]] == 0.4)
        assert np.all(lbw[py[1:][~inside[1:]]] != 0.4)
        second = (times >= 7.0 - 1e-9) & (times <= 7.5 + 1e-9)
        assert np.array_equal(ubw[py[1:]], np.where(second[1:], -0.3, 1.0))


@pytest.mark.parametrize("name", ["robot.toml", "robot_full.toml", "robot_three_stage.toml"])
def test_the_pattern_determines_the_bounds(examples_dir: Path, name: str) -> None:
    # back ends cache their bounds per pattern: equal patterns must mean equal bounds
    tr = _transcription(examples_dir, name)
    seen: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    for t in np.r_[np.linspace(-12.0, 12.0, 481), [3.0 - 1e-9, 3.5 + 1e-9, 7.0 - 2e-9]]:
        lbg, ubg = tr.bounds(float(t))
        first = seen.setdefault(tr.pattern(float(t)), (lbg, ubg))
        assert np.array_equal(first[0], lbg) and np.array_equal(first[1], ubg)
    assert len(seen) > 3
