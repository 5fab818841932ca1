"""Time windows are ``[[windows]]`` in a problem file; ``[[obstacles]]`` is an alias."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import load
from mgmpc.errors import ConfigError
from mgmpc.sets import Box, TimeVaryingSet, TimeWindow


def test_windows_and_the_obstacles_alias_give_the_same_problem(tmp_path: Path,
                                                                examples_dir: Path) -> None:
    a = load(examples_dir / "robot.toml")
    path = variant(tmp_path, examples_dir, "[[obstacles]]", "[[windows]]")
    text = path.read_text().replace("[[obstacles]]", "[[windows]]")
    path.write_text(text)
    b = load(path)
    Sa, Sb = a.problem.stages[0].state_set, b.problem.stages[0].state_set
    assert len(Sa.windows) == len(Sb.windows) == 2
    for wa, wb in zip(Sa.windows, Sb.windows, strict=True):
        assert (wa.t_start, wa.t_end) == (wb.t_start, wb.t_end)
        np.testing.assert_array_equal(wa.set.h, wb.set.h)


def test_both_keys_in_one_file_are_refused(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, "[[obstacles]]", "[[windows]]")  # one of each now
    with pytest.raises(ConfigError, match=r"both \[\[windows\]\] and \[\[obstacles\]\]"):
        load(path)


@pytest.mark.parametrize("key", ["windows", "obstacles"])
def test_a_bad_window_is_named_by_the_key_the_file_used(tmp_path: Path, examples_dir: Path,
                                                        key: str) -> None:
    path = variant(tmp_path, examples_dir, "t = [3.0, 3.5]", "t = [3.5, 3.0]")
    path.write_text(path.read_text().replace("[[obstacles]]", f"[[{key}]]"))
    with pytest.raises(ConfigError, match=rf"{key}\[0\]\.t: window must be \[t_start, t_end\]"):
        load(path)
    bad = variant(tmp_path, examples_dir, "states = { py = [0.4, 1.0] }",
                  "states = { pz = [0.4, 1.0] }")
    bad.write_text(bad.read_text().replace("[[obstacles]]", f"[[{key}]]"))
    with pytest.raises(ConfigError, match=rf"{key}\[0\]\.states: \['pz'\] is not a state"):
        load(bad)


def test_a_two_sided_window_is_tightened_on_both_sides() -> None:
    """A comfort band 20 <= T <= 23 inside 15 <= T <= 30: both rows cut the base."""
    base = Box([15.0], [30.0])
    band = TimeVaryingSet(base, [TimeWindow(8.0, 18.0, Box([20.0], [23.0]))])
    tight = band.tighten_windows(0.5)
    inside = tight.at(10.0)
    assert inside.support(np.array([1.0])) == pytest.approx(22.5)
    assert -inside.support(np.array([-1.0])) == pytest.approx(20.5)
    assert tight.at(2.0).support(np.array([1.0])) == pytest.approx(30.0)  # the base is untouched
