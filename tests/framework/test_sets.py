"""Tests of mgmpc.sets: polytopes, boxes and time-varying sets with obstacle windows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mgmpc.errors import DimensionError, EmptySetError, SetError, UnboundedSetError
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow, as_polytope

INF = np.inf


# ------------------------------------------------------------------------------------------
# helpers and strategies
# ------------------------------------------------------------------------------------------


def sorted_rows(V: np.ndarray, decimals: int = 7) -> np.ndarray:
    """Rows rounded and sorted lexicographically, to compare vertex sets."""
    R = np.round(np.asarray(V, dtype=float), decimals) + 0.0  # +0.0 turns -0.0 into 0.0
    return R[np.lexsort(R.T[::-1])]


def random_polytope(seed: int, n: int, k: int = 12) -> Polytope:
    """Hull of k random points in R^n around (1, 2, ...)."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(k, n)) + np.arange(1, n + 1)
    return Polytope.from_vertices(pts, name=f"rand{seed}")


def directions(seed: int, n: int, k: int = 8) -> np.ndarray:
    rng = np.random.default_rng(seed + 1000)
    return np.vstack([rng.normal(size=(k, n)), np.eye(n), -np.eye(n)])


@st.composite
def boxes(draw: st.DrawFn, n_max: int = 4) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(1, n_max))
    lo = draw(st.lists(st.floats(-10, 10), min_size=n, max_size=n))
    width = draw(st.lists(st.floats(0.01, 5), min_size=n, max_size=n))
    lb = np.array(lo)
    return lb, lb + np.array(width)


def general(B: Box) -> Polytope:
    """The same set without the Box fast paths."""
    return Polytope(B.H, B.h, name="general")


# ------------------------------------------------------------------------------------------
# construction, membership, errors
# ------------------------------------------------------------------------------------------


def triangle() -> Polytope:
    # x >= 0, y >= 0, x + y <= 1
    return Polytope([[-1, 0], [0, -1], [1, 1]], [0, 0, 1], name="T")


def test_membership_and_violation() -> None:
    T = triangle()
    assert T.dim == 2 and T.n_constraints == 3
    assert T.contains([0.2, 0.3])
    assert T.contains([0.5, 0.5])  # on the boundary
    assert not T.contains([0.6, 0.6])
    assert T.contains([0.6, 0.4 + 1e-10])  # within tol
    assert not T.contains([0.6, 0.4 + 1e-6])
    np.testing.assert_array_equal(
        T.contains_points([[0.1, 0.1], [1.0, 1.0], [-0.1, 0.0], [0.0, 1.0]]),
        [True, False, False, True],
    )
    assert T.violation([0.2, 0.2]) == 0.0
    assert T.violation([1.0, 1.0]) == pytest.approx(1.0)
    assert T.violation([-0.5, 0.2]) == pytest.approx(0.5)


def test_inactive_rows_and_whole_space() -> None:
    P = Polytope([[1.0, 0.0], [0.0, 1.0]], [1.0, INF])
    assert P.contains([1.0, 1e9])
    assert not P.contains([1.1, 0.0])
    R2 = Polytope(np.zeros((0, 2)), np.zeros(0))
    assert R2.dim == 2 and R2.n_constraints == 0
    assert R2.contains([1e6, -1e6]) and not R2.is_empty() and not R2.is_bounded()
    assert R2.support([1.0, 0.0]) == INF
    assert R2.violation([3.0, 4.0]) == 0.0


def test_arrays_are_read_only_copies() -> None:
    H = np.eye(2)
    h = np.ones(2)
    P = Polytope(H, h)
    H[0, 0] = 5.0  # the caller's array stays writable and does not alias the set
    assert P.H[0, 0] == 1.0
    with pytest.raises(ValueError):
        P.H[0, 0] = 2.0
    with pytest.raises(ValueError):
        P.h[0] = 2.0
    B = Box([0, 0], [1, 1])
    with pytest.raises(ValueError):
        B.lb[0] = -1.0
    T = triangle()
    V = T.vertices()
    V += 1.0  # the caller gets its own copy of the (cached) vertices
    assert np.allclose(sorted_rows(T.vertices()), [[0, 0], [0, 1], [1, 0]])


