"""A fuzzer of problem files: every mutation of the examples is accepted or an mgmpc error.

Each example draws one of the example problem files, applies 0 to 3 structural mutations (drop
a key, add a key, a wrong type, NaN/inf/huge numbers, huge and empty arrays, reversed intervals,
unicode and path-like strings, deep nesting), writes it as TOML or YAML, optionally mutates the
bytes (Latin-1 or UTF-16 encoding, a stray 0xFF, truncation, deeply nested text) and then loads
it, builds its controller and runs two closed-loop steps. The outcome must be "accepted" or an
:class:`~mgmpc.errors.MgmpcError`; any other exception fails the test.

Example counts: ``HYPOTHESIS_PROFILE=ci`` (``make test``) runs :data:`CI_EXAMPLES`, fixed seed;
``HYPOTHESIS_PROFILE=deep`` runs :data:`DEEP_EXAMPLES`. They are split over :data:`SHARDS` tests
(``[shard-k]``, seed ``SEED * SHARDS + k``, the same strategies): one test cannot be split by xdist, and
200 examples in one test left a worker idle while the other finished it. The shards' example
counts add up to the profile's. Counting mode (one shard, seed ``SEED``), for before/after figures:
``MGMPC_FUZZ_RECORD=out.jsonl`` records every outcome instead of failing (with
``MGMPC_FUZZ_EXAMPLES`` and ``MGMPC_FUZZ_SEED``; ``MGMPC_FUZZ_SKIP=K`` resumes after K), e.g.::

    MGMPC_FUZZ_RECORD=/tmp/after.jsonl MGMPC_FUZZ_EXAMPLES=2000 MGMPC_FUZZ_SEED=10 \\
        .venv/bin/python -m pytest tests/framework/test_problem_fuzz.py -k fuzz -q
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import shutil
import signal
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomllib
import yaml
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from mgmpc.build import load
from mgmpc.errors import MgmpcError
from mgmpc.simulation import simulate

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BASES: dict[str, dict[str, Any]] = {
    p.name: tomllib.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*.toml"))
}
CI_EXAMPLES = 200
DEEP_EXAMPLES = 2500
RECORD = os.environ.get("MGMPC_FUZZ_RECORD")
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "dev")
N_EXAMPLES = int(os.environ.get("MGMPC_FUZZ_EXAMPLES", 0)) or {
    "ci": CI_EXAMPLES, "deep": DEEP_EXAMPLES}.get(PROFILE, 30)
SEED = int(os.environ.get("MGMPC_FUZZ_SEED", 0))
SKIP = int(os.environ.get("MGMPC_FUZZ_SKIP", 0))  # counting mode: resume after this many
SAVE = os.environ.get("MGMPC_FUZZ_SAVE")  # counting mode: also save each file here (a corpus)
SHARDS = 1 if RECORD else 8  # counting mode keeps one sequence (SKIP resumes it)
_calls = [0]
_seen: dict[tuple[str, bytes], tuple[str, BaseException | None]] = {}  # outcome by file bytes
SIM_STEPS = 2
TIMEOUT_S = 60  # counting mode only: a mutation that runs longer counts as a hang

# ------------------------------------------------------------------ writing TOML and YAML


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                            "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k), ensure_ascii=False)} = {_toml_value(x)}"
                               for k, x in v.items() if x is not None) + "}"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """``data`` as TOML, every top-level value inline (None, which TOML lacks, is left out)."""
    return "".join(f"{json.dumps(str(k), ensure_ascii=False)} = {_toml_value(v)}\n"
                   for k, v in data.items() if v is not None)


# ------------------------------------------------------------------ mutations

# libyaml's emitter where PyYAML has it: the pure-Python one spent most of the generation time on
# the huge arrays (40 000 numbers); both write valid YAML of the same data
_YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path into ``data`` (dict keys and list indices), depth first: the order of
    :func:`_n_paths` and :func:`_path_at`, which :func:`structural` uses instead of this list."""
    out = []
    for k, v in _children(data):
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


def _children(data: Any) -> Any:
    return data.items() if isinstance(data, dict) else enumerate(data) \
        if isinstance(data, list) else ()


def _n_paths(data: Any, sizes: dict[int, int]) -> int:
    """``len(_paths(data))`` without building the paths; ``sizes`` caches it by ``id`` (a
    mutation can repeat one list, e.g. ``[[1.0] * 200] * 200``) while ``data`` is unchanged."""
    if id(data) not in sizes:
        values = data.values() if isinstance(data, dict) else data \
            if isinstance(data, list) else ()
        sizes[id(data)] = len(values) + sum(_n_paths(v, sizes) for v in values
                                            if isinstance(v, (dict, list)))
    return sizes[id(data)]


