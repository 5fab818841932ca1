"""The one "did you mean" of the messages that name a single closest match."""

from __future__ import annotations

import pytest

from mgmpc.errors import ConfigError, did_you_mean
from mgmpc.proofs import check_file


def test_closest_name_or_nothing() -> None:
    assert did_you_mean("pyy", ("px", "py", "vx")) == "did you mean 'py'? "
    assert did_you_mean("zzz", ("px", "py")) == ""
    assert did_you_mean("a", ()) == ""


def test_the_checker_words_an_unknown_obligation_with_it(examples_dir) -> None:
    with pytest.raises(ConfigError, match=r"--only model-consistensy: unknown obligation; "
                                          r"did you mean 'model-consistency'\? expected one of"):
        check_file(examples_dir / "robot.toml", only=["model-consistensy"])
