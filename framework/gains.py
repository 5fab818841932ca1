"""Feedback gains for linear models ``x+ = A x + B u``: LQR and dead-beat.

Both return ``K`` for the law ``u = K x`` (so the closed loop is ``A_K = A + B K``), the
convention of the tube scheme's ancillary law ``u_d = u + K (x_d - x)``.

* :func:`lqr_gain` solves the discrete algebraic Riccati equation
  (:func:`scipy.linalg.solve_discrete_are`); :func:`lqr` also returns its solution ``P``.
* :func:`deadbeat_gain` places every closed-loop pole at 0 (``A_K`` nilpotent), so the error of
  a tube dies in at most ``n`` steps and the mRPI sum is exact. Each independent block of
  coordinates with one input gets Ackermann's formula; a block with several inputs gets the
  Ackermann gain along one input direction ``b = B v`` (after a random pre-feedback that makes
  the block cyclic, Heymann's lemma), accepted only when ``A_K^n = 0`` is verified
  numerically. Dead-beat is impossible for an uncontrollable block (its uncontrollable poles
  stay) and the error names the block.
"""

from __future__ import annotations

import numpy as np

from mgmpc.errors import DimensionError, SchemeError

__all__ = ["lqr", "lqr_gain", "deadbeat_gain", "closed_loop", "spectral_radius",
           "coupled_blocks"]

FloatArray = np.ndarray

#: ``A_K^n`` entries below this (relative to ``1 + max |A|^n``) count as zero (nilpotent).
NILPOTENT_TOL = 1e-8


def _system(A: FloatArray, B: FloatArray, where: str) -> tuple[FloatArray, FloatArray]:
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise DimensionError(
            f"{where}: A must be a square matrix (nx, nx), found shape {A.shape}; pass the "
            f"state matrix of x+ = A x + B u."
        )
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise DimensionError(
            f"{where}: B must have shape ({A.shape[0]}, nu) to match A, found {B.shape}; pass "
            f"one row per state."
        )
    return A, B


def lqr(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray,
        where: str = "lqr") -> tuple[FloatArray, FloatArray]:
    """The discrete LQR gain ``K`` and the Riccati solution ``P``.

    Parameters
    ----------
    A, B : numpy.ndarray
        System matrices, shapes ``(nx, nx)`` and ``(nx, nu)``.
    Q, R : numpy.ndarray
        Weights, positive semi-definite ``(nx, nx)`` and positive definite ``(nu, nu)``.
    where : str
        Context for messages.

    Returns
    -------
    K : numpy.ndarray, shape (nu, nx)
        ``K = -(R + B^T P B)^-1 B^T P A``; ``A + B K`` is Schur stable.
    P : numpy.ndarray, shape (nx, nx)
        The stabilising solution of ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q``;
        ``x^T P x`` is the optimal infinite-horizon cost.

    Raises
    ------
    DimensionError
        If the shapes do not match.
    SchemeError
        If the Riccati equation has no stabilising solution (``(A, B)`` not stabilisable, or
        ``R`` not positive definite).
    """
    A, B = _system(A, B, where)
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    nx, nu = B.shape
    if Q.shape != (nx, nx) or R.shape != (nu, nu):
        raise DimensionError(
            f"{where}: Q must be ({nx}, {nx}) and R ({nu}, {nu}), found {Q.shape} and "
            f"{R.shape}; give one weight per state and per input."
        )
    import scipy.linalg  # local: importing the schemes that use gains does not load scipy

    try:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise SchemeError(
            f"{where}: the discrete Riccati equation for the LQR gain has no stabilising "
            f"solution ({exc}); expected a stabilisable (A, B) and R positive definite. Check "
            f"the weights (Q_K/R_K) or give K explicitly."
        ) from exc
    K: FloatArray = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def lqr_gain(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray,
             where: str = "lqr") -> FloatArray:
    """The discrete LQR gain ``K`` (``u = K x``); see :func:`lqr`.

    Parameters
    ----------
    A, B : numpy.ndarray
        System matrices, shapes ``(nx, nx)`` and ``(nx, nu)``.
    Q, R : numpy.ndarray
        Weights, positive semi-definite ``(nx, nx)`` and positive definite ``(nu, nu)``.
    where : str
        Context for messages.

    Returns
    -------
    numpy.ndarray, shape (nu, nx)
    """
    return lqr(A, B, Q, R, where)[0]


def closed_loop(A: FloatArray, B: FloatArray, K: FloatArray) -> FloatArray:
    """``A_K = A + B K``.

    Parameters
    ----------
    A, B : numpy.ndarray
        System matrices.
    K : numpy.ndarray, shape (nu, nx)
        Gain of ``u = K x``.

    Returns
    -------
    numpy.ndarray, shape (nx, nx)
    """
    out: FloatArray = np.asarray(A, float) + np.asarray(B, float) @ np.asarray(K, float)
    return out


def spectral_radius(M: FloatArray) -> float:
    """``max |eig(M)|``.

    Parameters
    ----------
    M : numpy.ndarray, shape (n, n)

    Returns
    -------
    float
    """
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, float)))))


def _components(adj: np.ndarray) -> list[np.ndarray]:
    """Connected components of an undirected graph given by a boolean adjacency matrix."""
    n = adj.shape[0]
    seen = np.zeros(n, dtype=bool)
    out: list[np.ndarray] = []
    for start in range(n):
        if seen[start]:
            continue
        stack, comp = [start], []
        seen[start] = True
        while stack:
            i = stack.pop()
            comp.append(i)
            for j in np.flatnonzero(adj[i] & ~seen):
                seen[j] = True
                stack.append(int(j))
        out.append(np.array(sorted(comp)))
    return out