def _path_at(data: Any, i: int, sizes: dict[int, int]) -> tuple:
    """``_paths(data)[i]``, walking down to it (``sizes`` as in :func:`_n_paths`)."""
    path: tuple = ()
    while True:
        for k, v in _children(data):
            if i == 0:
                return (*path, k)
            i -= 1
            n = _n_paths(v, sizes) if isinstance(v, (dict, list)) else 0
            if i < n:
                path, data = (*path, k), v
                break
            i -= n


def _get(data: Any, path: tuple) -> Any:
    for k in path:
        data = data[k]
    return data


DEEP = "@@deep:"


def _deep_text(text: str, suffix: str) -> str:
    """Expand the placeholders of deep values into nested arrays or tables, as text."""
    import re

    def expand(m: re.Match[str]) -> str:
        n, table = int(m.group(1)), m.group(2) == "1"
        opener = ("{a = " if suffix == ".toml" else "{a: ") if table else "["
        return opener * n + "1" + ("}" if table else "]") * n

    return re.sub(r"['\"]?" + re.escape(DEEP) + r"(\d+):([01])['\"]?", expand, text)


def _nested(depth: int, table: bool) -> Any:
    v: Any = 1.0
    for _ in range(depth):
        v = {"a": v} if table else [v]
    return v


NUMBERS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, 10**30, -1, 0, -0.0, 1e-320,
           2**63, 0.5, 3]
STRINGS = ["", "../escaped", "/tmp/abs", "ü", "💥", "\u202eevil", "a" * 300, "1e9", "nan",
           "casadi", "qp", "os.system", "mgmpc:app", "true"]
KEYS = ["stpes", "allow_unsafe", "__class__", "ü", "jit", "ipopt.output_file", "steps",
        "options", "seed", "t0", "plugin", "params", "", "x" * 100]


@st.composite
def value_mutation(draw: st.DrawFn, old: Any) -> tuple[Any, str]:
    kind = draw(st.sampled_from(["number", "string", "type", "empty", "huge", "deep",
                                 "reverse", "scale"]))
    if kind == "number":
        v = draw(st.sampled_from(NUMBERS))
    elif kind == "string":
        v = draw(st.one_of(st.sampled_from(STRINGS), st.text(max_size=20)))
    elif kind == "type":
        v = draw(st.sampled_from([True, None, {}, [], {"a": 1}, [[1.0, 2.0]], "x", 7]))
    elif kind == "empty":
        v = draw(st.sampled_from([[], {}, "", [[]]]))
    elif kind == "huge":
        v = draw(st.sampled_from([[0.1] * 10_000, [[1.0] * 200] * 200,
                                  {f"k{i}": 1.0 for i in range(2000)}]))
    elif kind == "deep":  # beyond 40 levels: a placeholder, expanded in the text (see _deep_text)
        n, table = draw(st.sampled_from([40, 300, 3000])), draw(st.booleans())
        v = _nested(n, table) if n <= 40 else f"{DEEP}{n}:{int(table)}"
    elif kind == "reverse" and isinstance(old, list):
        v = list(reversed(old))
    elif kind == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
        v = old * draw(st.sampled_from([-1, 0, 1e6, 1e300, 0.5]))
        v = int(v) if isinstance(old, int) and math.isfinite(v) else v
    else:
        v = draw(st.sampled_from(NUMBERS))
    return v, kind


@st.composite
def structural(draw: st.DrawFn, data: dict[str, Any]) -> str:
    """Mutate ``data`` in place at a random path; a description."""
    # a path drawn by its index in _paths(data): the same draw as sampled_from(_paths(data)) (a
    # range is sampled like the list, with the same label), without building every path of the
    # huge arrays that an earlier mutation may have put in
    sizes: dict[int, int] = {}
    n_paths = _n_paths(data, sizes)
    op = draw(st.sampled_from(["drop", "add", "value", "value", "value"]))
    path = _path_at(data, draw(st.sampled_from(range(n_paths))), sizes) if n_paths else ()
    parent = _get(data, path[:-1]) if path else data
    if op == "drop" and path:
        del parent[path[-1]]
        return f"drop {path}"
    if op == "add":
        target = _get(data, path) if path else data
        if not isinstance(target, dict):
            target = parent if isinstance(parent, dict) else data
        key = draw(st.one_of(st.sampled_from(KEYS), st.text(max_size=10)))
        v, kind = draw(value_mutation(None))
        target[key] = v
        return f"add {key!r} ({kind}) under {path}"
    if not path:
        return "none"
    v, kind = draw(value_mutation(parent[path[-1]]))
    parent[path[-1]] = v
    return f"value {path} <- {kind}"


