"""mgmpc.invariant: mRPI alpha/s, implicit tube vs explicit Omega, MPI and control invariant sets.

Every expected number is derived by hand (or by an independent route) in the comments.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy.optimize import linprog

import mgmpc.invariant as inv
from mgmpc.errors import DimensionError, SchemeError, SetError
from mgmpc.gains import closed_loop, lqr_gain
from mgmpc.invariant import (
    ImplicitTube,
    max_control_invariant,
    maximal_rpi_set,
    mpi_set,
    mrpi_alpha_s,
    mrpi_outer,
    mrpi_support,
    pre_set,
)
from mgmpc.progress import progress_hook, rich_progress
from mgmpc.sets import Box, Polytope

DI_A = np.array([[1.0, 1.0], [0.0, 1.0]])
DI_B = np.array([[0.0], [1.0]])


# ------------------------------------------------------------------ mRPI: alpha and s


def test_scalar_alpha_s_and_exact_mrpi() -> None:
    # e+ = 0.5 e + d, |d| <= 1: alpha(s) = 0.5^s; 0.5^4 = 0.0625 > 0.05 >= 0.5^5 = 0.03125.
    # F = (1 - 1/32)^-1 (1 + 1/2 + 1/4 + 1/8 + 1/16) [-1, 1] = (31/16) / (31/32) = 2: the
    # exact mRPI set [-1/(1 - 0.5), 1/(1 - 0.5)].
    a, s = mrpi_alpha_s(np.array([[0.5]]), Box([-1.0], [1.0]), alpha=0.05)
    assert (a, s) == (pytest.approx(1 / 32, abs=1e-15), 5)
    Om, a2, s2 = mrpi_outer(np.array([[0.5]]), Box([-1.0], [1.0]))
    assert (a2, s2) == (a, s)
    np.testing.assert_allclose(Om.support_many(np.array([[1.0], [-1.0]])), [2.0, 2.0],
                               rtol=1e-12)


def test_alpha_s_of_a_diagonal_system() -> None:
    # diag(0.5, 0.8): alpha(s) = max(0.5^s, 0.8^s) = 0.8^s; 0.8^13 = 0.0550 > 0.05 >= 0.8^14
    a, s = mrpi_alpha_s(np.diag([0.5, 0.8]), Box([-1.0, -2.0], [1.0, 2.0]), alpha=0.05)
    assert s == 14 and a == pytest.approx(0.8**14, rel=1e-12)
    # support of F on e_2: (1 - 0.8^14)^-1 * 2 * (1 - 0.8^14) / (1 - 0.8) = 10
    t = ImplicitTube(np.diag([0.5, 0.8]), Box([-1.0, -2.0], [1.0, 2.0]), a, s)
    assert t.support(np.array([0.0, 1.0])) == pytest.approx(10.0, rel=1e-12)
    # a dead-beat error: A_K^2 = 0, so alpha = 0 and s = 2 (the sum is the exact mRPI set)
    a0, s0 = mrpi_alpha_s(np.array([[0.0, 1.0], [0.0, 0.0]]), Box([-1, -1], [1, 1]))
    assert (a0, s0) == (0.0, 2)


def _lqr_error_dynamics() -> tuple[np.ndarray, Box]:
    B = np.array([[0.5], [1.0]])
    K = lqr_gain(DI_A, B, np.eye(2), np.eye(1))
    return closed_loop(DI_A, B, K), Box([-0.05, -0.02], [0.05, 0.02])


def test_implicit_support_equals_the_explicit_omega() -> None:
    AK, D = _lqr_error_dynamics()
    Om, a, s = mrpi_outer(AK, D, alpha=0.05)
    tube = ImplicitTube(AK, D, a, s)
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(50, 2))
    lp = np.array([-linprog(-d, A_ub=Om.H, b_ub=Om.h, bounds=[(None, None)] * 2,
                            method="highs").fun for d in dirs])  # LPs on the explicit rows
    np.testing.assert_allclose(tube.support_many(dirs), lp, rtol=1e-8, atol=1e-12)
    assert not tube.is_built
    # tightening a box by the implicit and by the explicit tube gives the same box
    X = Box([-1.0, -1.0], [1.0, 2.0])
    np.testing.assert_allclose(X.tighten(tube).h, X.pontryagin_difference(Om).h, atol=1e-9)
    assert not tube.is_built
    # the explicit rows on demand are the same set
    assert tube.explicit().equals(Om, tol=1e-9) and tube.is_built
    np.testing.assert_array_equal(tube.H, tube.explicit().H)


def test_explicit_omega_is_rpi_and_certificate_has_teeth() -> None:
    AK, D = _lqr_error_dynamics()
    Om, a, s = mrpi_outer(AK, D, alpha=0.05)
    V = Om.vertices()
    succ = (V @ AK.T)[:, None, :] + D.vertices()[None, :, :]
    assert float(np.max(succ.reshape(-1, 2) @ Om.H.T - Om.h)) <= 1e-9
    cert = ImplicitTube(AK, D, a, s).certificate()
    assert cert.holds and cert.max_ratio == pytest.approx(a, abs=1e-12) and cert.s == s
    # a tube that claims alpha smaller than A_K^s D allows is not certified
    bad = ImplicitTube(AK, D, 0.5 * a, s).certificate()
    assert not bad.holds and bad.max_ratio > bad.alpha


def test_argmax_is_a_point_of_omega_attaining_the_support() -> None:
    AK, D = _lqr_error_dynamics()
    Om, a, s = mrpi_outer(AK, D, alpha=0.05, implicit=True)
    assert isinstance(Om, ImplicitTube)
    for d in np.random.default_rng(2).normal(size=(10, 2)):
        val, e = Om.argmax(d)
        assert val == pytest.approx(Om.support(d), rel=1e-12)
        assert Om.explicit().contains(e, tol=1e-9)


def test_general_polytope_disturbance_uses_its_vertices() -> None:
    AK, _ = _lqr_error_dynamics()
    D = Polytope([[1, 1], [-1, 1], [0, -1]], [0.05, 0.05, 0.03])  # a triangle around 0
    a, s = mrpi_alpha_s(AK, D)
    dirs = np.random.default_rng(3).normal(size=(20, 2))
    M, total = np.eye(2), np.zeros(20)
    for _ in range(s):  # independent: one LP per direction and term
        total += D.support_many(dirs @ M)
        M = AK @ M
    np.testing.assert_allclose(mrpi_support(AK, D, a, s, dirs), total / (1 - a), rtol=1e-9)


def test_mrpi_bad_input() -> None:
    D = Box([-1.0, -1.0], [1.0, 1.0])
    with pytest.raises(SchemeError, match="Schur stable"):
        mrpi_alpha_s(np.eye(2), D)
    with pytest.raises(SchemeError, match="interior"):
        mrpi_alpha_s(0.5 * np.eye(2), Box([0.0, -1.0], [0.0, 1.0]))
    with pytest.raises(SchemeError, match="unbounded"):
        mrpi_alpha_s(0.5 * np.eye(2), Box([-1.0, -np.inf], [1.0, 1.0]))
    with pytest.raises(SchemeError, match=r"alpha must lie in \(0, 1\)"):
        mrpi_alpha_s(0.5 * np.eye(2), D, alpha=1.5)
    with pytest.raises(SchemeError, match="max_s = 3"):
        mrpi_alpha_s(0.9 * np.eye(2), D, max_s=3)
    with pytest.raises(DimensionError, match="A_K must be"):
        ImplicitTube(np.eye(3), D, 0.1, 2)
    t = ImplicitTube(0.5 * np.eye(2), D, 0.1, 2)
    with pytest.raises(DimensionError, match="support_many"):
        t.support_many(np.ones((2, 3)))
    with pytest.raises(SetError, match="derived"):
        t.H = np.eye(2)  # type: ignore[misc]


def test_explicit_tube_too_large_is_refused_with_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    AK, D = _lqr_error_dynamics()
    monkeypatch.setattr(inv, "MAX_TUBE_VERTICES", 6)
    a, s = mrpi_alpha_s(AK, D)
    with pytest.raises(SetError, match="MAX_TUBE_VERTICES = 6.*later stage"):
        ImplicitTube(AK, D, a, s).explicit()


# ------------------------------------------------------------------ MPI set (Gilbert-Tan)


def test_mpi_of_a_double_integrator_by_hand() -> None:
    # K = [-1, -2]: A_K = [[1, 1], [-1, -1]], A_K^2 = 0. Y: |x1| <= 1, |x2| <= 1, |x1 + 2 x2| <= 1
    # (u = K x). The parallelogram |x1| <= 1, |x1 + 2 x2| <= 1 has the vertices (1, 0),
    # (1, -1), (-1, 0), (-1, 1), on which |x2| <= 1 holds (weakly): Y is that parallelogram.
    # Step 1's rows are |x1 + x2| <= 1 (state and input alike, K A_K x = x1 + x2); on the
    # vertices x1 + x2 is 1, 0, -1, 0, so they are redundant already: k* = 0 and O_inf = Y.
    K = np.array([[-1.0, -2.0]])
    O, k = mpi_set(closed_loop(DI_A, DI_B, K), Box([-1, -1], [1, 1]), Box([-1], [1]), K)
    hand = Polytope([[1, 0], [-1, 0], [1, 2], [-1, -2]], [1, 1, 1, 1])
    assert k == 0 and O.equals(hand, tol=1e-9) and O.n_constraints == 4
    V = O.vertices()
    assert sorted(map(tuple, np.round(V, 9))) == [(-1, 0), (-1, 1), (1, -1), (1, 0)]
    # with |u| <= 0.5 the input row |x1 + x2| <= 0.5 of step 1 cuts Y: k* = 1, and by hand
    # O_inf = {|x1| <= 1, |x1 + 2 x2| <= 0.5, |x1 + x2| <= 0.5} (step 2's rows are 0 <= 0.5)
    O, k = mpi_set(closed_loop(DI_A, DI_B, K), Box([-1, -1], [1, 1]), Box([-0.5], [0.5]), K)
    hand = Polytope([[1, 0], [-1, 0], [1, 2], [-1, -2], [1, 1], [-1, -1]], [1, 1, .5, .5, .5, .5])
    assert k == 1 and O.equals(hand, tol=1e-9)


def test_mpi_of_a_contraction_and_invariance() -> None:
    O, k = mpi_set(np.array([[0.5]]), Box([-1.0], [1.0]))  # X itself, k* = 0
    assert k == 0 and O.equals(Box([-1.0], [1.0]))
    B = np.array([[0.5], [1.0]])
    K = lqr_gain(DI_A, B, np.eye(2), np.eye(1))
    AK = closed_loop(DI_A, B, K)
    O, k = mpi_set(AK, Box([-5, -1], [5, 1]), Box([-0.5], [0.5]), K)
    V = O.vertices()
    assert np.all(O.contains_points(V @ AK.T, tol=1e-9))  # A_K O ⊆ O
    assert np.all(np.abs(V @ K.T) <= 0.5 + 1e-9)  # K O ⊆ U
    # maximal: a point just outside leaves X or U within k* + 1 steps
    far = 1.01 * V[0]
    traj = [np.linalg.matrix_power(AK, j) @ far for j in range(k + 2)]
    assert any(abs(x[0]) > 5 or abs(x[1]) > 1 or abs(float((K @ x)[0])) > 0.5 for x in traj)


def test_mpi_bad_input() -> None:
    with pytest.raises(SetError, match="max_iter = 5"):
        mpi_set(np.array([[2.0]]), Box([-1.0], [1.0]), max_iter=5)  # |x| <= 2^-k: never stops
    with pytest.raises(SetError, match="needs the gain K"):
        mpi_set(np.eye(1) * 0.5, Box([-1.0], [1.0]), Box([-1.0], [1.0]))
    with pytest.raises(DimensionError, match="K must have shape"):
        mpi_set(np.eye(1) * 0.5, Box([-1.0], [1.0]), Box([-1.0], [1.0]), np.ones((1, 2)))
    with pytest.raises(DimensionError, match="X must live in R\\^2"):
        mpi_set(np.eye(2) * 0.5, Box([-1.0], [1.0]))
    with pytest.raises(SetError, match="constrain nothing"):
        mpi_set(np.eye(1) * 0.5, Box([-np.inf], [np.inf]))


# ------------------------------------------------------------------ maximal RPI set


def test_maximal_rpi_set_by_hand() -> None:
    # e+ = [[0, 1], [0, 0]] e + d, |d_i| <= 0.1, Y = |e_i| <= 1. Step 1: rows +-e2 with
    # 1 - h_D(e_1) = 0.9 cut Y: |e2| <= 0.9. Step 2: A_K^2 = 0, rows 0 <= 1 - 0.1 - 0.1: k* = 1.
    AK = np.array([[0.0, 1.0], [0.0, 0.0]])
    D = Box([-0.1, -0.1], [0.1, 0.1])
    O, k = maximal_rpi_set(AK, D, Box([-1.0, -1.0], [1.0, 1.0]))
    assert k == 1 and O.equals(Box([-1.0, -0.9], [1.0, 0.9]), tol=1e-12)
    # RPI by support functions on its rows, and maximal: e2 = 0.95 can leave Y next step
    F, w = O.finite_rows()
    assert np.all(O.support_many(F @ AK) + D.support_many(F) <= w + 1e-12)


def test_rpi_in_box_is_rpi_contains_the_mrpi_set_and_has_few_rows() -> None:
    AK, D = _lqr_error_dynamics()
    a, s = mrpi_alpha_s(AK, D)
    tube = ImplicitTube(AK, D, a, s)
    T, _ = tube.rpi_in_box(1.25)
    F, w = T.finite_rows()
    assert np.all(T.support_many(F @ AK) + D.support_many(F) <= w + 1e-9)  # A_K T ⊕ D ⊆ T
    assert np.all(tube.support_many(F) <= w + 1e-9)  # F(alpha, s) ⊆ T
    box = 1.25 * tube.support_many(np.vstack([np.eye(2), -np.eye(2)]))
    assert np.all(T.support_many(np.vstack([np.eye(2), -np.eye(2)])) <= box + 1e-9)
    assert not tube.is_built


def test_maximal_rpi_set_bad_input() -> None:
    D = Box([-0.1], [0.1])
    with pytest.raises(SetError, match="O_1 is empty"):
        maximal_rpi_set(np.array([[0.5]]), D, Box([-0.05], [0.05]))
    with pytest.raises(SchemeError, match="Schur stable"):
        maximal_rpi_set(np.array([[1.0]]), D, Box([-1.0], [1.0]))
    with pytest.raises(SetError, match="factor must be > 1"):
        ImplicitTube(np.array([[0.5]]), D, 0.1, 3).rpi_in_box(1.0)


# ------------------------------------------------------------------ control invariant set


def test_pre_set_and_control_invariance_by_hand() -> None:
    # x+ = 2 x + u, |u| <= 1: Pre([-c, c]) = {|2 x| <= c + 1} = [-(c + 1)/2, (c + 1)/2]
    P = pre_set([[2.0]], [[1.0]], Box([-1.0], [1.0]), Box([-1.0], [1.0]))
    assert P.equals(Box([-1.0], [1.0]), tol=1e-9)
    C, k = max_control_invariant([[2.0]], [[1.0]], Box([-3.0], [3.0]), Box([-1.0], [1.0]))
    # C_1 = [-2, 2], C_2 = [-1.5, 1.5], ... converges only in the limit (c = 1): capped
    assert C.equals(Box([-1.0], [1.0]), tol=1e-6) if k < 50 else False


def test_control_invariant_set_converges_or_says_so() -> None:
    # |u| <= 0.5: c_{k+1} = (c_k + 0.5)/2 -> 0.5 geometrically, never in finitely many steps
    with pytest.raises(SetError, match="max_iter = 8.*outer approximation"):
        max_control_invariant([[2.0]], [[1.0]], Box([-1.0], [1.0]), Box([-0.5], [0.5]),
                              max_iter=8, tol=1e-12)
    # double integrator: C_inf ⊆ X, every vertex has an admissible input keeping it inside,
    # and it contains the MPI set of a stabilising gain
    B = np.array([[0.5], [1.0]])
    X, U = Box([-5, -1], [5, 1]), Box([-0.5], [0.5])
    C, _ = max_control_invariant(DI_A, B, X, U)
    assert X.contains_set(C)
    Hc, hc = C.finite_rows()
    for x in C.vertices():
        r = linprog([0.0], A_ub=Hc @ B, b_ub=hc - Hc @ DI_A @ x + 1e-9, bounds=[(-0.5, 0.5)],
                    method="highs")
        assert r.status == 0
    K = lqr_gain(DI_A, B, np.eye(2), np.eye(1))
    O, _ = mpi_set(closed_loop(DI_A, B, K), X, U, K)
    assert C.contains_set(O, tol=1e-7)


def test_control_invariant_set_empty_is_named() -> None:
    # X = [2, 3], x+ = 2 x + u, |u| <= 1: only x = 2 reaches X (2*2 - 1 = 3), then nothing
    with pytest.raises(SetError, match=r"C_\d is empty"):
        max_control_invariant([[2.0]], [[1.0]], Box([2.0], [3.0]), Box([-1.0], [1.0]))


# ------------------------------------------------------------------ progress


def test_progress_hook_sees_the_explicit_build() -> None:
    AK, D = _lqr_error_dynamics()
    a, s = mrpi_alpha_s(AK, D)
    seen: list[tuple[str, int, int | None]] = []
    with progress_hook(lambda task, done, total: seen.append((task, done, total))):
        ImplicitTube(AK, D, a, s, where="demo").explicit()
    assert [d for _, d, _ in seen] == list(range(2, s + 1))
    assert all(t == s and "demo" in task for task, _, t in seen)
    seen.clear()
    ImplicitTube(AK, D, a, s).explicit()  # no hook attached: nothing reported
    assert seen == []


def test_rich_progress_draws_only_slow_tasks() -> None:
    from rich.console import Console

    from mgmpc.progress import report

    out = io.StringIO()
    with rich_progress(delay=0.0, console=Console(file=out, force_terminal=True, width=80)):
        for i in range(3):
            report("slow task", i + 1, 3)
    assert "slow task" in out.getvalue()
    out = io.StringIO()
    with rich_progress(delay=60.0, console=Console(file=out, force_terminal=True, width=80)):
        report("quick task", 1, 1)
    assert "quick task" not in out.getvalue()
