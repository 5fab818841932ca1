"""Bounded memos keyed by the exact bytes of their inputs.

The build path and the checker meet the same computation again: an LP of the shift from the
measured and from the nominal successor, an explicit tube or a condensed QP when a problem is
built twice, the consistent input set of a sweep's repeats. :func:`exact_key` turns the inputs into
bytes that equal only for equal inputs (shapes, dtypes and every stored number), and a
:class:`Memo` keeps the last few outcomes under such keys. One lock guards each memo, so threads
of one process (a campaign's tasks) can share it; the computation itself runs outside the lock.
"""

from __future__ import annotations

import threading
from collections.abc import Hashable
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = ["Memo", "exact_key"]

V = TypeVar("V")


def exact_key(*parts: Any) -> bytes:
    """``parts`` as bytes that are equal only for equal parts.

    Dense arrays give their shape, dtype and data; scipy sparse matrices their format, shape,
    dtypes and stored arrays (as stored); sequences that hold arrays go item by item; anything
    else its ``repr`` (exact for Python and numpy numbers, ``None``, strings and tuples of them).

    Parameters
    ----------
    *parts : object
        The inputs.

    Returns
    -------
    bytes
    """
    out: list[bytes] = []
    for a in parts:
        if hasattr(a, "indptr"):
            out += [repr((a.format, a.shape, a.data.dtype.str, a.indices.dtype.str,
                          a.indptr.dtype.str)).encode(),
                    a.indptr.tobytes(), a.indices.tobytes(), a.data.tobytes()]
        elif isinstance(a, np.ndarray):
            out += [repr((a.shape, a.dtype.str)).encode(), np.ascontiguousarray(a).tobytes()]
        elif isinstance(a, (list, tuple)):
            r = repr(a)  # numbers and None print exactly; arrays print abridged: item by item
            out += [b"[", exact_key(*a), b"]"] if "array(" in r or "..." in r else [r.encode()]
        else:
            out.append(repr(a).encode())
    return b"|".join(out)


class Memo(Generic[V]):
    """The last ``kept`` values by key (the oldest dropped first), safe to share between threads.

    Parameters
    ----------
    kept : int
        How many values to keep.
    """

    def __init__(self, kept: int) -> None:
        self.kept = int(kept)
        self._values: dict[Hashable, V] = {}
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> V | None:
        """The value kept under ``key``, or None.

        Parameters
        ----------
        key : hashable
            From :func:`exact_key`, or any key that is equal only for equal inputs.
        """
        with self._lock:
            return self._values.get(key)

    def put(self, key: Hashable, value: V) -> V:
        """Keep ``value`` under ``key`` (dropping the oldest beyond ``kept``); returns it.

        Parameters
        ----------
        key : hashable
            As for :meth:`get`.
        value : object
            What to keep.
        """
        with self._lock:
            self._values.pop(key, None)
            while self._values and len(self._values) >= self.kept:
                self._values.pop(next(iter(self._values)))
            self._values[key] = value
        return value

    def clear(self) -> None:
        """Forget every value."""
        with self._lock:
            self._values.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._values)