def test_shape_errors_name_expected_and_found() -> None:
    with pytest.raises(DimensionError, match=r"expected.*found") as ei:
        Polytope(np.eye(2), [1.0, 2.0, 3.0], name="X")
    assert "'X'" in str(ei.value) and "(3,)" in str(ei.value) and "(2,)" in str(ei.value)
    with pytest.raises(DimensionError, match=r"expected.*found"):
        Polytope([1.0, 2.0], [1.0])
    with pytest.raises(DimensionError, match=r"expected.*found"):
        triangle().contains([1.0, 2.0, 3.0])
    with pytest.raises(DimensionError, match=r"expected.*found"):
        triangle().contains_points(np.zeros((3, 3)))
    with pytest.raises(DimensionError, match=r"expected.*found"):
        triangle().support_many(np.zeros(2))
    with pytest.raises(DimensionError, match=r"expected.*found"):
        Box([0.0, 0.0], [1.0, 1.0, 1.0], name="B")
    with pytest.raises(DimensionError, match=r"expected.*found"):
        triangle().linear_image(np.eye(3))
    with pytest.raises(DimensionError, match=r"expected.*found"):
        triangle().intersect(Box([0.0], [1.0]))
    with pytest.raises(SetError, match="finite"):
        Polytope([[np.nan, 1.0]], [1.0])
    with pytest.raises(SetError):
        Polytope([[1.0, 1.0]], [-INF])


def test_lb_greater_than_ub_raises_empty_set_error_with_index() -> None:
    with pytest.raises(EmptySetError, match=r"lb\[1\]"):
        Box([0.0, 2.0, 0.0], [1.0, 1.0, 1.0], name="bad")
    assert issubclass(EmptySetError, SetError)


def test_as_polytope_and_repr() -> None:
    B = Box([0, 0], [1, 2], name="B")
    assert as_polytope(B) is B
    with pytest.raises(SetError):
        as_polytope(np.eye(2))  # type: ignore[arg-type]
    assert repr(triangle()) == "Polytope('T', 3 constraints in R^2)"
    assert "Box('B'" in repr(B) and "R^2" in repr(B)
    assert isinstance(Polytope.from_box([0], [1]), Box)


# ------------------------------------------------------------------------------------------
# support, vertices, Chebyshev centre, redundancy
# ------------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 3))
def test_support_matches_brute_force_over_vertices(seed: int, n: int) -> None:
    P = random_polytope(seed, n)
    V = P.vertices()
    assert np.all(P.contains_points(V, tol=1e-7))
    D = directions(seed, n)
    np.testing.assert_allclose(P.support_many(D), (V @ D.T).max(axis=0), rtol=1e-7, atol=1e-7)
    assert P.support(D[0]) == pytest.approx(float(np.max(V @ D[0])), abs=1e-7)
    # re-hulling the vertices gives the same set
    assert Polytope.from_vertices(V).equals(P)


def test_vertices_of_triangle_from_h_rep() -> None:
    V = triangle().vertices()
    np.testing.assert_allclose(sorted_rows(V), [[0, 0], [0, 1], [1, 0]], atol=1e-9)


def test_vertices_of_flat_h_representations() -> None:
    # the segment x + y = 1, 0 <= x <= 1 (an equality written as two inequalities)
    seg = Polytope([[1, 1], [-1, -1], [1, 0], [-1, 0]], [1, -1, 1, 0])
    np.testing.assert_allclose(sorted_rows(seg.vertices()), [[0, 1], [1, 0]], atol=1e-9)
    # a square face of the unit cube in R^3 (z = 0.5) and a single point
    face = Polytope(np.vstack([np.eye(3), -np.eye(3)]), [1, 1, 0.5, 0, 0, -0.5])
    np.testing.assert_allclose(
        sorted_rows(face.vertices()),
        [[0, 0, 0.5], [0, 1, 0.5], [1, 0, 0.5], [1, 1, 0.5]],
        atol=1e-9,
    )
    pt = Polytope([[1, 0], [-1, 0], [0, 1], [0, -1]], [2, -2, 3, -3])
    np.testing.assert_allclose(pt.vertices(), [[2, 3]], atol=1e-9)


