"""The package layout of mgmpc.sets and its numerical kernels (mgmpc.sets._kernels)."""

from __future__ import annotations

import numpy as np
import pytest

import mgmpc.sets
from mgmpc.sets import _kernels, ellipsoid, polytope, timevarying

# every name the single module mgmpc/sets.py defined, public or private
FORMER_NAMES = {
    _kernels: ["FloatArray", "BoolArray", "_ZERO_ROW", "_readonly", "_shape_str", "_vector",
               "_matrix", "_LPResult", "_solve_lp", "_null_space", "_free", "_hull",
               "_facets_of_cloud", "_cdd_facets", "_vertices_full_dim", "_empty_rows", "_dedupe"],
    polytope: ["MAX_BOX_VERTICES", "Polytope", "tightened_rhs", "_with_rhs", "Box", "as_polytope"],
    timevarying: ["TimeWindow", "TimeVaryingSet"],
    ellipsoid: ["Ellipsoid"],
}


@pytest.mark.parametrize("module", list(FORMER_NAMES), ids=lambda m: m.__name__)
def test_former_names_are_re_exported_from_their_module(module) -> None:
    for name in FORMER_NAMES[module]:
        assert getattr(mgmpc.sets, name) is getattr(module, name), name


def test_public_names_are_unchanged() -> None:
    assert sorted(mgmpc.sets.__all__) == sorted(
        ["Polytope", "Box", "as_polytope", "TimeWindow", "TimeVaryingSet", "tightened_rhs", "Ellipsoid"])
    assert mgmpc.sets.Box.__mro__[1] is mgmpc.sets.Polytope


def test_hull_of_a_square_with_an_inner_point() -> None:
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0], [1.0, 0.5]])
    A, b, ext = _kernels._hull(pts)
    assert A.shape == (4, 2)
    assert np.allclose(np.linalg.norm(A, axis=1), 1.0)
    assert np.all(A @ pts.T - b[:, None] <= 1e-9)
    assert sorted(map(tuple, ext.round(12))) == [(0.0, 0.0), (0.0, 1.0), (2.0, 0.0), (2.0, 1.0)]


def test_hull_of_a_flat_cloud_gets_its_equality_as_two_rows() -> None:
    pts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    A, b, _ = _kernels._hull(pts)
    assert A.shape == (5, 3)  # 3 edges of the triangle + z <= 1 + -z <= -1
    assert np.all(A @ np.array([0.2, 0.2, 1.0]) <= b + 1e-9)
    assert not np.all(A @ np.array([0.2, 0.2, 1.1]) <= b + 1e-9)


def test_vertices_of_a_box_by_polar_duality() -> None:
    A = np.vstack([np.eye(2), -np.eye(2)])
    b = np.array([1.0, 2.0, 1.0, 2.0])
    V = _kernels._vertices_full_dim(A, b, np.zeros(2), 3.0)
    assert sorted(map(tuple, V.round(9))) == [(-1.0, -2.0), (-1.0, 2.0), (1.0, -2.0), (1.0, 2.0)]


def test_null_space_dedupe_and_empty_rows() -> None:
    N = _kernels._null_space(np.array([[1.0, 1.0, 0.0]]))
    assert N.shape == (3, 2)
    assert np.allclose(np.array([[1.0, 1.0, 0.0]]) @ N, 0.0)
    assert np.allclose(N.T @ N, np.eye(2))
    P = _kernels._dedupe(np.array([[1.0, 2.0], [1.0 + 1e-13, 2.0], [3.0, 4.0]]))
    assert P.shape == (2, 2)
    H, h = _kernels._empty_rows(3)
    assert H.shape == (1, 3) and h.tolist() == [-1.0]


def test_solve_lp_statuses() -> None:
    c = np.array([1.0])
    ok = _kernels._solve_lp(c, np.array([[-1.0]]), np.array([-2.0]), _kernels._free(1), "test")
    assert ok.status == "optimal" and ok.x is not None and ok.fun == pytest.approx(2.0)
    inf = _kernels._solve_lp(c, np.array([[1.0], [-1.0]]), np.array([0.0, -1.0]), _kernels._free(1), "t")
    assert inf.status == "infeasible" and inf.x is None
    unb = _kernels._solve_lp(c, np.array([[1.0]]), np.array([0.0]), _kernels._free(1), "t")
    assert unb.status == "unbounded" and unb.x is None
