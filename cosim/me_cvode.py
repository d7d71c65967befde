"""CVODE (SUNDIALS) for model-exchange FMUs; the event logic is in :mod:`cosim.model_exchange`.

`CVodeIntegrator`
    CVODE from the SUNDIALS 7 shared libraries that fmpy ships (the same ``CDLL`` objects
    ``fmpy.sundials.libraries`` loads). The functions are bound here with their own ctypes
    prototypes (fresh function objects, so fmpy's own bindings are untouched): fmpy's
    ``CVodeSolver`` hard-codes BDF and the absolute tolerance and does not bind
    ``CVodeSetStopTime``. BDF or Adams-Moulton with Newton iteration and a dense linear solver;
    the stop time is set to the end of every integration segment so the solver never steps past a
    communication point or a time event; root finding on the event indicators; ``CV_ONE_STEP``
    when the FMU needs ``completedIntegratorStep`` after every internal step, ``CV_NORMAL``
    otherwise. A model without states integrates one dummy state (x' = 0), as fmpy does, so its
    event indicators are still monitored.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable
from ctypes import CFUNCTYPE, POINTER, byref, c_char_p, c_double, c_int, c_int64, c_long, c_void_p, cast
from typing import Any

import numpy as np

from cosim.errors import SystemDefinitionError
from cosim.instance import CallFailed
from cosim.me_equations import REACHED, ROOT, STEP, ModelEquations

logger = logging.getLogger(__name__)

_DOUBLE_P = POINTER(c_double)

# -- SUNDIALS bindings ------------------------------------------------------------------------------

#: int (*CVRhsFn)(sunrealtype t, N_Vector y, N_Vector ydot, void *user_data), vectors as addresses
_RHS_FN = CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
#: int (*CVRootFn)(sunrealtype t, N_Vector y, sunrealtype *gout, void *user_data)
_ROOT_FN = CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
#: void (*SUNErrHandlerFn)(int line, const char *func, const char *file, const char *msg,
#:                         SUNErrCode err_code, void *err_user_data, SUNContext sunctx)
_ERR_FN = CFUNCTYPE(None, c_int, c_char_p, c_char_p, c_char_p, c_int, c_void_p, c_void_p)

_CV_NORMAL = 1
_CV_ONE_STEP = 2
_CV_TSTOP_RETURN = 1
_CV_ROOT_RETURN = 2
_LMM = {"adams": 1, "bdf": 2}  # CV_ADAMS, CV_BDF

#: CVODE return flags (cvode.h)
_CV_FLAGS = {
    -1: "CV_TOO_MUCH_WORK", -2: "CV_TOO_MUCH_ACC", -3: "CV_ERR_FAILURE", -4: "CV_CONV_FAILURE",
    -5: "CV_LINIT_FAIL", -6: "CV_LSETUP_FAIL", -7: "CV_LSOLVE_FAIL", -8: "CV_RHSFUNC_FAIL",
    -9: "CV_FIRST_RHSFUNC_ERR", -10: "CV_REPTD_RHSFUNC_ERR", -11: "CV_UNREC_RHSFUNC_ERR",
    -12: "CV_RTFUNC_FAIL", -13: "CV_NLS_INIT_FAIL", -14: "CV_NLS_SETUP_FAIL", -15: "CV_CONSTR_FAIL",
    -16: "CV_NLS_FAIL", -20: "CV_MEM_FAIL", -21: "CV_MEM_NULL", -22: "CV_ILL_INPUT",
    -23: "CV_NO_MALLOC", -24: "CV_BAD_K", -25: "CV_BAD_T", -26: "CV_BAD_DKY", -27: "CV_TOO_CLOSE",
    -28: "CV_VECTOROP_ERR", -32: "CV_CONTEXT_ERR", -99: "CV_UNRECOGNIZED_ERR",
}


class _Sundials:
    """The SUNDIALS functions used here, bound on the libraries fmpy loads."""

    def __init__(self) -> None:
        from fmpy.sundials import libraries as lib  # loads the shared libraries (and checks v7)

        core, nvec, cvode = lib.sundials_core, lib.sundials_nvecserial, lib.sundials_cvode

        def bind(dll: Any, name: str, restype: Any, *argtypes: Any) -> Any:
            fn = dll[name]  # a new function object: fmpy's own prototypes stay as they are
            fn.restype = restype
            fn.argtypes = list(argtypes)
            return fn

        vp, dbl = c_void_p, c_double
        self.SUNContext_Create = bind(core, "SUNContext_Create", c_int, c_int, POINTER(c_void_p))
        self.SUNContext_Free = bind(core, "SUNContext_Free", c_int, POINTER(c_void_p))
        self.SUNContext_ClearErrHandlers = bind(core, "SUNContext_ClearErrHandlers", c_int, vp)
        self.SUNContext_PushErrHandler = bind(core, "SUNContext_PushErrHandler", c_int, vp, _ERR_FN, vp)
        self.SUNContext_GetLogger = bind(core, "SUNContext_GetLogger", c_int, vp, POINTER(c_void_p))
        self.SUNLogger_SetWarningFilename = bind(core, "SUNLogger_SetWarningFilename", c_int, vp, c_char_p)
        self.N_VNew_Serial = bind(nvec, "N_VNew_Serial", vp, c_int64, vp)
        self.N_VGetArrayPointer_Serial = bind(nvec, "N_VGetArrayPointer_Serial", _DOUBLE_P, vp)
        self.N_VDestroy = bind(core, "N_VDestroy", None, vp)
        self.SUNDenseMatrix = bind(lib.sundials_sunmatrixdense, "SUNDenseMatrix", vp, c_int64, c_int64, vp)
        self.SUNMatDestroy = bind(core, "SUNMatDestroy", None, vp)
        self.SUNLinSol_Dense = bind(lib.sundials_sunlinsoldense, "SUNLinSol_Dense", vp, vp, vp, vp)
        self.SUNLinSolFree = bind(core, "SUNLinSolFree", c_int, vp)
        self.CVodeCreate = bind(cvode, "CVodeCreate", vp, c_int, vp)
        self.CVodeInit = bind(cvode, "CVodeInit", c_int, vp, _RHS_FN, dbl, vp)
        self.CVodeReInit = bind(cvode, "CVodeReInit", c_int, vp, dbl, vp)
        self.CVodeSStolerances = bind(cvode, "CVodeSStolerances", c_int, vp, dbl, dbl)
        self.CVodeSVtolerances = bind(cvode, "CVodeSVtolerances", c_int, vp, dbl, vp)
        self.CVodeRootInit = bind(cvode, "CVodeRootInit", c_int, vp, c_int, _ROOT_FN)
        self.CVodeSetLinearSolver = bind(cvode, "CVodeSetLinearSolver", c_int, vp, vp, vp)
        self.CVodeSetMaxNumSteps = bind(cvode, "CVodeSetMaxNumSteps", c_int, vp, c_long)
        self.CVodeSetStopTime = bind(cvode, "CVodeSetStopTime", c_int, vp, dbl)
        self.CVodeSetNoInactiveRootWarn = bind(cvode, "CVodeSetNoInactiveRootWarn", c_int, vp)
        self.CVodeGetRootInfo = bind(cvode, "CVodeGetRootInfo", c_int, vp, POINTER(c_int))
        self.CVodeGetNumSteps = bind(cvode, "CVodeGetNumSteps", c_int, vp, POINTER(c_long))
        self.CVode = bind(cvode, "CVode", c_int, vp, dbl, vp, _DOUBLE_P, c_int)
        self.CVodeFree = bind(cvode, "CVodeFree", None, POINTER(c_void_p))


_SUNDIALS: list[_Sundials] = []


def _sundials(instance: str) -> _Sundials:
    if not _SUNDIALS:
        try:
            _SUNDIALS.append(_Sundials())
        except Exception as exc:  # noqa: BLE001 (fmpy raises bare Exception on a version mismatch)
            raise SystemDefinitionError(
                f"instance '{instance}': the CVode solver is not available ({exc}); use "
                "solver = 'euler' or install an fmpy that ships SUNDIALS 7 for this platform"
            ) from exc
    return _SUNDIALS[0]


class CVodeIntegrator:
    """CVODE on the FMU's equations (see the module docstring).

    Parameters
    ----------
    eq : ModelEquations
    t0 : float
        Initial time; the states and nominals are read from the FMU.
    method : {"bdf", "adams"}
        Linear multistep method (Newton iteration with a dense linear solver in both cases).
    rtol : float
        Relative tolerance.
    atol : float or None
        Absolute tolerance of every state; None: ``rtol * nominal`` per state (as
        ``fmpy.simulate_fmu``), re-read from the FMU on `reinit`.
    max_steps : int
        Internal steps one ``CV_NORMAL`` call may take (CVodeSetMaxNumSteps).

    Attributes
    ----------
    t : float
        Time reached.
    n_rhs : int
        Right-hand-side evaluations (fmiGetDerivatives calls, including those of the
        finite-difference Jacobian).
    n_root_evals : int
        Event-indicator evaluations of the root finding.
    roots : numpy.ndarray
        After a `ROOT` return: per indicator, +1 / -1 if it crossed zero upwards / downwards.
    """

    def __init__(self, eq: ModelEquations, t0: float, method: str = "bdf", rtol: float = 1e-6,
                 atol: float | None = None, max_steps: int = 5000) -> None:
        self.eq = eq
        self.t = float(t0)
        self.method = method
        self.rtol = float(rtol)
        self.atol = atol
        self.max_steps = int(max_steps)
        self.n_rhs = 0
        self.n_root_evals = 0
        self._api = _sundials(eq.instance)
        self._mem: c_void_p | None = None
        self._ctx: c_void_p | None = None
        self._y: int | None = None
        self._abstol: int | None = None
        self._A: int | None = None
        self._LS: int | None = None
        self._nst_base = 0
        self._pending: BaseException | None = None
        self._discarded = ""
        self._last_error = ""
        self._armed = False
        self._tstop = math.nan
        self._stalled = 0
        try:
            self._create()
        except BaseException:
            self.close()
            raise

    # -- setup ---------------------------------------------------------------------------------
    def _setup_failed(self, what: str, flag: int) -> CallFailed:
        msg = self._last_error or _CV_FLAGS.get(flag, str(flag))
        return CallFailed(self.eq.instance, f"CVode ({what} failed: {msg})", 3)

    def _create(self) -> None:
        api = self._api
        eq = self.eq
        ctx = c_void_p()
        if api.SUNContext_Create(0, byref(ctx)) != 0:
            raise self._setup_failed("SUNContext_Create", -20)
        self._ctx = ctx
        # replace SUNDIALS' default handler (which prints to stderr) by one that keeps the message
        api.SUNContext_ClearErrHandlers(ctx)
        self._err_cb = _ERR_FN(self._on_error)
        api.SUNContext_PushErrHandler(ctx, self._err_cb, None)
        # CVODE's warnings ("t + h = t on the next step" ...) go to stdout by default, which would
        # corrupt a JSON summary printed there; the failures that follow them are reported anyway
        sun_logger = c_void_p()
        if api.SUNContext_GetLogger(ctx, byref(sun_logger)) == 0 and sun_logger:
            api.SUNLogger_SetWarningFilename(sun_logger, os.devnull.encode())
        n = max(eq.nx, 1)
        self._y = api.N_VNew_Serial(n, ctx)
        self._abstol = api.N_VNew_Serial(n, ctx)
        if not self._y or not self._abstol:
            raise self._setup_failed("N_VNew_Serial", -20)
        self._py = api.N_VGetArrayPointer_Serial(self._y)
        self._pabstol = api.N_VGetArrayPointer_Serial(self._abstol)
        self.y = np.ctypeslib.as_array(self._py, (n,))
        self._abstol_np = np.ctypeslib.as_array(self._pabstol, (n,))
        self.y[:] = 0.0
        if eq.nx:
            st = eq.get_x(eq.comp, self._py, eq.nx)
            if st > 1:
                raise eq.failed("get_x", st)
        self._tret = c_double(0.0)
        self._ptret = _DOUBLE_P(self._tret)
        self._zbuf = (c_double * max(eq.nz, 1))()
        self._z_np = np.frombuffer(self._zbuf, dtype=np.float64)[: eq.nz]
        self._rootsbuf = (c_int * max(eq.nz, 1))()
        self.roots = np.frombuffer(self._rootsbuf, dtype=np.int32)[: eq.nz]
        mem = api.CVodeCreate(_LMM[self.method], ctx)
        if not mem:
            raise self._setup_failed("CVodeCreate", -20)
        self._mem = c_void_p(mem)
        self._rhs_cb = _RHS_FN(self._make_rhs())
        flag = api.CVodeInit(self._mem, self._rhs_cb, self.t, self._y)
        if flag:
            raise self._setup_failed("CVodeInit", flag)
        self._set_tolerances()
        if eq.nz:
            self._root_cb = _ROOT_FN(self._make_root())
            flag = api.CVodeRootInit(self._mem, eq.nz, self._root_cb)
            if flag:
                raise self._setup_failed("CVodeRootInit", flag)
            api.CVodeSetNoInactiveRootWarn(self._mem)
        self._A = api.SUNDenseMatrix(n, n, ctx)
        self._LS = api.SUNLinSol_Dense(self._y, self._A, ctx) if self._A else None
        if not self._A or not self._LS:
            raise self._setup_failed("SUNDenseMatrix/SUNLinSol_Dense", -20)
        flag = api.CVodeSetLinearSolver(self._mem, self._LS, self._A)
        if flag:
            raise self._setup_failed("CVodeSetLinearSolver", flag)
        flag = api.CVodeSetMaxNumSteps(self._mem, self.max_steps)
        if flag:
            raise self._setup_failed("CVodeSetMaxNumSteps", flag)
        # hot-path bindings
        self._cvode = api.CVode
        self._set_stop = api.CVodeSetStopTime

    def _set_tolerances(self) -> None:
        api = self._api
        eq = self.eq
        if self.atol is not None:
            flag = api.CVodeSStolerances(self._mem, self.rtol, float(self.atol))
        else:
            nom = self._abstol_np
            nom[:] = 1.0
            if eq.nx:
                st = eq.get_nominals(eq.comp, self._pabstol, eq.nx)
                if st > 1:
                    raise eq.failed("get_nominals", st)
                bad = ~(np.isfinite(nom) & (nom > 0.0))
                if bad.any():
                    logger.debug("instance %s: non-positive state nominals %s replaced by 1", eq.instance, nom[bad])
                    nom[bad] = 1.0
            nom *= self.rtol
            flag = api.CVodeSVtolerances(self._mem, self.rtol, self._abstol)
        if flag:
            raise self._setup_failed("CVodeSStolerances/CVodeSVtolerances", flag)

    # -- callbacks (called by CVODE; exceptions are kept and re-raised after CVode returns) ----
    def _on_error(self, line, func, file, msg, code, udata, ctx) -> None:  # noqa: ANN001 (C callback)
        self._last_error = (msg or b"").decode("utf-8", "replace").strip()

    def _make_rhs(self) -> Callable[[float, int, int, Any], int]:
        eq = self.eq
        comp, nx = eq.comp, eq.nx
        set_time, set_x, get_dx = eq.set_time, eq.set_x, eq.get_dx
        cache: dict[int, Any] = {}
        data = self._api.N_VGetArrayPointer_Serial
        isfinite = math.isfinite

        def bad(status: int, role: str) -> int:
            if status == 2:  # discard: CVODE retries with a smaller step
                self._discarded = f"{eq.names[role]} returned discard"
                return 1
            self._pending = eq.failed(role, status)
            return -1

        if nx == 0:
            def rhs0(t: float, y: int, ydot: int, _user: Any) -> int:
                p = cache.get(ydot)
                if p is None:
                    p = cache[ydot] = data(ydot)
                p[0] = 0.0
                return 0

            return rhs0

        def rhs(t: float, y: int, ydot: int, _user: Any) -> int:
            try:
                py = cache.get(y)
                if py is None:
                    py = cache[y] = data(y)
                pdy = cache.get(ydot)
                if pdy is None:
                    pdy = cache[ydot] = data(ydot)
                st = set_time(comp, t)
                if st > 1:
                    return bad(st, "set_time")
                st = set_x(comp, py, nx)
                if st > 1:
                    return bad(st, "set_x")
                st = get_dx(comp, pdy, nx)
                self.n_rhs += 1
                if st > 1:
                    return bad(st, "get_dx")
                if not isfinite(sum(pdy[:nx])) and not all(map(isfinite, pdy[:nx])):
                    # recoverable: a too-long trial step (sqrt of a negative ...); CVODE retries shorter
                    self._discarded = f"{eq.names['get_dx']} returned non-finite derivatives at t = {t!r} s"
                    return 1
                return 0
            except BaseException as exc:  # noqa: BLE001 (must not unwind through C)
                self._pending = exc
                return -1

        return rhs

    def _make_root(self) -> Callable[[float, int, int, Any], int]:
        eq = self.eq
        comp, nx, nz = eq.comp, eq.nx, eq.nz
        set_time, set_x, get_z = eq.set_time, eq.set_x, eq.get_z
        vcache: dict[int, Any] = {}
        gcache: dict[int, Any] = {}
        data = self._api.N_VGetArrayPointer_Serial

        def root(t: float, y: int, gout: int, _user: Any) -> int:
            try:
                pg = gcache.get(gout)
                if pg is None:
                    pg = gcache[gout] = cast(c_void_p(gout), _DOUBLE_P)
                st = set_time(comp, t)
                if st > 1:
                    self._pending = eq.failed("set_time", st)
                    return -1
                if nx:
                    py = vcache.get(y)
                    if py is None:
                        py = vcache[y] = data(y)
                    st = set_x(comp, py, nx)
                    if st > 1:
                        self._pending = eq.failed("set_x", st)
                        return -1
                st = get_z(comp, pg, nz)
                self.n_root_evals += 1
                if st > 1:
                    self._pending = eq.failed("get_z", st)
                    return -1
                return 0
            except BaseException as exc:  # noqa: BLE001
                self._pending = exc
                return -1

        return root

    # -- integration -----------------------------------------------------------------------------
    def _failure(self, flag: int, t_stop: float) -> BaseException:
        pending, self._pending = self._pending, None
        if pending is not None:
            return pending
        name = _CV_FLAGS.get(flag, f"flag {flag}")
        msg = (self._last_error or name).rstrip(". ")
        if flag == -1:
            msg += (f": more than max_internal_steps = {self.max_steps} internal steps before "
                    f"t = {t_stop:.9g} s; raise max_internal_steps or check the model")
        if self._discarded:
            msg += f"; {self._discarded}"
        self._last_error = ""
        self._discarded = ""
        return CallFailed(self.eq.instance, f"CVode ({msg}) [{name}]", 3)

    def step(self, t_stop: float, one_step: bool) -> int:
        """Integrate towards ``t_stop`` (never beyond it).

        Parameters
        ----------
        t_stop : float
            End of the segment (> `t`): the communication point or the next time event.
        one_step : bool
            Return after one internal step (``CV_ONE_STEP``; for completedIntegratorStep),
            else integrate to ``t_stop`` or to the first root (``CV_NORMAL``).

        Returns
        -------
        int
            `STEP`, `REACHED` or `ROOT`; the FMU's time and states are set to `t`.
        """
        mem = self._mem
        if not self._armed or t_stop != self._tstop:
            flag = self._set_stop(mem, t_stop)
            if flag < 0:
                raise self._failure(flag, t_stop)
            self._tstop = t_stop
            self._armed = True
        flag = self._cvode(mem, t_stop, self._y, self._ptret, _CV_ONE_STEP if one_step else _CV_NORMAL)
        if flag < 0:
            raise self._failure(flag, t_stop)
        if self._pending is not None:  # an exception CVODE recovered from (should not happen)
            raise self._failure(flag, t_stop)
        eq = self.eq
        if flag == _CV_TSTOP_RETURN:
            t = t_stop
            self._armed = False  # CVODE clears the stop time once it returns there
        else:
            t = self._tret.value
        st = eq.set_time(eq.comp, t)
        if st > 1:
            raise eq.failed("set_time", st)
        if eq.nx:
            st = eq.set_x(eq.comp, self._py, eq.nx)
            if st > 1:
                raise eq.failed("set_x", st)
        if flag == _CV_ROOT_RETURN:
            self.t = t
            self._api.CVodeGetRootInfo(mem, self._rootsbuf)
            return ROOT
        if t >= t_stop:
            self.t = t_stop
            self._stalled = 0
            return REACHED
        if t <= self.t:  # t + h == t: CVODE warns and goes on; a few of those are a failure
            self._stalled += 1
            if self._stalled >= 10:
                note = f"; {self._discarded}" if self._discarded else ""
                raise CallFailed(eq.instance, f"CVode (no progress at t = {t!r} s: the step size "
                                 f"underflowed, t + h == t{note}) [step size underflow]", 3)
        else:
            self._stalled = 0
        self.t = t
        return STEP

    def reinit(self, t: float, nominals: bool = True) -> None:
        """Restart at ``t`` from the FMU's current states (after an event or an input change).

        Parameters
        ----------
        t : float
        nominals : bool
            Re-read the state nominals (after events; their absolute tolerances follow).
        """
        eq = self.eq
        self._nst_base += self._steps_now()
        if eq.nx:
            st = eq.get_x(eq.comp, self._py, eq.nx)
            if st > 1:
                raise eq.failed("get_x", st)
        if nominals and self.atol is None and eq.nx:
            self._set_tolerances()
        flag = self._api.CVodeReInit(self._mem, t, self._y)
        if flag:
            raise self._failure(flag, t)
        self.t = t
        self._armed = False

    def indicators(self) -> np.ndarray:
        """The event indicators at the FMU's current time and states (a reused buffer)."""
        eq = self.eq
        if eq.nz:
            st = eq.get_z(eq.comp, self._zbuf, eq.nz)
            if st > 1:
                raise eq.failed("get_z", st)
        return self._z_np

    def begin_interval(self, t: float, t_end: float) -> int:
        """Start a communication interval; returns the step budget of the interval."""
        return self.max_steps

    def _steps_now(self) -> int:
        if self._mem is None:
            return 0
        n = c_long(0)
        self._api.CVodeGetNumSteps(self._mem, byref(n))
        return int(n.value)

    @property
    def n_steps(self) -> int:
        """Internal steps taken since creation (over all re-initialisations)."""
        return self._nst_base + self._steps_now()

    def close(self) -> None:
        """Free the CVODE memory, the linear solver, the matrix, the vectors and the context."""
        api = self._api
        if self._mem is not None:
            self._nst_base += self._steps_now()
            api.CVodeFree(byref(self._mem))
            self._mem = None
        if self._LS:
            api.SUNLinSolFree(self._LS)
        self._LS = None
        if self._A:
            api.SUNMatDestroy(self._A)
        self._A = None
        for attr in ("_y", "_abstol"):
            v = getattr(self, attr)
            if v:
                api.N_VDestroy(v)
            setattr(self, attr, None)
        if self._ctx is not None:
            api.SUNContext_Free(byref(self._ctx))
            self._ctx = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 (interpreter shutdown)
            pass


__all__ = ["CVodeIntegrator"]
