"""Time-varying sets: :class:`TimeWindow` and :class:`TimeVaryingSet`.

A :class:`TimeVaryingSet` is a base polytope plus windows of *absolute* time during which extra
constraints hold (the obstacles of the paper). The one rule that decides whether a window holds
at a time lives here: a window holds on its closed interval widened by a tolerance
(:meth:`TimeWindow.interval`), tested by :func:`within`; :meth:`TimeWindow.active`,
:meth:`TimeVaryingSet.rhs` and the transcription's time-varying rows
(:meth:`TimeVaryingSet.row_intervals`) all read it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mgmpc.errors import DimensionError, EmptySetError, SetError
from mgmpc.sets._kernels import BoolArray, FloatArray, _shape_str, _vector
from mgmpc.sets.polytope import Polytope, _with_rhs, tightened_rhs
from mgmpc.tolerances import TOLERANCES

# --------------------------------------------------------------------------------------------
# time-varying sets
# --------------------------------------------------------------------------------------------


def within(t: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> BoolArray:
    """Return ``lo <= t <= hi`` elementwise (broadcast): the window-activity rule.

    Parameters
    ----------
    t : array_like
        Absolute time(s).
    lo, hi : array_like
        The widened interval ends (:meth:`TimeWindow.interval`); infinite for rows that always
        hold.

    Returns
    -------
    numpy.ndarray of bool
    """
    tv = np.asarray(t, dtype=float)
    return np.asarray((tv >= lo) & (tv <= hi), dtype=bool)


@dataclass(frozen=True)
class TimeWindow:
    """A set that must hold during the closed interval ``[t_start, t_end]`` of absolute time.

    Parameters
    ----------
    t_start, t_end : float
        Interval ends (seconds of absolute time), ``t_start <= t_end``; may be infinite.
    set : Polytope
        The extra constraints active in the window.

    Raises
    ------
    SetError
        If ``t_end < t_start``, an end is NaN, or ``set`` is not a Polytope.
    """

    t_start: float
    t_end: float
    set: Polytope

    def __post_init__(self) -> None:
        t0, t1 = float(self.t_start), float(self.t_end)
        if np.isnan(t0) or np.isnan(t1) or t1 < t0:
            raise SetError(
                f"TimeWindow: expected t_start <= t_end, found t_start={self.t_start} and "
                f"t_end={self.t_end}; give the window's interval of absolute time in order."
            )
        if not isinstance(self.set, Polytope):
            raise SetError(
                f"TimeWindow [{t0:g}, {t1:g}]: expected a Polytope as set, found "
                f"{type(self.set).__name__}; build one with Polytope(H, h) or Box(lb, ub)."
            )
        object.__setattr__(self, "t_start", t0)
        object.__setattr__(self, "t_end", t1)

    def interval(self, tol: float = TOLERANCES.equality) -> tuple[float, float]:
        """Return ``(t_start - tol, t_end + tol)``: the times at which the window holds.

        Parameters
        ----------
        tol : float
            Tolerance on both ends.

        Returns
        -------
        tuple of float
        """
        return self.t_start - tol, self.t_end + tol

    def active(self, t: ArrayLike, tol: float = TOLERANCES.equality) -> BoolArray:
        """Return ``t_start - tol <= t <= t_end + tol`` elementwise (:func:`within`).

        Parameters
        ----------
        t : array_like
            Absolute time(s), any shape.
        tol : float
            Tolerance on both ends.

        Returns
        -------
        numpy.ndarray of bool, same shape as ``t``
        """
        return within(t, *self.interval(tol))


class TimeVaryingSet:
    """A base polytope plus windows of absolute time in which extra constraints hold.

    These are the paper's obstacles: during a window the state must also satisfy the
    window's set (for example ``0.4 <= p_y`` while an obstacle occupies ``p_y < 0.4``).

    Parameters
    ----------
    base : Polytope
        Constraints that hold at all times.
    windows : sequence of TimeWindow
        Extra constraints with their time intervals.
    name : str, optional
        Name of the set.

    Attributes
    ----------
    base : Polytope
    windows : tuple of TimeWindow
    name : str or None

    Raises
    ------
    DimensionError
        If a window's set does not live in the base's space.
    SetError
        If ``base`` is not a Polytope or a window is not a TimeWindow.
    """

    def __init__(
        self, base: Polytope, windows: Sequence[TimeWindow] = (), *, name: str | None = None
    ) -> None:
        self.name = None if name is None else str(name)
        label = self._label()
        if not isinstance(base, Polytope):
            raise SetError(
                f"{label}: expected a Polytope as base, found {type(base).__name__}; build one "
                "with Polytope(H, h) or Box(lb, ub)."
            )
        wins = tuple(windows)
        for j, w in enumerate(wins):
            if not isinstance(w, TimeWindow):
                raise SetError(
                    f"{label}: expected TimeWindow objects, found {type(w).__name__} at "
                    f"windows[{j}]; wrap it as TimeWindow(t_start, t_end, set)."
                )
            if w.set.dim != base.dim:
                raise DimensionError(
                    f"{label}: expected windows[{j}].set in R^{base.dim} like the base, found "
                    f"R^{w.set.dim}; give the window constraints on the full state."
                )
        self.base: Polytope = base
        self.windows: tuple[TimeWindow, ...] = wins
        self._stack: tuple[FloatArray, FloatArray, NDArray[np.int_]] | None = None
        self._at: dict[tuple[bool, ...], Polytope] = {}

    def _label(self) -> str:
        return f"TimeVaryingSet '{self.name}'" if self.name else "unnamed TimeVaryingSet"

    @property
    def dim(self) -> int:
        """Dimension of the space."""
        return self.base.dim

    def at(self, t: float) -> Polytope:
        """Return the set at absolute time ``t``: the base intersected with active windows.

        Parameters
        ----------
        t : float
            Absolute time.

        Returns
        -------
        Polytope
            The base itself when no window is active; one object per pattern of active
            windows (the sets are immutable), so what it caches (supports, emptiness) is
            computed once.
        """
        key = tuple(bool(w.active(t)) for w in self.windows)
        out = self._at.get(key)
        if out is None:
            out = self.base
            for w, on in zip(self.windows, key, strict=True):
                if on:
                    out = out.intersect(w.set)
            self._at[key] = out
        return out

    def stacked(self) -> tuple[FloatArray, FloatArray, NDArray[np.int_]]:
        """Return all rows: base rows first, then each window's rows in order.

        Returns
        -------
        H_all : numpy.ndarray, shape (M, n)
        h_all : numpy.ndarray, shape (M,)
        owner : numpy.ndarray of int, shape (M,)
            -1 for base rows, ``j`` for the rows of window ``j``.
        """
        if self._stack is None:
            sets = [self.base] + [w.set for w in self.windows]
            H = np.vstack([s.H for s in sets])
            h = np.concatenate([s.h for s in sets])
            owner = np.concatenate(
                [np.full(s.n_constraints, j - 1, dtype=int) for j, s in enumerate(sets)]
            )
            H.setflags(write=False)
            h.setflags(write=False)
            owner.setflags(write=False)
            self._stack = (H, h, owner)
        return self._stack

    def rhs(self, times: ArrayLike, tol: float = TOLERANCES.equality) -> FloatArray:
        """Return the right-hand sides of :meth:`stacked` rows at each time.

        Parameters
        ----------
        times : array_like, shape (T,)
            Absolute times (a scalar counts as ``T = 1``).
        tol : float
            Tolerance of the window ends (see :meth:`TimeWindow.active`).

        Returns
        -------
        numpy.ndarray, shape (T, M)
            ``h_all`` where the owning window is active (base rows always), ``+inf`` elsewhere.
        """
        tv = np.asarray(times, dtype=float)
        if tv.ndim == 0:
            tv = tv.reshape(1)
        if tv.ndim != 1:
            raise DimensionError(
                f"{self._label()}.rhs(times): expected shape (T,), found "
                f"{_shape_str(tv.shape)}; pass a 1-D array of absolute times."
            )
        _, h, _ = self.stacked()
        lo, hi = self.row_intervals(tol)
        return np.where(within(tv[:, None], lo[None, :], hi[None, :]), h[None, :], np.inf)

    def row_intervals(self, tol: float = TOLERANCES.equality) -> tuple[FloatArray, FloatArray]:
        """Return, per row of :meth:`stacked`, the interval of absolute time in which it holds.

        Parameters
        ----------
        tol : float
            Tolerance of the window ends (:meth:`TimeWindow.interval`).

        Returns
        -------
        lo, hi : numpy.ndarray, shape (M,)
            ``-inf`` and ``+inf`` for base rows; the owning window's widened interval otherwise.
            A row holds at ``t`` iff ``within(t, lo, hi)``.
        """
        _, _, owner = self.stacked()
        ends = [(-np.inf, np.inf)] + [w.interval(tol) for w in self.windows]
        lo = np.array([a for a, _ in ends], dtype=float)
        hi = np.array([b for _, b in ends], dtype=float)
        return lo[owner + 1], hi[owner + 1]

    def contains(self, x: ArrayLike, t: float, tol: float = TOLERANCES.equality) -> bool:
        """Return whether ``x`` lies in the set at time ``t`` (rows within ``tol``).

        Parameters
        ----------
        x : array_like, shape (n,)
        t : float
        tol : float

        Returns
        -------
        bool
        """
        return self._residual(x, t) <= tol

    def violation(self, x: ArrayLike, t: float) -> float:
        """Return ``max(0, max_i (H_all x - rhs(t))_i)``.

        Parameters
        ----------
        x : array_like, shape (n,)
        t : float

        Returns
        -------
        float
        """
        return max(0.0, self._residual(x, t))

    def _residual(self, x: ArrayLike, t: float) -> float:
        xv = _vector(x, self.dim, f"{self._label()}(x)", "pass one value per coordinate.")
        H, _, _ = self.stacked()
        if H.shape[0] == 0:
            return -np.inf
        return float(np.max(H @ xv - self.rhs(np.array([float(t)]))[0]))

    def map_sets(
        self, fn: Callable[[Polytope], Polytope], *, windows_only: bool = False
    ) -> TimeVaryingSet:
        """Apply ``fn`` to the base (unless ``windows_only``) and to every window's set.

        Parameters
        ----------
        fn : callable
            Maps a Polytope to a Polytope of the same dimension.
        windows_only : bool
            Leave the base unchanged.

        Returns
        -------
        TimeVaryingSet
        """
        base = self.base if windows_only else fn(self.base)
        wins = [TimeWindow(w.t_start, w.t_end, fn(w.set)) for w in self.windows]
        return TimeVaryingSet(base, wins, name=self.name)

    def tighten_windows(self, margin: float | ArrayLike) -> TimeVaryingSet:
        """Tighten every window row that cuts the base by ``margin`` (on both sides of a band).

        A window row ``a_i x <= h_i`` *cuts* the base when ``h_i < base.support(a_i) - eps``
        (``eps = 1e-9 (1 + |support|)``, to absorb LP round-off); such a row becomes
        ``h_i - margin * ||a_i||_2`` for a scalar ``margin`` (the obstacle grows by a Euclidean
        ball) or ``h_i - |a_i| · margin`` for a vector ``margin`` of shape ``(n,)`` (it grows
        by the box ``[-margin, margin]``).  Rows that do not cut the base (for example
        ``p_y <= 1`` when the base already says ``p_y <= 1``) and inactive rows are left
        unchanged, so the outer limits of the state space are not tightened twice.  The base
        is unchanged.  Box windows stay boxes.

        Parameters
        ----------
        margin : float or array_like, shape (n,)
            Non-negative margin.

        Returns
        -------
        TimeVaryingSet

        Raises
        ------
        DimensionError
            If a vector margin does not have shape ``(n,)``.
        SetError
            If the margin is negative or not finite.
        EmptySetError
            If the base is empty, or a tightened window leaves no point of the base.
        """
        mv = np.asarray(margin, dtype=float)
        if mv.ndim != 0:
            mv = _vector(mv, self.dim, f"{self._label()}.tighten_windows(margin)",
                         "pass a scalar or one margin per coordinate.")
        if not (np.all(np.isfinite(mv)) and np.all(mv >= 0)):
            raise SetError(
                f"{self._label()}.tighten_windows: expected a finite margin >= 0, found "
                f"{mv}; pass the (non-negative) obstacle enlargement."
            )
        new_windows = []
        for j, w in enumerate(self.windows):
            S = w.set
            h = S.h.copy()
            fin = np.flatnonzero(np.isfinite(h))
            if fin.size:
                A = S.H[fin]
                sb = self.base.support_many(A)
                cuts = h[fin] < sb - 1e-9 * (1.0 + np.abs(np.where(np.isfinite(sb), sb, 0.0)))
                # scalar: Euclidean ball of radius margin; vector: box [-margin, margin]
                shift = float(mv) * np.linalg.norm(A, axis=1) if mv.ndim == 0 else np.abs(A) @ mv
                h[fin] = np.where(cuts, h[fin] - shift, h[fin])
            new_set = _with_rhs(S, h)
            if new_set is None or self.base.intersect(Polytope(S.H, h)).is_empty():
                raise EmptySetError(
                    f"{self._label()}.tighten_windows: expected window {j} "
                    f"([{w.t_start:g}, {w.t_end:g}] s, {S._label()}) to keep points of the base "
                    f"after tightening by {mv}, found it empty; use a smaller margin or "
                    "check the obstacle geometry."
                )
            new_windows.append(TimeWindow(w.t_start, w.t_end, new_set))
        return TimeVaryingSet(self.base, new_windows, name=self.name)

    def pontryagin_difference(self, other: Polytope) -> TimeVaryingSet:
        """Apply :meth:`Polytope.pontryagin_difference` to the base and every window set.

        Parameters
        ----------
        other : Polytope

        Returns
        -------
        TimeVaryingSet
        """
        return self.map_sets(lambda s: s.pontryagin_difference(other))

    def tighten(self, other: Polytope, M: ArrayLike | None = None) -> TimeVaryingSet:
        """Return ``X ⊖ M Q`` on the base and on every window (support functions, one call).

        The rows of the base and of all windows (:meth:`stacked`) are tightened together with
        :func:`tightened_rhs`; Box windows stay boxes. Each tightened window must keep a point
        of the tightened base.

        Parameters
        ----------
        other : Polytope
            The non-empty set ``Q``.
        M : array_like, shape (n, q), optional
            Linear map applied to ``Q`` (identity by default).

        Returns
        -------
        TimeVaryingSet

        Raises
        ------
        EmptySetError
            If the tightened base is empty, or a tightened window leaves no point of it (the
            message names the window and its interval).
        """
        label = self._label()
        H, h, owner = self.stacked()
        hn = tightened_rhs(H, h, other, M, f"{label}.tighten")
        base = _with_rhs(self.base, hn[owner == -1])
        if base is None or base.is_empty():
            raise EmptySetError(
                f"{label}.tighten: expected a non-empty result, found the tightened base empty "
                f"({other._label()} does not fit inside {self.base._label()}); shrink the "
                "subtracted set or enlarge the base."
            )
        wins = []
        for j, w in enumerate(self.windows):
            Wn = _with_rhs(w.set, hn[owner == j])
            if Wn is None or base.intersect(Wn).is_empty():
                raise EmptySetError(
                    f"{label}.tighten: expected time window {j} ([{w.t_start:g}, "
                    f"{w.t_end:g}] s) to keep a point of the tightened base, found none; "
                    f"{other._label()} does not fit in the free space of that window. Shrink "
                    "the subtracted set or relax the window."
                )
            wins.append(TimeWindow(w.t_start, w.t_end, Wn))
        return TimeVaryingSet(base, wins, name=self.name)

    def intersect_base(self, other: Polytope) -> TimeVaryingSet:
        """Return the same windows over the base ``base ∩ other``.

        Parameters
        ----------
        other : Polytope

        Returns
        -------
        TimeVaryingSet
        """
        return TimeVaryingSet(self.base.intersect(other), self.windows, name=self.name)

    def __repr__(self) -> str:
        label = repr(self.name) if self.name else "unnamed"
        return (f"TimeVaryingSet({label}, base={self.base!r}, "
                f"{len(self.windows)} window{'s' if len(self.windows) != 1 else ''})")