def test_chebyshev_center_of_box_is_its_centre() -> None:
    B = Box([0.0, -1.0, 2.0], [4.0, 1.0, 8.0])
    for S in (B, general(B)):
        c, r = S.chebyshev_center()
        assert r == pytest.approx(1.0)
        # the smallest side fixes r; the centre of a box is the midpoint (Box path) and the
        # LP's centre must at least keep the unit ball inside
        assert S.contains(c) and np.all(c - r >= B.lb - 1e-9) and np.all(c + r <= B.ub + 1e-9)
    np.testing.assert_allclose(B.chebyshev_center()[0], [2.0, 0.0, 5.0])
    cube = general(Box([-1.0, 3.0], [1.0, 5.0]))
    c, r = cube.chebyshev_center()
    np.testing.assert_allclose(c, [0.0, 4.0], atol=1e-9)
    assert r == pytest.approx(1.0)
    c, r = triangle().chebyshev_center()
    assert r == pytest.approx(1.0 / (2.0 + np.sqrt(2.0)))
    np.testing.assert_allclose(c, [r, r], atol=1e-9)


def test_minimal_drops_redundant_and_inactive_rows() -> None:
    # the triangle plus x + y <= 3 (redundant), x <= 2 (redundant), y <= inf, a duplicate row
    P = Polytope(
        [[-1, 0], [0, -1], [1, 1], [1, 1], [1, 0], [0, 1], [-2, 0]],
        [0, 0, 1, 3, 2, INF, 0],
    )
    Q = P.minimal()
    assert Q.n_constraints == 3
    assert Q.equals(triangle())
    assert sorted_rows(np.column_stack([Q.H / np.abs(Q.H).max(1, keepdims=True), Q.h])).shape == (
        3,
        3,
    )
    # an axis box with inf rows: only finite rows are kept
    assert Box([0, -INF], [1, 2]).minimal().n_constraints == 3
    # minimal of an empty set is empty
    assert Polytope([[1.0], [-1.0]], [0.0, -1.0]).minimal().is_empty()


# ------------------------------------------------------------------------------------------
# emptiness and unboundedness
# ------------------------------------------------------------------------------------------


def test_emptiness_detection() -> None:
    E = Polytope([[1.0, 0.0], [-1.0, 0.0]], [0.0, -1.0], name="E")  # x <= 0 and x >= 1
    assert E.is_empty()
    assert not triangle().is_empty()
    assert not Polytope([[1.0], [-1.0]], [0.5, -0.5]).is_empty()  # a single point
    with pytest.raises(EmptySetError, match="'E'"):
        E.support([1.0, 0.0])
    with pytest.raises(EmptySetError):
        E.vertices()
    with pytest.raises(EmptySetError):
        E.chebyshev_center()
    with pytest.raises(EmptySetError):
        E.bounding_box()
    assert triangle().contains_set(E)  # the empty set is a subset of everything
    assert not E.contains_set(triangle())
    assert Box([0, 0], [1, 1]).intersect(Box([2, 2], [3, 3])).is_empty()
    assert E.linear_image([[1.0, 1.0]]).is_empty()
    assert E.minkowski_sum(triangle()).is_empty()


def test_unbounded_detection() -> None:
    U = Polytope([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], [1.0, 1.0, 1.0], name="strip")
    assert not U.is_bounded()
    assert triangle().is_bounded()
    assert U.support([-1.0, 0.0]) == INF
    assert U.support([1.0, 0.5]) == pytest.approx(1.5)
    with pytest.raises(UnboundedSetError):
        U.vertices()
    with pytest.raises(UnboundedSetError, match="unbounded"):
        U.bounding_box()
    with pytest.raises(UnboundedSetError):
        U.linear_image([[1.0, 0.0]])
    with pytest.raises(UnboundedSetError):
        U.minkowski_sum(triangle())
    with pytest.raises(UnboundedSetError):
        Polytope([[1.0, 0.0]], [1.0]).chebyshev_center()
    B = Box([0, -INF], [1, INF])
    assert not B.is_bounded()
    with pytest.raises(UnboundedSetError):
        B.vertices()
    # an invertible map works on unbounded sets
    img = U.linear_image([[2.0, 0.0], [0.0, 1.0]], [1.0, 0.0])
    assert img.contains([3.0, 1.0]) and not img.contains([3.1, 0.0]) and img.contains([-1e6, 0])


