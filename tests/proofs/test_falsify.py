"""Falsification that climbs toward failures (mgmpc.proofs.falsify): target() on the violation
margin, a local search from the best points, and the N / seed / smallest margin of a sampled
verdict."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
from proofs_helpers import ROOT

from mgmpc.cost import QuadraticCost
from mgmpc.model import LinearModel
from mgmpc.problem import Problem, Stage, Transition
from mgmpc.projection import Projection
from mgmpc.proofs import check_problem, falsify
from mgmpc.proofs._common import CheckContext
from mgmpc.registry import registry
from mgmpc.sets import Box, Polytope

DRAG = ROOT / "examples" / "robot_drag.toml"

# A nonlinear projection v = u + b(x), b a narrow bump (height 1.52, half-width 0.05) at x = C.
# With U = [-3, 3] the coarse pair (z, v) has a preimage iff v - b(z) >= -3: it fails only for
# v < -1.48 and |z - C| < 0.006, a region of about 1e-4 of Z x V = [-1, 1] x [-1.5, 1.5].
HEIGHT, WIDTH, C = 1.52, 0.05, 0.6180339887
BUDGET = 40  # the examples of the targeted search; the local search adds half of it


def _bump(x: float, height: float = HEIGHT) -> float:
    return height / (1.0 + ((x - C) / WIDTH) ** 2)


def _in_region(z: float, v: float) -> bool:
    return v - _bump(z) < -3.0


def _narrow(height: float = HEIGHT) -> CheckContext:
    fine = LinearModel("fine", ["x"], ["u"], 0.5, [[1.0]], [[0.5]],
                       state_set=Box([-10.0], [10.0]), input_set=Box([-3.0], [3.0]))
    coarse = LinearModel("coarse", ["z"], ["v"], 0.5, [[1.0]], [[0.5]],
                         state_set=Box([-1.0], [1.0]), input_set=Box([-1.5], [1.5]))
    P = Projection("bump", fine, coarse, lambda x, u: (x[0], u[0] + _bump(x[0], height)))
    cost = QuadraticCost.build(1, 1, [1.0], [1.0])
    problem = Problem([Stage(fine, 2, cost), Stage(coarse, 3, cost)], [Transition(P)],
                      name="narrow-bump")
    return CheckContext(problem=problem, backend=registry.get("backend", "casadi"),
                        x0=np.zeros(1))


def _surjective(examples: int, seed: int, height: float = HEIGHT):  # noqa: ANN202
    (v,) = check_problem(_narrow(height), only=["projection-surjective"], examples=examples,
                         seed=seed)
    return v


@functools.cache
def _surjective_default(examples: int, seed: int):  # noqa: ANN202
    """:func:`_surjective` with the default search settings, computed once per module for the
    tests that only read the verdict (the seed-reproduction test computes its own second one)."""
    assert falsify.SearchSettings() == falsify.SETTINGS  # not under a test's monkeypatch
    return _surjective(examples, seed)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_blind_sampling_misses_the_narrow_region_with_the_same_budget(monkeypatch, seed) -> None:
    monkeypatch.setattr(falsify, "SETTINGS", falsify.blind())
    v = _surjective(int(BUDGET * 1.5), seed)  # every evaluation the targeted search may use
    assert v.status == "holds", v.message
    assert v.search["local"] == 0 and not v.search["targeted"]
    assert v.search["min_margin"] > 1.0  # it never came close
    assert "drawn blindly" in v.message


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_target_and_local_search_find_the_narrow_region(seed) -> None:
    v = _surjective_default(BUDGET, seed)
    assert v.status == "violated", v.message
    assert v.kind == "sampled" and f"seed {seed}" in v.method
    ce = v.counterexample
    assert _in_region(ce["z"][0], ce["v"][0]), ce
    assert ce["residual"] > 1e-7
    s = v.search
    assert s["violated"] and s["examples"] <= BUDGET * 1.5
    assert s["min_margin"] == pytest.approx(-ce["residual"])
    assert s["where"]["z"] == ce["z"] and s["where"]["v"] == ce["v"]


def test_the_local_search_is_what_reaches_the_region(monkeypatch) -> None:
    """Without the local search (target() only) the same budget stops short of the region."""
    monkeypatch.setattr(falsify, "SETTINGS", falsify.SearchSettings(local_share=0.0))
    v = _surjective(int(BUDGET * 1.5), 2)
    assert v.status == "holds"
    assert v.search["local"] == 0 and v.search["min_margin"] > 0.0


def test_report_is_consistent_and_the_seed_reproduces_it() -> None:
    a, b = _surjective_default(BUDGET, 1), _surjective(BUDGET, 1)  # b: computed anew
    assert a.search == b.search and a.counterexample == b.counterexample
    s = a.search
    assert s["examples"] == s["vertices"] + s["drawn"] + s["local"]
    assert s["vertices"] == 4 and s["seed"] == 1 and s["obligation"] == "projection-surjective"
    assert f"sampled: {s['examples']} examples, seed 1" in a.method
    other = _surjective_default(BUDGET, 2)
    assert other.search["seed"] == 2 and other.search != s  # the seed matters


def test_a_pass_reports_n_seed_and_the_smallest_margin_where() -> None:
    """Below the bump's reach (height 1.2 < 1.5) every pair has a preimage: margin >= 0.3."""
    v = _surjective(BUDGET, 1, height=1.2)
    assert v.status == "holds", v.message
    s = v.search
    assert s["min_margin"] == pytest.approx(0.3, abs=2e-3)  # 3 - |(-1.5) - 1.2| at z = C
    z, vv = s["where"]["z"][0], s["where"]["v"][0]
    assert vv == pytest.approx(-1.5) and z == pytest.approx(C, abs=0.01)
    assert s["where"]["source"] == "local search"
    assert f"smallest margin {s['min_margin']:.6g}" in v.message
    assert f"{s['examples']} examples" in v.message and "seed 1" in v.message


