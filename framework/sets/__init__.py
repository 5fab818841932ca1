"""Convex polyhedral sets: :class:`Polytope`, :class:`Box` and time-varying sets.

A :class:`Polytope` is stored in H-representation ``{x : H x <= h}``.  Linear programs are
solved with HiGHS (:func:`mgmpc.lp.solve_lp`); facet and vertex enumeration are analytic or
combinatorial in small dimensions and use Qhull (cddlib as the fallback) above them
(:mod:`mgmpc.sets._kernels` explains why).

:class:`Box` is an axis-aligned polytope with analytic fast paths.  :class:`TimeVaryingSet` is
a base polytope plus :class:`TimeWindow` s of *absolute* time during which extra constraints
hold (the obstacles of the paper).

All sets are immutable: their arrays are read-only and every operation returns a new set.

Conventions
-----------
* Rows with ``h_i = +inf`` are inactive (they constrain nothing).  They are kept in ``H``/``h``
  so that row indices stay stable (a :class:`Box` always has ``2 n`` rows), and dropped by
  :meth:`Polytope.minimal`.
* Membership tolerances are absolute on the stored rows: ``x`` is in the set when
  ``H x - h <= tol`` row by row.
* The empty set is representable; its canonical form is the single row ``0 x <= -1``.

Layout
------
* :mod:`mgmpc.sets._kernels`: LP wrapper, hulls, vertex enumeration and small array helpers;
* :mod:`mgmpc.sets.polytope`: :class:`Polytope`, :class:`Box`, :func:`as_polytope`,
  :func:`tightened_rhs`;
* :mod:`mgmpc.sets.timevarying`: :class:`TimeWindow`, :class:`TimeVaryingSet`;
* :mod:`mgmpc.sets.ellipsoid`: :class:`Ellipsoid`.

Every name of the former single module ``mgmpc/sets.py`` is importable from here.
"""

from __future__ import annotations

from mgmpc.sets._kernels import _ZERO_ROW as _ZERO_ROW
from mgmpc.sets._kernels import BoolArray as BoolArray
from mgmpc.sets._kernels import FloatArray as FloatArray
from mgmpc.sets._kernels import _cdd_facets as _cdd_facets
from mgmpc.sets._kernels import _dedupe as _dedupe
from mgmpc.sets._kernels import _empty_rows as _empty_rows
from mgmpc.sets._kernels import _facets_of_cloud as _facets_of_cloud
from mgmpc.sets._kernels import _free as _free
from mgmpc.sets._kernels import _hull as _hull
from mgmpc.sets._kernels import _LPResult as _LPResult
from mgmpc.sets._kernels import _matrix as _matrix
from mgmpc.sets._kernels import _null_space as _null_space
from mgmpc.sets._kernels import _readonly as _readonly
from mgmpc.sets._kernels import _shape_str as _shape_str
from mgmpc.sets._kernels import _solve_lp as _solve_lp
from mgmpc.sets._kernels import _vector as _vector
from mgmpc.sets._kernels import _vertices_full_dim as _vertices_full_dim
from mgmpc.sets.ellipsoid import Ellipsoid as Ellipsoid
from mgmpc.sets.polytope import MAX_BOX_VERTICES as MAX_BOX_VERTICES
from mgmpc.sets.polytope import Box as Box
from mgmpc.sets.polytope import Polytope as Polytope
from mgmpc.sets.polytope import _with_rhs as _with_rhs
from mgmpc.sets.polytope import as_polytope as as_polytope
from mgmpc.sets.polytope import tightened_rhs as tightened_rhs
from mgmpc.sets.timevarying import TimeVaryingSet as TimeVaryingSet
from mgmpc.sets.timevarying import TimeWindow as TimeWindow

__all__ = [
    "Polytope",
    "Box",
    "as_polytope",
    "TimeWindow",
    "TimeVaryingSet",
    "tightened_rhs",
    "Ellipsoid",
]