def nonzero(M: FloatArray) -> np.ndarray:
    """Boolean pattern of the entries of ``M`` above ``1e-12`` relative to its largest entry.

    Parameters
    ----------
    M : numpy.ndarray

    Returns
    -------
    numpy.ndarray of bool
    """
    scale = float(np.max(np.abs(M), initial=0.0))
    return np.asarray(np.abs(M) > 1e-12 * max(scale, 1.0))


def coupled_blocks(adj: np.ndarray) -> list[np.ndarray]:
    """The connected components of the (symmetrised) coupling pattern ``adj``.

    Parameters
    ----------
    adj : numpy.ndarray of bool, shape (n, n)
        ``adj[i, j]``: coordinates ``i`` and ``j`` are coupled.

    Returns
    -------
    list of numpy.ndarray of int
        Sorted index arrays, one per block, in order of their smallest index.
    """
    a = np.asarray(adj, dtype=bool)
    a = a | a.T
    a[np.arange(a.shape[0]), np.arange(a.shape[0])] = False
    return _components(a)


def _is_nilpotent(M: FloatArray) -> bool:
    n = M.shape[0]
    scale = 1.0 + float(np.max(np.abs(M), initial=0.0)) ** n
    return float(np.max(np.abs(np.linalg.matrix_power(M, n)), initial=0.0)) <= NILPOTENT_TOL * scale


def _ackermann(Ab: FloatArray, b: FloatArray) -> FloatArray | None:
    """Ackermann's gain for the characteristic polynomial ``z^n`` (``None``: not controllable)."""
    n = Ab.shape[0]
    C = np.column_stack([np.linalg.matrix_power(Ab, k) @ b for k in range(n)])
    if np.linalg.matrix_rank(C) < n:
        return None
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    out: FloatArray = -(e_n @ np.linalg.solve(C, np.linalg.matrix_power(Ab, n)))
    return out


def _deadbeat_block(Ab: FloatArray, Bb: FloatArray) -> FloatArray | None:
    """Dead-beat gain of one block, or ``None`` when none was found."""
    n, m = Bb.shape
    if m == 1:
        k = _ackermann(Ab, Bb[:, 0])
        return None if k is None else k[None, :]
    # several inputs: one input direction v (b = B v) makes the pair single-input; a random
    # pre-feedback F first makes A + B F cyclic when A is not (Heymann's lemma)
    rng = np.random.default_rng(0)
    for trial in range(20):
        F = np.zeros((m, n)) if trial < 10 else 0.1 * rng.normal(size=(m, n))
        v = rng.normal(size=m)
        k = _ackermann(Ab + Bb @ F, Bb @ v)
        if k is not None:
            K = F + np.outer(v, k)
            if _is_nilpotent(Ab + Bb @ K):
                return K
    return None


def deadbeat_gain(A: FloatArray, B: FloatArray, model: str = "model",
                  where: str = "deadbeat") -> FloatArray:
    """A dead-beat gain ``K``: ``A + B K`` nilpotent (every pole at 0).

    The coordinates are split into independent blocks (coupled through ``A`` or ``B``). A block
    with one input gets Ackermann's gain for the characteristic polynomial ``z^n``
    (``K = -e_n^T C^-1 A^n``, ``C`` its controllability matrix); a block with several inputs
    gets Ackermann's gain along one input direction ``B v`` (``K = F + v k``, with a
    pre-feedback ``F`` making it cyclic where needed), accepted when ``A_K^n = 0`` is verified.
    A block without inputs must already be nilpotent.

    Parameters
    ----------
    A, B : numpy.ndarray
        System matrices, shapes ``(nx, nx)`` and ``(nx, nu)``.
    model : str
        Model name for messages.
    where : str
        Context for messages.

    Returns
    -------
    numpy.ndarray, shape (nu, nx)

    Raises
    ------
    SchemeError
        If a block is not controllable (pole placement at 0 is impossible), has no input and
        is not nilpotent, or has several inputs and no input direction gives a numerically
        nilpotent closed loop.
    """
    A, B = _system(A, B, where)
    nx, nu = B.shape
    adj = np.zeros((nx + nu, nx + nu), dtype=bool)
    adj[:nx, :nx] = nonzero(A)
    adj[:nx, nx:] = nonzero(B)
    K = np.zeros((nu, nx))
    for comp in coupled_blocks(adj):
        xs = comp[comp < nx]
        us = comp[comp >= nx] - nx
        if xs.size == 0:
            continue
        Ab = A[np.ix_(xs, xs)]
        if us.size == 0:
            if not _is_nilpotent(Ab):
                raise SchemeError(
                    f"{where}: a dead-beat K needs A + B K nilpotent, but the states "
                    f"{xs.tolist()} of '{model}' are not driven by any input and their dynamics "
                    f"are not nilpotent; use K = \"lqr\" or give K explicitly."
                )
            continue
        Kb = _deadbeat_block(Ab, B[np.ix_(xs, us)])
        if Kb is None:
            C = np.hstack([np.linalg.matrix_power(Ab, k) @ B[np.ix_(xs, us)]
                           for k in range(xs.size)])
            why = ("are not controllable from the inputs " + str(us.tolist())
                   + " (uncontrollable poles cannot be moved to 0)"
                   if np.linalg.matrix_rank(C) < xs.size else
                   "are coupled to the inputs " + str(us.tolist()) + " and no single input "
                   "direction gave a numerically nilpotent A + B K")
            raise SchemeError(
                f"{where}: no dead-beat K found: the states {xs.tolist()} of '{model}' {why}; "
                f"use K = \"lqr\" or give K explicitly."
            )
        K[np.ix_(us, xs)] = Kb
    return K
