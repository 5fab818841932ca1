"""Progress of long set computations: a callback hook, and a rich progress bar to attach to it.

Set computations that can take long (the explicit Minkowski sum of a tube, the iterations of an
invariant set) call :func:`report` with a task label, the work done and the total (``None``
when unknown). Nothing is shown unless a hook is attached:

>>> from mgmpc.progress import progress_hook
>>> seen = []
>>> with progress_hook(lambda task, done, total: seen.append((task, done, total))):
...     report("demo", 1, 2)
>>> seen
[('demo', 1, 2)]

:func:`rich_progress` is a ready hook for a command-line front end: it draws a rich progress bar
for a task only once that task has been running for more than ``delay`` seconds (default 1 s),
so quick computations print nothing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

__all__ = ["ProgressHook", "progress_hook", "report", "rich_progress"]

#: ``hook(task, done, total)``: ``done`` units of ``total`` (``None``: unknown) of ``task``.
ProgressHook = Callable[[str, int, "int | None"], None]

_HOOK: ContextVar[ProgressHook | None] = ContextVar("mgmpc_progress_hook", default=None)


def report(task: str, done: int, total: int | None) -> None:
    """Tell the attached hook (if any) that ``done`` of ``total`` units of ``task`` are done.

    Parameters
    ----------
    task : str
        What is being computed (shown to the user), e.g. ``"tube Omega: Minkowski sum"``.
    done : int
        Units done so far.
    total : int or None
        Units in all, ``None`` when unknown (an iteration with a cap counts the cap).
    """
    hook = _HOOK.get()
    if hook is not None:
        hook(task, done, total)


@contextmanager
def progress_hook(hook: ProgressHook | None) -> Iterator[None]:
    """Attach ``hook`` to every :func:`report` inside the ``with`` block (this context only).

    Parameters
    ----------
    hook : callable or None
        ``hook(task, done, total)``; ``None`` detaches.

    Yields
    ------
    None
    """
    token = _HOOK.set(hook)
    try:
        yield
    finally:
        _HOOK.reset(token)


@contextmanager
def rich_progress(delay: float = 1.0, console: Any = None) -> Iterator[None]:
    """Attach a rich progress bar that shows a task once it has run for more than ``delay`` s.

    Parameters
    ----------
    delay : float
        Seconds a task must run before its bar appears.
    console : rich.console.Console, optional
        Where to draw (default: rich's standard error console).

    Yields
    ------
    None
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=console or Console(stderr=True), transient=True)
    started: dict[str, float] = {}
    ids: dict[str, Any] = {}

    def hook(task: str, done: int, total: int | None) -> None:
        now = time.perf_counter()
        t0 = started.setdefault(task, now)
        if task not in ids:
            if now - t0 <= delay:
                return
            if not ids:
                bar.start()
            ids[task] = bar.add_task(task, total=total)
        bar.update(ids[task], completed=done, total=total)

    try:
        with progress_hook(hook):
            yield
    finally:
        if ids:
            bar.stop()
