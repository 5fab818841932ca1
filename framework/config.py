"""Problem files: pydantic models with ``extra="forbid"``, read from TOML or YAML.

A misspelt key, a wrong type or a missing field is a :class:`~mgmpc.errors.ConfigError` naming
the file, the key path (``stages[1].cost.Qq``) and, for a misspelt key, the closest valid one.

A problem file is data from anyone: bytes that are not UTF-8, nesting deeper than
:data:`MAX_NESTING`, more than :data:`MAX_VALUES` values (YAML aliases counted at each use), a
file larger than :data:`MAX_FILE_BYTES` and sizes beyond the documented limits (:data:`MAX_STAGES`,
:data:`MAX_STAGE_STEPS`, :data:`MAX_HORIZON`, :data:`MAX_SIMULATION_STEPS`; the tree limits
:data:`MAX_SCENARIOS` and :data:`MAX_PREDICTION_NODES` are checked by :mod:`mgmpc.build`) are
:class:`~mgmpc.errors.ConfigError` s too, raised before anything is built.
"""

from __future__ import annotations

import difflib
import math
import reprlib
import typing
from pathlib import Path
from typing import Annotated, Any

import tomllib
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)

from mgmpc.errors import ConfigError

__all__ = [
    "ProblemSpec", "StageSpec", "TransitionSpec", "PluginRef", "ConstraintsSpec", "CostSpec",
    "WindowSpec", "TerminalSpec", "SoftSpec", "StateSoftSpec", "NormSpec", "NormCostSpec",
    "ReferenceTableSpec",
    "SimulationSpec", "TargetSpec", "BackendSpec", "RowSpec",
    "load_problem_file", "validation_error_to_config_error", "MAX_STAGES", "MAX_STAGE_STEPS",
    "MAX_HORIZON", "MAX_SIMULATION_STEPS", "MAX_SCENARIOS", "MAX_PREDICTION_NODES",
    "MAX_DISTURBANCE", "MAX_NESTING", "MAX_VALUES", "MAX_FILE_BYTES", "LIMITS_DOC",
]

#: Most stages in a chain.
MAX_STAGES = 16
#: Most prediction steps of one stage.
MAX_STAGE_STEPS = 10_000
#: Most prediction steps of the whole chain (the sum over the stages).
MAX_HORIZON = 10_000
#: Most scenarios (leaves of the prediction tree: realisations ** robust_horizon, over all stages).
MAX_SCENARIOS = 10_000
#: Most prediction nodes (states) of the whole OCP, over every branch of the tree.
MAX_PREDICTION_NODES = 200_000
#: Largest disturbance half-width along a coordinate the state set leaves unbounded.
MAX_DISTURBANCE = 1e100
#: Most closed-loop steps of a simulation.
MAX_SIMULATION_STEPS = 100_000
#: Deepest nesting of tables and arrays in a problem file.
MAX_NESTING = 32

#: libyaml's safe loader where PyYAML was built with it (8x faster than the pure-Python one on
#: large files; the same safe constructors), else the pure-Python ``SafeLoader``.
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
#: Most values (numbers, strings, tables, arrays) in a problem file, counting every use of a
#: YAML alias (an alias repeats its target: a small file can stand for a huge one).
MAX_VALUES = 1_000_000
#: Largest problem file read.
MAX_FILE_BYTES = 10_000_000
#: Where the limits are documented (quoted in the messages).
LIMITS_DOC = "docs/problem-files.md, section Limits"

Interval = tuple[float, float]
HalfWidth = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


def _at_most(value: int, limit: int, what: str, name: str) -> int:
    """``value`` when it is within ``limit``, else a ValueError naming the size and the limit."""
    if value > limit:
        raise ValueError(f"{value} {what} exceed the limit of {limit} ({name}, {LIMITS_DOC}); "
                         f"give a smaller number")
    return value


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


Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class SoftSpec(Strict):
    """An exact penalty making constraints soft: ``weight * sum(s)`` (``l1``) or
    ``weight * sum(s**2)`` (``l2``) of the slacks ``s >= 0`` by which the rows may be exceeded."""

    weight: Positive
    norm: typing.Literal["l1", "l2"] = "l1"


class StateSoftSpec(SoftSpec):
    """:class:`SoftSpec` for a stage's state bounds and rows; ``states``: only the rows on these
    states (default: all of them)."""

    states: list[str] | None = None


