"""Helpers shared by the framework tests (imported like tests/proofs/proofs_helpers.py)."""

from __future__ import annotations

from pathlib import Path


def variant(tmp_path: Path, examples_dir: Path, old: str, new: str, name: str = "robot.toml",
            suffix: str = ".toml") -> Path:
    """A copy of an example with the text ``old`` replaced by ``new`` once (``old`` must occur)."""
    text = (examples_dir / name).read_text()
    assert old in text, f"fixture text {old!r} not found in {name}"
    out = tmp_path / f"variant{suffix}"
    out.write_text(text.replace(old, new, 1))
    return out
