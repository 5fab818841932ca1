"""The package layout of mgmpc.sets and its numerical kernels (mgmpc.sets._kernels)."""

from __future__ import annotations

import numpy as np
import pytest

import mgmpc.sets
from mgmpc.errors import EmptySetError
from mgmpc.sets import Box, Polytope, _kernels, ellipsoid, polytope, timevarying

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


# ---------------------------------------------------------------- routes without Qhull


def _qhull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit facet rows and the extreme points of a full-dimensional cloud by Qhull, as the
    reference."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    eq = np.unique(np.round(hull.equations, 9), axis=0)
    return eq[:, :-1], -eq[:, -1], points[np.unique(hull.vertices)]


def _same_rows(A1: np.ndarray, b1: np.ndarray, A2: np.ndarray, b2: np.ndarray) -> float:
    """Largest ``|[A b]|`` difference after matching each row of the first to one of the second
    (inf when the row counts differ)."""
    if A1.shape != A2.shape:
        return np.inf
    R1, R2 = np.column_stack([A1, b1]), np.column_stack([A2, b2])
    return max(float(np.min(np.max(np.abs(R2 - r), axis=1))) for r in R1)


@pytest.mark.parametrize("seed", range(5))
def test_planar_hull_is_qhulls(seed: int) -> None:
    pts = np.random.default_rng(seed).normal(size=(40, 2)) * [3.0, 0.01]  # thin: whitened first
    A, b, ext = _kernels._hull(pts)
    Aq, bq, extq = _qhull(pts)
    assert _same_rows(A, b, Aq, bq) < 1e-9
    assert sorted(map(tuple, ext)) == sorted(map(tuple, extq))


def test_planar_hull_drops_points_on_edges() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    on_edges = np.array([[0.5, 0.0], [1.0, 0.25], [0.5, 1.0], [0.0, 0.75]])
    A, b, ext = _kernels._hull(np.vstack([on_edges, square]))
    assert A.shape == (4, 2)
    assert sorted(map(tuple, ext)) == sorted(map(tuple, square))


def test_facets_come_in_one_canonical_order() -> None:
    pts = np.random.default_rng(3).normal(size=(30, 2))
    A, b, _ = _kernels._hull(pts)
    A2, b2, _ = _kernels._hull(pts[::-1].copy())
    np.testing.assert_allclose(A, A2, atol=1e-12)  # the same rows in the same order
    np.testing.assert_allclose(b, b2, atol=1e-12)
    key = [tuple(r) for r in np.round(A, 9)]
    assert key == sorted(key)


@pytest.mark.parametrize(("n", "k", "seed"), [(2, 5, 0), (3, 5, 1), (4, 6, 2), (4, 7, 3),
                                              (5, 7, 4)])
