"""Back-end options from problem files: an allow-list per back end, unsafe options refused.

A problem file is data: whoever wrote it must not be able to make ``mgmpc run`` write files,
compile or load code. Solver options are therefore checked before they reach a solver:

* an option on the back end's allow-list (:class:`Opt`: tolerances, iteration limits, print levels,
  warm-start flags, barrier parameters, a linear solver from a fixed set) passes, its value checked;
* an option known to be unsafe (writes a file, compiles or loads code, names a library) is a
  :class:`~mgmpc.errors.ConfigError` naming the option, why, and the escape hatch
  ``--allow-unsafe-options`` (CLI) / ``allow_unsafe=True`` (API);
* any other option is a :class:`~mgmpc.errors.ConfigError` naming it and the closest allowed ones
  (with the escape hatch it is handed to the solver unchecked, which rejects names it does not know).

The allow-lists are documented in docs/problem-files.md.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from mgmpc.errors import ConfigError

__all__ = ["Opt", "ESCAPE_HATCH", "check_choice", "check_number", "check_options",
           "check_solver_name", "flatten_options", "unsafe_reason"]

#: How to run a trusted file with options outside the allow-list (quoted in every refusal).
ESCAPE_HATCH = ("if you trust this problem file, pass --allow-unsafe-options (mgmpc run / mgmpc "
                "check) or allow_unsafe=True (mgmpc.load(...) / BuiltProblem.controller(...))")

_PLAIN_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
# a key component containing one of these writes files, compiles or loads code
_UNSAFE_WORDS: tuple[tuple[str, str], ...] = (
    ("jit", "compiles generated C code with a compiler (just-in-time compilation)"),
    ("compiler", "chooses the program that compiles generated code (it runs as a shell command)"),
    ("lib", "loads a shared library"),
    ("plugin", "loads a plugin library"),
    ("dump", "writes the solver's inputs and outputs to files"),
    ("codegen", "generates and compiles code"),
    ("callback", "calls back into code"),
)
# ... and a component with one of these words (between '_' or '.') names a file or directory
_UNSAFE_TOKENS: tuple[tuple[str, str], ...] = (
    ("file", "reads or writes a file"),
    ("path", "names a file-system path"),
    ("dir", "names a directory to write to"),
)


@dataclass(frozen=True)
class Opt:
    """One allowed option: its kind and the values it accepts.

    Parameters
    ----------
    kind : {"number", "int", "bool", "yesno", "choice"}
        A finite real, an integer, a boolean, the strings ``"yes"``/``"no"``, or one of ``choices``.
    lo : float, optional
        Smallest accepted value (numbers and integers).
    hi : float, optional
        Largest accepted value.
    choices : tuple of str
        For ``kind="choice"``.
    """

    kind: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()

    def describe(self) -> str:
        """The accepted values in words (for messages and the docs)."""
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "yesno":
            return "'yes' or 'no'"
        if self.kind == "bool":
            return "true or false"
        what = "a finite number" if self.kind == "number" else "an integer"
        rng = [f">= {self.lo:g}"] if self.lo is not None else []
        rng += [f"<= {self.hi:g}"] if self.hi is not None else []
        return what + (" " + " and ".join(rng) if rng else "")

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` is of this option's kind and within its range."""
        if self.kind == "bool":
            return isinstance(value, bool)
        if self.kind == "yesno":
            return value in ("yes", "no")
        if self.kind == "choice":
            return isinstance(value, str) and value in self.choices
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.kind == "int" and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        return (self.lo is None or value >= self.lo) and (self.hi is None or value <= self.hi)


def unsafe_reason(key: str, unsafe: Mapping[str, str]) -> str | None:
    """Why ``key`` is unsafe (it is in ``unsafe`` or a component names files, code or libraries).

    Parameters
    ----------
    key : str
        A flattened option name (``"ipopt.output_file"``).
    unsafe : mapping of str to str
        Known unsafe option names (full or last component) and why.

    Returns
    -------
    str or None
        The reason, or None for an option that is not known to be unsafe.
    """
    if key in unsafe:
        return unsafe[key]
    for part in key.split("."):
        if part in unsafe:
            return unsafe[part]
        low = part.lower()
        for word, why in _UNSAFE_WORDS:
            if word in low:
                return why
        tokens = set(low.split("_"))
        for word, why in _UNSAFE_TOKENS:
            if word in tokens:
                return why
    return None


def flatten_options(options: Mapping[str, Any], nested: tuple[str, ...] = ()) -> dict[str, Any]:
    """``{"ipopt": {"tol": 1e-8}}`` -> ``{"ipopt.tol": 1e-8}`` for the prefixes in ``nested``.

    Parameters
    ----------
    options : mapping
        As written in the file (TOML turns ``ipopt.tol = 1`` into a nested table).
    nested : tuple of str
        Keys whose table value is a solver's own option group.

    Returns
    -------
    dict
    """
    out: dict[str, Any] = {}
    for k, v in options.items():
        if k in nested and isinstance(v, Mapping):
            for k2, v2 in flatten_options(v).items():
                out[f"{k}.{k2}"] = v2
        else:
            out[str(k)] = v
    return out