class _OverNames(Strict):
    """A norm over named states or inputs: exactly one of ``states`` and ``inputs``, no name twice."""

    states: list[str] | None = Field(default=None, min_length=1)
    inputs: list[str] | None = Field(default=None, min_length=1)

    @model_validator(mode="after")
    def _one_kind(self) -> _OverNames:
        if (self.states is None) == (self.inputs is None):
            raise ValueError("give exactly one of 'states' or 'inputs' (the names the norm is "
                             "taken over)")
        names = self.states or self.inputs or []
        if len(set(names)) != len(names):
            raise ValueError(f"names repeat in {names}; give each once")
        return self


class NormSpec(_OverNames):
    """A Euclidean bound ``||(z_1, ..., z_k) - center||_2 <= max`` on named states or inputs of a
    stage, at every node (a second-order cone)."""

    max: Positive
    center: dict[str, Finite] | None = None


class ConstraintsSpec(Strict):
    """Bounds by name (``px = [0, 30]``), optional general rows, Euclidean norm bounds, and
    whether the state constraints are soft."""

    states: dict[str, Interval] = Field(default_factory=dict)
    inputs: dict[str, Interval] = Field(default_factory=dict)
    state_rows: list[RowSpec] = Field(default_factory=list)
    input_rows: list[RowSpec] = Field(default_factory=list)
    norms: list[NormSpec] = Field(default_factory=list)
    soft: StateSoftSpec | None = None


Weight = list[float] | list[list[float]]
Ref = dict[str, float] | list[float]


class NormCostSpec(_OverNames):
    """A cost term ``weight * ||z - ref||_p`` (``p`` = 1 or ``"inf"``) on named states or inputs
    at every stage node."""

    p: typing.Literal[1, "inf"]
    weight: Positive
    ref: dict[str, Finite] | None = None


class ReferenceTableSpec(Strict):
    """A state reference by absolute time: ``t = [...]`` and per named state its values at those
    times (linear in between, held beyond the ends)."""

    t: list[Finite] = Field(min_length=2)
    states: dict[str, list[Finite]] = Field(min_length=1)

    @model_validator(mode="after")
    def _shape(self) -> ReferenceTableSpec:
        if any(b <= a for a, b in zip(self.t, self.t[1:], strict=False)):
            raise ValueError(f"t must be strictly increasing, found {self.t}")
        for k, vals in self.states.items():
            if len(vals) != len(self.t):
                raise ValueError(f"states.{k} has {len(vals)} values for {len(self.t)} times; "
                                 f"give one value per entry of t")
        return self


class CostSpec(Strict):
    """Quadratic tracking cost; ``Q``/``R``/``P`` as diagonals or full matrices; linear
    (economic) terms ``q``/``r``; 1- and inf-norm terms ``norms``."""

    Q: Weight
    R: Weight
    P: Weight | None = None
    x_ref: Ref | None = None
    u_ref: Ref | None = None
    q: Ref | None = None
    r: Ref | None = None
    norms: list[NormCostSpec] = Field(default_factory=list)
    x_ref_table: ReferenceTableSpec | None = None


_SCHEME_LIST = TypeAdapter(Annotated[list[PluginRef], Field(min_length=1)])


class StageSpec(Strict):
    """One stage of the chain."""

    name: str | None = None
    model: PluginRef
    steps: int = Field(ge=1)
    constraints: ConstraintsSpec = Field(default_factory=ConstraintsSpec)
    cost: CostSpec
    scheme: PluginRef | list[PluginRef] = Field(
        default_factory=lambda: PluginRef(plugin="nominal"),
        description="one scheme table, or a list of them applied in order (mgmpc.scheme.ComposedScheme)")

    @field_validator("scheme", mode="wrap")
    @classmethod
    def _scheme_table_or_list(cls, v: Any, handler: Any) -> PluginRef | list[PluginRef]:
        # dispatch on the shape, so an error names one key path (not both union members)
        if isinstance(v, list):
            return _SCHEME_LIST.validate_python(v)
        if isinstance(v, (dict, PluginRef)):
            return PluginRef.model_validate(v)
        raise ValueError(f"expected a table {{ plugin = \"...\", params = {{ ... }} }} or a "
                         f"list of such tables (applied in order), found {_short_repr(v)}")

    @field_validator("steps")
    @classmethod
    def _steps_limit(cls, n: int) -> int:
        return _at_most(n, MAX_STAGE_STEPS, "prediction steps in one stage", "MAX_STAGE_STEPS")