def test_zonotope_facets_are_the_hull_of_its_corners(n: int, k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    G, c = rng.normal(size=(n, k)), rng.normal(size=n)
    rows = _kernels._zonotope(c, G)
    assert rows is not None
    A, b = rows
    corners = c + (((np.arange(2**k)[:, None] >> np.arange(k)) & 1) * 2.0 - 1.0) @ G.T
    Aq, bq, _ = _qhull(corners)
    assert _same_rows(A, b, Aq, bq) < 1e-9
    assert np.allclose(np.linalg.norm(A, axis=1), 1.0)


def test_zonotope_with_parallel_zero_and_flat_generators() -> None:
    # in R^3: two parallel generators, a zero one, all in the plane z = 0: a flat rectangle
    G = np.array([[1.0, 2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    c = np.array([0.5, 0.0, 2.0])
    rows = _kernels._zonotope(c, G)
    assert rows is not None
    P = Polytope(*rows)
    assert P.equals(Box([-2.5, -1.0, 2.0], [3.5, 1.0, 2.0]), tol=1e-9)
    assert rows[0].shape == (6, 3)  # 4 edges of the rectangle, z <= 2 and -z <= -2
    point = _kernels._zonotope(c, np.zeros((3, 2)))
    assert point is not None and Polytope(*point).equals(Box(c, c), tol=1e-12)


def test_too_many_generator_subsets_hand_over_to_the_hull(monkeypatch: pytest.MonkeyPatch) -> None:
    G = np.random.default_rng(0).normal(size=(3, 6))
    assert _kernels._zonotope(np.zeros(3), G) is not None
    monkeypatch.setattr(_kernels, "MAX_GENERATOR_SUBSETS", 14)  # C(6, 2) = 15
    assert _kernels._zonotope(np.zeros(3), G) is None
    # the box image then takes the general route (vertices and hull), to the same set
    B = Box([-1.0] * 6, [1.0] * 6)
    monkeypatch.setattr(_kernels, "MAX_GENERATOR_SUBSETS", 4096)
    fast = B.linear_image(G)
    monkeypatch.setattr(polytope, "_zonotope", lambda c, G: None)
    assert B.linear_image(G).equals(fast, tol=1e-9)


@pytest.mark.parametrize(("n", "m", "seed"), [(3, 9, 0), (3, 14, 1), (4, 10, 2), (5, 12, 3)])
def test_vertices_by_subsets_are_qhulls(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, n))
    A /= np.linalg.norm(A, axis=1)[:, None]
    A = np.vstack([A, np.eye(n), -np.eye(n)])  # bounded
    b = rng.uniform(0.5, 2.0, size=A.shape[0])
    V = _kernels._vertices_full_dim(A, b, np.zeros(n), 3.0)
    from scipy.spatial import ConvexHull  # the polar route, as the reference

    eq = ConvexHull(A / b[:, None]).equations
    Vq = np.unique(np.round(eq[:, :-1] / -eq[:, -1:], 9), axis=0)
    assert V.shape == Vq.shape
    assert _same_rows(V, np.zeros(len(V)), Vq, np.zeros(len(Vq))) < 1e-8


def test_a_degenerate_vertex_is_found_once() -> None:
    # a square pyramid: four facets through its apex (0, 0, 1)
    A = np.array([[1.0, 0, 1], [-1.0, 0, 1], [0, 1.0, 1], [0, -1.0, 1], [0, 0, -1.0]])
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = A @ np.array([0.0, 0.0, 1.0])
    b[-1] = 0.0
    V = _kernels._vertices_full_dim(A, b, np.array([0.0, 0.0, 0.3]), 2.0)
    assert sorted(map(tuple, V.round(9))) == [(-1.0, -1.0, 0.0), (-1.0, 1.0, 0.0),
                                             (0.0, 0.0, 1.0), (1.0, -1.0, 0.0), (1.0, 1.0, 0.0)]


@pytest.mark.parametrize("seed", range(20))
def test_planar_hull_of_a_noisy_grid_keeps_its_corners(seed: int) -> None:
    """Vertex sums of two rectangles, with rounding noise on the coordinates: points that share
    an x up to 1e-16 must not cost the hull a corner (a tolerance inside the chain did)."""
    rng = np.random.default_rng(seed)
    x, y = np.sort(rng.uniform(0, 1, 3)), np.sort(rng.uniform(0, 2, 3))
    grid = np.array([[a, b] for a in x for b in y])
    pts = grid * (1.0 + rng.choice([-1.0, 0.0, 1.0], size=grid.shape) * 2.2e-16)
    A, b, ext = _kernels._hull(pts)
    P = Polytope(A, b)
    assert A.shape == (4, 2)
    assert P.equals(Box([x[0], y[0]], [x[-1], y[-1]]), tol=1e-12)
    assert len(ext) == 4


# ---------------------------------------------------------------- supports without LPs


@pytest.fixture
def lp_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the LPs the set classes solve."""
    calls = [0]
    solve = polytope._solve_lp

    def counted(*args, **kwargs):
        calls[0] += 1
        return solve(*args, **kwargs)

    monkeypatch.setattr(polytope, "_solve_lp", counted)
    return calls


def test_a_box_in_disguise_answers_supports_without_lps(lp_calls: list[int]) -> None:
    # rows bounding single coordinates, scaled, repeated and one-sided: the box [-1, 2] x [0, inf)
    P = Polytope([[2.0, 0.0], [-1.0, 0.0], [4.0, 0.0], [0.0, -3.0]], [4.0, 1.0, 100.0, 0.0])
    D = np.array([[1.0, 0.0], [-1.0, 0.0], [0.5, -2.0], [0.0, 1.0]])
    np.testing.assert_array_equal(P.support_many(D), [2.0, 1.0, 1.0, np.inf])
    assert P.is_empty() is False and P.is_bounded() is False
    assert lp_calls[0] == 0
    rotated = Polytope(P.H @ np.array([[0.6, -0.8], [0.8, 0.6]]), P.h)  # the LP route, for reference
    R = np.array([[0.6, -0.8], [0.8, 0.6]])
    np.testing.assert_allclose(rotated.support_many(D[:3] @ R), P.support_many(D[:3]), atol=1e-9)
    assert lp_calls[0] > 0


def test_crossing_bounds_are_left_to_the_lps(lp_calls: list[int]) -> None:
    P = Polytope([[1.0, 0.0], [-1.0, 0.0]], [0.0, -1.0])  # x <= 0 and x >= 1
    assert P.is_empty() and lp_calls[0] == 1
    with pytest.raises(EmptySetError, match="empty"):
        P.support([1.0, 0.0])


def test_a_direction_is_solved_once_per_set(lp_calls: list[int]) -> None:
    P = Polytope([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], [1.0, 0.0, 0.0])  # a triangle
    D = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_allclose(P.support_many(D), [1.0, 1.0, 1.0])
    assert lp_calls[0] == 2
    np.testing.assert_allclose(P.support_many(D[:1]), [1.0])
    assert lp_calls[0] == 2


def test_the_set_at_a_time_is_one_object_per_pattern_of_windows() -> None:
    from mgmpc.sets import TimeVaryingSet, TimeWindow

    S = TimeVaryingSet(Box([0.0], [10.0]), [TimeWindow(1.0, 2.0, Polytope([[1.0]], [5.0])),
                                             TimeWindow(1.5, 3.0, Polytope([[-1.0]], [-1.0]))])
    assert S.at(0.0) is S.base and S.at(5.0) is S.base
    assert S.at(1.2) is S.at(1.4)
    assert S.at(1.7) is S.at(1.9) is not S.at(1.2)
    assert S.at(1.7).equals(Box([1.0], [5.0])) and S.at(2.5).equals(Box([1.0], [10.0]))


def test_hulls_and_minimal_sets_skip_the_redundancy_lps(lp_calls: list[int]) -> None:
    T = Polytope.from_vertices([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0], [0.5, 0.2]])
    Z = Box([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0]).linear_image([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    for S in (T, Z):
        M = S.minimal()
        np.testing.assert_array_equal(M.H, S.H)
        np.testing.assert_array_equal(M.h, S.h)
    assert lp_calls[0] == 0 and T.n_constraints == 3 and Z.n_constraints == 6
    P = Polytope([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0], [1.0, 1.0]], [1.0, 1.0, 0.0, 5.0])
    M = P.minimal()  # an emptiness LP, then one LP per row: the last row is redundant
    assert M.n_constraints == 3 and lp_calls[0] == 5
    assert M.minimal().n_constraints == 3 and lp_calls[0] == 5
