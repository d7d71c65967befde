"""`FakeModel`: a model-exchange FMU written in Python behind fmpy's raw-function interface
(``component`` + ``_functions``, FMI 2 or FMI 3 flavour), whose derivative, event indicators and event
behaviour are known exactly -- events, termination and failures of `cosim.model_exchange` without any
C FMU. Used by tests/cosim/test_me_stepper.py and test_me_stepper_events.py."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

from cosim.model_exchange import MeOutcome, MeSolverSettings, ModelExchangeStepper


class FakeModel:
    """A model-exchange FMU in Python behind fmpy's raw-function interface.

    Parameters
    ----------
    x0 : states at t = 0.
    der : ``der(t, x, model) -> list`` (may read ``model.mode`` / ``model.u``).
    ind : ``ind(t, x, model) -> list`` of event indicators (``nz`` of them).
    on_update : called at every NewDiscreteStates / UpdateDiscreteStates with the model; may set
        ``mode``, ``x``, ``next_event`` (None = undefined), ``terminate``, ``more`` (another
        iteration needed), ``values_changed``.
    cis : ``cis(model) -> bool`` enterEventMode of completedIntegratorStep (None: never; and
        ``needs_cis=False`` declares completedIntegratorStepNotNeeded).
    """

    def __init__(self, fmi: int = 2, x0: tuple[float, ...] = (1.0,), der=None, ind=None, nz: int = 0,
                 on_update=None, cis=None, needs_cis: bool = True, next_event: float | None = None,
                 dx_status: int = 0) -> None:
        self.fmi = fmi
        self.t = 0.0
        self.x = list(x0)
        self.mode = 0
        self.u = 0.0
        self.der = der or (lambda t, x, m: [0.0] * len(x))
        self.ind = ind or (lambda t, x, m: [])
        self.on_update = on_update
        self.cis_fn = cis
        self.next_event = next_event
        self.terminate = False
        self.more = False
        self.values_changed = False
        self.dx_status = dx_status
        self.in_event_mode = True  # after exitInitializationMode
        self.event_times: list[float] = []
        self.n_updates = 0
        self.n_cis = 0
        self.n_dx = 0
        self.component = 4711
        p = f"fmi{fmi}"
        self._functions: dict[str, Callable[..., int]] = {
            f"{p}SetTime": self._set_time,
            f"{p}SetContinuousStates": self._set_x,
            f"{p}GetContinuousStates": self._get_x,
            ("fmi2GetDerivatives" if fmi == 2 else "fmi3GetContinuousStateDerivatives"): self._get_dx,
            f"{p}GetEventIndicators": self._get_z,
            f"{p}GetNominalsOfContinuousStates": self._get_nominals,
            f"{p}EnterEventMode": self._enter_event,
            f"{p}EnterContinuousTimeMode": self._enter_ct,
            f"{p}CompletedIntegratorStep": self._cis,
            ("fmi2NewDiscreteStates" if fmi == 2 else "fmi3UpdateDiscreteStates"): (
                self._new_discrete_states2 if fmi == 2 else self._update_discrete_states3),
        }
        self.md = SimpleNamespace(
            numberOfContinuousStates=len(x0), numberOfEventIndicators=nz,
            modelExchange=SimpleNamespace(needsCompletedIntegratorStep=needs_cis),
        )

    # raw FMI functions: (component, ...) -> status
    def _set_time(self, c: Any, t: float) -> int:
        self.t = t
        return 0

    def _set_x(self, c: Any, p: Any, n: int) -> int:
        assert not self.in_event_mode
        self.x = [p[i] for i in range(n)]
        return 0

    def _get_x(self, c: Any, p: Any, n: int) -> int:
        for i in range(n):
            p[i] = self.x[i]
        return 0

    def _get_dx(self, c: Any, p: Any, n: int) -> int:
        self.n_dx += 1
        d = self.der(self.t, self.x, self)
        for i in range(n):
            p[i] = d[i]
        return self.dx_status

    def _get_z(self, c: Any, p: Any, n: int) -> int:
        z = self.ind(self.t, self.x, self)
        for i in range(n):
            p[i] = z[i]
        return 0

    def _get_nominals(self, c: Any, p: Any, n: int) -> int:
        for i in range(n):
            p[i] = 1.0
        return 0

    def _enter_event(self, c: Any) -> int:
        assert not self.in_event_mode
        self.in_event_mode = True
        self.event_times.append(self.t)
        return 0

    def _enter_ct(self, c: Any) -> int:
        assert self.in_event_mode
        self.in_event_mode = False
        return 0

    def _update(self) -> None:
        assert self.in_event_mode
        self.n_updates += 1
        self.more = False
        if self.on_update is not None:
            self.on_update(self)

    def _new_discrete_states2(self, c: Any, pinfo: Any) -> int:
        self._update()
        info = pinfo.contents
        info.newDiscreteStatesNeeded = int(self.more)
        info.terminateSimulation = int(self.terminate)
        info.nominalsOfContinuousStatesChanged = 0
        info.valuesOfContinuousStatesChanged = int(self.values_changed)
        info.nextEventTimeDefined = int(self.next_event is not None)
        info.nextEventTime = self.next_event if self.next_event is not None else 0.0
        return 0

    def _update_discrete_states3(self, c: Any, need: Any, term: Any, nom: Any, val: Any, defined: Any,
                                 tnext: Any) -> int:
        self._update()
        need[0] = self.more
        term[0] = self.terminate
        nom[0] = False
        val[0] = self.values_changed
        defined[0] = self.next_event is not None
        tnext[0] = self.next_event if self.next_event is not None else 0.0
        return 0

    def _cis(self, c: Any, no_set: Any, enter: Any, term: Any) -> int:
        assert not self.in_event_mode
        self.n_cis += 1
        enter[0] = bool(self.cis_fn(self)) if self.cis_fn is not None else False
        term[0] = False
        return 0


def fake_stepper(model: FakeModel, **settings: Any) -> ModelExchangeStepper:
    stepper = ModelExchangeStepper("fake", model, model.md, MeSolverSettings(**settings))
    stepper.start(0.0)
    return stepper


def run_grid(stepper: ModelExchangeStepper, h: float, t1: float) -> MeOutcome:
    out = None
    for k in range(int(round(t1 / h))):
        out = stepper.advance(k * h, (k + 1) * h)
        if out.terminated:
            break
    assert out is not None
    return out