def _refuse_unsafe(who: str, where: str, key: str, why: str) -> ConfigError:
    return ConfigError(
        f"{who}: {where}['{key}'] is refused: it {why}, and a problem file must not write files, "
        f"compile or load code; remove it, or {ESCAPE_HATCH}."
    )


def check_solver_name(name: Any, known: tuple[str, ...], *, who: str, where: str = "solver",
                      allow_unsafe: bool = False) -> str:
    """A solver name must be a plain registered name (it decides which library is loaded).

    Parameters
    ----------
    name : Any
        The name from the options.
    known : tuple of str
        The registered names.
    who : str
        The back end, for the message (``"back end 'casadi'"``).
    where : str
        The option's key, for the message.
    allow_unsafe : bool
        Accept any plain or path-like name (the escape hatch).

    Returns
    -------
    str

    Raises
    ------
    ConfigError
        For a name that is not a string, a path-like name, or an unknown plain name.
    """
    if not isinstance(name, str):
        raise ConfigError(f"{who}: {where}: expected a solver name (a string, one of "
                          f"{list(known)}), found {name!r}.")
    if allow_unsafe or name in known:
        return name
    if not _PLAIN_NAME.fullmatch(name):
        raise _refuse_unsafe(who, "options", where,
                             f"is not a plain solver name ({name!r}), and the solver name decides "
                             f"which shared library is loaded")
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.5)
    hint = f"did you mean {', '.join(repr(c) for c in close)}? " if close else ""
    raise ConfigError(f"{who}: {where} {name!r} is not a known solver; {hint}expected one of "
                      f"{list(known)}.")


def check_options(options: Mapping[str, Any] | None, allowed: Mapping[str, Opt],
                  unsafe: Mapping[str, str], *, who: str, where: str = "options",
                  nested: tuple[str, ...] = (), allow_unsafe: bool = False) -> dict[str, Any]:
    """Validate solver options against an allow-list; the flattened options to hand over.

    Parameters
    ----------
    options : mapping or None
        The options as given.
    allowed : mapping of str to Opt
        The allow-list (flattened names).
    unsafe : mapping of str to str
        Options known to write files, compile or load code, with the reason.
    who : str
        The back end and solver, for the message.
    where : str
        The name of the options table, for the message.
    nested : tuple of str
        Keys whose table value is an option group (see :func:`flatten_options`).
    allow_unsafe : bool
        Pass unsafe and unknown options through unchecked (the escape hatch); values of allowed
        options are still checked.

    Returns
    -------
    dict
        Flattened options.

    Raises
    ------
    ConfigError
        For an unsafe option, an unknown one (with the closest allowed names) or a value of the
        wrong kind.
    """
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ConfigError(f"{who}: {where}: expected a table of solver options, found "
                          f"{type(options).__name__}.")
    flat = flatten_options(options, nested)
    for key, value in flat.items():
        spec = allowed.get(key)
        if spec is not None:
            if not spec.accepts(value):
                raise ConfigError(f"{who}: {where}['{key}']: expected {spec.describe()}, found "
                                  f"{value!r}.")
            continue
        if allow_unsafe:
            continue
        why = unsafe_reason(key, unsafe)
        if why is not None:
            raise _refuse_unsafe(who, where, key, why)
        close = difflib.get_close_matches(key, list(allowed), n=3, cutoff=0.6)
        hint = (f"closest allowed: {', '.join(repr(c) for c in close)}" if close else
                f"allowed: {', '.join(sorted(allowed))}")
        raise ConfigError(f"{who}: {where}['{key}'] is not an allowed option; {hint} (the full "
                          f"list is in docs/problem-files.md); to pass it unchecked, "
                          f"{ESCAPE_HATCH}.")
    return flat


def check_choice(value: Any, allowed: tuple[str, ...], option: str, *, who: str) -> str:
    """``value`` if it is one of ``allowed``, else a ConfigError naming the back end and option.

    Parameters
    ----------
    value : Any
        The option's value (a keyword argument of a back end's constructor).
    allowed : tuple of str
        The values it may take.
    option : str
        The option's name.
    who : str
        The back end's name, for the message.

    Returns
    -------
    str
    """
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(f"back end '{who}': option '{option}' = {value!r} is not allowed; "
                          f"expected one of {list(allowed)}.")
    return value


def check_number(value: Any, option: str, *, who: str, lo: float | None = None,
                 integer: bool = False) -> Any:
    """``value`` if it is a finite number (an integer when asked) ``>= lo``, or ``> 0`` when
    ``lo`` is None; else a ConfigError naming the back end and option.

    Parameters
    ----------
    value : Any
        The option's value.
    option : str
        The option's name.
    who : str
        The back end's name, for the message.
    lo : float, optional
        The smallest value allowed (default: any positive value).
    integer : bool
        Whether only integers are allowed (``bool`` never is).

    Returns
    -------
    int or float
    """
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or not math.isfinite(value) or (
            value <= 0 if lo is None else value < lo):
        if lo is None:
            kind = "a positive integer" if integer else "a positive finite number"
        else:
            kind = (f"an integer >= {lo:g}" if integer else f"a finite number >= {lo:g}")
        raise ConfigError(f"back end '{who}': option '{option}' = {value!r} is not allowed; "
                          f"expected {kind}.")
    return value