class TransitionSpec(Strict):
    """The projection from stage i to stage i+1."""

    projection: PluginRef
    exact_shift: bool = False
    #: pin the coarser stage's nodes to multiples of its own dt (multi-rate chains: the finer
    #: stage's length cycles with the phase of t; docs/proof.md, "Multi-rate chains")
    aligned: bool = False


class WindowSpec(Strict):
    """Bounds on named states that hold during a window of absolute time ``t = [t_start, t_end]``.

    A window may bound a state on one side or on both (a comfort band, an obstacle to pass above
    or below); schemes may tighten its rows on both sides. The paper's obstacles are windows.
    """

    name: str | None = None
    t: Interval
    states: dict[str, Interval]
    soft: SoftSpec | None = None

    @field_validator("t")
    @classmethod
    def _ordered_finite(cls, t: Interval) -> Interval:

        if not all(math.isfinite(x) for x in t):
            raise ValueError(f"window times must be finite numbers of seconds, found {list(t)}")
        if t[0] > t[1]:
            raise ValueError(f"window must be [t_start, t_end] with t_start <= t_end, found {list(t)}")
        return t


class TerminalSpec(Strict):
    """The terminal set Z_f of the last stage: typed (bounds by name, optional rows, Euclidean
    balls ``norms`` on named states) or computed.

    With ``compute`` the framework computes Z_f for the last stage's (linear) model inside its
    state set, intersected with the bounds and rows given here:

    - ``"control-invariant"``: the maximal control invariant set under the stage's input set;
    - ``"mpi"``: the maximal positively invariant set of ``x+ = A x + B (u_e + K (x - x_e))``
      (``gain``: ``"lqr"`` from the stage's cost, ``"zero"``, or a matrix), about the
      equilibrium ``about`` (default: the stage cost's reference);
    - ``"equilibrium"``: the single point ``about``.

    ``norms`` (the :class:`NormSpec` table of ``constraints.norms``, on states only) make Z_f an
    intersection with Euclidean balls ``||z[names] - center||_2 <= max`` (second-order cones on
    the last node).
    """

    states: dict[str, Interval] = Field(default_factory=dict)
    state_rows: list[RowSpec] = Field(default_factory=list)
    norms: list[NormSpec] = Field(default_factory=list)
    compute: typing.Literal["control-invariant", "mpi", "equilibrium"] | None = None
    gain: typing.Literal["lqr", "zero"] | list[list[Finite]] = "lqr"
    about: dict[str, Finite] | None = None
    max_iter: int = Field(default=100, ge=1, le=10_000)

    @model_validator(mode="after")
    def _options_need_compute(self) -> TerminalSpec:
        if self.compute is None and (self.about is not None or self.gain != "lqr"):
            raise ValueError("terminal.about and terminal.gain need terminal.compute = "
                             "'mpi' | 'equilibrium' | 'control-invariant'")
        for j, nb in enumerate(self.norms):
            if nb.inputs is not None:
                raise ValueError(f"terminal.norms[{j}] is over inputs {nb.inputs}; a terminal set "
                                 "bounds the final state: give 'states' (the names of the last "
                                 "stage's states the ball is taken over)")
        return self


class TargetSpec(Strict):
    """Where the closed loop should end up (for the summary)."""

    states: dict[str, Finite] = Field(min_length=1)
    tol: float = Field(default=0.05, gt=0, allow_inf_nan=False)


class DisturbanceSpec(Strict):
    """Additive plant disturbance, uniform in a box (for robust first stages).

    The half-widths are checked against the state set's extent when the problem is built.
    """

    states: dict[str, HalfWidth]
    seed: int = Field(default=0, ge=0)


class SimulationSpec(Strict):
    """Closed-loop settings."""

    steps: int = Field(default=40, ge=1)
    t0: Finite = 0.0
    target: TargetSpec | None = None
    disturbance: DisturbanceSpec | None = None

    @field_validator("steps")
    @classmethod
    def _steps_limit(cls, n: int) -> int:
        return _at_most(n, MAX_SIMULATION_STEPS, "closed-loop steps", "MAX_SIMULATION_STEPS")


