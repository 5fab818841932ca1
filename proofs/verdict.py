"""The result of one proof obligation: :class:`Verdict`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = ["Verdict", "Status", "plain"]

Status = Literal["holds", "violated", "not-applicable"]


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
        ``"exact: <certificate>"`` or ``"sampled: N examples, seed S"``; a sampled pass means
        "no counterexample in N examples", never "proved".
    status : {"holds", "violated", "not-applicable"}
        The outcome.
    time_s : float
        Wall-clock time of the check.
    message : str
        One paragraph: what was checked, and when violated which step fails and how to fix it.
    counterexample : dict
        Plain numbers (lists, floats, strings) a user can paste into a test; empty unless violated.
    """

    obligation: str
    reference: str
    method: str
    status: Status
    time_s: float
    message: str
    counterexample: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """``True`` unless the obligation is violated (not-applicable counts as ok)."""
        return self.status != "violated"

    def to_dict(self) -> dict[str, Any]:
        """The verdict as a JSON-ready dictionary.

        Returns
        -------
        dict
        """
        return {
            "obligation": self.obligation, "reference": self.reference, "method": self.method,
            "status": self.status, "time_s": round(float(self.time_s), 4),
            "message": self.message, "counterexample": plain(self.counterexample),
        }
