"""acados back end (optional extra ``mgmpc[acados]``): SQP-RTI on generated and compiled C code.

For *full* problems only: one stage (no projection, no tree, no tube, no disturbance offsets),
every row other than the initial state and the dynamics a bound on one state or one input (box
constraints, time windows included), a stage-wise cost without references by time. Anything else
is refused at build with the feature named (:meth:`AcadosBackend.check_structure`).

Built once (docs/backends.md, "acados"):

- the stage's model, cost and terminal cost become an ``AcadosOcp`` with discrete dynamics and an
  external cost; the C code is generated and compiled once per problem into a build directory
  keyed by a hash of the problem (``$MGMPC_ACADOS_DIR``, default ``~/.cache/mgmpc/acados``) and
  loaded from there by every later controller of the same problem;
- the bounds are set per shooting node, again only when the windows' activity pattern changes.

A step: the controller's warm start (the previous solution shifted by one step) is written into
the solver's iterate, then one SQP-RTI iteration (one QP, HPIPM). Without a warm start (the first
step, the controller's cold retry) the solver is reset and iterated from the roll-out to ``tol``.
The answer goes through the controller's verification like any other back end's.

acados is imported only when a controller is created: the plugin loads without it.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.backend_options import Opt, check_choice, check_number, check_options, check_solver_name
from mgmpc.errors import BackendError, ConfigError, UnsupportedProblemError
from mgmpc.features import refuse_features
from mgmpc.transcription import Transcription

__all__ = ["AcadosBackend", "EXTRA", "MODES", "HESSIANS", "build_root"]

#: How to install what this back end needs.
EXTRA = "pip install 'mgmpc[acados]'"
#: ``"rti"``: one SQP-RTI iteration per warm step; ``"sqp"``: iterate every step to ``tol``.
MODES = ("rti", "sqp")
#: ``"gauss-newton"``: the cost's Hessian only; ``"exact"``: with the dynamics' (mirrored).
HESSIANS = ("gauss-newton", "exact")
#: The QP solvers (acados' names).
_QP = {"hpipm": "PARTIAL_CONDENSING_HPIPM", "hpipm-full": "FULL_CONDENSING_HPIPM",
       "qpoases": "FULL_CONDENSING_QPOASES"}
#: A bound on an index that is bounded at some time but not now (acados 0.2 has no infinity).
_BIG = 1e9
#: acados' return statuses -> the normalised ones (:data:`mgmpc.backend.NORMALISED_STATUSES`).
_STATUS = {0: ("success", "optimal"), 1: ("NaN or failure", "error"),
           2: ("maximum iterations", "max_iter"), 3: ("minimum step", "error"),
           4: ("QP solver failed", "error")}
#: Settings of the generated solver a problem file may set (they are part of the build's hash).
_OPTIONS: dict[str, Opt] = {
    "qp_solver_iter_max": Opt("int", lo=1),
    "qp_solver_warm_start": Opt("int", lo=0, hi=2),
    "qp_tol": Opt("number", lo=0.0),
    "levenberg_marquardt": Opt("number", lo=0.0),
    "hpipm_mode": Opt("choice", choices=("BALANCE", "SPEED_ABS", "SPEED", "ROBUST")),
}


def build_root() -> Path:
    """The directory the generated solvers are cached in: ``$MGMPC_ACADOS_DIR`` or
    ``~/.cache/mgmpc/acados``.

    Returns
    -------
    Path
    """
    env = os.environ.get("MGMPC_ACADOS_DIR")
    return Path(env) if env else Path.home() / ".cache" / "mgmpc" / "acados"


def _load_acados() -> Any:
    """Import the acados wheel's Python interface with its paths set and its libraries loaded.

    Raises
    ------
    BackendError
        acados is missing, or its casadi clobbered the installed casadi.
    """
    try:
        acados = importlib.import_module("acados")
        template = importlib.import_module("acados.acados_template")
    except ImportError as exc:
        raise BackendError(
            f"back end 'acados' needs the acados Python interface, which is not installed "
            f"({exc}); install the optional extra: {EXTRA}, or choose back end 'sqp' or "
            f"'casadi'.") from None
    _check_casadi()
    os.environ.setdefault("ACADOS_SOURCE_DIR", acados.DIR)
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", acados.TEMPLATE_DIR)
    os.environ.setdefault("TERA_PATH", acados.TERA_PATH)
    # the wheel's libacados finds its siblings by name only: load them first, globally
    for lib in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so"):
        path = os.path.join(acados.LIB_DIR, lib)
        if os.path.exists(path):
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
    return template


def _check_casadi() -> None:
    """The wheel vendors a casadi into the same ``casadi/`` folder: installed after casadi, it
    replaces casadi's core by its own (no IPOPT, plugins that no longer load)."""
    from importlib import metadata

    try:
        declared = metadata.version("casadi")
    except metadata.PackageNotFoundError:
        return
    if ca.__version__ != declared:
        raise BackendError(
            f"back end 'acados': the casadi that imports is {ca.__version__}, but the installed "
            f"casadi package is {declared}: the acados wheel's vendored casadi overwrote casadi's "
            f"files (it was installed after casadi); repair with: pip install --force-reinstall "
            f"--no-deps casadi=={declared}")


