"""Problem files: pydantic models with ``extra="forbid"``, read from TOML or YAML.

A misspelt key, a wrong type or a missing field is a :class:`~mgmpc.errors.ConfigError` naming
the file, the key path (``stages[1].cost.Qq``) and, for a misspelt key, the closest valid one.
"""

from __future__ import annotations

import difflib
import typing
from pathlib import Path
from typing import Annotated, Any

import tomllib
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from mgmpc.errors import ConfigError

__all__ = [
    "ProblemSpec", "StageSpec", "TransitionSpec", "PluginRef", "ConstraintsSpec", "CostSpec",
    "WindowSpec", "TerminalSpec", "SimulationSpec", "TargetSpec", "BackendSpec", "RowSpec",
    "load_problem_file", "validation_error_to_config_error",
]

Interval = tuple[float, float]
HalfWidth = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class Strict(BaseModel):
    """Base of every config model: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class PluginRef(Strict):
    """A plugin by name with its parameters (validated by the plugin's own ``Params``)."""

    plugin: str
    params: dict[str, Any] = Field(default_factory=dict)


class RowSpec(Strict):
    """A general linear constraint ``sum coeffs[name] * name <= le``."""

    coeffs: dict[str, float]
    le: float


class ConstraintsSpec(Strict):
    """Bounds by name (``px = [0, 30]``) and optional general rows."""

    states: dict[str, Interval] = Field(default_factory=dict)
    inputs: dict[str, Interval] = Field(default_factory=dict)
    state_rows: list[RowSpec] = Field(default_factory=list)
    input_rows: list[RowSpec] = Field(default_factory=list)


Weight = list[float] | list[list[float]]
Ref = dict[str, float] | list[float]


class CostSpec(Strict):
    """Quadratic tracking cost; ``Q``/``R``/``P`` as diagonals or full matrices."""

    Q: Weight
    R: Weight
    P: Weight | None = None
    x_ref: Ref | None = None
    u_ref: Ref | None = None


class StageSpec(Strict):
    """One stage of the chain."""

    name: str | None = None
    model: PluginRef
    steps: int = Field(ge=1)
    constraints: ConstraintsSpec = Field(default_factory=ConstraintsSpec)
    cost: CostSpec
    scheme: PluginRef = Field(default_factory=lambda: PluginRef(plugin="nominal"))


class TransitionSpec(Strict):
    """The projection from stage i to stage i+1."""

    projection: PluginRef
    exact_shift: bool = False


class WindowSpec(Strict):
    """Constraints holding in a window of absolute time (the paper's obstacles)."""

    name: str | None = None
    t: Interval
    states: dict[str, Interval]

    @field_validator("t")
    @classmethod
    def _ordered_finite(cls, t: Interval) -> Interval:
        import math

        if not all(math.isfinite(x) for x in t):
            raise ValueError(f"window times must be finite numbers of seconds, found {list(t)}")
        if t[0] > t[1]:
            raise ValueError(f"window must be [t_start, t_end] with t_start <= t_end, found {list(t)}")
        return t


class TerminalSpec(Strict):
    """The terminal set Z_f of the last stage (bounds by name, optional rows)."""

    states: dict[str, Interval] = Field(default_factory=dict)
    state_rows: list[RowSpec] = Field(default_factory=list)


class TargetSpec(Strict):
    """Where the closed loop should end up (for the summary)."""

    states: dict[str, float]
    tol: float = Field(default=0.05, gt=0)


class DisturbanceSpec(Strict):
    """Additive plant disturbance, uniform in a box (for robust first stages)."""

    states: dict[str, HalfWidth]
    seed: int = 0


class SimulationSpec(Strict):
    """Closed-loop settings."""

    steps: int = Field(default=40, ge=1)
    t0: float = 0.0
    target: TargetSpec | None = None
    disturbance: DisturbanceSpec | None = None


class BackendSpec(Strict):
    """Which back end and its options."""

    plugin: str = "casadi"
    options: dict[str, Any] = Field(default_factory=dict)


class ProblemSpec(Strict):
    """A whole problem file."""

    name: str
    description: str = ""
    stages: list[StageSpec] = Field(min_length=1)
    transitions: list[TransitionSpec] = Field(default_factory=list)
    obstacles: list[WindowSpec] = Field(default_factory=list)
    terminal: TerminalSpec | None = None
    initial: dict[str, float]
    simulation: SimulationSpec = Field(default_factory=SimulationSpec)
    backend: BackendSpec = Field(default_factory=BackendSpec)

    @model_validator(mode="after")
    def _chain(self) -> ProblemSpec:
        if len(self.transitions) != len(self.stages) - 1:
            raise ValueError(
                f"{len(self.stages)} stages need {len(self.stages) - 1} [[transitions]] entries, "
                f"found {len(self.transitions)}; add one projection between each pair of stages"
            )
        return self

    @classmethod
    def from_file(cls, path: str | Path) -> ProblemSpec:
        """Read a TOML (``.toml``) or YAML (``.yaml``/``.yml``) problem file."""
        return load_problem_file(path)


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names of the sub-model reached by following ``loc`` from ``model``."""
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return []
        field = current.model_fields.get(str(part))
        if field is None:
            return []
        current = _unwrap(field.annotation)
    if isinstance(current, type) and issubclass(current, BaseModel):
        return list(current.model_fields)
    return []


def _unwrap(tp: Any) -> Any:
    """Strip Optional/list wrappers down to a BaseModel class when there is one."""
    for arg in (typing.get_args(tp) or ()):
        inner = _unwrap(arg)
        if isinstance(inner, type) and issubclass(inner, BaseModel):
            return inner
    return tp


def format_loc(loc: tuple[Any, ...]) -> str:
    """``('stages', 1, 'cost', 'Q')`` -> ``stages[1].cost.Q``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def validation_error_to_config_error(exc: ValidationError, source: str,
                                     model: type[BaseModel], prefix: tuple[Any, ...] = ()
                                     ) -> ConfigError:
    """Turn a pydantic error into one readable :class:`ConfigError` (all problems listed)."""
    lines = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        path = format_loc(prefix + loc)
        if err["type"] == "extra_forbidden":
            allowed = _allowed_keys(model, loc[:-1])
            close = difflib.get_close_matches(str(loc[-1]), allowed, n=1, cutoff=0.5)
            fix = (f"did you mean '{close[0]}'?" if close else
                   f"valid keys here: {', '.join(allowed)}" if allowed else "remove it")
            lines.append(f"{path}: unknown key '{loc[-1]}'; {fix}")
        elif err["type"] == "missing":
            lines.append(f"{path}: required key is missing; add it")
        elif not loc or err["type"] == "value_error":
            msg = str(err["msg"]).removeprefix("Value error, ")
            lines.append(f"{path or 'top level'}: {msg}")
        else:
            found = err.get("input")
            found_s = repr(found) if not isinstance(found, dict) else "a table"
            lines.append(f"{path}: {err['msg']} (found {found_s})")
    return ConfigError(f"{source}: invalid problem file:\n  " + "\n  ".join(lines))


def load_problem_file(path: str | Path) -> ProblemSpec:
    """Parse and validate a problem file; every failure is a :class:`ConfigError`."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such problem file; give the path to a .toml or .yaml file.")
    text = p.read_text(encoding="utf-8")
    suffix = p.suffix.lower()
    try:
        if suffix == ".toml":
            data = tomllib.loads(text)
        elif suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text)
        else:
            raise ConfigError(f"{p}: unknown file type '{suffix}'; use .toml, .yaml or .yml.")
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{p}: not valid {suffix[1:].upper()}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a table of keys, found {type(data).__name__}.")
    try:
        return ProblemSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, str(p), ProblemSpec) from None