# ------------------------------------------------------------------------------------------
# Box fast paths against the general path
# ------------------------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(box=boxes(), seed=st.integers(0, 10_000))
def test_box_analytics_agree_with_general_path(
    box: tuple[np.ndarray, np.ndarray], seed: int
) -> None:
    lb, ub = box
    B = Box(lb, ub)
    P = general(B)
    n = B.dim
    rng = np.random.default_rng(seed)
    D = directions(seed, n, k=4)
    np.testing.assert_allclose(B.support_many(D), P.support_many(D), rtol=1e-8, atol=1e-8)
    assert B.support(D[0]) == pytest.approx(P.support(D[0]), abs=1e-8)
    X = rng.uniform(lb - 1.0, ub + 1.0, size=(20, n))
    np.testing.assert_array_equal(B.contains_points(X), P.contains_points(X))
    assert B.contains(X[0]) == P.contains(X[0])
    assert B.is_empty() is P.is_empty() is False
    assert B.is_bounded() is P.is_bounded() is True
    np.testing.assert_allclose(sorted_rows(B.vertices()), sorted_rows(P.vertices()), atol=1e-6)
    bb = P.bounding_box()
    np.testing.assert_allclose(bb.lb, lb, atol=1e-9)
    np.testing.assert_allclose(bb.ub, ub, atol=1e-9)
    assert B.chebyshev_center()[1] == pytest.approx(P.chebyshev_center()[1], abs=1e-8)
    # Box o Box operations agree with the general ones
    other = Box(lb + 0.3 * (ub - lb), ub + 0.7)  # overlaps B
    assert isinstance(B.minkowski_sum(other), Box)
    assert B.minkowski_sum(other).equals(P.minkowski_sum(general(other)), tol=1e-6)
    assert isinstance(B.intersect(other), Box)
    assert B.intersect(other).equals(P.intersect(general(other)))
    small = Box(-(ub - lb) / 4, (ub - lb) / 4)
    diff = B.pontryagin_difference(small)
    assert isinstance(diff, Box)
    assert diff.equals(P.pontryagin_difference(general(small)))
    np.testing.assert_allclose(diff.lb, lb + (ub - lb) / 4)
    # scaled
    assert B.scaled(2.0).equals(P.scaled(2.0))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_box_with_infinite_bounds_agrees_with_general_path(seed: int) -> None:
    rng = np.random.default_rng(seed)
    lb = np.array([-INF, 0.0, -1.0])
    ub = np.array([2.0, INF, 1.0])
    B = Box(lb, ub)
    P = general(B)
    D = rng.normal(size=(6, 3))
    D[0] = [1.0, 0.0, 0.5]
    D[1] = [0.0, -1.0, 0.0]
    np.testing.assert_allclose(B.support_many(D), P.support_many(D), rtol=1e-8, atol=1e-8)
    X = rng.normal(scale=3.0, size=(30, 3))
    np.testing.assert_array_equal(B.contains_points(X), P.contains_points(X))
    assert B.chebyshev_center()[1] == pytest.approx(P.chebyshev_center()[1])
    assert B.support([1.0, 0.0, 0.0]) == 2.0 and B.support([0.0, 1.0, 0.0]) == INF


# ------------------------------------------------------------------------------------------
# Minkowski sum and Pontryagin difference
# ------------------------------------------------------------------------------------------


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_pontryagin_then_minkowski_is_inside(seed: int) -> None:
    P = random_polytope(seed, 2, k=15).scaled(3.0)
    for Q in (Box([-0.1, -0.2], [0.2, 0.1]), random_polytope(seed + 1, 2, k=5).scaled(0.05)):
        c = Q.chebyshev_center()[0]
        Q = Q.linear_image(np.eye(2), -c)  # centre Q at the origin so P - Q is not empty
        D = P.pontryagin_difference(Q)
        R = D.minkowski_sum(Q)
        assert P.contains_set(R, tol=1e-7)
        # the defining property on sample points: x in D  =>  x + vert(Q) in P
        for x in D.vertices():
            assert np.all(P.contains_points(x + Q.vertices(), tol=1e-7))
        # and P - Q is the largest such set: its support equals h_i - support_Q(H_i)
        A, b = P.H, P.h
        np.testing.assert_array_less(D.support_many(A), b - Q.support_many(A) + 1e-7)


