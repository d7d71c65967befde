"""Model-exchange FMUs as co-simulation components: one integrator per instance, FMI event handling.

A `ModelExchangeStepper` advances one model-exchange (ME) FMU, FMI 2.0 or 3.0, from communication
point to communication point with its inputs held, the way a co-simulation FMU's doStep would. The
master instantiates the FMU (fmpy ``FMU2Model`` / ``FMU3Model``), sets it up and runs the
initialisation mode; the stepper takes over after ``exitInitializationMode``. The integrators
(CVODE, explicit Euler) are in :mod:`cosim.me_cvode` and :mod:`cosim.me_euler`.

Event handling (FMI 2.0.x section 3.1 "Mathematical description" and 3.2.2 - 3.2.4: evaluation of
the model equations, the calling-sequence state machine and its pseudo-code; FMI 3.0 section 3.1
"Mathematical Description", 3.2 "State Machine for Model Exchange" / 3.2.1 "Continuous-Time Mode"
for fmi3CompletedIntegratorStep and fmi3EnterEventMode, and 2.3.5 "Event Mode" for
fmi3UpdateDiscreteStates):

* **initial event iteration** (`ModelExchangeStepper.start`): after exitInitializationMode the FMU
  is in Event Mode; fmi2NewDiscreteStates / fmi3UpdateDiscreteStates is called until no new
  discrete states are needed, then fmi*EnterContinuousTimeMode, and the integrator starts from the
  FMU's states and nominals.
* **integration** (`ModelExchangeStepper.advance`, from t to t_end): the integrator never steps
  past the next stop, min(t_end, nextEventTime), so inputs held over the interval and time events
  are seen exactly. When the FMU does not declare ``completedIntegratorStepNotNeeded`` (FMI 2) /
  declares ``needsCompletedIntegratorStep`` (FMI 3), fmi*CompletedIntegratorStep is called after
  every internal step, with valid time and states set, including the step that ends at a located
  state event (FMI 3.0 3.2.1: "must be called after this state event location procedure").
* **events**, handled in this order per step: a *time event* (time reached nextEventTime; one
  within 1e-12 max(1, |t|) of t_end counts as at t_end), a *state event* (an event indicator
  changed sign, prez < 0 and z >= 0 or prez > 0 and z <= 0, located by the integrator), a *step
  event* (completedIntegratorStep returned enterEventMode). At each: fmi*EnterEventMode, the event
  iteration, fmi*EnterContinuousTimeMode, and the integrator restarts from the FMU's states (and
  nominals) -- always, since the right-hand side may jump even when the states do not.
* **inputs**: a continuous input set in Continuous-Time Mode at a communication point
  (`ModelExchangeStepper.mark_inputs_changed`) restarts the integrator there; if an event
  indicator changed sign through the input change, that is a state event at that point. A discrete
  input is set in Event Mode (`ModelExchangeStepper.input_event`), which the standard requires for
  discrete changes of inputs (FMI 3.0 fmi3EnterEventMode: "the importer plans discrete changes to
  inputs").
* **termination**: terminateSimulation from the event iteration or from completedIntegratorStep
  ends the interval at that time with ``MeOutcome.terminated``; the master then calls fmi*Terminate.

FMI calls use fmpy's raw function pointers (``fmu._functions``) with preallocated arguments; a
status worse than warning raises `cosim.instance.CallFailed`, which the master turns into a
`cosim.errors.StepError` carrying the FMU's log. A solver failure is reported the same way, as
the pseudo-function ``"CVode (<the CVODE message>) [<flag>]"``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from ctypes import c_bool, c_double, c_int, c_size_t, pointer
from typing import Any

import numpy as np
from fmpy.fmi2 import fmi2EventInfo

from cosim.errors import CosimError, SystemDefinitionError
from cosim.instance import CallFailed
from cosim.me_cvode import CVodeIntegrator
from cosim.me_equations import REACHED, ROOT, ModelEquations, crossed
from cosim.me_euler import EulerIntegrator
from cosim.me_settings import MeOutcome, MeSolverSettings

logger = logging.getLogger(__name__)

#: fmi*NewDiscreteStates / UpdateDiscreteStates calls allowed in one event iteration.
MAX_EVENT_ITERATIONS = 1000
#: Consecutive events allowed at one time instant (a model that chatters in super-dense time).
MAX_EVENTS_AT_ONE_TIME = 100

class ModelExchangeStepper:
    """One model-exchange FMU instance advanced over communication intervals.

    Parameters
    ----------
    name : str
        Instance name (in every error message).
    fmu : fmpy.fmi2.FMU2Model or fmpy.fmi3.FMU3Model
        Instantiated, set up and taken through enter/exitInitializationMode by the caller (any
        object with fmpy's ``component`` and raw ``_functions`` table works).
    model_description : fmpy.model_description.ModelDescription
        Gives ``numberOfContinuousStates``, ``numberOfEventIndicators`` (FMI 3: the FMU's
        fmi3GetNumberOf* answers take precedence) and ``modelExchange.needsCompletedIntegratorStep``.
    settings : MeSolverSettings, optional
        Default: CVODE BDF, rtol 1e-6.

    For a `cosim.instance.FmuInstance` use `from_instance`.

    Attributes
    ----------
    name : str
    fmi : int
        2 or 3.
    n_states, n_event_indicators : int
    needs_completed_integrator_step : bool
    settings : MeSolverSettings

    Examples
    --------
    >>> stepper = ModelExchangeStepper("md", fmu, md, MeSolverSettings(rtol=1e-8))  # doctest: +SKIP
    >>> stepper.start(0.0)                                                           # doctest: +SKIP
    >>> for k in range(n):                                                           # doctest: +SKIP
    ...     out = stepper.advance(k * h, (k + 1) * h)
    ...     if out.terminated:
    ...         break
    """

    def __init__(self, name: str, fmu: Any, model_description: Any = None,
                 settings: MeSolverSettings | None = None) -> None:
        if model_description is None:
            raise SystemDefinitionError(f"instance '{name}': a model description is needed")
        self.name = name
        self.settings = settings if settings is not None else MeSolverSettings()
        self.settings.validate(name)
        functions = getattr(fmu, "_functions", None) or {}
        if "fmi3SetTime" in functions:
            self.fmi = 3
        elif "fmi2SetTime" in functions:
            self.fmi = 2
        else:
            raise SystemDefinitionError(
                f"instance '{name}': {type(fmu).__name__} is not a model-exchange FMU object "
                "(expected fmpy's FMU2Model or FMU3Model)"
            )
        self.fmu = fmu
        self._comp = fmu.component
        me = getattr(model_description, "modelExchange", None)
        self.needs_completed_integrator_step = bool(getattr(me, "needsCompletedIntegratorStep", True))
        nx = int(model_description.numberOfContinuousStates or 0)
        nz = int(model_description.numberOfEventIndicators or 0)
        if self.fmi == 3:
            nx, nz = self._fmi3_sizes(functions, nx, nz)
        self.n_states = nx
        self.n_event_indicators = nz
        p = f"fmi{self.fmi}"
        try:
            self._eq = ModelEquations(name, self._comp, nx, nz, functions, self.fmi)
            self._enter_event = functions[f"{p}EnterEventMode"]
            self._enter_ct = functions[f"{p}EnterContinuousTimeMode"]
            self._cis = functions[f"{p}CompletedIntegratorStep"]
            self._update = functions["fmi2NewDiscreteStates" if self.fmi == 2 else "fmi3UpdateDiscreteStates"]
        except KeyError as exc:
            raise SystemDefinitionError(
                f"instance '{name}': the FMU object lacks the model-exchange function {exc.args[0]}"
            ) from exc
        self._update_name = "fmi2NewDiscreteStates" if self.fmi == 2 else "fmi3UpdateDiscreteStates"
        self._cis_name = f"{p}CompletedIntegratorStep"
        # preallocated arguments of the event functions
        if self.fmi == 2:
            self._info = fmi2EventInfo()
            self._update_args: tuple = (pointer(self._info),)
            self._cis_enter, self._cis_term = c_int(0), c_int(0)
            self._cis_true: Any = 1
        else:
            self._u = [c_bool(False) for _ in range(5)] + [c_double(0.0)]
            self._update_args = tuple(pointer(v) for v in self._u)
            self._cis_enter, self._cis_term = c_bool(False), c_bool(False)
            self._cis_true = True
        self._cis_args = (self._cis_true, pointer(self._cis_enter), pointer(self._cis_term))
        self._integ: CVodeIntegrator | EulerIntegrator | None = None
        self._z_last = np.zeros(nz)
        self._reset_state(0.0)

    @classmethod
    def from_instance(cls, inst: Any, settings: MeSolverSettings | None = None) -> ModelExchangeStepper:
        """The stepper of a `cosim.instance.FmuInstance` instantiated as model exchange."""
        return cls(inst.name, inst.fmu, inst.file.model_description, settings)

    def _fmi3_sizes(self, functions: Mapping[str, Any], nx: int, nz: int) -> tuple[int, int]:
        """FMI 3: the actual sizes (they may depend on structural parameters)."""
        out = []
        for fname, declared in (("fmi3GetNumberOfContinuousStates", nx), ("fmi3GetNumberOfEventIndicators", nz)):
            fn = functions.get(fname)
            if fn is None:
                out.append(declared)
                continue
            value = c_size_t(0)
            st = fn(self._comp, pointer(value))
            if st > 1:
                raise CallFailed(self.name, fname, st)
            out.append(int(value.value))
        return out[0], out[1]

    def _reset_state(self, t0: float) -> None:
        self._time = float(t0)
        self._next_event = math.inf
        self._terminated = False
        self._reason = ""
        self._inputs_changed = False
        self._n_time = self._n_state = self._n_step = self._n_input = 0
        self._stats_base = [0, 0, 0]  # rhs, internal steps, indicator evaluations of closed integrators
        self._same_time = (math.nan, 0)

    # -- public API ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """The FMU's current time [s]."""
        return self._time

    @property
    def terminated(self) -> bool:
        """True once the FMU requested termination."""
        return self._terminated

    @property
    def next_event_time(self) -> float | None:
        """The next time event the FMU announced, or None."""
        return None if math.isinf(self._next_event) else self._next_event

    @property
    def n_rhs_evaluations(self) -> int:
        """Derivative evaluations since `start` (CVODE: including its finite-difference Jacobians)."""
        integ = self._integ
        return self._stats_base[0] + (integ.n_rhs if integ is not None else 0)

    @property
    def n_internal_steps(self) -> int:
        """Integrator steps since `start`."""
        integ = self._integ
        return self._stats_base[1] + (integ.n_steps if integ is not None else 0)

    def statistics(self) -> dict[str, Any]:
        """Solver and event counters since `start` (for ``run.json``)."""
        integ = self._integ
        return {
            "solver": self.settings.solver,
            "n_internal_steps": self.n_internal_steps,
            "n_rhs_evaluations": self.n_rhs_evaluations,
            "n_indicator_evaluations": self._stats_base[2] + (integ.n_root_evals if integ is not None else 0),
            "n_time_events": self._n_time,
            "n_state_events": self._n_state,
            "n_step_events": self._n_step,
            "n_input_events": self._n_input,
        }

    def start(self, t0: float) -> MeOutcome:
        """Initial event iteration, Continuous-Time Mode, integrator at ``t0``.

        Call right after exitInitializationMode (the FMU is in Event Mode).

        Parameters
        ----------
        t0 : float
            Start time (the one the FMU was set up with).

        Returns
        -------
        MeOutcome
            ``terminated`` if the FMU requested termination in the initial event iteration.

        Raises
        ------
        CallFailed
            An FMI call returned error/fatal.
        """
        self._close_integrator()
        self._reset_state(t0)
        if self._iterate(t0):
            return self._outcome()
        self._call(self._enter_ct, "EnterContinuousTimeMode")
        st = self._eq.set_time(self._comp, self._time)
        if st > 1:
            raise self._eq.failed("set_time", st)
        s = self.settings
        if s.solver == "cvode":
            self._integ = CVodeIntegrator(self._eq, self._time, s.method, s.rtol, s.atol, s.max_internal_steps)
        else:
            self._integ = EulerIntegrator(self._eq, self._time, s.euler_step, s.max_internal_steps)
        self._remember_indicators()
        logger.debug("instance %s: model exchange started at t = %.9g s (%d states, %d event indicators, "
                     "%s, next time event %s)", self.name, t0, self.n_states, self.n_event_indicators,
                     s.solver, self.next_event_time)
        return self._outcome()

    def mark_inputs_changed(self) -> None:
        """A continuous input was set to a new value at the current communication point.

        The master sets it (in Continuous-Time Mode), before or after this call; the next `advance`
        restarts the integrator at its start.
        """
        self._inputs_changed = True

    def input_event(self, set_inputs: Callable[[], None]) -> MeOutcome:
        """Change discrete inputs at the current time, in Event Mode.

        fmi*EnterEventMode, ``set_inputs()``, the event iteration, fmi*EnterContinuousTimeMode,
        integrator restart.

        Parameters
        ----------
        set_inputs : callable
            Sets the new input values (fmiSet* calls on this FMU).

        Returns
        -------
        MeOutcome
        """
        if self._terminated:
            return self._outcome()
        self._need_integrator()
        self._n_input += 1
        self._inputs_changed = False
        if not self._event(self._time, set_inputs):
            self._remember_indicators()
        return self._outcome()

    def advance(self, t: float, t_end: float) -> MeOutcome:
        """Integrate from ``t`` to ``t_end`` with the inputs held, handling every event on the way.

        Parameters
        ----------
        t : float
            Current communication point (the stepper's `time`, to 1e-12 relative).
        t_end : float
            Next communication point (> t).

        Returns
        -------
        MeOutcome
            ``time == t_end``, or the termination time with ``terminated``. The FMU's time and
            continuous states are set there, so its outputs can be read.

        Raises
        ------
        CallFailed
            An FMI call returned error/fatal, the solver failed, or more than
            ``max_internal_steps`` steps were needed.
        SystemDefinitionError
            ``euler_step`` does not divide the interval.
        """
        if self._terminated:
            return self._outcome()
        integ = self._need_integrator()
        now = self._time
        if abs(t - now) > 1e-12 * max(1.0, abs(now)) or not t_end > now:
            raise CosimError(
                f"instance '{self.name}': advance({t!r}, {t_end!r}) but the model is at t = {now!r} "
                "(advance from the current time to a later one)"
            )
        eps_end = 1e-12 * max(1.0, abs(t_end))
        budget = integ.begin_interval(now, t_end)
        if self._inputs_changed:
            self._inputs_changed = False
            integ.reinit(now, nominals=False)
            if self.n_event_indicators and crossed(self._z_last, integ.indicators()).any():
                self._n_state += 1
                logger.debug("instance %s: state event from an input change at t = %.17g s", self.name, now)
                if self._event(now):
                    return self._outcome()
        step = integ.step
        one_step = self.needs_completed_integrator_step
        cis, comp, cis_args = self._cis, self._comp, self._cis_args
        cis_enter, cis_term = self._cis_enter, self._cis_term
        while t_end - now > eps_end:
            tnext = self._next_event
            time_event = False
            target = t_end
            if tnext <= t_end + eps_end:
                if tnext - now <= 1e-12 * max(1.0, abs(now)):  # due now (announced at or before now)
                    self._n_time += 1
                    if self._event(now):
                        return self._outcome()
                    continue
                time_event = True
                if tnext < t_end - eps_end:
                    target = tnext
            budget -= 1
            if budget < 0:
                raise CallFailed(
                    self.name,
                    f"{'CVode' if self.settings.solver == 'cvode' else 'Euler'} (more than "
                    f"max_internal_steps = {self.settings.max_internal_steps} steps and events in the "
                    f"communication interval [{t!r}, {t_end!r}] s, stopped at t = {now!r} s; raise "
                    "max_internal_steps, or check the model for stiffness or chattering events)",
                    3,
                )
            flag = step(target, one_step)
            now = integ.t
            step_event = False
            if one_step:
                st = cis(comp, *cis_args)
                if st > 1:
                    raise CallFailed(self.name, self._cis_name, st)
                if cis_term.value:
                    self._time = now
                    self._terminate(now, self._cis_name)
                    return self._outcome()
                step_event = bool(cis_enter.value)
            state_event = flag == ROOT
            time_event = time_event and flag == REACHED
            if state_event or time_event or step_event:
                self._n_time += time_event
                self._n_state += state_event
                self._n_step += step_event
                if state_event and logger.isEnabledFor(logging.DEBUG):
                    logger.debug("instance %s: state event at t = %.17g s (indicators %s)", self.name, now,
                                 np.flatnonzero(integ.roots).tolist())
                self._time = now
                if self._event(now):
                    return self._outcome()
        if now != t_end:  # stopped by an event within eps of t_end
            st = self._eq.set_time(comp, t_end)
            if st > 1:
                raise self._eq.failed("set_time", st)
            integ.reinit(t_end, nominals=False)
        self._time = t_end
        if self.n_event_indicators:
            self._remember_indicators()
        return self._outcome()

    def reset(self) -> None:
        """Forget the run (integrator freed, counters cleared); `start` begins a new one."""
        self._close_integrator()
        self._reset_state(0.0)

    def close(self) -> None:
        """Free the integrator (CVODE memory). Idempotent."""
        self._close_integrator()

    def __enter__(self) -> ModelExchangeStepper:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------
    def _need_integrator(self) -> CVodeIntegrator | EulerIntegrator:
        if self._integ is None:
            raise CosimError(f"instance '{self.name}': start() the model-exchange stepper before advancing it")
        return self._integ

    def _close_integrator(self) -> None:
        integ = self._integ
        if integ is not None:
            self._stats_base[0] += integ.n_rhs
            self._stats_base[1] += integ.n_steps
            self._stats_base[2] += integ.n_root_evals
            integ.close()
            self._integ = None

    def _outcome(self) -> MeOutcome:
        return MeOutcome(self._time, self._terminated, self._reason, self._n_time, self._n_state,
                         self._n_step, self._n_input)

    def _call(self, fn: Callable[..., int], short: str) -> None:
        st = fn(self._comp)
        if st > 1:
            raise CallFailed(self.name, f"fmi{self.fmi}{short}", st)

    def _remember_indicators(self) -> None:
        if self.n_event_indicators and self._integ is not None:
            np.copyto(self._z_last, self._integ.indicators())

    def _terminate(self, t: float, function: str) -> None:
        self._terminated = True
        self._reason = f"terminateSimulation from {function} at t = {t:.9g} s"
        logger.info("instance %s: %s", self.name, self._reason)

    def _iterate(self, t: float) -> bool:
        """The event iteration (FMU in Event Mode); True if the FMU requested termination."""
        update, args, comp = self._update, self._update_args, self._comp
        for _ in range(MAX_EVENT_ITERATIONS):
            st = update(comp, *args)
            if st > 1:
                raise CallFailed(self.name, self._update_name, st)
            if self.fmi == 2:
                info = self._info
                need, term = info.newDiscreteStatesNeeded, info.terminateSimulation
                defined, tnext = info.nextEventTimeDefined, info.nextEventTime
            else:
                u = self._u
                need, term, defined, tnext = u[0].value, u[1].value, u[4].value, u[5].value
            if term:
                self._time = t
                self._terminate(t, self._update_name)
                return True
            if not need:
                break
        else:
            raise CallFailed(
                self.name,
                f"{self._update_name} (the event iteration at t = {t!r} s did not converge in "
                f"{MAX_EVENT_ITERATIONS} iterations)",
                3,
            )
        if defined and tnext == tnext:  # NaN: undefined
            self._next_event = float(tnext)
        else:
            self._next_event = math.inf
        return False

    def _event(self, t: float, set_inputs: Callable[[], None] | None = None) -> bool:
        """Handle one event at ``t``; True if the FMU requested termination."""
        last, count = self._same_time
        count = count + 1 if last == t else 1
        self._same_time = (t, count)
        if count > MAX_EVENTS_AT_ONE_TIME:
            raise CallFailed(
                self.name,
                f"{self._update_name} (more than {MAX_EVENTS_AT_ONE_TIME} consecutive events at "
                f"t = {t!r} s; the model chatters or announces nextEventTime <= time)",
                3,
            )
        self._call(self._enter_event, "EnterEventMode")
        if set_inputs is not None:
            set_inputs()
        if self._iterate(t):
            return True
        self._call(self._enter_ct, "EnterContinuousTimeMode")
        integ = self._integ
        assert integ is not None
        integ.reinit(t, nominals=True)
        return False


__all__ = ["MeOutcome", "MeSolverSettings", "ModelExchangeStepper", "MAX_EVENT_ITERATIONS",
           "MAX_EVENTS_AT_ONE_TIME"]
