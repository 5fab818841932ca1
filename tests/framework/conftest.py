"""Fixtures of the framework tests: the examples' OCPs built once per worker."""

from __future__ import annotations

from typing import Any

import pytest

_TRANSCRIPTIONS: dict[str, Any] = {}


@pytest.fixture(scope="session")
def example_transcriptions(example_problem):  # noqa: ANN001, ANN201
    """``example_transcriptions(name)``: the OCPs of ``examples/<name>``, one per phase, built as
    the controller builds them (``shift_fingerprint.phase_transcriptions``) from the shared
    ``example_problem(name)``, once per worker.

    Shared by the compile and the shift fingerprints, which only read them; a test that changes
    a transcription (its bounds, its rows) builds its own.
    """
    from shift_fingerprint import phase_transcriptions

    def get(name: str) -> Any:
        if name not in _TRANSCRIPTIONS:
            _TRANSCRIPTIONS[name] = phase_transcriptions(example_problem(name).problem)
        return _TRANSCRIPTIONS[name]

    return get
