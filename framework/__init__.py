"""mgmpc: multi-granularity robust model predictive control with built-in verification.

The public API::

    from mgmpc import Box, Polytope, LinearModel, LinearProjection, Stage, Problem, Controller
    built = mgmpc.load("examples/robot.toml")
    result = built.simulate()
"""

from __future__ import annotations

from mgmpc.backend import Backend, SolveResult
from mgmpc.build import BuiltProblem, build_problem, load
from mgmpc.controller import Controller, StepResult
from mgmpc.cost import QuadraticCost
from mgmpc.errors import *  # noqa: F403
from mgmpc.errors import __all__ as _errors_all
from mgmpc.graph import PredictionGraph, Segment
from mgmpc.model import LinearModel, Model
from mgmpc.problem import Problem, Stage, Transition
from mgmpc.projection import LinearProjection, Projection
from mgmpc.registry import registry as plugin_registry
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow
from mgmpc.shift import ShiftedCandidate, shifted_candidate
from mgmpc.simulate import Result, Target, simulate
from mgmpc.transcription import Transcription

__version__ = "0.1.0"

__all__ = [
    "Box", "Polytope", "TimeVaryingSet", "TimeWindow", "Model", "LinearModel", "Projection",
    "LinearProjection", "QuadraticCost", "Scheme", "SchemeContext", "Problem", "Stage",
    "Transition", "PredictionGraph", "Segment", "Transcription", "Backend", "SolveResult",
    "Controller", "StepResult", "ShiftedCandidate", "shifted_candidate", "Result", "Target",
    "simulate", "plugin_registry", "BuiltProblem", "build_problem", "load", "__version__",
    *_errors_all,
]
