"""Plant disturbances for :func:`mgmpc.simulation.simulate`: sequences and seeded samplers.

A disturbance is what :func:`~mgmpc.simulation.simulate` adds to the plant's successor at every
step. It can be given as

* an array of shape ``(steps, nx)`` (or a :class:`SequenceDisturbance`): row ``k`` at step ``k``;
* a seeded sampler: :class:`UniformDisturbance` (uniform in a bounded set ``W``) or
  :class:`VertexDisturbance` (a vertex of ``W`` drawn at random at every step, the worst case
  of a polytopic set), each optionally on the scaled set ``scale * W`` (``scale > 1`` leaves the
  assumed set on purpose);
* a function ``d(k, x)`` of the step index and the plant state.

The samplers hold only numbers (the set's matrices and vertices) and a seed, so they pickle and
can be sent to other processes; :meth:`Sampler.reset` restarts their random stream, which
``simulate`` calls at the start of every run, so the same sampler gives the same sequence.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mgmpc.errors import ConfigError, DimensionError, SetError
from mgmpc.sets import Box, Polytope

__all__ = ["Sampler", "SequenceDisturbance", "UniformDisturbance", "VertexDisturbance",
           "disturbance_from_name", "DISTURBANCE_KINDS"]

#: Names :func:`disturbance_from_name` accepts (``scaled`` takes a factor: ``scaled:1.2``).
DISTURBANCE_KINDS = ("uniform", "vertices", "scaled:FACTOR")

#: Rejection sampling in the bounding box gives up after this many draws per sample.
_MAX_REJECTION_DRAWS = 100_000


def _check_seed(seed: Any, where: str) -> Any:
    """``seed`` as accepted by :func:`numpy.random.default_rng` (int >= 0, SeedSequence or None)."""
    if seed is None or isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"{where}: seed must be an integer >= 0 or a numpy SeedSequence, "
                          f"found {seed!r}; give e.g. seed=1.")
    return int(seed)


def _check_scale(scale: Any, where: str) -> float:
    try:
        s = float(scale)
    except (TypeError, ValueError):
        s = float("nan")
    if isinstance(scale, bool) or not (np.isfinite(s) and s > 0):
        raise ConfigError(f"{where}: scale must be a finite number > 0, found {scale!r}; "
                          f"1 is the set itself, 1.2 the set 20 % larger.")
    return s


def _as_set(W: Polytope | ArrayLike, where: str) -> Polytope:
    """A bounded, non-empty set; an array of half-widths ``a`` is the box ``|w_i| <= a_i``."""
    if not isinstance(W, Polytope):
        try:
            a = np.asarray(W, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected a Polytope or a vector of half-widths, found "
                              f"{type(W).__name__}.") from None
        if a.ndim != 1 or a.size < 1:
            raise DimensionError(f"{where}: half-widths must be a vector of shape (nx,), found "
                                 f"shape {a.shape}.")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ConfigError(f"{where}: half-widths must be finite and >= 0, found {a.tolist()}.")
        return Box(-a, a)
    try:
        W.bounding_box()
    except SetError as exc:
        raise ConfigError(f"{where}: the disturbance set must be bounded and non-empty: {exc}") from None
    return W


class Sampler:
    """Base of the seeded samplers: ``d(k, x)`` after :meth:`reset`, picklable.

    Parameters
    ----------
    W : Polytope or array_like
        The set (bounded, non-empty), or half-widths ``a`` for the box ``|w_i| <= a_i``.
    seed : int or numpy.random.SeedSequence, optional
        Seed of the random stream (None: fresh entropy, not reproducible).
    scale : float
        Sample in ``scale * W`` (> 0).
    """

    kind = "sampler"

    def __init__(self, W: Polytope | ArrayLike, seed: Any = None, scale: float = 1.0) -> None:
        where = type(self).__name__
        self.W = _as_set(W, where)
        self.seed = _check_seed(seed, where)
        self.scale = _check_scale(scale, where)
        self.nx = self.W.dim
        self._rng: np.random.Generator | None = None
        self._prepare()

    def _prepare(self) -> None:
        """Precompute what :meth:`sample` needs from ``W`` (subclasses)."""

    def reset(self) -> None:
        """Restart the random stream from the seed."""
        self._rng = np.random.default_rng(self.seed)

    @property
    def rng(self) -> np.random.Generator:
        """The random stream (started on first use)."""
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        return self._rng

    def sample(self) -> np.ndarray:
        """One point of ``W`` (before scaling)."""
        raise NotImplementedError

    def __call__(self, k: int, x: np.ndarray) -> np.ndarray:
        """The disturbance of step ``k`` (the state ``x`` is not used)."""
        return self.scale * self.sample()

    def describe(self) -> str:
        """A short label for reports (``uniform``, ``vertices x 1.2``)."""
        return self.kind + (f" x {self.scale:g}" if self.scale != 1.0 else "")

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_rng"] = None  # a copy restarts from the seed
        return state


class UniformDisturbance(Sampler):
    """Uniform in ``scale * W``: exact on a box, rejection sampling in the bounding box otherwise
    (arguments as :class:`Sampler`: ``W``, ``seed``, ``scale``)."""

    kind = "uniform"

    def _prepare(self) -> None:
        bb = self.W.bounding_box()
        self._lb, self._ub = np.array(bb.lb), np.array(bb.ub)
        self._is_box = isinstance(self.W, Box)

    def sample(self) -> np.ndarray:
        """One point uniformly distributed in ``W``."""
        if self._is_box:
            return self.rng.uniform(self._lb, self._ub)
        for _ in range(_MAX_REJECTION_DRAWS):
            w = self.rng.uniform(self._lb, self._ub)
            if self.W.contains(w):
                return w
        raise ConfigError(f"UniformDisturbance: no point of the set among {_MAX_REJECTION_DRAWS} "
                          f"draws in its bounding box (the set is nearly flat); give a "
                          f"full-dimensional set or VertexDisturbance.")


class VertexDisturbance(Sampler):
    """A vertex of ``scale * W`` drawn uniformly at every step, the extreme disturbances
    (arguments as :class:`Sampler`: ``W``, ``seed``, ``scale``)."""

    kind = "vertices"

    def _prepare(self) -> None:
        self._vertices = np.array(self.W.vertices(), dtype=float)

    def sample(self) -> np.ndarray:
        """One vertex of ``W``, each with the same probability."""
        return np.array(self._vertices[self.rng.integers(len(self._vertices))])


class SequenceDisturbance:
    """A fixed sequence: row ``k`` of ``values`` (shape ``(steps, nx)``) at step ``k``.

    Parameters
    ----------
    values : array_like, shape (steps, nx)
        Finite disturbances, one row per step.
    """

    kind = "sequence"

    def __init__(self, values: ArrayLike) -> None:
        try:
            v = np.array(values, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"SequenceDisturbance: expected an array of shape (steps, nx), found "
                              f"{type(values).__name__}.") from None
        if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 1:
            raise DimensionError(f"SequenceDisturbance: expected an array of shape (steps, nx), "
                                 f"found shape {v.shape}; give one row per step.")
        if not np.all(np.isfinite(v)):
            bad = np.argwhere(~np.isfinite(v))[0]
            raise ConfigError(f"SequenceDisturbance: values must be finite, found "
                              f"{v[bad[0], bad[1]]} at step {bad[0]}, component {bad[1]}.")
        self.values = v
        self.nx = v.shape[1]

    def reset(self) -> None:
        """Nothing to restart (kept for the sampler interface)."""

    def __call__(self, k: int, x: np.ndarray) -> np.ndarray:
        """Row ``k``."""
        return np.array(self.values[k])

    def describe(self) -> str:
        """``sequence``."""
        return self.kind


def disturbance_from_name(name: str, W: Polytope | ArrayLike, seed: Any = None) -> Sampler:
    """A sampler from a campaign name: ``uniform``, ``vertices`` or ``scaled:FACTOR``.

    ``scaled:1.2`` samples uniformly in ``1.2 W`` (20 % outside the assumed set at its border).

    Parameters
    ----------
    name : str
        One of :data:`DISTURBANCE_KINDS`.
    W : Polytope or array_like
        The assumed set (or half-widths).
    seed : int or numpy.random.SeedSequence, optional
        Seed of the random stream.

    Returns
    -------
    Sampler

    Raises
    ------
    ConfigError
        An unknown name or a bad factor.
    """
    if name == "uniform":
        return UniformDisturbance(W, seed)
    if name == "vertices":
        return VertexDisturbance(W, seed)
    if isinstance(name, str) and name.startswith("scaled:"):
        text = name.split(":", 1)[1]
        try:
            factor = float(text)
        except ValueError:
            factor = float("nan")
        if not (np.isfinite(factor) and factor > 0):
            raise ConfigError(f"disturbance {name!r}: the factor after 'scaled:' must be a "
                              f"finite number > 0, found {text!r}; e.g. scaled:1.2.")
        return UniformDisturbance(W, seed, scale=factor)
    raise ConfigError(f"disturbance {name!r}: expected one of {', '.join(DISTURBANCE_KINDS)}, "
                      f"found {name!r}.")
