"""Lock-step link on shared memory: doorbell and spin paths, attach, fallback, faults.

Timing assertions are in seconds only (the host has 2 shared cores); the paths are told apart by
the master's wait counters (`LockstepPort.stats`), not by clocks.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.master import Master
from cosim.port import LawPort
from controller.registry import make_law
from hil import shm_channel
from hil.errors import LinkTimeout, PeerLost, ProtocolError
from hil.lockstep import ControllerFailed, LockstepPort, child_env, serve_lockstep

pytestmark = pytest.mark.skipif(shm_channel.unavailable_reason() is not None,
                                reason=f"no shared-memory data path: {shm_channel.unavailable_reason()}")


@pytest.fixture
def sock() -> Path:
    d = Path("/tmp") / f"flxs-{os.getpid()}-{time.monotonic_ns() % 10**9}"
    d.mkdir()
    yield d / "c.sock"
    for p in d.iterdir():
        p.unlink()
    d.rmdir()


@pytest.fixture(scope="module")
def reference() -> dict:
    """In-process runs the link must reproduce bit for bit."""
    refs = {}
    for system, law, params, duration in (("flexlink2dof", "foc", {}, 0.3),
                                          ("flexlink1dof", "dalpha", {"memory": 200}, 0.3)):
        with Master(builtin_system(system)) as m:
            refs[system] = (law, params, duration, m.run(LawPort(make_law(law, **params)), duration=duration))
    return refs


def _run(system: str, port: LockstepPort, duration: float):
    with Master(builtin_system(system)) as m:
        return m.run(port, duration=duration)


@pytest.mark.parametrize("system", ["flexlink2dof", "flexlink1dof"])
def test_doorbell_and_spin_paths_give_the_same_bits(sock: Path, reference: dict, system: str) -> None:
    """spin 0: no wait spins, each sleeps and is woken by a doorbell (or finds the message at once);
    spin 10 s: no wait ever blocks and no doorbell is sent.
    Both reproduce the in-process law bit for bit."""
    law, params, duration, ref = reference[system]
    n_waits = int(round(duration / builtin_system(system).settings.step_size)) + 2  # steps + reset

    cpus = sorted(os.sched_getaffinity(0))
    with LockstepPort(sock, controller=law, params=params, spin=0.0) as port:
        assert port.transport == "shm" and port.spec["spin"] == 0.0
        if len(cpus) >= 2:  # else the woken controller may run on this core inside send(), every time
            os.sched_setaffinity(port.process.pid, {cpus[1]})
            os.sched_setaffinity(0, {cpus[0]})
        try:
            blocking = _run(system, port, duration)
        finally:
            os.sched_setaffinity(0, cpus)
        st = port.stats
    # never a spin: the controller sleeps between requests (the master rings it each time) and
    # the master sleeps until the answer's doorbell
    assert st["doorbells"] + st["blocked"] >= n_waits // 2, st
    if len(cpus) >= 2:
        assert st["blocked"] >= 1 and st["woken"] >= 1, st

    with LockstepPort(sock, controller=law, params=params, spin=10.0) as port:
        assert port.spec["spin"] == 10.0
        spinning = _run(system, port, duration)
        st = port.stats
    assert st["blocked"] == 0 and st["doorbells"] == 0, st

    for got in (blocking, spinning):
        assert got.columns == ref.columns
        assert np.array_equal(got.data, ref.data), "lock-step link changed the results"


def test_socket_data_path_still_bit_identical(sock: Path, reference: dict) -> None:
    law, params, duration, ref = reference["flexlink2dof"]
    with LockstepPort(sock, controller=law, params=params, transport="socket") as port:
        assert port.transport == "socket"
        got = _run("flexlink2dof", port, duration)
    assert np.array_equal(got.data, ref.data)


def test_controller_refusing_shared_memory_falls_back_and_says_so(sock: Path, reference: dict,
                                                                   monkeypatch, caplog) -> None:
    law, params, duration, ref = reference["flexlink1dof"]
    monkeypatch.setenv(shm_channel.ENV_DISABLE, "0")  # inherited by the spawned controller
    with caplog.at_level(logging.WARNING, logger="hil.lockstep"):
        with LockstepPort(sock, controller=law, params=params) as port:
            assert port.transport == "socket"
            got = _run("flexlink1dof", port, duration)
    assert np.array_equal(got.data, ref.data)
    assert any("using the socket data path" in r.getMessage() and shm_channel.ENV_DISABLE in r.getMessage()
               for r in caplog.records)
    with pytest.raises(ProtocolError, match="no shared memory"):
        LockstepPort(sock, controller=law, params=params, transport="shm")


def test_master_attaches_to_a_controller_started_separately(sock: Path, reference: dict) -> None:
    law, params, duration, ref = reference["flexlink2dof"]
    ctrl = subprocess.Popen([sys.executable, "-m", "flexlink.cli", "controller", "--link", "lockstep",
                             "--socket", str(sock), "--controller", law], env=child_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with LockstepPort(sock, startup_timeout=60.0) as port:
            assert port.process is None and port.transport == "shm"
            assert port.spec["pid"] == ctrl.pid
            got = _run("flexlink2dof", port, duration)
            again = _run("flexlink2dof", port, duration)  # reset over shared memory, rerun
        out, err = ctrl.communicate(timeout=30)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
            ctrl.communicate()
    assert ctrl.returncode == 0, err
    assert np.array_equal(got.data, ref.data) and np.array_equal(again.data, ref.data)


_HANGING = textwrap.dedent("""
    import sys, threading
    from hil.lockstep import serve_lockstep

    class Hanging:
        measured, commands, sample_time, name = ("x",), ("q",), 0.001, "hanging"
        def reset(self):
            pass
        def step(self, t, measured, out):
            if t > 0.0015:
                threading.Event().wait()   # blocks forever inside the law
            out[:] = measured + 1.0

    serve_lockstep(Hanging(), sys.argv[1], accept_timeout=60)
