"""Every example's shifted candidates are the recorded ones, bit for bit.

:mod:`mgmpc.shift` is split along the proof's steps without any change of behaviour: replaying the
recorded inputs of :func:`mgmpc.shift.shifted_candidate` (every example's closed loop, a few steps,
every back end that takes it; ``tests/fixtures/shift_fingerprints.json``, recorded before the
split) must give the same candidate ``w``, ``x_next`` and failure texts, with the measured next
state and without it. Regenerate with ``python tests/framework/shift_fingerprint.py
tests/fixtures/shift_fingerprints.json`` only for an intended change of the candidates.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shift_fingerprint import EXAMPLES, candidate_digest, pack, replay, unpack

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "shift_fingerprints.json"


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(GOLDEN.read_text())


def test_every_example_is_recorded(recorded: dict) -> None:
    assert sorted(recorded) == sorted(p.name for p in EXAMPLES)
    # every example ran its closed loop with at least two back ends, a few steps each
    for name, cases in recorded.items():
        assert len({c["backend"] for c in cases}) >= 2, name
        assert len(cases) >= 6, name


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_candidates_are_unchanged(path: Path, recorded: dict, example_transcriptions) -> None:  # noqa: ANN001
    trs = example_transcriptions(path.name)
    for case in recorded[path.name]:
        where = f"{case['backend']} step {case['step']}"
        assert candidate_digest(replay(trs, case, False)) == case["digest"], where
        assert candidate_digest(replay(trs, case, True)) == case["digest_nominal"], where


def test_a_changed_solution_is_seen(recorded: dict, example_transcriptions) -> None:  # noqa: ANN001
    """The fingerprint can fail: one entry of the recorded solution moved by 1e-9 changes it."""
    path = next(p for p in EXAMPLES if p.name == "robot.toml")
    case = dict(recorded["robot.toml"][0])
    w = unpack(case["w"])
    w[w.size // 2] += 1e-9
    case["w"] = pack(w)
    assert candidate_digest(replay(example_transcriptions(path.name), case, False)) != \
        recorded["robot.toml"][0]["digest"]
