"""mgmpc.gains: LQR against closed-form Riccati solutions, dead-beat against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc.errors import DimensionError, SchemeError
from mgmpc.gains import closed_loop, coupled_blocks, deadbeat_gain, lqr, lqr_gain, spectral_radius

DI_A = np.array([[1.0, 1.0], [0.0, 1.0]])
DI_B = np.array([[0.5], [1.0]])


def test_scalar_lqr_is_the_golden_ratio() -> None:
    # x+ = x + u, Q = R = 1: P = P - P^2 / (1 + P) + 1  =>  P^2 - P - 1 = 0,  P = (1 + sqrt 5) / 2
    K, P = lqr(np.eye(1), np.eye(1), np.eye(1), np.eye(1))
    phi = (1 + np.sqrt(5)) / 2
    assert P[0, 0] == pytest.approx(phi, rel=1e-12)
    assert K[0, 0] == pytest.approx(-phi / (1 + phi), rel=1e-12)  # = -1/phi


def test_lqr_of_the_double_integrator_matches_riccati_iteration() -> None:
    Q, R = np.diag([1.0, 0.5]), np.array([[0.3]])
    P = np.zeros((2, 2))  # independent: value iteration of the Riccati recursion
    for _ in range(5000):
        G = np.linalg.solve(R + DI_B.T @ P @ DI_B, DI_B.T @ P @ DI_A)
        P = DI_A.T @ P @ DI_A - DI_A.T @ P @ DI_B @ G + Q
    K, Pk = lqr(DI_A, DI_B, Q, R)
    np.testing.assert_allclose(Pk, P, rtol=1e-9)
    np.testing.assert_allclose(K, -np.linalg.solve(R + DI_B.T @ P @ DI_B, DI_B.T @ P @ DI_A),
                               rtol=1e-9)
    assert spectral_radius(closed_loop(DI_A, DI_B, K)) < 1
    np.testing.assert_array_equal(lqr_gain(DI_A, DI_B, Q, R), K)


def test_deadbeat_of_the_double_integrator_by_hand() -> None:
    # Ackermann: C = [B, AB] = [[0.5, 1.5], [1, 1]], K = -[0 1] C^-1 A^2 = -[1, 1.5]
    K = deadbeat_gain(DI_A, DI_B)
    np.testing.assert_allclose(K, [[-1.0, -1.5]], atol=1e-12)
    AK = closed_loop(DI_A, DI_B, K)
    np.testing.assert_allclose(AK @ AK, np.zeros((2, 2)), atol=1e-12)


def test_deadbeat_with_several_inputs() -> None:
    A = np.array([[0.9, 0.2], [0.1, 1.1]])
    AK = closed_loop(A, np.eye(2), deadbeat_gain(A, np.eye(2)))
    assert np.max(np.abs(AK @ AK)) < 1e-9 and np.max(np.abs(AK)) > 1e-3  # nilpotent, not 0
    # A = I is not cyclic: no single input direction works without the pre-feedback
    AK = closed_loop(np.eye(2), np.eye(2), deadbeat_gain(np.eye(2), np.eye(2)))
    assert np.max(np.abs(AK @ AK)) < 1e-9
    # three coupled states, two inputs
    A3 = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.2, 0.0, 0.9]])
    B3 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    AK = closed_loop(A3, B3, deadbeat_gain(A3, B3))
    assert np.max(np.abs(np.linalg.matrix_power(AK, 3))) < 1e-9


def test_deadbeat_blocks_and_undriven_nilpotent_states() -> None:
    # two independent double integrators plus an undriven state with x+ = 0
    A = np.zeros((5, 5))
    A[:2, :2] = DI_A
    A[2:4, 2:4] = DI_A
    B = np.zeros((5, 2))
    B[:2, 0] = DI_B[:, 0]
    B[2:4, 1] = DI_B[:, 0]
    K = deadbeat_gain(A, B)
    np.testing.assert_allclose(K[0, :2], [-1.0, -1.5], atol=1e-12)
    np.testing.assert_allclose(K[1, 2:4], [-1.0, -1.5], atol=1e-12)
    assert np.all(K[:, 4] == 0)
    assert [b.tolist() for b in coupled_blocks(np.abs(A) > 0)] == [[0, 1], [2, 3], [4]]


def test_deadbeat_refuses_what_is_impossible() -> None:
    with pytest.raises(SchemeError, match=r"states \[1\].*not driven by any input"):
        deadbeat_gain(np.diag([0.5, 2.0]), np.array([[1.0], [0.0]]))
    with pytest.raises(SchemeError, match="not controllable"):
        deadbeat_gain(DI_A, np.array([[1.0], [0.0]]))


def test_lqr_refuses_unstabilisable_and_bad_shapes() -> None:
    with pytest.raises(SchemeError, match="no stabilising"):
        lqr(np.diag([2.0, 0.5]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
    with pytest.raises(DimensionError, match="square"):
        lqr(np.ones((2, 3)), np.ones((2, 1)), np.eye(2), np.eye(1))
    with pytest.raises(DimensionError, match="B must have shape"):
        lqr(np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1))
    with pytest.raises(DimensionError, match="Q must be"):
        lqr(np.eye(2), np.ones((2, 1)), np.eye(3), np.eye(1))
    with pytest.raises(DimensionError, match="square"):
        deadbeat_gain(np.ones((2, 3)), np.ones((2, 1)))
