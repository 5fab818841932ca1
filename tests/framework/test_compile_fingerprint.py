"""Every example compiles to the same graphs and transcriptions as the recorded fingerprints.

The graph builder (:mod:`mgmpc.graph_build`) and the transcription are restructured without any
change of behaviour: segment count, parents, links, sets' ``H``/``h``, terminal sets, and the
transcription's sizes, bounds at several times, blocks, labels, ``g`` and ``f`` at a point must all
match ``tests/fixtures/compile_fingerprints.json`` (recorded before the restructuring; regenerate
with ``python tests/framework/compile_fingerprint.py tests/fixtures/compile_fingerprints.json``
only for an intended change of the compiled OCPs).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from compile_fingerprint import EXAMPLES, fingerprints, transcription_fingerprint

from mgmpc.build import load
from mgmpc.transcription import Transcription

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "compile_fingerprints.json"
EXAMPLES_DIR = EXAMPLES[0].parent


@pytest.fixture(scope="module")
def current(example_transcriptions) -> dict:  # noqa: ANN001
    return json.loads(json.dumps(fingerprints(transcriptions=example_transcriptions)))


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(GOLDEN.read_text())


def test_every_example_is_recorded(current: dict, recorded: dict) -> None:
    assert sorted(recorded) == sorted(p.name for p in EXAMPLES) == sorted(current)


@pytest.mark.parametrize("name", [p.name for p in EXAMPLES])
def test_graph_is_unchanged(name: str, current: dict, recorded: dict) -> None:
    now, then = current[name], recorded[name]
    assert len(now) == len(then)
    for a, b in zip(now, then, strict=True):
        assert a["graph"]["n"] == b["graph"]["n"]
        assert [s["parent"] for s in a["graph"]["segments"]] == \
            [s["parent"] for s in b["graph"]["segments"]]
        assert a["graph"] == b["graph"]


@pytest.mark.parametrize("name", [p.name for p in EXAMPLES])
def test_transcription_is_unchanged(name: str, current: dict, recorded: dict) -> None:
    for a, b in zip(current[name], recorded[name], strict=True):
        ta, tb = a["transcription"], b["transcription"]
        assert ta["sizes"] == tb["sizes"]
        assert ta["blocks"] == tb["blocks"]
        assert ta["labels"] == tb["labels"]
        assert ta["bounds"] == tb["bounds"]
        assert ta == tb


def test_a_changed_row_is_seen(recorded: dict) -> None:
    """The fingerprint can fail: one bound of the robot example moved changes it."""
    tr = Transcription(load(EXAMPLES_DIR / "robot.toml").problem.graph())
    tr.lbg = tr.lbg.copy()
    tr.lbg[0] -= 1e-6  # the initial condition's first equality
    assert transcription_fingerprint(tr)["bounds"] != recorded["robot.toml"][0]["transcription"]["bounds"]