""")


@pytest.mark.parametrize("spin", [0.0, 10.0])
def test_law_blocking_forever_detected_by_the_timeout(sock: Path, spin: float) -> None:
    """A law that never returns: LinkTimeout after the port's timeout, also when the spin budget
    is longer than the timeout."""
    ctrl = subprocess.Popen([sys.executable, "-c", _HANGING, str(sock)], env=child_env())
    try:
        port = LockstepPort(sock, timeout=1.0, spin=spin, startup_timeout=60.0)
        out = np.zeros(1)
        port.exchange(0.0, np.array([1.5]), out)
        assert out[0] == 2.5
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match=r"did not answer within 1.0 s"):
            port.exchange(0.002, np.array([1.0]), out)
        assert time.monotonic() - t0 < 1.0 + 3.0
        port.close()
    finally:
        ctrl.kill()
        ctrl.wait()


def test_killed_while_the_master_spins_is_noticed_by_the_socket_poll(sock: Path) -> None:
    """Spin budget 10 s, timeout 8 s: a SIGKILLed controller is still reported as PeerLost within
    seconds (the spinning wait polls the socket every PEER_POLL_S), not at the timeout."""
    ctrl = subprocess.Popen([sys.executable, "-c", _HANGING, str(sock)], env=child_env())
    try:
        port = LockstepPort(sock, timeout=8.0, spin=10.0, startup_timeout=60.0)
        out = np.zeros(1)
        port.exchange(0.0, np.array([1.5]), out)
        threading.Timer(0.3, os.kill, (ctrl.pid, signal.SIGKILL)).start()
        t0 = time.monotonic()
        with pytest.raises(PeerLost, match="closed the lock-step link"):
            port.exchange(0.002, np.array([1.0]), out)   # hangs in the law, then the process dies
        assert time.monotonic() - t0 < 4.0
        assert port.stats["blocked"] == 0    # it was noticed while spinning
        port.close()
    finally:
        ctrl.kill()
        ctrl.wait()


@pytest.mark.parametrize("transport,spin", [("shm", None), ("shm", 0.0), ("socket", None)])
def test_law_failure_passed_through(sock: Path, transport: str, spin: float | None) -> None:
    class Failing:
        measured, commands, sample_time, name = ("x", "y"), ("q",), 0.001, "failing"

        def reset(self) -> None:
            pass

        def step(self, t, measured, out) -> None:
            if t > 0.0015:
                raise ValueError("diverged " + "x" * 10000)   # longer than the message area
            out[0] = measured[0] * 2 + measured[1]

    errors: list[BaseException] = []
    ready = threading.Event()

    def serve() -> None:
        try:
            serve_lockstep(Failing(), sock, accept_timeout=10, ready=ready.set)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    th = threading.Thread(target=serve)
    th.start()
    ready.wait(10)
    port = LockstepPort(sock, transport=transport, spin=spin)
    assert port.transport == transport
    out = np.zeros(1)
    port.reset()
    port.exchange(0.0, np.array([1.5, 0.25]), out)
    assert out[0] == 3.25
    with pytest.raises(ControllerFailed, match="ValueError: diverged xxx") as info:
        port.exchange(0.002, np.array([1.0, 0.0]), out)
    if transport == "shm":
        assert str(info.value).endswith("(truncated)")
    port.close()
    th.join(10)
    assert errors and isinstance(errors[0], ControllerFailed) and "t = 0.002 s" in str(errors[0])


def _threaded_controller(sock: Path, law) -> tuple[threading.Thread, list]:
    errors: list[BaseException] = []
    ready = threading.Event()

    def serve() -> None:
        try:
            serve_lockstep(law, sock, accept_timeout=10, ready=ready.set)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    th = threading.Thread(target=serve)
    th.start()
    assert ready.wait(10)
    return th, errors


class _Double:
    measured, commands, sample_time, name = ("x",), ("q",), 0.001, "double"

    def reset(self) -> None:
        pass

    def step(self, t, measured, out) -> None:
        out[0] = 2.0 * measured[0]


@pytest.mark.parametrize("broken", ["send_fd", "attach_segment"])
def test_descriptor_not_passed_or_not_mapped_falls_back(sock: Path, monkeypatch, caplog, broken: str) -> None:
    """SCM_RIGHTS refused by the controller's host, or mmap refused by the master's: both sides go
    on over the socket data path and log why."""
    def refuse(*args, **kwargs):
        raise OSError("refused for the test")

    monkeypatch.setattr(shm_channel, broken, refuse)
    th, errors = _threaded_controller(sock, _Double())
    with caplog.at_level(logging.WARNING, logger="hil.lockstep"):
        port = LockstepPort(sock)
        assert port.transport == "socket"
        out = np.zeros(1)
        port.reset()
        port.exchange(0.0, np.array([1.25]), out)
        assert out[0] == 2.5
        port.close()
    th.join(10)
    assert not errors
    messages = " | ".join(r.getMessage() for r in caplog.records)
    assert "using the socket data path" in messages


def test_any_array_layout_crosses(sock: Path) -> None:
    """The master's arrays need not be contiguous float64 vectors (they are copied with numpy)."""
    th, errors = _threaded_controller(sock, _Double())
    port = LockstepPort(sock)
    port.reset()
    strided_out = np.zeros(4)[::4]
    for k, (measured, out) in enumerate([(np.arange(3.0)[::3], strided_out), (np.array([1.5], np.float32),
                                         np.zeros(1, np.float32)), (np.array([0.1]), np.zeros(1)),
                                         (np.array([0.3]), np.zeros(1))]):
        port.exchange(k * 1e-3, measured, out)
        assert out[0] == 2.0 * measured[0]
    port.close()
    th.join(10)
    assert not errors
