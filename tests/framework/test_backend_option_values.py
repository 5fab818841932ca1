"""The shared checks of back-end option values (mgmpc.backend_options.check_choice / check_number)
used by the sqp and acados back ends: the value passes through or a ConfigError names the back end,
the option, the value and what is expected."""

from __future__ import annotations

import pytest

from mgmpc.backend_options import check_choice, check_number
from mgmpc.errors import ConfigError


def test_a_choice_passes_or_names_the_allowed_values() -> None:
    assert check_choice("rti", ("rti", "sqp"), "mode", who="sqp") == "rti"
    with pytest.raises(ConfigError, match=r"back end 'acados': option 'mode' = 'fast' is not "
                                          r"allowed; expected one of \['rti', 'sqp'\]\."):
        check_choice("fast", ("rti", "sqp"), "mode", who="acados")
    with pytest.raises(ConfigError, match="option 'mode' = 3"):
        check_choice(3, ("rti", "sqp"), "mode", who="sqp")


@pytest.mark.parametrize("value, kw, expected", [
    (0, {"lo": 1, "integer": True}, "expected an integer >= 1."),
    (1.5, {"lo": 1, "integer": True}, "expected an integer >= 1."),
    (True, {"lo": 0, "integer": True}, "expected an integer >= 0."),
    (float("nan"), {"lo": 1e-300}, "expected a finite number >= 1e-300."),
    (0.0, {}, "expected a positive finite number."),
    (float("inf"), {}, "expected a positive finite number."),
    (-2, {"integer": True}, "expected a positive integer."),
    ("1", {}, "expected a positive finite number."),
])
def test_a_bad_number_names_option_value_and_expectation(value: object, kw: dict,
                                                         expected: str) -> None:
    with pytest.raises(ConfigError) as err:
        check_number(value, "tol", who="sqp", **kw)
    assert str(err.value) == f"back end 'sqp': option 'tol' = {value!r} is not allowed; {expected}"


def test_good_numbers_pass_unchanged() -> None:
    assert check_number(0, "restore", who="sqp", lo=0, integer=True) == 0
    assert check_number(1e-8, "tol", who="acados") == 1e-8
    assert check_number(3, "max_iter", who="acados", integer=True) == 3