class BackendSpec(Strict):
    """Which back end and its options."""

    plugin: str = "casadi"
    options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("options")
    @classmethod
    def _no_escape_hatch(cls, options: dict[str, Any]) -> dict[str, Any]:
        if "allow_unsafe" in options:
            raise ValueError("'allow_unsafe' cannot be set by a problem file; whoever runs the "
                             "file decides (--allow-unsafe-options, or allow_unsafe=True in "
                             "Python); remove the key")
        return options


class ProblemSpec(Strict):
    """A whole problem file."""

    name: str
    description: str = ""
    stages: list[StageSpec] = Field(min_length=1)

    @field_validator("stages", mode="before")
    @classmethod
    def _stages_limit(cls, stages: Any) -> Any:
        if isinstance(stages, list):
            _at_most(len(stages), MAX_STAGES, "stages", "MAX_STAGES")
        return stages
    transitions: list[TransitionSpec] = Field(default_factory=list)
    windows: list[WindowSpec] = Field(default_factory=list)
    terminal: TerminalSpec | None = None
    initial: dict[str, float]
    simulation: SimulationSpec = Field(default_factory=SimulationSpec)
    backend: BackendSpec = Field(default_factory=BackendSpec)

    #: the key the file used for its windows (``windows``, or its alias ``obstacles``)
    _window_key: str = PrivateAttr(default="windows")

    @model_validator(mode="wrap")
    @classmethod
    def _windows_alias(cls, data: Any, handler: typing.Callable[[Any], ProblemSpec]) -> ProblemSpec:
        """``[[obstacles]]`` is accepted as an alias of ``[[windows]]`` (not both in one file)."""
        key = "windows"
        if isinstance(data, dict) and "obstacles" in data:
            if "windows" in data:
                raise ValueError("the file gives both [[windows]] and [[obstacles]], which is an "
                                 "alias of [[windows]]; put every time window under [[windows]]")
            data = {("windows" if k == "obstacles" else k): v for k, v in data.items()}
            key = "obstacles"
        spec = handler(data)
        spec._window_key = key
        return spec

    @property
    def window_key(self) -> str:
        """The key the file used for its time windows: ``"windows"`` or ``"obstacles"``."""
        return self._window_key

    @model_validator(mode="after")
    def _chain(self) -> ProblemSpec:
        _at_most(sum(st.steps for st in self.stages), MAX_HORIZON,
                 "prediction steps in the chain (the sum of stages[i].steps)", "MAX_HORIZON")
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


def file_aliases(data: Any) -> dict[str, str]:
    """Top-level fields that ``data`` gives under an alias: ``{"windows": "obstacles"}`` or ``{}``.

    Parameters
    ----------
    data : Any
        The parsed problem file.

    Returns
    -------
    dict of str to str
    """
    if isinstance(data, dict) and "obstacles" in data and "windows" not in data:
        return {"windows": "obstacles"}
    return {}