@st.composite
def byte_mutation(draw: st.DrawFn, raw: bytes, suffix: str) -> tuple[bytes, str]:
    kind = draw(st.sampled_from(["none"] * 6 + ["latin1", "utf16", "ff", "truncate", "deep-text",
                                                 "flip"]))
    if kind == "latin1":
        return raw.decode().replace('"', '"é', 1).encode("latin-1", "replace"), kind
    if kind == "utf16":
        return raw.decode().encode("utf-16"), kind
    if kind == "ff":
        i = draw(st.integers(0, len(raw)))
        return raw[:i] + b"\xff" + raw[i:], kind
    if kind == "truncate":
        return raw[: draw(st.integers(0, len(raw)))], kind
    if kind == "deep-text":
        n = draw(st.sampled_from([50, 500, 5000]))
        opener, closer = draw(st.sampled_from([("[", "]"), ("{a = ", "}") if suffix == ".toml"
                                               else ("{a: ", "}")]))
        sep = " = " if suffix == ".toml" else ": "
        return raw + f"\ndeep{sep}{opener * n}1{closer * n}\n".encode(), f"{kind} {n}"
    if kind == "flip" and raw:
        i = draw(st.integers(0, len(raw) - 1))
        b = draw(st.integers(0, 255))
        return raw[:i] + bytes([b]) + raw[i + 1:], kind
    return raw, "none"


#: An unmutated example's text per (name, suffix), written once (it is drawn often)
_TEXTS: dict[tuple[str, str], str] = {}


@st.composite
def mutated_problem(draw: st.DrawFn) -> tuple[str, bytes, list[str]]:
    """``(suffix, bytes, what was done)``: a mutated example problem file."""
    name = draw(st.sampled_from(sorted(BASES)))
    what = [name]
    n_mutations = draw(st.integers(0, 3))
    data = copy.deepcopy(BASES[name]) if n_mutations else BASES[name]  # read only when unmutated
    for _ in range(n_mutations):
        what.append(draw(structural(data)))
    suffix = draw(st.sampled_from([".toml", ".yaml"]))
    key = (name, suffix)
    if n_mutations or key not in _TEXTS:
        text = to_toml(data) if suffix == ".toml" else yaml.dump(data, Dumper=_YAML_DUMPER,
                                                                 allow_unicode=True)
        text = _deep_text(text, suffix)
        if not n_mutations:
            _TEXTS[key] = text
    text = text if n_mutations else _TEXTS[key]
    raw, kind = draw(byte_mutation(text.encode("utf-8"), suffix))
    what.append(f"{suffix} bytes: {kind}")
    return suffix, raw, what


# ------------------------------------------------------------------ running one file


class _HangError(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise _HangError


#: The directory each file is written to, alone (emptied after every file): one directory for
#: the process instead of one per file, whose removal cost about 4 ms of waiting each
_WORKDIR = tempfile.TemporaryDirectory(prefix="mgmpc-fuzz-")


def _empty(d: Path) -> None:
    for p in d.iterdir():
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def outcome(suffix: str, raw: bytes) -> tuple[str, BaseException | None]:
    """``("accepted" | "mgmpc error" | "other: <type>", exception)`` for one file."""
    d = Path(_WORKDIR.name)
    _empty(d)
    f = d / f"problem{suffix}"
    f.write_bytes(raw)
    try:
        try:
            built = load(f)
            ctrl = built.controller()
            n = min(SIM_STEPS, built.spec.simulation.steps)
            res = simulate(ctrl, built.x0, n, t0=built.spec.simulation.t0, target=built.target,
                           disturbance=built.disturbance(), record_predictions=False,
                           on_infeasible="stop")
            json.dumps(res.summary(), default=float)
            return "accepted", None
        except MgmpcError as exc:
            return "mgmpc error", exc
        except _HangError as exc:
            return f"other: hang > {TIMEOUT_S} s", exc
        except Exception as exc:  # noqa: BLE001 - what the fuzzer is looking for
            return f"other: {type(exc).__name__}", exc
    finally:
        _empty(d)


def _shard_examples(shard: int) -> int:
    """Shard ``shard``'s part of :data:`N_EXAMPLES` (the parts add up to it)."""
    return N_EXAMPLES // SHARDS + (shard < N_EXAMPLES % SHARDS)


def _check_case(case: tuple[str, bytes, list[str]]) -> None:
    """One drawn file: accepted or an mgmpc error (counting mode: recorded instead)."""
    suffix, raw, what = case
    _calls[0] += 1
    if SAVE:
        Path(SAVE, f"{_calls[0]:05d}{suffix}").write_bytes(raw)
    if RECORD and _calls[0] <= SKIP:  # generated (the sequence stays the same), not run
        return
    if RECORD:
        old = signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(TIMEOUT_S)
    try:
        # the same bytes have the same outcome: a file met before (mostly an unmutated example,
        # which hypothesis draws often) is not loaded, built and simulated again
        key = (suffix, hashlib.sha256(raw).digest())
        if RECORD or key not in _seen:
            _seen[key] = outcome(suffix, raw)
        result, exc = _seen[key]
    finally:
        if RECORD:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, old)
    if RECORD:
        with open(RECORD, "a") as fh:
            fh.write(json.dumps({"outcome": result, "what": what,
                                 "error": None if exc is None else f"{type(exc).__name__}: {str(exc)[:300]}"}) + "\n")
        return
    assert not result.startswith("other"), f"{result} for {what}: {exc!r}"


