"""The exception tree of mgmpc.

Every user-facing error raised by mgmpc is an instance of :class:`MgmpcError`.
Each subclass also inherits the matching builtin, so ``except ValueError``
keeps working for callers that do not know mgmpc.

Messages follow one pattern: *what* object, *what was expected*, *what was
found*, and *how to fix it*.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "MgmpcError",
    "ConfigError",
    "DimensionError",
    "PluginError",
    "UnknownPluginError",
    "SetError",
    "EmptySetError",
    "UnboundedSetError",
    "ModelError",
    "SchemeError",
    "BackendError",
    "UnsupportedProblemError",
    "MeasurementError",
    "ControlStepError",
    "InfeasibleError",
    "InitialStateError",
    "SolverError",
    "InputLimitError",
    "CheckError",
]


class MgmpcError(Exception):
    """Base class of every error mgmpc raises on purpose."""


class ConfigError(MgmpcError, ValueError):
    """A problem file or configuration object is invalid (key path and fix in the message)."""


class DimensionError(MgmpcError, ValueError):
    """An array has the wrong shape: the message gives the expected and the found shape."""


class PluginError(MgmpcError, TypeError):
    """A plugin does not implement its protocol, or failed to load."""


class UnknownPluginError(MgmpcError, LookupError):
    """No plugin of that kind has that name; the message lists the closest matches."""


class SetError(MgmpcError, ValueError):
    """A set operation cannot be carried out (for example mismatched dimensions)."""


class EmptySetError(SetError):
    """A set that must be non-empty is empty (for example an over-tightened constraint set)."""


class UnboundedSetError(SetError):
    """A set that must be bounded (compact) is not."""


class ModelError(MgmpcError, ValueError):
    """A model, projection or stage is ill-defined."""


class SchemeError(MgmpcError, ValueError):
    """A robust scheme cannot be applied to the stage it was paired with."""


class BackendError(MgmpcError, RuntimeError):
    """A back end failed to build or to run."""


class UnsupportedProblemError(BackendError, TypeError):
    """A back end was asked to handle a problem outside its declared capabilities."""


class MeasurementError(MgmpcError, ValueError):
    """A measured state or time handed to the controller is unusable (NaN, infinite)."""


class ControlStepError(MgmpcError, RuntimeError):
    """A control step produced no input the controller can stand behind; nothing was applied.

    The subclasses say why: the OCP is infeasible (:class:`InfeasibleError`), the solvers failed
    on an OCP that is feasible (:class:`SolverError`), or the input would leave the input set
    (:class:`InputLimitError`).
    """


class InfeasibleError(ControlStepError):
    """An optimal control problem has no feasible point; the message names the conflicting constraints."""


class InitialStateError(InfeasibleError, ValueError):
    """The measured/initial state lies outside the first stage's state set."""


class SolverError(ControlStepError):
    """A solver returned an unusable result and no feasible fallback was available."""


class InputLimitError(ControlStepError):
    """The input a step would apply lies outside the plant's input set (e.g. a tube's ancillary
    law driven outside its tube by a disturbance larger than the scheme assumed)."""


class CheckError(MgmpcError, AssertionError):
    """A proof obligation is violated; carries the counterexample."""

    def __init__(self, message: str, counterexample: dict | None = None) -> None:
        super().__init__(message)
        self.counterexample = counterexample or {}


def did_you_mean(name: str, options: Iterable[str]) -> str:
    """``"did you mean 'X'? "`` for the closest of ``options`` to ``name`` (difflib, cutoff
    0.4), or ``""``: the one suggestion of the messages that name a single closest match.
    (Not in ``__all__``, which lists the exceptions.)

    Parameters
    ----------
    name : str
        What the user wrote.
    options : iterable of str
        The valid names.
    """
    import difflib

    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.4)
    return f"did you mean '{close[0]}'? " if close else ""