def format_loc(loc: tuple[Any, ...]) -> str:
    """``('stages', 1, 'cost', 'Q')`` -> ``stages[1].cost.Q``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def validation_error_to_config_error(exc: ValidationError, source: str,
                                     model: type[BaseModel], prefix: tuple[Any, ...] = (),
                                     aliases: dict[str, str] | None = None) -> ConfigError:
    """Turn a pydantic error into one readable :class:`ConfigError` (all problems listed).

    ``aliases`` maps a top-level field to the key the file used for it (``windows`` ->
    ``obstacles``, :func:`file_aliases`), so that the message names what the user wrote.
    """
    lines = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        if loc and loc[0] in (aliases or {}):
            loc = ((aliases or {})[loc[0]], *loc[1:])  # name the key the file used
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
            found_s = _short_repr(found) if not isinstance(found, dict) else "a table"
            lines.append(f"{path}: {err['msg']} (found {found_s})")
    return ConfigError(f"{source}: invalid problem file:\n  " + "\n  ".join(lines))


_REPR = reprlib.Repr()
_REPR.maxlist = _REPR.maxdict = 6
_REPR.maxlevel = 3
_REPR.maxstring = _REPR.maxother = 60


def _short_repr(value: Any) -> str:
    """A short ``repr`` of a value from a file (a huge or deeply shared array stays short)."""
    return _REPR.repr(value)


def _expanded_size(data: Any, limit: int) -> int:
    """How many values ``data`` holds with every shared container counted at each use (as a
    consumer sees it); stops counting beyond ``limit``. ``data`` must be at most
    :data:`MAX_NESTING` deep (checked first), so the recursion is shallow."""
    memo: dict[int, int] = {}

    def size(obj: Any) -> int:
        if not isinstance(obj, (dict, list)):
            return 1
        hit = memo.get(id(obj))
        if hit is not None:
            return hit
        n = 1
        for child in (obj.values() if isinstance(obj, dict) else obj):
            n += size(child)
            if n > limit:
                break
        memo[id(obj)] = n
        return n

    return size(data)


def _nesting_depth(data: Any, limit: int) -> int:
    """Depth of nested tables/arrays in ``data``, counting no further than ``limit + 1``.

    Level by level, each container visited once per level (YAML aliases can share and even
    contain themselves), so neither recursion nor shared sub-trees can blow up.
    """
    level, depth = [data], 0
    while level and depth <= limit:
        nxt: dict[int, Any] = {}
        for obj in level:
            items = obj.values() if isinstance(obj, dict) else obj
            for child in items:
                if isinstance(child, (dict, list)):
                    nxt[id(child)] = child
        depth += 1
        level = list(nxt.values())
    return depth


def _decode(raw: bytes, p: Path) -> str:
    """The text of a problem file, which must be UTF-8 (a UTF-8 byte-order mark is allowed)."""
    for bom, enc in ((b"\xff\xfe", "UTF-16 (little-endian)"), (b"\xfe\xff", "UTF-16 (big-endian)")):
        if raw.startswith(bom):
            raise ConfigError(f"{p}: the file is encoded as {enc} (byte-order mark at byte offset "
                              f"0), expected UTF-8; re-save it as UTF-8.")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            f"{p}: not valid UTF-8: byte 0x{raw[exc.start]:02x} at byte offset {exc.start} "
            f"(line {line}) cannot be decoded ({exc.reason}); problem files must be UTF-8: re-save "
            f"it as UTF-8 (e.g. iconv -f latin1 -t utf-8)."
        ) from None


def load_problem_file(path: str | Path) -> ProblemSpec:
    """Parse and validate a problem file; every failure is a :class:`ConfigError`.

    Parameters
    ----------
    path : str or pathlib.Path
        A ``.toml``, ``.yaml`` or ``.yml`` file, UTF-8, at most :data:`MAX_FILE_BYTES`.

    Returns
    -------
    ProblemSpec

    Raises
    ------
    ConfigError
        Missing or unreadable file, unknown suffix, not UTF-8 (with the byte offset), not valid
        TOML/YAML, nesting deeper than :data:`MAX_NESTING`, or an invalid problem.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".yaml", ".yml"):
        if not p.is_file():
            raise ConfigError(f"{p}: no such problem file; give the path to a .toml or .yaml file.")
        raise ConfigError(f"{p}: unknown file type '{suffix}'; use .toml, .yaml or .yml.")
    try:
        if not p.is_file():
            raise ConfigError(f"{p}: no such problem file; give the path to a .toml or .yaml file.")
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{p}: {size} bytes exceed the limit of {MAX_FILE_BYTES} for a "
                              f"problem file (MAX_FILE_BYTES, {LIMITS_DOC}).")
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the problem file ({exc.strerror}); check the path "
                          f"and its permissions.") from None
    text = _decode(raw, p)
    deep = ConfigError(f"{p}: tables or arrays are nested deeper than the limit of {MAX_NESTING} "
                       f"levels (MAX_NESTING, {LIMITS_DOC}); a problem file needs a few levels.")
    try:
        data = tomllib.loads(text) if suffix == ".toml" else yaml.load(text, Loader=_YAML_LOADER)
    except RecursionError:
        raise deep from None
    except (yaml.YAMLError, ValueError, OverflowError) as exc:  # TOMLDecodeError is a ValueError
        if "maximum nesting depth" in str(exc):  # libyaml's own depth limit (1000 levels)
            raise deep from None
        raise ConfigError(f"{p}: not valid {suffix[1:].upper()}: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a table of keys, found {type(data).__name__}.")
    if _nesting_depth(data, MAX_NESTING) > MAX_NESTING:
        raise deep
    n = _expanded_size(data, MAX_VALUES)
    if n > MAX_VALUES:
        raise ConfigError(f"{p}: the file holds more than {MAX_VALUES} values (MAX_VALUES, "
                          f"{LIMITS_DOC}), counting each use of a YAML alias; a problem file "
                          f"needs a few hundred.")
    try:
        return ProblemSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, str(p), ProblemSpec,
                                               aliases=file_aliases(data)) from None
