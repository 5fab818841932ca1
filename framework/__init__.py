"""mgmpc: multi-granularity robust model predictive control with built-in verification.

The public API::

    from mgmpc import Box, Polytope, LinearModel, LinearProjection, Stage, Problem, Controller
    built = mgmpc.load("examples/robot.toml")
    result = built.simulate()
"""

from __future__ import annotations

import importlib
from typing import Any

from mgmpc.errors import *  # noqa: F403  (light: no numerical imports)
from mgmpc.errors import __all__ as _errors_all

__version__ = "0.1.0"

# Public names and the modules that hold them. They are imported on first access (PEP 562), so
# `import mgmpc` and mgmpc's pytest plugin stay light: casadi, scipy and cdd load only when used.
_LAZY = {
    "Box": "mgmpc.sets", "Polytope": "mgmpc.sets", "TimeVaryingSet": "mgmpc.sets",
    "TimeWindow": "mgmpc.sets",
    "Model": "mgmpc.model", "LinearModel": "mgmpc.model",
    "Projection": "mgmpc.projection", "LinearProjection": "mgmpc.projection",
    "QuadraticCost": "mgmpc.cost",
    "Scheme": "mgmpc.scheme", "SchemeContext": "mgmpc.scheme",
    "Problem": "mgmpc.problem", "Stage": "mgmpc.problem", "Transition": "mgmpc.problem",
    "PredictionGraph": "mgmpc.graph", "Segment": "mgmpc.graph",
    "Transcription": "mgmpc.transcription",
    "Backend": "mgmpc.backend", "SolveResult": "mgmpc.backend",
    "Controller": "mgmpc.controller", "StepResult": "mgmpc.controller",
    "ShiftedCandidate": "mgmpc.shift", "shifted_candidate": "mgmpc.shift",
    "Result": "mgmpc.simulation", "Target": "mgmpc.simulation", "simulate": "mgmpc.simulation",
    "BuiltProblem": "mgmpc.build", "build_problem": "mgmpc.build", "load": "mgmpc.build",
}
_ALIASES = {"plugin_registry": ("mgmpc.registry", "registry")}

__all__ = [*_LAZY, *_ALIASES, "__version__", *_errors_all]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif name in _ALIASES:
        mod, attr = _ALIASES[name]
        value = getattr(importlib.import_module(mod), attr)
    else:
        raise AttributeError(f"module 'mgmpc' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
