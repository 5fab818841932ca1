"""Campaigns: many disturbed closed loops of one problem file as tasks on dask.distributed.

A campaign is a list of runs (:func:`plan_runs`): ``runs`` closed loops at every point of the
sweep grid (``--sweep stages[0].model.params.m=0.4:0.6:3``), each with its own seed derived
from the campaign seed and the run index by :class:`numpy.random.SeedSequence`, so run ``i``
draws the same disturbances on any machine, in any order and after a resume.

Every run is a task (:func:`run_task`) that returns one row; the client writes the row as one
Parquet file ``run-NNNNNN.parquet`` (atomic rename) the moment it arrives, so a crash or Ctrl-C
loses nothing and ``--resume`` skips the run indices that have a file. A run that raises becomes
a row with ``status = "error"``. The columns are :func:`schema` (version
:data:`SCHEMA_VERSION`, documented in docs/campaigns.md); :func:`summarise` reads them back.
"""

from __future__ import annotations

import difflib
import json
import os
import re
import socket
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc.errors import ConfigError, MgmpcError
from mgmpc.outputs import check_output_dir, output_file, slug, write_bytes_atomic, write_json

__all__ = ["SCHEMA_VERSION", "schema", "Sweep", "RunSpec", "CampaignSpec", "parse_sweep",
           "plan_runs", "run_task", "run_campaign", "read_rows", "summarise", "MAX_CAMPAIGN_RUNS",
           "realisation_box"]

#: Version of the row columns; bumped whenever a column changes meaning or is removed.
SCHEMA_VERSION = 1

#: Most runs one campaign plans (runs times the sweep grid).
MAX_CAMPAIGN_RUNS = 1_000_000

_ROW_FILE = re.compile(r"^run-(\d{6,})\.parquet$")
MANIFEST = "campaign.json"


def schema() -> Any:
    """The pyarrow schema of a row (version :data:`SCHEMA_VERSION`; docs/campaigns.md)."""
    import pyarrow as pa

    return pa.schema([
        ("schema_version", pa.int32()),
        ("run", pa.int64()),
        ("seed", pa.int64()),
        ("disturbance", pa.string()),
        ("params", pa.string()),  # JSON object: swept key path -> value
        ("status", pa.string()),  # "ok", "stopped" (a step without an input), "error"
        ("error_type", pa.string()),
        ("error_message", pa.string()),
        ("steps", pa.int32()),
        ("steps_planned", pa.int32()),
        ("target_reached", pa.bool_()),
        ("steps_to_target", pa.int32()),
        ("max_violation", pa.float64()),
        ("violations", pa.string()),  # JSON object: constraint -> largest violation
        ("infeasible_steps", pa.int32()),  # steps without an input (the loop stops at the first)
        ("stopped_at", pa.int32()),
        ("steps_not_run", pa.int32()),
        ("fallbacks", pa.int32()),
        ("rejected_answers", pa.int32()),
        ("solve_times_s", pa.list_(pa.float64())),
        ("max_disturbance", pa.float64()),
        ("closed_loop_cost", pa.float64()),
        ("wall_time_s", pa.float64()),
        ("worker", pa.string()),
    ])


# ---------------------------------------------------------------------------- sweeps
@dataclass(frozen=True)
class Sweep:
    """One swept key path and its values (``NAME=a:b:n`` is ``n`` values from ``a`` to ``b``)."""

    path: str
    values: tuple[float, ...]


def parse_sweep(text: str) -> Sweep:
    """Parse ``NAME=a:b:n`` (``n`` evenly spaced values, ``a`` and ``b`` included).

    Parameters
    ----------
    text : str
        For example ``stages[0].model.params.m=0.4:0.6:3``.

    Returns
    -------
    Sweep

    Raises
    ------
    ConfigError
        Not of that form, non-finite bounds, or ``n`` not an integer >= 1.
    """
    name, sep, rng = str(text).partition("=")
    parts = rng.split(":")
    fix = "write NAME=a:b:n, e.g. stages[0].model.params.m=0.4:0.6:3"
    if not sep or not name.strip() or len(parts) != 3:
        raise ConfigError(f"--sweep {text!r}: expected NAME=a:b:n, found {text!r}; {fix}.")
    try:
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f"--sweep {text!r}: a and b must be numbers, found {parts[0]!r} and "
                          f"{parts[1]!r}; {fix}.") from None
    if not (np.isfinite(a) and np.isfinite(b)):
        raise ConfigError(f"--sweep {text!r}: a and b must be finite, found {a} and {b}; {fix}.")
    if not re.fullmatch(r"[1-9]\d{0,5}", parts[2].strip()):
        raise ConfigError(f"--sweep {text!r}: n must be an integer from 1 to 999999, found "
                          f"{parts[2]!r}; {fix}.")
    n = int(parts[2])
    values = (a,) if n == 1 else tuple(float(v) for v in np.linspace(a, b, n))
    return Sweep(name.strip(), values)


