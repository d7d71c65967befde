"""The runtime's guard against non-finite model values, on every path a model computes on.

The Gain test model (``y = k u + b``, no bounds) overflows to ``inf`` for finite inputs
``k = u = 1e200``. Whether the model computes in exit-initialization, in a get after a set (outputs
brought up to date) or in doStep, the runtime must refuse the value: an error status, a message that
names ``Gain.y`` and says what was expected, the previous values kept and readable (nothing
half-updated), and the instance in the error state until it is reset.
"""

from __future__ import annotations

import pytest

from fmu_harness import FMICallException, Slave

FMI = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]
HUGE = 1e200   # finite; k * u = 1e400 overflows


@pytest.fixture
def gain(test_fmu):
    slaves: list[Slave] = []

    def make(fmi: int) -> Slave:
        slave = Slave(test_fmu("Gain", fmi), logging_on=True)
        slaves.append(slave)
        slave.instantiate()
        return slave

    yield make
    for slave in slaves:
        slave.close()


def _assert_names_the_value(slave: Slave) -> None:
    text = slave.log_text()
    assert "non-finite value Gain.y = inf" in text, text
    assert "expected a finite number" in text, text


@pytest.mark.parametrize("fmi", FMI)
def test_exit_initialization_refuses_a_non_finite_output(gain, fmi: int) -> None:
    slave = gain(fmi)
    slave.enter_initialization()
    slave.set("k", HUGE)
    slave.set("u", HUGE)
    with pytest.raises(FMICallException):
        slave.exit_initialization()
    _assert_names_the_value(slave)


@pytest.mark.parametrize("fmi", FMI)
def test_get_after_set_refuses_a_non_finite_output_and_keeps_the_last_one(gain, fmi: int) -> None:
    slave = gain(fmi)
    slave.initialize(parameters={"k": HUGE, "u": 2.0})
    slave.step(0.0, 0.01)
    assert slave.get("y") == pytest.approx(2 * HUGE)
    slave.set("u", HUGE)                 # outputs stale: the next get brings them up to date
    with pytest.raises(FMICallException):
        slave.get("y")
    _assert_names_the_value(slave)
    assert slave.get("y") == pytest.approx(2 * HUGE)   # the last finite value, readable in the error state
    with pytest.raises(FMICallException):
        slave.set("u", 1.0)
    assert "must not be called in the error state: reset or free the instance first" in slave.log_text()
    slave.reset()
    slave.initialize(parameters={"k": 3.0, "u": 2.0})
    assert slave.get("y") == 6.0


@pytest.mark.parametrize("fmi", FMI)
def test_do_step_refuses_a_non_finite_output(gain, fmi: int) -> None:
    slave = gain(fmi)
    slave.initialize(parameters={"k": HUGE, "u": 2.0})
    slave.step(0.0, 0.01)
    slave.set("u", HUGE)
    with pytest.raises(FMICallException):
        slave.step(0.01, 0.01)
    _assert_names_the_value(slave)
    assert slave.get("y") == pytest.approx(2 * HUGE)   # the step's outputs were rolled back
