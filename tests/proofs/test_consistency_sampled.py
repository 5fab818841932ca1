"""Sampled model-consistency (Assumption 2.5) for a nonlinear detailed model."""

from __future__ import annotations

import pytest

from mgmpc.proofs import check_file


def _drag(tmp_path, examples_dir, bound: float):
    text = (examples_dir / "robot_drag.toml").read_text()
    old = "velocity_bound = { vx = 1.4, vy = 1.4 }"
    assert old in text
    f = tmp_path / f"drag_{bound}.toml"
    f.write_text(text.replace(old, f"velocity_bound = {{ vx = {bound}, vy = {bound} }}"))
    return f


def test_nonlinear_model_is_sampled_and_holds(examples_dir) -> None:
    (v,) = check_file(examples_dir / "robot_drag.toml", only=["model-consistency"], examples=20)
    assert v.status == "holds"
    assert v.method.startswith("sampled:") and "seed 0" in v.method
    assert "no counterexample in" in v.message


@pytest.mark.parametrize("bound", [3.0, 1.6])
def test_too_loose_bound_for_the_drag_model_is_caught(tmp_path, examples_dir, bound) -> None:
    """With drag the reachable velocity change is below dt F_max / m = 3 m/s: 2 * 1.6 > 2.9."""
    (v,) = check_file(_drag(tmp_path, examples_dir, bound), only=["model-consistency"], examples=20)
    assert v.status == "violated"
    ce = v.counterexample
    assert ce["residual"] > 1e-3
    # the counterexample is a jump between opposite extreme velocities
    jumps = [abs(a - b) for a, b in zip(ce["v"], ce["v_next"], strict=True)]
    assert max(jumps) > 2.9