_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def _split_path(path: str) -> list[str | int]:
    """``stages[0].model.params.m`` -> ``['stages', 0, 'model', 'params', 'm']``."""
    out: list[str | int] = []
    for piece in path.split("."):
        m = _PART.fullmatch(piece)
        if m is None:
            raise ConfigError(f"--sweep {path}: {piece!r} is not a key or key[index]; write e.g. "
                              f"stages[0].model.params.m.")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def set_key_path(data: dict[str, Any], path: str, value: float) -> None:
    """Set ``value`` at ``path`` in the raw problem ``data``; the last key may be new.

    Parameters
    ----------
    data : dict
        A problem file as plain data (``ProblemSpec.model_dump``).
    path : str
        Dotted key path with list indices (``stages[0].model.params.m``).
    value : float
        The value to set.

    Raises
    ------
    ConfigError
        A key or index on the way that does not exist (the message gives the closest key).
    """
    parts = _split_path(path)
    node: Any = data
    where = ""
    for i, key in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(key, int):
            if not isinstance(node, list) or key >= len(node):
                n = len(node) if isinstance(node, list) else 0
                raise ConfigError(f"--sweep {path}: {where or 'top level'} has no item [{key}] "
                                  f"(it has {n}); use an index below {n}.")
        else:
            if not isinstance(node, dict) or (key not in node and not last):
                keys = list(node) if isinstance(node, dict) else []
                close = difflib.get_close_matches(key, keys, n=1, cutoff=0.5)
                fix = f"did you mean '{close[0]}'?" if close else f"keys there: {', '.join(keys) or 'none'}"
                raise ConfigError(f"--sweep {path}: {where or 'top level'} has no key '{key}'; {fix}")
            if last and not isinstance(node, dict):
                raise ConfigError(f"--sweep {path}: {where} is not a table.")
        if last:
            node[key] = value
        else:
            node = node[key]
            where += f"[{key}]" if isinstance(key, int) else (f".{key}" if where else key)


# ---------------------------------------------------------------------------- planning
@dataclass(frozen=True)
class RunSpec:
    """One closed loop of a campaign: its index, seed and swept values."""

    run: int
    seed: int
    params: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class CampaignSpec:
    """What every task needs besides its :class:`RunSpec` (small and picklable)."""

    file: str
    disturbance: str = "uniform"
    backend: str | None = None
    steps: int | None = None
    allow_unsafe: bool = False
    seed: int = 0
    runs: int = 1
    sweeps: tuple[Sweep, ...] = field(default=())

    def manifest(self) -> dict[str, Any]:
        """The campaign's identity, written to ``campaign.json`` and compared on ``--resume``."""
        return {"schema_version": SCHEMA_VERSION, "file": self.file, "disturbance": self.disturbance,
                "backend": self.backend, "steps": self.steps, "seed": self.seed, "runs": self.runs,
                "sweeps": [{"path": s.path, "values": list(s.values)} for s in self.sweeps]}


def plan_runs(spec: CampaignSpec) -> list[RunSpec]:
    """``spec.runs`` runs at every point of the sweep grid, run indices ``0 .. N-1``.

    Run ``i`` gets the seed ``SeedSequence(spec.seed, spawn_key=(i,))`` (as a 63-bit integer), so
    it does not depend on how many runs there are or where they are executed.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign.

    Returns
    -------
    list of RunSpec

    Raises
    ------
    ConfigError
        More than :data:`MAX_CAMPAIGN_RUNS` runs.
    """
    grid = list(product(*[[(s.path, v) for v in s.values] for s in spec.sweeps])) or [()]
    total = spec.runs * len(grid)
    if total > MAX_CAMPAIGN_RUNS:
        raise ConfigError(f"campaign: {spec.runs} runs x {len(grid)} sweep points = {total} runs "
                          f"exceed the limit of {MAX_CAMPAIGN_RUNS} (MAX_CAMPAIGN_RUNS); run fewer.")
    out = []
    for g, point in enumerate(grid):
        for r in range(spec.runs):
            i = g * spec.runs + r
            ss = np.random.SeedSequence(spec.seed, spawn_key=(i,))
            out.append(RunSpec(i, int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1)), tuple(point)))
    return out


