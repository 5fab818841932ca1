"""The checker: one obligation per assumption of the paper, as verdicts, strategies and properties.

==========================  ===================  ===========================================
obligation                  paper                module
==========================  ===================  ===========================================
``projection-surjective``   Assumption 2.1       :mod:`mgmpc.proofs.projection`
``constraint-projection``   Assumption 2.3       :mod:`mgmpc.proofs.projection`
``tube-feasible``           Assumption 2.4       :mod:`mgmpc.proofs.tightening`
``model-consistency``       Assumption 2.5       :mod:`mgmpc.proofs.consistency`
``terminal-invariance``     (4f)                 :mod:`mgmpc.proofs.terminal`
``initial-feasibility``     Assumption 3.1       :mod:`mgmpc.proofs.feasibility`
``recursive-feasibility``   Proposition 3.2      :mod:`mgmpc.proofs.feasibility`
==========================  ===================  ===========================================

Each obligation returns a :class:`~mgmpc.proofs.verdict.Verdict`: holds, violated,
not-applicable (with its reason), unchecked (with its reason) or error (an exception in the check,
naming the obligation, the transition or stage and the set); see docs/verdicts.md.

This package module is light on purpose (the pytest plugin imports it): the checker is loaded on
first attribute access, e.g. ``mgmpc.proofs.check_problem``.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["Verdict", "check_problem", "check_file", "OBLIGATIONS", "CheckContext",
           "obligation_names"]

_LAZY = {
    "Verdict": "mgmpc.proofs.verdict",
    "check_problem": "mgmpc.proofs.runner",
    "check_file": "mgmpc.proofs.runner",
    "OBLIGATIONS": "mgmpc.proofs.runner",
    "obligation_names": "mgmpc.proofs.runner",
    "CheckContext": "mgmpc.proofs._common",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mgmpc.proofs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