@contextlib.contextmanager
def _quiet(log: Path) -> Iterator[None]:
    """Send what acados and ``make`` print (Python's streams and file descriptors 1 and 2) to
    ``log``: a ``--json -`` on standard output stays JSON."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with open(log, "a", encoding="utf-8", errors="replace") as fh:
        try:
            os.dup2(fh.fileno(), 1)
            os.dup2(fh.fileno(), 2)
            with contextlib.redirect_stdout(fh), contextlib.redirect_stderr(fh):
                yield
        finally:
            fh.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


class AcadosBackend(Backend):
    """Full problems (one stage, box constraints) by acados' SQP-RTI; built and compiled once.

    Parameters
    ----------
    transcription : Transcription
        The OCP.
    solver : str
        The QP solver: ``"hpipm"`` (default, partial condensing), ``"hpipm-full"`` or
        ``"qpoases"`` (full condensing).
    mode : str
        ``"rti"`` (default) or ``"sqp"`` (:data:`MODES`).
    hessian : str
        ``"gauss-newton"`` (default) or ``"exact"`` (:data:`HESSIANS`).
    options : dict, optional
        Settings of the generated solver (``qp_solver_iter_max``, ``qp_solver_warm_start``,
        ``qp_tol``, ``levenberg_marquardt``, ``hpipm_mode``).
    max_iter : int
        Most SQP-RTI iterations of one solve (>= 1).
    tol : float
        A cold solve, and every solve in mode ``"sqp"``, stops when
        ``max|dw| <= tol (1 + max|w|)`` (> 0).
    defect_tol : float
        A warm solve in mode ``"rti"`` takes one iteration, and another while the largest
        dynamics defect ``|x(j+1) - f(x(j), u(j))|`` exceeds it (> 0): one iteration from a
        nonlinear model's warm start leaves a defect the controller's verification rejects.
    allow_unsafe : bool
        Accepted for the common signature; the settings are always checked.

    Raises
    ------
    BackendError
        acados is not installed (the message names the extra), or the code did not compile.
    UnsupportedProblemError
        A problem that is not a full one (:meth:`check_structure`).
    ConfigError
        Unknown option, solver, mode or Hessian, or a value out of range.
    """

    name: ClassVar[str] = "acados"
    supports_trees: ClassVar[bool] = False
    #: Full problems only: the conformance check (:func:`mgmpc.conformance.check_backend`)
    #: gives it a one-stage OCP.
    single_stage: ClassVar[bool] = True
    #: What the optional extra brings: tests of conformance skip without it.
    optional_modules: ClassVar[tuple[str, ...]] = ("acados.acados_template",)
    solvers: ClassVar[tuple[str, ...]] = tuple(_QP)
    allowed_options: ClassVar[dict[str, dict[str, Opt]]] = dict.fromkeys(_QP, _OPTIONS)

    def __init__(self, transcription: Transcription, solver: str = "hpipm", mode: str = "rti",
                 hessian: str = "gauss-newton", options: dict[str, Any] | None = None,
                 max_iter: int = 50, tol: float = 1e-8, defect_tol: float = 1e-8, *,
                 allow_unsafe: bool = False,
                 **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'acados': unknown option(s) {sorted(unknown)}; accepted: solver, mode, "
                f"hessian, options, max_iter, tol, defect_tol.")
        solver = check_solver_name(solver, self.solvers, who="back end 'acados'")
        self.mode = check_choice(mode, MODES, "mode", who="acados")
        self.hessian = check_choice(hessian, HESSIANS, "hessian", who="acados")
        self.max_iter = int(check_number(max_iter, "max_iter", who="acados", integer=True))
        self.tol = float(check_number(tol, "tol", who="acados"))
        self.defect_tol = float(check_number(defect_tol, "defect_tol", who="acados"))
        self.settings = check_options(options, _OPTIONS, {}, who=f"back end 'acados', solver "
                                      f"'{solver}'")
        self.solver_name = solver
        super().__init__(transcription, allow_unsafe=allow_unsafe)
        self.check_structure(transcription)
        template = _load_acados()
        self._build(transcription, template)
        self._key: bytes | None = None
        self._reset_next = True
        self._last_w0: np.ndarray | None = None
        self._bound_cache: dict[bytes, np.ndarray] = {}

    # ------------------------------------------------------------------ what it accepts
    @classmethod
    def check_structure(cls, tr: Transcription) -> None:
        """Refuse anything but a full problem, naming the feature.

        Parameters
        ----------
        tr : Transcription
            The OCP.

        Raises
        ------
        UnsupportedProblemError
            More than one stage, an initial tube, disturbance offsets, references by time, or
            a row that is not a bound on one state or input (other than the initial state and
            the dynamics).
        ConfigError
            Soft constraints, norm bounds or norm costs (:func:`mgmpc.features.refuse_features`).
        """
        who = "back end 'acados' solves full problems only (one stage, box constraints)"
        other = "; use back end 'sqp' or 'casadi'."
        segs = tr.graph.segments
        if len(segs) != 1:
            raise UnsupportedProblemError(
                f"{who}, but the prediction has {len(segs)} segments (several stages or a "
                f"scenario tree){other}")
        s = segs[0]
        if s.initial_tube is not None:
            raise UnsupportedProblemError(f"{who}, but stage 1 ('{s.label}') starts in an initial "
                                          f"tube (scheme '{s.scheme}'){other}")
        if s.disturbance is not None and np.any(np.asarray(s.disturbance) != 0):
            raise UnsupportedProblemError(f"{who}, but stage 1 ('{s.label}') carries disturbance "
                                          f"offsets in its dynamics{other}")
        refuse_features(tr, "acados", ())
        if tr.has_references:
            raise UnsupportedProblemError(f"{who}, but the cost has references by time "
                                          f"(cost.x_ref_table or x_ref_t){other}")
        vb = tr.variable_bounds()
        kinds = np.empty(tr.ng, dtype=object)
        for b in tr.blocks:
            kinds[b.start:b.start + b.size] = b.kind
        for row in vb.rest.rows:
            if kinds[row] not in ("initial", "dynamics"):
                raise UnsupportedProblemError(
                    f"{who}, but row {tr.label(int(row), 0.0)} is not a bound on one state or "
                    f"input{other}")

    # ------------------------------------------------------------------ built once
    def _build(self, tr: Transcription, template: Any) -> None:
        """The AcadosOcp, its code generated and compiled (or loaded from the build cache)."""
        s = tr.graph.segments[0]
        m, N = s.model, s.steps
        L = tr.layouts[0]
        self._X, self._U, self.N = L.X, L.U, N
        self._f = m.casadi_function()
        self._F: ca.Function | None = self._f.map(N) if N else None
        nx, nu = m.nx, m.nu
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        weight = float(tr.weights[0])
        dyn = m.casadi_function()(x, u)
        stage = weight * s.cost.stage(x, u)
        term = weight * s.cost.terminal(x)
        self._check_cost(tr, x, u, stage, term)
        # which indices ever carry a bound (base rows or any window)
        lbw, ubw = self._bounds_any(tr)
        ix = [np.flatnonzero(np.isfinite(lbw[L.X[:, j]]) | np.isfinite(ubw[L.X[:, j]]))
              for j in range(N + 1)]
        iu = [np.flatnonzero(np.isfinite(lbw[L.U[:, j]]) | np.isfinite(ubw[L.U[:, j]]))
              for j in range(N)]
        # acados has one index set for the middle nodes: their union
        self._ix = np.unique(np.concatenate(ix[1:N] or [np.zeros(0, int)])).astype(int)
        self._iu = np.unique(np.concatenate(iu)).astype(int) if N else np.zeros(0, int)
        self._ixe = ix[N]
        qp = _QP[self.solver_name]
        funcs = ca.Function("key", [x, u], [dyn, stage, term]).serialize()
        key = json.dumps({"f": funcs, "N": N, "dt": m.dt, "ix": self._ix.tolist(),
                          "iu": self._iu.tolist(), "ixe": self._ixe.tolist(), "qp": qp,
                          "hessian": self.hessian, "settings": self.settings,
                          "casadi": ca.__version__}, sort_keys=True)
        digest = hashlib.sha256(key.encode()).hexdigest()[:16]
        name = f"mgmpc_{digest}"
        ocp = template.AcadosOcp()
        model = template.AcadosModel()
        model.name, model.x, model.u = name, x, u
        model.disc_dyn_expr = dyn
        model.cost_expr_ext_cost = stage
        model.cost_expr_ext_cost_e = term
        ocp.model = model
        ocp.dims.N = N
        ocp.cost.cost_type = "EXTERNAL"
        ocp.cost.cost_type_e = "EXTERNAL"
        ocp.constraints.x0 = np.zeros(nx)
        big = np.full(nx, _BIG)
        if self._ix.size:
            ocp.constraints.idxbx = self._ix
            ocp.constraints.lbx, ocp.constraints.ubx = -big[self._ix], big[self._ix]
        if self._iu.size:
            ocp.constraints.idxbu = self._iu
            bu = np.full(self._iu.size, _BIG)
            ocp.constraints.lbu, ocp.constraints.ubu = -bu, bu
        if self._ixe.size:
            ocp.constraints.idxbx_e = self._ixe
            ocp.constraints.lbx_e, ocp.constraints.ubx_e = -big[self._ixe], big[self._ixe]
        so = ocp.solver_options
        so.integrator_type = "DISCRETE"
        so.nlp_solver_type = "SQP_RTI"
        so.qp_solver = qp
        so.hessian_approx = "EXACT"
        so.exact_hess_dyn = 1 if self.hessian == "exact" else 0
        so.exact_hess_constr = 0
        if self.hessian == "exact":
            so.regularize_method = "MIRROR"
        so.print_level = 0
        so.tf = N * m.dt
        for k, v in self.settings.items():
            setattr(so, k, v)
        root = build_root() / digest
        root.mkdir(parents=True, exist_ok=True)
        ocp.code_export_directory = str(root / "c_generated_code")
        json_file = str(root / "ocp.json")
        lib = root / "c_generated_code" / f"libacados_ocp_solver_{name}.so"
        log = root / "build.log"
        import fcntl

        with open(root / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # one process generates; the others wait and load
            fresh = not lib.exists()
            cwd = os.getcwd()
            try:
                with _quiet(log):
                    self._solver = template.AcadosOcpSolver(
                        ocp, json_file=json_file, generate=fresh, build=fresh, verbose=False)
            except Exception as exc:  # noqa: BLE001 - generation, make or loading: all reported
                tail = log.read_text(errors="replace").strip().splitlines()[-5:] if log.exists() else []
                raise BackendError(
                    f"back end 'acados': generating or compiling the solver in {root} failed "
                    f"({type(exc).__name__}: {exc}); the build log ends with: {' | '.join(tail)}; "
                    f"a C compiler (cc) and make must be on PATH.") from exc
            finally:
                os.chdir(cwd)
        self.build_dir = root
        self.built_now = fresh
        self._bind(nx, nu)

    @staticmethod
    def _check_cost(tr: Transcription, x: ca.SX, u: ca.SX, stage: ca.SX, term: ca.SX) -> None:
        """The stage-wise cost must be the transcription's objective (checked at a point)."""
        L, N = tr.layouts[0], tr.graph.segments[0].steps
        rng = np.random.default_rng(0)
        w = rng.standard_normal(tr.nw)
        x0 = w[L.X[:, 0]]
        fs = ca.Function("stage", [x, u], [stage])
        ft = ca.Function("term", [x], [term])
        total = sum(float(fs(w[L.X[:, j]], w[L.U[:, j]])) for j in range(N))
        total += float(ft(w[L.X[:, N]]))
        f = tr.objective(w, x0)
        if not np.isclose(total, f, rtol=1e-9, atol=1e-9):
            raise UnsupportedProblemError(
                f"back end 'acados' solves full problems only (one stage, box constraints), but "
                f"the objective is not the sum of the stage costs and the terminal cost "
                f"({f:.6g} against {total:.6g} at a test point); use back end 'sqp' or 'casadi'.")

    @staticmethod
    def _bounds_any(tr: Transcription) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds with every window active: which indices are ever bounded."""
        tv = tr.tv
        ubg = tr.ubg.copy()
        ubg[tv.rows] = np.minimum(ubg[tv.rows], tv.h)
        lbw, ubw, _, _ = tr.box_bounds(tr.lbg, ubg)
        lb0, ub0, _, _ = tr.box_bounds(*tr.bounds(0.0))
        return np.where(np.isfinite(lb0), lb0, lbw), np.where(np.isfinite(ub0), ub0, ubw)

    def _bind(self, nx: int, nu: int) -> None:
        """Direct ctypes calls on node buffers for the per-node getters and setters (the
        wrapper's ``set`` and ``get`` look up and re-declare each function on every call), and
        CasADi function buffers for the model and the objective (no DM conversions)."""
        sv = self._solver
        lib = sv.shared_lib
        sig = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
               ctypes.c_void_p]
        for fn in ("ocp_nlp_out_set", "ocp_nlp_out_get", "ocp_nlp_constraints_model_set"):
            getattr(lib, fn).argtypes = sig
        self._out_set, self._out_get = lib.ocp_nlp_out_set, lib.ocp_nlp_out_get
        self._con_set = lib.ocp_nlp_constraints_model_set
        self._ptr = (sv.nlp_config, sv.nlp_dims, sv.nlp_out, sv.nlp_in)
        # acados multiplies each stage cost by its time step: the transcription's cost is a sum
        cost_set = lib.ocp_nlp_cost_model_set
        cost_set.argtypes = sig
        one = np.ones(1)
        for j in range(self.N):
            cost_set(sv.nlp_config, sv.nlp_dims, sv.nlp_in, j, b"scaling", one.ctypes.data)
        solve = getattr(lib, f"{sv.model_name}_acados_solve")
        solve.argtypes, solve.restype = [ctypes.c_void_p], ctypes.c_int
        self._solve_c = solve
        self._capsule = sv.capsule
        X, U, N = self._X, self._U, self.N
        # the iterate node by node (acados' order): w[_xi] is x(0), x(1), ... one after another
        self._xi, self._ui = X.T.copy(), U[:, :N].T.copy()
        self._xa, self._ua = np.zeros((N + 1, nx)), np.zeros((N, nu))
        self._px = [self._xa[j].ctypes.data for j in range(N + 1)]
        self._pu = [self._ua[j].ctypes.data for j in range(N)]
        # per node: the bounded columns of w and buffers for their bounds
        # (field names, first node, columns of w per node) of the input, state, terminal bounds
        self._bnodes = [((b"lbu", b"ubu"), 0, U[self._iu, :N].T.copy()),
                        ((b"lbx", b"ubx"), 1, X[self._ix, 1:N].T.copy()),
                        ((b"lbx", b"ubx"), N, X[self._ixe, N:N + 1].T.copy())]
        self._bset: np.ndarray | None = None  # the (lo, hi) of w last handed to acados
        # model and objective through function buffers (X column-major: node after node)
        self._xf = np.zeros(nx * N)
        self._dyn_in = (np.zeros(nx * N), np.zeros(nu * N))
        self._dyn_buf = self._buffer(self._F, self._dyn_in, self._xf) if self._F is not None else None
        self._wv, self._x0v, self._fv = np.zeros(self.transcription.nw), np.zeros(nx), np.zeros(1)
        self._f_io = (np.zeros(nx), np.zeros(nu), np.zeros(nx))
        self._f_buf = self._buffer(self._f, self._f_io[:2], self._f_io[2])
        get = lib.ocp_nlp_get
        get.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]
        self._time = np.zeros(1)
        self._get_time = lambda: get(sv.nlp_config, sv.nlp_solver, b"time_tot",
                                     self._time.ctypes.data)
        tr = self.transcription
        self._obj_buf = self._buffer(ca.Function("mgmpc_acados_f", [tr.w, tr.p], [tr.f]),
                                     (self._wv, self._x0v), self._fv)

    @staticmethod
    def _buffer(fn: ca.Function, args: tuple[np.ndarray, ...], out: np.ndarray) -> Any:
        """``fn`` bound to ``args`` and ``out`` (call the result to evaluate in place)."""
        buf, trigger = fn.buffer()
        for k, a in enumerate(args):
            buf.set_arg(k, memoryview(a))  # type: ignore[arg-type]
        buf.set_res(0, memoryview(out))  # type: ignore[arg-type]
        return (buf, trigger)

    # ------------------------------------------------------------------ per step
    def _set_con(self, stage: int, field: bytes, v: np.ndarray) -> None:
        c, d, _, i = self._ptr
        self._con_set(c, d, i, stage, field, np.ascontiguousarray(v, float).ctypes.data)

    def _write(self, w: np.ndarray) -> None:
        """The iterate ``w`` (transcription layout) into the solver."""
        c, d, o, _ = self._ptr
        self._xa[:] = w[self._xi]
        self._ua[:] = w[self._ui]
        for j, p in enumerate(self._px):
            self._out_set(c, d, o, j, b"x", p)
        for j, p in enumerate(self._pu):
            self._out_set(c, d, o, j, b"u", p)

    def _read(self) -> np.ndarray:
        """The solver's iterate in the transcription's layout."""
        c, d, o, _ = self._ptr
        for j, p in enumerate(self._px):
            self._out_get(c, d, o, j, b"x", p)
        for j, p in enumerate(self._pu):
            self._out_get(c, d, o, j, b"u", p)
        w = np.empty(self.transcription.nw)
        w[self._xi] = self._xa
        w[self._ui] = self._ua
        return w

    def _set_bounds(self, t: float) -> bool:
        """Per-node bounds at ``t``: only the nodes whose bounds changed since the last solve;
        False when two bounds contradict each other (an infeasible OCP)."""
        tr = self.transcription
        key = tr.pattern(t)
        if key == self._key:
            return True
        got = self._bound_cache.get(key)
        if got is None:
            if len(self._bound_cache) >= 4096:
                self._bound_cache.clear()
            lbw, ubw, _, _ = tr.box_bounds(*tr.bounds(t))
            if np.any(lbw > ubw):
                return False
            got = self._bound_cache[key] = np.stack([np.where(np.isfinite(lbw), lbw, -_BIG),
                                                     np.where(np.isfinite(ubw), ubw, _BIG)])
        prev = self._bset
        changed = None if prev is None else np.any(got != prev, axis=0)
        for (lo_f, hi_f), first, cols in self._bnodes:
            if not cols.size:
                continue
            nodes = range(cols.shape[0]) if changed is None else np.flatnonzero(
                changed[cols].any(axis=1))
            for j in nodes:
                self._set_con(first + int(j), lo_f, got[0, cols[j]])
                self._set_con(first + int(j), hi_f, got[1, cols[j]])
        self._bset, self._key = got, key
        return True

    def _simulate_last(self, w: np.ndarray) -> None:
        """``x(N) = f(x(N-1), u(N-1))`` in ``w`` (the shifted warm start's new last state)."""
        if self.N:
            xin, uin, out = self._f_io
            xin[:] = w[self._xi[-2]]
            uin[:] = w[self._ui[-1]]
            self._f_buf[1]()
            w[self._xi[-1]] = out

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        """One SQP-RTI iteration from the shifted warm start ``w0``; from the roll-out (solver
        reset) to ``tol`` without one, or in mode ``"sqp"``. ``lam_g0`` is not used: acados
        keeps its own multipliers between solves."""
        tr = self.transcription
        x0 = np.asarray(x0, float)
        if not self._set_bounds(t):
            return SolveResult(w=tr.initial_guess(x0), success=False, objective=float("nan"),
                               status="acados: lower bound above upper bound (contradicting "
                                      "windows)", solve_time_s=0.0, iterations=0,
                               normalised="infeasible")
        self._set_con(0, b"lbx", x0)
        self._set_con(0, b"ubx", x0)
        cold = w0 is None or self._reset_next
        if cold:
            self._solver.reset()
            self._reset_next = False
        if w0 is None:
            w = tr.initial_guess(x0)
        else:  # the shifted solution, its last state simulated from the one before
            w = np.array(w0, float)
            w[self._X[:, 0]] = x0
            self._simulate_last(w)
            self._last_w0 = w
        self._write(w)
        return self._iterate(x0, w, rti=w0 is not None and self.mode == "rti")

    def fallback_solve(self, x0: np.ndarray, t: float) -> SolveResult | None:
        """SQP-RTI iterated to ``tol`` from this step's warm start (None without one): the
        second opinion when the single iteration and the cold retry from the roll-out fail."""
        if self._last_w0 is None:
            return None
        x0 = np.asarray(x0, float)
        if not self._set_bounds(t):
            return None
        self._set_con(0, b"lbx", x0)
        self._set_con(0, b"ubx", x0)
        self._solver.reset()
        self._write(self._last_w0)
        return self._iterate(x0, self._last_w0, rti=False)

    def _iterate(self, x0: np.ndarray, w: np.ndarray, rti: bool) -> SolveResult:
        """SQP-RTI iterations from the iterate ``w`` already in the solver: with ``rti``, one,
        and more only while the dynamics defect exceeds ``defect_tol``; otherwise until the step
        is below ``tol``; at most ``max_iter``."""
        spent, it, status, converged = 0.0, 0, 0, False
        for _ in range(self.max_iter):
            status = int(self._solve_c(self._capsule))
            self._get_time()
            spent += float(self._time[0])
            it += 1
            w_new = self._read()
            if status != 0:
                w = w_new
                break
            step = float(np.max(np.abs(w_new - w), initial=0.0))
            w = w_new
            if rti:
                if self._defect(w) <= self.defect_tol:
                    converged = True
                    break
            elif step <= self.tol * (1.0 + float(np.max(np.abs(w), initial=0.0))):
                converged = True
                break
        raw, normalised = _STATUS.get(status, (f"status {status}", "error"))
        if status == 0 and not converged:
            raw, normalised, status = (f"not converged in {self.max_iter} iterations", "max_iter",
                                       2)
        return SolveResult(w=w, status=f"acados: {raw}", success=status == 0,
                           objective=self._objective(w, x0), solve_time_s=spent, iterations=it,
                           normalised=normalised)

    def _defect(self, w: np.ndarray) -> float:
        """Largest ``|x(j+1) - f(x(j), u(j))|`` over the horizon."""
        if self._dyn_buf is None:
            return 0.0
        xin, uin = self._dyn_in
        xin[:] = w[self._xi[:-1]].ravel()
        uin[:] = w[self._ui].ravel()
        self._dyn_buf[1]()
        return float(np.max(np.abs(w[self._xi[1:]].ravel() - self._xf)))

    def _objective(self, w: np.ndarray, x0: np.ndarray) -> float:
        """``f(w, x0)`` of the transcription."""
        self._wv[:] = w
        self._x0v[:] = x0
        self._obj_buf[1]()
        return float(self._fv[0])

    def reset(self) -> None:
        """Forget the iterate and multipliers: the next solve starts from the roll-out."""
        self._reset_next = True
        self._last_w0 = None

    def limit_hint(self, kind: str) -> str:
        """Which option to raise for an iteration limit."""
        if kind == "iteration-limit":
            return f"raise backend option 'max_iter' (now {self.max_iter})"
        return ""