def test_minkowski_and_pontryagin_of_boxes_are_exact() -> None:
    B1 = Box([0.0, -1.0], [4.0, 1.0], name="B1")
    B2 = Box([-0.5, -0.25], [0.5, 0.25], name="B2")
    S = B1 + B2
    np.testing.assert_allclose(S.lb, [-0.5, -1.25])
    np.testing.assert_allclose(S.ub, [4.5, 1.25])
    D = B1 - B2
    np.testing.assert_allclose(D.lb, [0.5, -0.75])
    np.testing.assert_allclose(D.ub, [3.5, 0.75])
    assert (D + B2).equals(B1)
    assert (S - B2).equals(B1)
    # the same through the general path
    G = general(B1).pontryagin_difference(general(B2)).minkowski_sum(general(B2))
    assert G.equals(B1, tol=1e-7)
    assert (general(B1) & general(B2)).equals(B1 & B2)
    with pytest.raises(EmptySetError, match=r"B2.*B1|B1.*B2"):
        B2 - B1
    with pytest.raises(EmptySetError, match=r"'T'.*'B1'"):
        triangle() - B1


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_minkowski_sum_of_thin_box_and_simplex_in_r4(seed: int) -> None:
    # degenerate input (many coplanar vertex sums) on which floating-point cddlib drops facets
    rng = np.random.default_rng(seed)
    lb = rng.normal(size=4)
    thin = general(Box(lb, lb + np.array([1e-3, 1.0, 1.0, 1.0])))
    simplex = Polytope.from_vertices(0.3 * rng.normal(size=(5, 4)))
    S = thin.minkowski_sum(simplex)
    assert S.is_bounded()
    D = rng.normal(size=(12, 4))
    np.testing.assert_allclose(
        S.support_many(D), thin.support_many(D) + simplex.support_many(D), atol=1e-7
    )
    R = Polytope(S.H, S.h)  # forget the known vertices: enumerate them from the H-rep
    np.testing.assert_allclose(sorted_rows(R.vertices(), 6), sorted_rows(S.vertices(), 6))


def test_minkowski_sum_of_triangle_and_box_vertices() -> None:
    S = triangle() + Box([0.0, 0.0], [1.0, 1.0])
    expected = [[0, 0], [2, 0], [2, 1], [1, 2], [0, 2]]
    np.testing.assert_allclose(sorted_rows(S.vertices()), sorted_rows(expected), atol=1e-9)


# ------------------------------------------------------------------------------------------
# linear images and preimages
# ------------------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(box=boxes(n_max=3), seed=st.integers(0, 10_000), p=st.integers(1, 4))
def test_linear_image_of_box_by_random_matrix(
    box: tuple[np.ndarray, np.ndarray], seed: int, p: int
) -> None:
    lb, ub = box
    B = Box(lb, ub)
    n = B.dim
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(p, n))
    c = rng.normal(size=p)
    img = B.linear_image(M, c)
    assert img.dim == p
    # contains the images of the box's corners
    Vb = B.vertices()
    W = Vb @ M.T + c
    assert np.all(img.contains_points(W, tol=1e-6))
    # its own vertices are images of corners (vert(M B + c) is a subset of M vert(B) + c)
    Vi = img.vertices()
    dist = np.min(np.linalg.norm(Vi[:, None, :] - W[None, :, :], axis=2), axis=1)
    assert np.all(dist < 1e-6 * (1.0 + np.abs(W).max()))
    # support_{MB + c}(a) == support_B(M^T a) + a^T c, both ways of containment
    A = rng.normal(size=(10, p))
    np.testing.assert_allclose(
        img.support_many(A), B.support_many(A @ M) + A @ c, rtol=1e-6, atol=1e-6
    )


def test_projection_of_box_from_r4_to_r2() -> None:
    B = Box([0.0, -3.0, -1.0, -3.0], [30.0, 3.0, 1.0, 3.0])
    M = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # (px, py)
    img = B.linear_image(M)
    assert img.dim == 2
    assert img.equals(Box([0.0, -1.0], [30.0, 1.0]))
    np.testing.assert_allclose(
        sorted_rows(img.vertices()), sorted_rows([[0, -1], [0, 1], [30, -1], [30, 1]])
    )