# ---------------------------------------------------------------------------- the task
_LOCAL = threading.local()  # per worker thread: the built problem and controller in use


def _swept_spec(file: str, params: tuple[tuple[str, float], ...]) -> tuple[Path, Any]:
    """The problem file ``file`` with the swept values ``params`` set, validated again."""
    from pydantic import ValidationError

    from mgmpc.build import resolve_problem_path
    from mgmpc.config import ProblemSpec, load_problem_file, validation_error_to_config_error

    path = resolve_problem_path(file)
    problem_spec = load_problem_file(path)
    if not params:
        return path, problem_spec
    raw = problem_spec.model_dump(mode="python", by_alias=True, exclude_unset=True)
    for p, v in params:
        set_key_path(raw, p, v)
    try:
        return path, ProblemSpec.model_validate(raw)
    except ValidationError as exc:
        raise validation_error_to_config_error(
            exc, f"{path} with --sweep {', '.join(f'{p}={v:g}' for p, v in params)}",
            ProblemSpec) from None


def _built(spec: CampaignSpec, params: tuple[tuple[str, float], ...]) -> tuple[Any, Any, Any]:
    """(built problem, controller, disturbance half-widths) for one sweep point, cached."""
    key = (spec.file, spec.backend, spec.allow_unsafe, params)
    cache: dict[tuple[Any, ...], Any] = _LOCAL.__dict__.setdefault("cache", {})
    if key not in cache:
        from mgmpc.build import _disturbance_half_width, build_problem

        path, problem_spec = _swept_spec(spec.file, params)
        built = build_problem(problem_spec, source=str(path), allow_unsafe=spec.allow_unsafe)
        half = _disturbance_half_width(problem_spec, built.problem.stages[0], str(path))
        if half is None:
            half = realisation_box(built)
        if half is None:
            raise ConfigError(f"{path}: a campaign needs the assumed disturbance set: add "
                              f"[simulation] disturbance = {{ states = {{ NAME = half-width }} }} "
                              f"to the file (or use a scenario tree, whose realisations span it).")
        cache.clear()  # one sweep point at a time per worker keeps memory flat
        cache[key] = (built, built.controller(spec.backend), half)
    return cache[key]


def realisation_box(built: Any) -> np.ndarray | None:
    """Half-widths of the box spanned by a first-stage scenario tree's realisations (the set the
    tree assumes), or None without a tree. A campaign uses it when the file declares no
    ``[simulation] disturbance``.

    Parameters
    ----------
    built : BuiltProblem
        The built problem.

    Returns
    -------
    numpy.ndarray or None
        ``max_j |d_j|`` per state of the first stage's model.
    """
    nx = built.problem.first_model.nx
    ds = [np.asarray(s.disturbance, float).reshape(nx, -1)
          for s in built.problem.graph().segments
          if s.disturbance is not None and s.model.nx == nx and s.stage == 0]
    if not ds:
        return None
    half = np.max(np.abs(np.hstack(ds)), axis=1)
    return half if np.any(half > 0) else None


