"""Ctrl-C during a solver call stops the run, even where the solver swallows it.

CasADi's IPOPT interface checks for Ctrl-C between iterations, catches the ``KeyboardInterrupt``
itself and returns with the status ``NonIpopt_Exception_Thrown``, which a caller would read as an
ordinary solver failure (and retry). :func:`interrupt_guard` records the signal while the solver runs
and raises :class:`KeyboardInterrupt` once it returns, so an interrupt is never mistaken for a
failed solve.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["interrupt_guard"]


@contextmanager
def interrupt_guard() -> Iterator[None]:
    """Run the body; if SIGINT arrived meanwhile, raise :class:`KeyboardInterrupt` after it.

    The handler in place (Python's default raises :class:`KeyboardInterrupt`) is called as usual;
    whatever it raises is raised again after the body, in case the solver caught it. The handler
    is restored on exit. Outside the main thread (where Python delivers no signals) and when SIGINT
    is ignored or handled outside Python, the body runs unguarded.

    Raises
    ------
    KeyboardInterrupt
        When SIGINT arrived while the body ran (with Python's default handler), after the body
        returned.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIG_IGN, SIG_DFL, or a handler installed outside Python
        yield
        return
    raised: list[BaseException] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        try:
            previous(signum, frame)  # Python's default raises KeyboardInterrupt
        except BaseException as exc:
            raised.append(exc)  # the solver may swallow it: raised again below
            raise

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if raised:
        raise raised[0]
