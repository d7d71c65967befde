"""Early termination and discards requested by a model (flx_request_terminate, flx_discard), and
time events, with the Stair test model: co-simulation and model exchange, FMI 2.0 and 3.0."""

from __future__ import annotations

import ctypes
from ctypes import byref

import pytest
from fmpy import simulate_fmu
from fmpy.fmi2 import fmi2Discard, fmi2LastSuccessfulTime, fmi2Terminated

from fmu_harness import FMICallException, Slave
from me_harness import MEInstance

FMI = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]


@pytest.fixture
def stair(test_fmu, request):
    slaves: list[Slave] = []

    def make(fmi: int, **parameters: float) -> Slave:
        slave = Slave(test_fmu("Stair", fmi), logging_on=True)
        slaves.append(slave)
        slave.initialize(parameters=parameters)
        return slave

    yield make
    for slave in slaves:
        slave.close()


def raw_do_step3(slave: Slave, t: float, h: float) -> tuple[int, bool, float]:
    """fmi3DoStep without fmpy's status check: (status, terminateSimulation, lastSuccessfulTime)."""
    event, terminate, early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
    last = ctypes.c_double()
    status = slave.raw._functions["fmi3DoStep"](slave.raw.component, t, h, True, byref(event), byref(terminate),
                                                byref(early), byref(last))
    return status, terminate.value, last.value


def run_cs(slave: Slave, h: float, stop: float) -> tuple[float, list[int]]:
    """Step until the model asks to terminate (or stop); (time reached, counter after each step)."""
    t, counters = 0.0, []
    for k in range(round(stop / h)):
        t_next = (k + 1) * h
        if slave.fmi == 3:
            status, terminate, last = raw_do_step3(slave, t, t_next - t)
            assert status == 0
            t = t_next
            counters.append(slave.get("counter"))
            if terminate:
                assert last == pytest.approx(t, abs=1e-12)
                return t, counters
        else:
            try:
                slave.step(t, t_next - t)
            except FMICallException as exc:
                assert exc.status == fmi2Discard
                assert slave.raw.getBooleanStatus(fmi2Terminated) is True
                t = slave.raw.getRealStatus(fmi2LastSuccessfulTime)
                counters.append(slave.get("counter"))
                return t, counters
            assert slave.raw.getBooleanStatus(fmi2Terminated) is False
            t = t_next
            counters.append(slave.get("counter"))
    return t, counters


@pytest.mark.parametrize("fmi", FMI)
def test_cs_counts_at_step_ends_and_terminates_after_the_step_reaching_terminate_time(stair, fmi: int) -> None:
    slave = stair(fmi)
    t, counters = run_cs(slave, 0.1, 10.0)
    assert t == pytest.approx(8.8, abs=1e-9)
    assert counters[9] == 1 and counters[8] == 0  # steps at t = 1.0 (within the tolerance) and 0.9
    assert counters[-1] == 8 and slave.get("y") == 4.0
    assert [(status, category) for status, category, message in slave.messages
            if "requests to terminate the simulation at t = 8.8" in message
            and message.endswith(": terminate_time reached")] == \
        [(0, "logEvents")]
    with pytest.raises(FMICallException):  # another step after the request is an error
        slave.step(t, 0.1)
    assert "requested to terminate the simulation" in slave.log_text()


@pytest.mark.parametrize("fmi", FMI)
def test_cs_terminate_in_the_middle_of_a_long_step(stair, fmi: int) -> None:
    slave = stair(fmi, terminate_time=2.5)
    t, counters = run_cs(slave, 1.0, 10.0)
    assert t == 3.0 and counters == [1, 2, 3]


@pytest.mark.parametrize("fmi", FMI)
def test_cs_discard_without_termination_keeps_the_state_before_the_step(stair, fmi: int) -> None:
    slave = stair(fmi, terminate_time=-1.0, discard_time=2.5)
    slave.step(0.0, 2.0)
    assert slave.get("counter") == 2
    if fmi == 3:
        status, terminate, last = raw_do_step3(slave, 2.0, 1.0)
        assert (status, terminate, last) == (fmi2Discard, False, 2.0)
    else:
        with pytest.raises(FMICallException) as info:
            slave.step(2.0, 1.0)
        assert info.value.status == fmi2Discard
        assert slave.raw.getBooleanStatus(fmi2Terminated) is False
        assert slave.raw.getRealStatus(fmi2LastSuccessfulTime) == 2.0
    assert slave.get("counter") == 2
    assert [(status, category) for status, category, message in slave.messages
            if "discarded the step from t = 2 by 1: the step would end at t = 3, past discard_time = 2.5"
            in message] == [(2, "logStatusDiscard")]
    slave.step(2.0, 0.5)  # a shorter step is fine
    assert slave.get("counter") == 2 and slave.get_vr("Float64", [0]) == [2.5]


@pytest.mark.parametrize("fmi", FMI)
def test_cs_simulate_fmu_stops_at_the_termination(test_fmu, fmi: int) -> None:
    result = simulate_fmu(str(test_fmu("Stair", fmi)), stop_time=10.0, output_interval=0.1)
    assert result["time"][-1] == pytest.approx(8.8) and result["counter"][-1] == 8


@pytest.mark.parametrize("fmi", FMI)
def test_me_time_events_and_termination_at_a_time_event(test_fmu, fmi: int) -> None:
    me = MEInstance(test_fmu("Stair", fmi))
    try:
        me.initialize()
        events = []
        while True:
            _, terminate, _, changed, defined, next_time = me.event_iteration()
            assert not changed
            if terminate:
                break
            assert defined
            events.append(next_time)
            me.raw.enterContinuousTimeMode()
            me.raw.setTime(next_time)
            me.raw.enterEventMode()
        assert events == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 8.8]
        assert me.get("counter") == 8 and me.get("y") == 4.0
        assert "requests to terminate the simulation at t = 8.8" in me.log_text()
        me.raw.terminate()
    finally:
        me.close()


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize("solver", ["CVode", "Euler"])
def test_me_simulate_fmu_counts_and_terminates(test_fmu, fmi: int, solver: str) -> None:
    result = simulate_fmu(str(test_fmu("Stair", fmi)), fmi_type="ModelExchange", solver=solver, stop_time=10.0,
                          output_interval=0.1, step_size=0.1 if solver == "Euler" else None)
    assert result["time"][-1] == pytest.approx(8.8)
    after = result[result["time"] > 3.05]
    assert result["counter"][-1] == 8 and after["counter"][0] == 3