def test_rank_one_image_is_a_segment() -> None:
    B = Box([0.0, 0.0], [1.0, 2.0])
    M = np.array([[1.0, 1.0], [2.0, 2.0]])
    seg = B.linear_image(M)
    assert seg.dim == 2 and seg.is_bounded() and not seg.is_empty()
    V = sorted_rows(seg.vertices())
    np.testing.assert_allclose(V, [[0.0, 0.0], [3.0, 6.0]], atol=1e-9)
    assert seg.contains([1.5, 3.0])
    assert not seg.contains([1.5, 3.1], tol=1e-6)
    assert seg.chebyshev_center()[1] == pytest.approx(0.0, abs=1e-9)
    again = Polytope(seg.H, seg.h)  # the same H-rep without the known vertices
    np.testing.assert_allclose(sorted_rows(again.vertices()), V, atol=1e-7)
    # support function of the flat image, both directions
    for a in ([1.0, 0.0], [-2.0, 1.0], [0.3, -0.7]):
        a = np.array(a)
        assert seg.support(a) == pytest.approx(B.support(M.T @ a), abs=1e-8)
    # a map into R^1
    line = B.linear_image([[1.0, -1.0]], [0.5])
    np.testing.assert_allclose(sorted_rows(line.vertices()), [[-1.5], [1.5]], atol=1e-9)


def test_preimage_and_permutation_image() -> None:
    B = Box([0.0, -1.0], [1.0, 1.0])
    M = np.array([[1.0, 1.0], [0.0, 1.0]])
    pre = B.preimage(M, [0.0, 0.5])  # {x : x1 + x2 in [0,1], x2 + 0.5 in [-1,1]}
    rng = np.random.default_rng(3)
    X = rng.uniform(-3, 3, size=(200, 2))
    np.testing.assert_array_equal(pre.contains_points(X), B.contains_points(X @ M.T + [0, 0.5]))
    perm = B.linear_image([[0.0, -2.0], [1.0, 0.0]], [1.0, 0.0])
    assert isinstance(perm, Box)
    np.testing.assert_allclose(perm.lb, [-1.0, 0.0])
    np.testing.assert_allclose(perm.ub, [3.0, 1.0])
    assert perm.equals(general(B).linear_image([[0.0, -2.0], [1.0, 0.0]], [1.0, 0.0]))


