"""``mgmpc check --scheduler``: the obligations of one problem file as dask.distributed tasks.

Each obligation is one task that loads the problem file by path on its worker (a LocalCluster
shares this machine's files; a real cluster needs the file at the same path on every worker, as
campaigns do) and runs :func:`~mgmpc.proofs.runner.check_problem` for that obligation alone, with
the same ``examples`` and ``seed``. Recursive feasibility runs on the client instead, and its exact
LPs are spread: the activity patterns of the time windows are cut into consecutive chunks, one task
per chunk and candidate family (:func:`~mgmpc.proofs.feasibility.family_check`), merged by
:func:`~mgmpc.proofs.feasibility_exact.merge_results` into what one loop over all patterns gives.
An obligation's verdict depends only on the problem, its own method and the seed, so the verdicts
are those of a local run; only the times differ. Verdicts are returned in the obligations' order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mgmpc.proofs.runner import DEFAULT_EXAMPLES, DEFAULT_SEED, _select, error_verdict
from mgmpc.proofs.verdict import Verdict

__all__ = ["check_file_distributed"]


def _load(path: str, backend: str | None, allow_unsafe: bool) -> Any:
    """The problem file as the local ``mgmpc check`` builds it (on whichever process runs this)."""
    from mgmpc.build import load

    built = load(path, allow_unsafe=allow_unsafe)
    return built if backend is None else built.with_backend(backend)


def _check_one(path: str, name: str, examples: int, seed: int, backend: str | None,
               allow_unsafe: bool) -> Verdict:
    """One obligation on a worker (the same call a local ``mgmpc check --only NAME`` makes)."""
    from mgmpc.proofs.runner import check_problem

    (v,) = check_problem(_load(path, backend, allow_unsafe), only=[name], examples=examples,
                         seed=seed)
    return v


def _family_chunk(path: str, backend: str | None, allow_unsafe: bool, family: str,
                  times: list[float]) -> Any:
    """The exact LPs of one candidate family at some pattern times, on a worker."""
    from mgmpc.proofs._common import CheckContext
    from mgmpc.proofs.feasibility import family_check

    return family_check(CheckContext.from_built(_load(path, backend, allow_unsafe)), family, times)


def _recursive_feasibility(c: Any, path: str, examples: int, seed: int, backend: str | None,
                           allow_unsafe: bool, token: str) -> Verdict:
    """Recursive feasibility on the client, its per-pattern LPs as tasks on ``c``'s workers."""
    import numpy as np

    from mgmpc.proofs._common import CheckContext
    from mgmpc.proofs.feasibility_exact import merge_results
    from mgmpc.proofs.runner import check_problem

    ctx = CheckContext.from_built(_load(path, backend, allow_unsafe), examples=examples, seed=seed)
    n_workers = max(1, len(c.scheduler_info().get("workers", {})))
    calls = [0]

    def pattern_map(family: str, times: list[float]) -> Any:
        chunks = [list(ch) for ch in np.array_split(np.asarray(times, float),
                                                     min(len(times), 2 * n_workers)) if ch.size]
        calls[0] += 1
        futs = [c.submit(_family_chunk, path, backend, allow_unsafe, family, ch, pure=False,
                         key=f"mgmpc-rf-{family.replace(' ', '_')}-{calls[0]}-{i}-{token}")
                for i, ch in enumerate(chunks)]
        return merge_results(c.gather(futs))

    ctx.pattern_map = pattern_map
    (v,) = check_problem(ctx, only=["recursive-feasibility"], examples=examples, seed=seed)
    return v


def check_file_distributed(path: str | Path, *, only: Sequence[str] | None = None,
                           examples: int = DEFAULT_EXAMPLES, seed: int = DEFAULT_SEED,
                           backend: str | None = None, allow_unsafe: bool = False,
                           scheduler: str | None = None, workers: int = 2, client: Any = None,
                           on_verdict: Callable[[Verdict], None] | None = None) -> list[Verdict]:
    """The verdicts of ``path``'s obligations, each computed as a task on dask.distributed.

    Parameters
    ----------
    path : str or pathlib.Path
        The problem file (an installed example's name is resolved to its file first).
    only : sequence of str, optional
        Obligation names (default: all).
    examples : int
        Sampled examples per sampled obligation.
    seed : int
        Seed of the sampled obligations.
    backend : str, optional
        ``NAME[:SOLVER]`` instead of the file's back end.
    allow_unsafe : bool
        Pass back-end options outside the allow-list.
    scheduler : str, optional
        Address of a running ``dask scheduler``; default: a LocalCluster of ``workers``.
    workers : int
        Worker processes of the LocalCluster.
    client : distributed.Client, optional
        Use this client (tests).
    on_verdict : callable, optional
        Called with each verdict as it arrives (in completion order).

    Returns
    -------
    list of Verdict
        One per obligation, in the obligations' order; a task that never returned (its workers
        kept dying) is that obligation's ``error`` verdict.
    """
    import uuid

    from distributed import as_completed

    from mgmpc.build import resolve_problem_path
    from mgmpc.cluster import dask_client

    chosen = _select(only)  # unknown names are a ConfigError before any cluster starts
    file = str(resolve_problem_path(path).resolve())
    token = uuid.uuid4().hex[:12]  # dask treats equal keys as the same task: one per call
    out: dict[str, Verdict] = {}
    with dask_client(scheduler, workers, client) as c:
        remote = [ob for ob in chosen if ob.name != "recursive-feasibility"]
        futures = [c.submit(_check_one, file, ob.name, examples, seed, backend, allow_unsafe,
                            pure=False, retries=1, key=f"mgmpc-check-{ob.name}-{token}")
                   for ob in remote]
        by_key = {f.key: ob for f, ob in zip(futures, remote, strict=True)}
        for ob in chosen:
            if ob.name == "recursive-feasibility":  # here, with its LPs spread
                try:
                    v = _recursive_feasibility(c, file, examples, seed, backend, allow_unsafe,
                                               token)
                except Exception as exc:
                    v = error_verdict(ob, exc)
                out[ob.name] = v
                if on_verdict is not None:
                    on_verdict(v)
        for fut in as_completed(futures):
            ob = by_key[fut.key]
            try:
                v = fut.result()
            except Exception as exc:  # the task itself failed (e.g. its workers died)
                v = error_verdict(ob, exc)
            out[ob.name] = v
            if on_verdict is not None:
                on_verdict(v)
    return [out[ob.name] for ob in chosen]