def _base_row(spec: CampaignSpec, run: RunSpec) -> dict[str, Any]:
    return {"schema_version": SCHEMA_VERSION, "run": run.run, "seed": run.seed,
            "disturbance": spec.disturbance, "params": json.dumps(dict(run.params)),
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def run_task(spec: CampaignSpec, run: RunSpec) -> dict[str, Any]:
    """One closed loop of the campaign as one row (an error row if anything raises).

    Parameters
    ----------
    spec : CampaignSpec
        The campaign.
    run : RunSpec
        Which run.

    Returns
    -------
    dict
        The row, with the columns of :func:`schema`.
    """
    from mgmpc.disturbances import disturbance_from_name
    from mgmpc.simulation import simulate

    row = _base_row(spec, run)
    t0 = time.perf_counter()
    try:
        built, ctrl, half = _built(spec, run.params)
        n = spec.steps if spec.steps is not None else built.spec.simulation.steps
        sampler = disturbance_from_name(spec.disturbance, half, seed=run.seed)
        res = simulate(ctrl, built.x0, n, t0=built.spec.simulation.t0, target=built.target,
                       disturbance=sampler, record_predictions=False, on_infeasible="stop")
        s = res.summary()
        d = res.realised_disturbances()
        stopped = res.failure is not None
        row.update({
            "status": "stopped" if stopped else "ok",
            "error_type": res.failure["error"] if stopped else None,
            "error_message": res.failure["message"] if stopped else None,
            "steps": s["steps"], "steps_planned": n, "target_reached": s["target_reached"],
            "steps_to_target": s["steps_to_target"], "max_violation": s["max_violation"],
            "violations": json.dumps(s["largest_violation"]),
            "infeasible_steps": int(stopped),
            "stopped_at": res.failure["k"] if stopped else None,
            "steps_not_run": n - s["steps"],
            "fallbacks": s["fallbacks"], "rejected_answers": s["rejected_answers"],
            "solve_times_s": res.solve_times().tolist(),
            "max_disturbance": float(np.abs(d).max(initial=0.0)),
            "closed_loop_cost": s["closed_loop_cost"],
        })
    except Exception as exc:  # a run that raises is a row, not the end of the campaign
        msg = str(exc) if isinstance(exc, MgmpcError) else "".join(
            traceback.format_exception_only(type(exc), exc)).strip()
        row.update({"status": "error", "error_type": type(exc).__name__, "error_message": msg})
    row["wall_time_s"] = time.perf_counter() - t0
    return row


# ---------------------------------------------------------------------------- rows on disk
def row_path(out: Path, run: int) -> Path:
    """The Parquet file of run ``run`` inside ``out``."""
    return output_file(out, f"run-{run:06d}.parquet")


def write_row(out: Path, row: dict[str, Any]) -> Path:
    """Write one row as its own Parquet file, atomically (temporary file and rename).

    Parameters
    ----------
    out : pathlib.Path
        The campaign directory.
    row : dict
        A row from :func:`run_task`.

    Returns
    -------
    pathlib.Path
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    sch = schema()
    table = pa.Table.from_pylist([{k: row.get(k) for k in sch.names}], schema=sch)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return write_bytes_atomic(row_path(out, int(row["run"])), sink.getvalue().to_pybytes())


def finished_runs(out: Path) -> set[int]:
    """Run indices that have a row file in ``out``."""
    if not out.is_dir():
        return set()
    return {int(m.group(1)) for p in out.iterdir() if (m := _ROW_FILE.match(p.name))}


def read_rows(out: str | Path) -> list[dict[str, Any]]:
    """Every row of a campaign directory, ordered by run index.

    Parameters
    ----------
    out : str or pathlib.Path
        The campaign directory (with ``run-*.parquet`` files).

    Returns
    -------
    list of dict
    """
    import pyarrow.parquet as pq

    d = Path(out)
    rows: list[dict[str, Any]] = []
    for run in sorted(finished_runs(d)):
        rows.extend(pq.read_table(row_path(d, run)).to_pylist())
    return rows


def campaign_dir(out: str | Path, file: str) -> Path:
    """``out/<slug of the problem file's stem>``, the directory of one campaign's rows."""
    return output_file(Path(out), slug(Path(file).stem, default="campaign"))


def _check_manifest(out: Path, spec: CampaignSpec, resume: bool) -> None:
    """Write ``campaign.json``; on resume it must match the campaign being resumed."""
    path = output_file(out, MANIFEST)
    have = finished_runs(out)
    if path.exists() and (have or resume):
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: cannot read the campaign manifest ({exc}); remove the "
                              f"directory or give another --out.") from None
        if resume and old != json.loads(json.dumps(spec.manifest())):
            diff = sorted(k for k in set(old) | set(spec.manifest())
                          if old.get(k) != json.loads(json.dumps(spec.manifest())).get(k))
            raise ConfigError(f"{out}: --resume of a different campaign: {', '.join(diff)} differ "
                              f"from {path}; use the same options or another --out.")
    if have and not resume:
        raise ConfigError(f"{out}: holds {len(have)} row(s) of a campaign; pass --resume to "
                          f"continue it, or give another --out.")
    write_json(path, spec.manifest(), indent=2)


# ---------------------------------------------------------------------------- the client
def run_campaign(spec: CampaignSpec, out: str | Path, *, resume: bool = False,
                 scheduler: str | None = None, workers: int = 2,
                 on_row: Callable[[dict[str, Any]], None] | None = None,
                 on_plan: Callable[[int, int], None] | None = None,
                 client: Any = None) -> Path:
    """Run the campaign on dask.distributed, one Parquet row file per finished run.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign.
    out : str or pathlib.Path
        The directory of this campaign's rows (created; see :func:`campaign_dir`).
    resume : bool
        Skip the runs that already have a row; otherwise ``out`` must hold no rows.
    scheduler : str, optional
        Address of a running ``dask scheduler`` (``tcp://host:8786``); default: a LocalCluster.
    workers : int
        Worker processes of the LocalCluster (one thread each); ignored with ``scheduler``.
    on_row : callable, optional
        Called with every row as it is written (progress bars).
    on_plan : callable, optional
        Called once with (runs in the campaign, runs already done).
    client : distributed.Client, optional
        Use this client (tests); neither a cluster is started nor the client closed.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ConfigError
        Bad options, an unusable ``out``, rows of another campaign in ``out``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"campaign: workers must be an integer >= 1, found {workers!r}.")
    d = check_output_dir(out, "--out")
    runs = plan_runs(spec)
    _validate_sweep_points(spec, runs)
    _check_manifest(d, spec, resume)
    done = finished_runs(d)
    todo = [r for r in runs if r.run not in done]
    if on_plan is not None:
        on_plan(len(runs), len(runs) - len(todo))
    if not todo:
        return d
    from distributed import as_completed

    from mgmpc.cluster import dask_client

    with dask_client(scheduler, workers, client) as client:
        # dask treats equal keys as the same task: one token per campaign call, so two
        # campaigns on one client (or a resume) never share a result
        token = uuid.uuid4().hex[:12]
        futures = client.map(run_task, [spec] * len(todo), todo, pure=False, retries=2,
                             key=[f"mgmpc-run-{r.run}-{token}" for r in todo])
        by_key = {f.key: r for f, r in zip(futures, todo, strict=True)}
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as exc:  # the task never returned: e.g. its workers kept dying
                row = {**_base_row(spec, by_key[fut.key]), "status": "error",
                       "error_type": type(exc).__name__, "error_message": str(exc), "worker": None}
            write_row(d, row)
            if on_row is not None:
                on_row(row)
            fut.release()
    return d


def _validate_sweep_points(spec: CampaignSpec, runs: Iterable[RunSpec]) -> None:
    """Every sweep point's key paths exist and give a valid problem file (before any task)."""
    for params in {r.params for r in runs if r.params}:
        _swept_spec(spec.file, params)


# ---------------------------------------------------------------------------- summary
def summarise(rows: list[dict[str, Any]], tol: float = 1e-6) -> dict[str, Any]:
    """The campaign's summary figures.

    Parameters
    ----------
    rows : list of dict
        From :func:`read_rows`.
    tol : float
        Violations above this count as violations (the solver tolerance).

    Returns
    -------
    dict
        ``runs``, ``ok``, ``stopped``, ``errors``, ``target_fraction``, ``runs_violating``,
        ``largest_violation`` (per constraint), ``infeasible_steps``, ``fallbacks``,
        ``solve_time_quantiles_s`` (50, 95, 99, max over every step of every run), ``by_params``
        (target fraction per sweep point) and ``errors_by_type``.
    """
    sim = [r for r in rows if r["status"] != "error"]
    worst: dict[str, float] = {}
    for r in sim:
        for k, v in json.loads(r["violations"] or "{}").items():
            worst[k] = max(worst.get(k, 0.0), float(v))
    st = np.array([t for r in sim for t in (r["solve_times_s"] or [])])
    q = {f"p{p}": float(np.percentile(st, p)) for p in (50, 95, 99)} if st.size else {}
    if st.size:
        q["max"] = float(st.max())
    by: dict[str, list[int]] = {}
    for r in sim:
        b = by.setdefault(r["params"], [0, 0])
        b[0] += 1
        b[1] += bool(r["target_reached"])
    errors: dict[str, int] = {}
    for r in rows:
        if r["status"] == "error":
            errors[r["error_type"]] = errors.get(r["error_type"], 0) + 1
    return {
        "runs": len(rows),
        "ok": sum(r["status"] == "ok" for r in rows),
        "stopped": sum(r["status"] == "stopped" for r in rows),
        "errors": len(rows) - len(sim),
        "target_fraction": (sum(bool(r["target_reached"]) for r in sim) / len(sim)) if sim else float("nan"),
        "runs_violating": sum((r["max_violation"] or 0.0) > tol for r in sim),
        "violation_tolerance": tol,
        "largest_violation": worst,
        "infeasible_steps": sum(r["infeasible_steps"] or 0 for r in sim),
        "fallbacks": sum(r["fallbacks"] or 0 for r in sim),
        "solve_time_quantiles_s": q,
        "by_params": {k: {"runs": n, "target_fraction": hit / n} for k, (n, hit) in by.items()},
        "errors_by_type": errors,
    }
