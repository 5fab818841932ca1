"""The result of one proof obligation: :class:`Verdict`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = ["Verdict", "Status", "STATUSES", "ErrorKind", "method_kind", "plain"]

Status = Literal["holds", "violated", "not-applicable", "unchecked", "error"]
#: Every status, in the order the summary line counts them.
STATUSES: tuple[Status, ...] = ("holds", "violated", "not-applicable", "unchecked", "error")
#: What an ``error`` verdict comes from: ``input`` (an :class:`~mgmpc.errors.MgmpcError` raised
#: while checking, e.g. an unbounded set) or ``internal`` (any other exception: a bug).
ErrorKind = Literal["", "input", "internal"]


def method_kind(method: str) -> str:
    """The kind of a verdict's method: ``exact``, ``sampled``, ``numerical``, ``re-solve only``
    or ``none``.

    Parameters
    ----------
    method : str
        A verdict's method, e.g. ``"exact: LP per vertex (720 LPs)"``.

    Returns
    -------
    str
        The word before the first colon when it is one of the kinds, else ``"none"``.

    Examples
    --------
    >>> method_kind("sampled: 40 examples, seed 0")
    'sampled'
    """
    head = method.split(":", 1)[0].strip()
    return head if head in ("exact", "sampled", "numerical", "re-solve only") else "none"


def plain(obj: Any) -> Any:
    """Return ``obj`` with numpy arrays and scalars turned into lists and floats (JSON-ready).

    Parameters
    ----------
    obj : Any
        Nested dicts, lists, tuples, numpy arrays or scalars.

    Returns
    -------
    Any
        The same structure made of ``dict``, ``list``, ``float``, ``int``, ``str``, ``bool`` and
        ``None`` only; floats are rounded to 9 significant digits so that they paste well.

    Examples
    --------
    >>> plain({"x": np.array([1.0, 2.5]), "n": np.int64(3)})
    {'x': [1.0, 2.5], 'n': 3}
    """
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if not np.isfinite(v):
            return v
        return float(f"{v:.9g}") + 0.0  # + 0.0 turns -0.0 into 0.0
    return obj


@dataclass
class Verdict:
    """What one obligation found.

    Parameters
    ----------
    obligation : str
        Name (``projection-surjective``, ``model-consistency``, ...).
    reference : str
        Where the paper states it (``Assumption 2.1``, ``Proposition 3.2``, ...).
    method : str
        ``"exact: <certificate>"``, ``"sampled: N examples, seed S"``, ``"numerical: ..."``
        (a solver's point, up to its tolerance), ``"re-solve only: ..."`` (no candidate of the
        proof, only re-solved OCPs) or ``"none"``; a sampled pass means "no counterexample in N
        examples", never "proved".
    status : {"holds", "violated", "not-applicable", "unchecked", "error"}
        The outcome. ``not-applicable``: nothing to check (``reason`` says why: no tube, no
        transition, ...). ``unchecked``: there is something to check but no method for it here
        (``reason`` says what). ``error``: the check itself failed (``message`` names the
        obligation, the stage and the set; ``error_kind`` says whether from the input or a bug).
    time_s : float
        Wall-clock time of the check.
    message : str
        One paragraph: what was checked, and when violated which step fails and how to fix it.
    counterexample : dict
        Plain numbers (lists, floats, strings) a user can paste into a test; empty unless violated
        (for an error: the exception, where it was raised and the last frames).
    reason : str
        Short reason of a not-applicable or unchecked verdict (``"no tube"``); empty otherwise.
    error_kind : {"", "input", "internal"}
        For an error verdict: ``input`` when a :class:`~mgmpc.errors.MgmpcError` was raised (the
        problem cannot be checked as given), ``internal`` for any other exception.
    search : dict
        For a sampled obligation, what its search for failures ran and found
        (:meth:`mgmpc.proofs.falsify.SearchReport.to_dict`): ``examples`` (vertices, drawn,
        local search), ``seed``, ``min_margin`` (the smallest violation margin found) and
        ``where`` (that sample); empty otherwise.
    """

    obligation: str
    reference: str
    method: str
    status: Status
    time_s: float
    message: str
    counterexample: dict[str, Any] = field(default_factory=dict)
    reason: str = ""
    error_kind: ErrorKind = ""
    search: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """``True`` when the obligation holds or does not apply (unchecked and error are not ok)."""
        return self.status in ("holds", "not-applicable")

    @property
    def kind(self) -> str:
        """The kind of the method (:func:`method_kind`)."""
        return method_kind(self.method)

    def to_dict(self) -> dict[str, Any]:
        """The verdict as a JSON-ready dictionary.

        Returns
        -------
        dict
        """
        return {
            "obligation": self.obligation, "reference": self.reference, "method": self.method,
            "kind": self.kind, "status": self.status, "reason": self.reason,
            "error_kind": self.error_kind, "time_s": round(float(self.time_s), 4),
            "message": self.message, "counterexample": plain(self.counterexample),
            "search": plain(self.search),
        }
