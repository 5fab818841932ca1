"""Small helpers that turn user input into checked float arrays (one place for shape errors)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from mgmpc.errors import DimensionError


def as_float_array(value: ArrayLike, name: str) -> np.ndarray:
    """``np.asarray(value, float)`` with a readable error for ragged or non-numeric input."""
    try:
        return np.asarray(value, dtype=float)
    except (ValueError, TypeError) as exc:
        lens = ([len(r) if hasattr(r, "__len__") else 1 for r in value]  # type: ignore[union-attr]
                if isinstance(value, (list, tuple)) else None)
        detail = f" (row lengths {lens})" if lens and len(set(lens)) > 1 else ""
        raise DimensionError(
            f"{name}: expected a rectangular array of numbers, found {value!r}{detail}; give every "
            f"row the same number of entries."
        ) from exc


def as_matrix(value: ArrayLike, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``value`` as a float matrix of ``shape`` or raise :class:`DimensionError`."""
    arr = as_float_array(value, name)
    if arr.ndim == 1 and shape[1] == 1 and arr.shape[0] == shape[0]:
        arr = arr.reshape(shape)
    if arr.ndim == 0 and shape == (1, 1):
        arr = arr.reshape(1, 1)
    if arr.shape != shape:
        raise DimensionError(
            f"Incompatible dimensions of {name}: expected {shape} but found {arr.shape}; "
            f"give a matrix with {shape[0]} rows and {shape[1]} columns."
        )
    return arr


def as_vector(value: ArrayLike, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a float vector of length ``size`` or raise :class:`DimensionError`."""
    arr = as_float_array(value, name)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.ndim == 2 and 1 in arr.shape and arr.size == size:
        arr = arr.reshape(size)
    if arr.shape != (size,):
        raise DimensionError(
            f"Incompatible dimensions of {name}: expected a vector of length {size} but found "
            f"shape {arr.shape}; give one number per entry."
        )
    return arr


def check_names(names: Sequence[str], what: str) -> tuple[str, ...]:
    """Validate a list of unique identifiers (state or input names)."""
    out = tuple(str(n) for n in names)
    dup = sorted({n for n in out if out.count(n) > 1})
    if dup:
        raise DimensionError(f"{what} names must be unique; found duplicates {dup}.")
    return out


def casadi_name(prefix: str, name: str) -> str:
    """A valid CasADi function name built from a user-facing name (``robot-detailed`` -> ``f_robot_detailed``)."""
    import re

    body = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", name)).strip("_")
    return f"{prefix}_{body or 'anon'}"