# ---------------------------------------------------------------------------- the parametrisation
def test_the_unit_cube_maps_into_the_sets() -> None:
    tri = Polytope(np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]]), np.array([0.0, 0.0, 1.0]))
    box = falsify._Box([tri, Box([-2.0], [2.0])])
    rng = np.random.default_rng(0)
    for _ in range(200):
        p, q = box.from_unit(rng.uniform(0.0, 1.0, 3))
        assert tri.contains(p, 1e-9) and -2.0 - 1e-12 <= q[0] <= 2.0 + 1e-12
    inside = (np.array([0.2, 0.3]), np.array([0.5]))
    back = box.from_unit(box.to_unit(inside))
    assert np.allclose(back[0], inside[0]) and np.allclose(back[1], inside[1])


# ---------------------------------------------------------------------------- the shipped example
@pytest.mark.slow
def test_robot_drag_keeps_passing_and_carries_n_seed_and_margin(tmp_path: Path, mgmpc_cli) -> None:
    out = tmp_path / "drag.json"
    p = mgmpc_cli("check", DRAG, "--examples", "12", "--seed", "3", "--json", out, cwd=ROOT)
    assert p.returncode == 0, p.stdout + p.stderr
    vs = {v["obligation"]: v for v in json.loads(out.read_text())["verdicts"]}
    for name in ("model-consistency", "recursive-feasibility"):
        v = vs[name]
        assert v["kind"] == "sampled" and v["status"] == "holds"
        s = v["search"]
        assert s["seed"] == 3 and s["examples"] >= 1 and s["min_margin"] is not None
        assert f"sampled: {s['examples']} examples, seed 3" in v["method"]
        assert s["where"] is not None
    assert vs["model-consistency"]["search"]["min_margin"] >= -1e-7
    assert "smallest margin" in vs["model-consistency"]["message"]
    assert "smallest margin" in vs["recursive-feasibility"]["method"]
    assert vs["projection-surjective"]["search"] == {}  # exact: no search



def test_unused_samples_spend_the_budget_unless_redrawn() -> None:
    """``redraw_unused``: samples the obligation does not use (here the left half of the box) are
    drawn again instead of spending the budget: twice as many used draws (14 and 28 measured)."""
    ctx = _narrow()
    sets = [Box([-1.0], [1.0])]

    def evaluate(t, parts):  # noqa: ANN001, ANN202 - uses only the right half of the box
        x = float(parts[0][0])
        return None if x < 0.0 else (1.0 + x, False, {"x": [x]})

    reps = [falsify.search(ctx, "half-used", falsify.draws([None], lambda t: sets),
                           lambda t: sets, evaluate, redraw_unused=r) for r in (False, True)]
    for rep in reps:
        assert rep.found is None and rep.best is not None and rep.best.parts[0][0] >= 0.0
    plain, redrawn = reps
    assert plain.drawn <= 0.5 * ctx.examples
    assert redrawn.drawn >= 1.5 * plain.drawn