@pytest.mark.slow
@pytest.mark.parametrize("shard", range(SHARDS), ids=[f"shard-{k}" for k in range(SHARDS)])
def test_fuzz_problem_files_give_mgmpc_errors_only(shard: int) -> None:
    """:data:`N_EXAMPLES` mutated files in :data:`SHARDS` parts, each its own seeded search."""
    fuzz = seed(SEED * SHARDS + shard)(settings(
        max_examples=_shard_examples(shard), deadline=None, print_blob=True,
        suppress_health_check=list(HealthCheck),
        **({"database": None, "derandomize": False} if RECORD else {}),
    )(given(case=mutated_problem())(_check_case)))
    fuzz()


def test_the_shards_add_up_to_the_profiles_examples() -> None:
    assert sum(_shard_examples(k) for k in range(SHARDS)) == N_EXAMPLES
    assert min(_shard_examples(k) for k in range(SHARDS)) == N_EXAMPLES // SHARDS  # balanced


def summarise(path: str) -> Counter[str]:
    """Counts by outcome of a counting run (``MGMPC_FUZZ_RECORD`` or :func:`replay`)."""
    with open(path) as fh:
        return Counter(json.loads(line)["outcome"] for line in fh)


def replay(corpus: str, out: str) -> Counter[str]:
    """Run every file of a saved corpus (``MGMPC_FUZZ_SAVE``) through :func:`outcome`, recording
    to ``out`` (JSON lines, resumable): the same mutations for two versions of the code, e.g.::

        python -c "import sys; sys.path.insert(0, 'tests/framework'); import test_problem_fuzz as f;
                   print(f.replay('/tmp/corpus', '/tmp/out.jsonl'))"
    """
    done = set()
    if os.path.exists(out):
        with open(out) as fh:
            done = {json.loads(line)["file"] for line in fh}
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for f in sorted(Path(corpus).iterdir()):
            if f.name in done:
                continue
            signal.alarm(TIMEOUT_S)
            try:
                result, exc = outcome(f.suffix, f.read_bytes())
            finally:
                signal.alarm(0)
            with open(out, "a") as fh:
                fh.write(json.dumps({"file": f.name, "outcome": result, "error": None if exc is None
                                     else f"{type(exc).__name__}: {str(exc)[:300]}"}) + "\n")
    finally:
        signal.signal(signal.SIGALRM, old)
    return summarise(out)


def test_writer_round_trips_the_examples() -> None:
    """The fuzzer's TOML writer is faithful: every example reads back equal (so the mutations,
    not the writer, decide the outcome)."""
    for name, data in BASES.items():
        assert tomllib.loads(to_toml(data)) == data, name
    assert np.isnan(tomllib.loads(to_toml({"x": math.nan}))["x"])


def test_a_path_drawn_by_index_is_the_path_of_the_list() -> None:
    """:func:`structural` draws an index and walks to it: the same path as indexing the list of
    :func:`_paths` (so the fuzzer draws what it drew when it sampled that list)."""
    shared = [[1.0, {"b": [2, 3]}]] * 3
    docs = [*BASES.values(), {"a": shared, "c": {}, "d": [[]], "e": _nested(40, True)}, [], {}]
    for data in docs:
        sizes: dict[int, int] = {}
        paths = _paths(data)
        assert _n_paths(data, sizes) == len(paths)
        assert [_path_at(data, i, sizes) for i in range(len(paths))] == paths
    assert _n_paths({"a": shared}, {}) == 1 + 3 * (1 + 5)  # a; 3 x (the entry, its 5 paths)