def test_scaled_and_bounding_box_of_triangle() -> None:
    T2 = triangle().scaled(2.0)
    assert T2.contains([1.0, 1.0]) and not T2.contains([1.1, 1.0])
    bb = triangle().bounding_box()
    np.testing.assert_allclose(bb.lb, [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(bb.ub, [1.0, 1.0], atol=1e-9)
    with pytest.raises(SetError):
        triangle().scaled(0.0)


# ------------------------------------------------------------------------------------------
# time-varying sets: the paper's obstacle windows
# ------------------------------------------------------------------------------------------

PY = 2  # states ordered (px, vx, py, vy)


def paper_set() -> TimeVaryingSet:
    base = Box([0.0, -3.0, -1.0, -3.0], [30.0, 3.0, 1.0, 3.0], name="X")
    w1 = Box([-INF, -INF, 0.4, -INF], [INF, INF, 1.0, INF], name="above")
    w2 = Box([-INF, -INF, -1.0, -INF], [INF, INF, -0.3, INF], name="below")
    return TimeVaryingSet(base, [TimeWindow(3.0, 3.5, w1), TimeWindow(7.0, 7.5, w2)], name="obs")


def test_time_window_validation_and_activity() -> None:
    w = TimeWindow(3.0, 3.5, Box([0.0], [1.0]))
    np.testing.assert_array_equal(
        w.active([2.9, 3.0, 3.2, 3.5, 3.5 + 1e-12, 3.6]), [False, True, True, True, True, False]
    )
    with pytest.raises(SetError, match="t_start"):
        TimeWindow(2.0, 1.0, Box([0.0], [1.0]))
    with pytest.raises(DimensionError, match=r"expected.*found"):
        TimeVaryingSet(Box([0.0, 0.0], [1.0, 1.0]), [w])


def test_obstacle_windows_at() -> None:
    S = paper_set()
    x = np.array([10.0, 1.0, 0.0, 0.0])  # py = 0
    assert S.dim == 4
    assert not S.at(3.2).contains(x)
    assert not S.contains(x, 3.2)
    assert S.violation(x, 3.2) == pytest.approx(0.4)
    assert S.at(5.0).contains(x) and S.contains(x, 5.0) and S.violation(x, 5.0) == 0.0
    assert S.at(5.0) is S.base
    assert not S.contains(x, 7.25) and S.violation(x, 7.25) == pytest.approx(0.3)
    assert S.contains([10.0, 1.0, 0.5, 0.0], 3.2)
    assert not S.contains([10.0, 1.0, 0.5, 0.0], 7.2)


def test_stacked_and_rhs() -> None:
    S = paper_set()
    H, h, owner = S.stacked()
    assert H.shape == (24, 4) and h.shape == (24,)
    np.testing.assert_array_equal(owner, [-1] * 8 + [0] * 8 + [1] * 8)
    times = np.arange(0.0, 10.0, 0.5)
    R = S.rhs(times)
    assert R.shape == (20, 24)
    np.testing.assert_array_equal(R[:, :8], np.broadcast_to(h[:8], (20, 8)))  # base always
    w1_rows = np.isfinite(R[:, 8:16]).any(axis=1)
    w2_rows = np.isfinite(R[:, 16:]).any(axis=1)
    np.testing.assert_array_equal(times[w1_rows], [3.0, 3.5])
    np.testing.assert_array_equal(times[w2_rows], [7.0, 7.5])
    i = int(np.flatnonzero(times == 3.0)[0])
    np.testing.assert_array_equal(R[i, 8:16], h[8:16])
    # rows (py <= 1 of window 1 and py >= -1 of window 2) carry the window values
    assert R[i, 8 + PY] == 1.0 and R[i, 8 + 4 + PY] == -0.4
    # the residual against rhs gives the same answer as at()
    x = np.array([10.0, 1.0, 0.0, 0.0])
    for t in times:
        r = S.rhs([t])[0]
        assert bool(np.all(H @ x <= r + 1e-9)) == S.at(float(t)).contains(x)


def test_tighten_windows_enlarges_obstacles_only() -> None:
    S = paper_set()
    T = S.tighten_windows(0.1)
    w1, w2 = T.windows[0].set, T.windows[1].set
    assert isinstance(w1, Box) and isinstance(w2, Box)
    assert w1.lb[PY] == pytest.approx(0.5) and w1.ub[PY] == 1.0  # py <= 1 untouched
    assert w2.ub[PY] == pytest.approx(-0.4) and w2.lb[PY] == -1.0  # py >= -1 untouched
    np.testing.assert_array_equal(np.isinf(w1.h), np.isinf(S.windows[0].set.h))
    assert T.base is S.base
    assert (T.windows[0].t_start, T.windows[0].t_end) == (3.0, 3.5)
    # the obstacle grew: py = 0.45 was allowed at 3.2, now it is not
    x = np.array([10.0, 0.0, 0.45, 0.0])
    assert S.contains(x, 3.2) and not T.contains(x, 3.2)
    # a per-coordinate margin and a general (non-Box) window row a x <= h with |a| weights
    Tv = S.tighten_windows(np.array([0.0, 0.0, 0.2, 0.0]))
    assert Tv.windows[0].set.lb[PY] == pytest.approx(0.6)  # type: ignore[attr-defined]
    G = TimeVaryingSet(
        S.base, [TimeWindow(0.0, 1.0, Polytope([[0.0, 0.0, -3.0, -4.0]], [-1.0]))]
    )
    Gt = G.tighten_windows(0.1)
    assert Gt.windows[0].set.h[0] == pytest.approx(-1.5)  # -1 - 0.1 * ||(0,0,-3,-4)||
    with pytest.raises(EmptySetError):
        S.tighten_windows(1.0)  # py >= 1.4 leaves nothing of the base
    with pytest.raises(SetError):
        S.tighten_windows(-0.1)


def test_time_varying_set_operations() -> None:
    S = paper_set()
    W = Box([-0.1, -0.1, -0.05, -0.1], [0.1, 0.1, 0.05, 0.1], name="W")
    D = S.pontryagin_difference(W)
    assert D.base.equals(Box([0.1, -2.9, -0.95, -2.9], [29.9, 2.9, 0.95, 2.9]))
    assert D.windows[0].set.lb[PY] == pytest.approx(0.45)  # type: ignore[attr-defined]
    assert D.windows[1].set.ub[PY] == pytest.approx(-0.35)  # type: ignore[attr-defined]
    M = S.map_sets(lambda s: s.scaled(2.0), windows_only=True)
    assert M.base is S.base and M.windows[0].set.lb[PY] == pytest.approx(0.8)  # type: ignore
    I = S.intersect_base(Box([0, -1, -1, -1], [5, 1, 1, 1]))
    assert not I.contains([6.0, 0.0, 0.0, 0.0], 0.0) and S.contains([6.0, 0.0, 0.0, 0.0], 0.0)
    assert len(I.windows) == 2
    with pytest.raises(DimensionError, match=r"expected.*found"):
        S.rhs(np.zeros((2, 2)))
