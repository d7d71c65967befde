"""Lock-step link: the controller in its own process gives BIT-identical results; death detected."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.master import Master
from cosim.port import LawPort
from controller.registry import make_law
from hil.errors import LinkError, LinkTimeout, PeerLost
from hil.lockstep import LockstepPort


@pytest.fixture
def sock(tmp_path: Path) -> Path:
    # AF_UNIX paths are limited to ~107 bytes: keep it short
    d = Path("/tmp") / f"flx-{os.getpid()}-{time.monotonic_ns() % 10**9}"
    d.mkdir()
    yield d / "c.sock"
    for p in d.iterdir():
        p.unlink()
    d.rmdir()


@pytest.mark.parametrize("system,law,params,duration", [
    ("flexlink2dof", "foc", {}, 1.0),
    ("flexlink1dof", "dalpha", {"memory": 200}, 1.0),
])
def test_lockstep_bit_identical_to_in_process(sock: Path, system: str, law: str, params: dict,
                                              duration: float) -> None:
    with Master(builtin_system(system)) as m:
        ref = m.run(LawPort(make_law(law, **params)), duration=duration)
        with LockstepPort(sock, controller=law, params=params) as port:
            assert port.transport == "shm"
            got = m.run(port, duration=duration)
            again = m.run(port, duration=duration)  # reset over the link: a rerun is identical too
    assert got.columns == ref.columns
    assert np.array_equal(got.data, ref.data), "lock-step link changed the results"
    assert np.array_equal(again.data, ref.data)
    assert np.any(ref["port." + ("q1" if system == "flexlink2dof" else "q")] != 0.0)


def _memfd_mappings() -> int:
    """Mappings of this process onto a lock-step memfd segment."""
    return Path("/proc/self/maps").read_text().count("memfd:flexlink-lockstep")


def test_killed_controller_detected_within_timeout(sock: Path, tmp_path: Path) -> None:
    """SIGKILL mid-run: PeerLost within the port's timeout, the partial run saved, nothing left in
    /dev/shm (the segment is an anonymous memfd, mapped here as such until the port closes)."""
    shm_before = set(os.listdir("/dev/shm"))
    maps_before = _memfd_mappings()
    out = tmp_path / "run"
    with Master(builtin_system("flexlink2dof")) as m:
        port = LockstepPort(sock, controller="pd65", timeout=2.0)
        assert port.transport == "shm"
        assert _memfd_mappings() == maps_before + 1
        calls = {"n": 0, "killed": 0.0}
        exchange = port.exchange

        def killing_exchange(t, measured, out):
            calls["n"] += 1
            if calls["n"] == 50:
                os.kill(port.process.pid, signal.SIGKILL)
                calls["killed"] = time.monotonic()
            exchange(t, measured, out)

        port.exchange = killing_exchange  # type: ignore[method-assign]
        with pytest.raises(PeerLost, match=r"controller process .*exited with status -9"):
            m.run(port, duration=1.0, out_dir=out)
        assert time.monotonic() - calls["killed"] < 2.0 + 1.0
        port.close()
    assert _memfd_mappings() == maps_before
    saved = np.load(out / "results.npz")
    assert 0 < len(saved["time"]) < 500 and saved["time"][-1] < 0.2
    assert not json.loads((out / "run.json").read_text())["complete"]
    new = set(os.listdir("/dev/shm")) - shm_before
    assert not [e for e in new if "flexlink" in e or "flx" in e], new


def test_hung_controller_times_out(sock: Path) -> None:
    port = LockstepPort(sock, controller="pd65", timeout=0.5)
    try:
        os.kill(port.process.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match="did not answer within 0.5 s"):
            port.exchange(0.0, np.zeros(4), np.zeros(2))
        assert time.monotonic() - t0 < 1.5
    finally:
        os.kill(port.process.pid, signal.SIGKILL)
        port.close()


def test_no_controller_listening(sock: Path) -> None:
    with pytest.raises(LinkTimeout, match="no controller listening"):
        LockstepPort(sock, startup_timeout=0.2)


def test_bad_controller_name_reported(sock: Path) -> None:
    with pytest.raises(LinkError, match="exited with status 1"):
        LockstepPort(sock, controller="no-such-law", startup_timeout=20.0)


def test_law_failure_in_the_process_reaches_the_master(sock: Path) -> None:
    """A law that raises in its process: the master gets its message, the process exits cleanly."""
    import threading

    from hil.lockstep import ControllerFailed, serve_lockstep

    class Failing:
        measured, commands, sample_time, name = ("x",), ("q",), 0.001, "failing"

        def reset(self) -> None:
            pass

        def step(self, t, measured, out) -> None:
            if t > 0.0015:
                raise ValueError("diverged")
            out[:] = measured * 2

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
    port = LockstepPort(sock)
    out = np.zeros(1)
    port.exchange(0.0, np.array([1.5]), out)
    assert out[0] == 3.0
    with pytest.raises(ControllerFailed, match="ValueError: diverged"):
        port.exchange(0.002, np.array([1.0]), out)
    port.close()
    th.join(5)
    assert errors and isinstance(errors[0], ControllerFailed) and "t = 0.002 s" in str(errors[0])
