"""One session of the virtual rig: the co-simulation master driving a `hil.rig.CanRigPort`.

`run_rig` waits for the controller, runs the master with the port, ends the session (FINISHED
handshake, or the fault frame and SAFE_STOP heartbeat on every abnormal end: a safety reaction of
the port, SIGINT/SIGTERM, a bus error, an FMU or simulation error), and writes the results and the
link report (``link.json``, atomically: `hil.node.write_text_atomic`).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

from cosim.builtin import available_systems, builtin_system
from cosim.master import Master
from cosim.recording import RunResult
from cosim.system import System
from cosim.system_toml import load_system

from hil.bus import LinkBus
from hil.errors import BusLost, ProtocolError
from hil.link_report import LinkReport
from hil.node import StopSignals, write_text_atomic
from hil.pacing import gc_paused
from hil.protocol import CTRL_HEARTBEAT, HEARTBEAT_PERIOD, STATE_NAMES
from hil.rig import CanRigPort, RigShutdown
from hil.timeouts import Timeout

logger = logging.getLogger(__name__)

FINISH_WAIT = 1.0
"""After its last step the rig repeats FINISHED every heartbeat period until the controller's
FINISHED heartbeat, at most this long [s]."""


def load_rig_system(name_or_file: str | Path) -> System:
    """A built-in system by name, or a system TOML file."""
    path = Path(name_or_file)
    if path.suffix == ".toml" or path.exists():
        return load_system(path, check=False)
    if str(name_or_file) not in available_systems():
        raise ProtocolError(f"--system {name_or_file!r}: neither a TOML file nor a built-in system "
                            f"({', '.join(available_systems())})")
    return builtin_system(str(name_or_file))


def finish_handshake(port: CanRigPort, wait: float = FINISH_WAIT) -> bool:
    """Send FINISHED heartbeats every heartbeat period until the controller's FINISHED heartbeat
    (True) or ``wait`` [s] passed (False)."""
    end = time.monotonic() + wait
    port.state = "FINISHED"
    port.heartbeat("FINISHED", force=True)
    while time.monotonic() < end:
        due = port._last_heartbeat + HEARTBEAT_PERIOD - time.monotonic()
        msg = port.bus.recv(max(0.0, min(HEARTBEAT_PERIOD, due, end - time.monotonic())))
        if msg is None:
            port.heartbeat("FINISHED")
            continue
        try:
            frame = port.codec.decode_fast(msg, time.monotonic())
        except Exception:  # noqa: BLE001 - rejected frames are counted by the codec; nothing to act on
            continue
        if frame is not None and frame.name == CTRL_HEARTBEAT and \
                STATE_NAMES.get(int(frame.get("State"))) == "FINISHED":
            port.heartbeat("FINISHED", force=True)
            return True
        port.heartbeat("FINISHED")
    return False


def _finished_at_once(port: CanRigPort) -> Any:
    """A master ``progress`` callback that sends the FINISHED heartbeat right after the last step,
    before the master builds and saves its results (which may take longer than the controller's
    sensor timeout on a loaded host)."""

    def progress(k: int, n_steps: int) -> None:
        if k >= n_steps and port.safe_stopped_at is None and port.report.ok:
            port.state = "FINISHED"
            port.heartbeat("FINISHED", force=True)

    return progress


def write_link_report(out_dir: str | Path, report: LinkReport) -> Path:
    """``out_dir/link.json`` (atomic)."""
    return write_text_atomic(Path(out_dir) / "link.json", json.dumps(report.as_dict(), indent=2))


def run_rig(system: System, bus: LinkBus, mode: str = "realtime", duration: float | None = None,
            command_timeout: Timeout | str | float | None = None, wait_controller: float = 30.0,
            out_dir: str | Path | None = None, layout: str = "classic",
            heartbeat_timeout: Timeout | str | float | None = None) -> tuple[RunResult | None, LinkReport]:
    """Run ``system`` as a virtual rig on ``bus`` until ``duration`` (default: its stop time), with
    the per-step frames of ``layout`` (``"classic"`` or ``"fd"``).

    Returns
    -------
    (RunResult or None, LinkReport)
        The co-simulation record (``port.*`` columns: the voltages actually applied; None when the
        session ended before the master ran) and the link report (``ok`` False after a safety
        reaction, with the reason). ``out_dir`` receives ``results.npz`` / ``run.json`` (also of a
        run cut short) and ``link.json``.

    Raises
    ------
    LinkError, CosimError
        After the fault frame and the SAFE_STOP heartbeat were sent: a refusal before the start, a
        bus error, an FMU or simulation error (the results so far are saved first).
    """
    measured = tuple(system.measured)
    commands = tuple(system.commands)
    s = system.settings
    if duration is not None and duration > s.stop_time - s.start_time:
        system = system.copy()
        system.settings.stop_time = system.settings.start_time + float(duration)
    result: RunResult | None = None
    port: CanRigPort | None = None
    with StopSignals() as stop, Master(system) as master:
        port = CanRigPort(bus, measured, commands, master.settings.step_size, mode=mode,
                          command_timeout=command_timeout, layout=layout, heartbeat_timeout=heartbeat_timeout,
                          stop=stop)
        try:
            port.wait_for_controller(wait_controller)
            with gc_paused(mode == "realtime"):
                result = master.run(port, duration=duration, out_dir=out_dir, progress=_finished_at_once(port),
                                    metadata={"hil": {"mode": mode, "bus": bus.description, "layout": layout}})
        except RigShutdown as exc:
            result = getattr(exc, "result", None)
            logger.error("%s", exc)
        except BaseException as exc:
            _abnormal_end(port, exc)
            raise
        finally:
            report = port.report
            report.steps = port.k
            report.extra.update(port.timing())
            if out_dir is not None:
                write_link_report(out_dir, report)
        if report.ok:
            report.reason = f"finished {port.k} steps ({mode})"
            report.extra["controller_finished"] = finish_handshake(port)
        else:
            port.heartbeat("SAFE_STOP", force=True)
        if out_dir is not None:
            write_link_report(out_dir, report)
    return result, report


def _abnormal_end(port: CanRigPort, exc: BaseException) -> None:
    """The fault frame and SAFE_STOP heartbeat for an exception that ends the session."""
    if isinstance(exc, KeyboardInterrupt):
        code, why = "SHUTDOWN", "interrupted"
    else:
        code, why = "INTERNAL", f"{type(exc).__name__}: {exc}"
    if port.safe_stopped_at is None and port.state == "READY":
        # before the start (a refusal already sent its own fault frame): nothing was stepped
        if not isinstance(exc, ProtocolError):
            _try(lambda: port.fault(code, why))
        return
    if not isinstance(exc, BusLost):
        _try(lambda: port.fault(code, why))
    else:
        _try(lambda: port.fault("INTERNAL", f"bus lost: {exc}"))
    port.report.ok = False
    if port.report.code == "NONE":
        port.report.code = code
        port.report.reason = why


def _try(action: Any) -> None:
    try:
        action()
    except BusLost as exc:  # the bus is gone: nothing can be said on it any more
        logger.error("fault frame not sent: %s", exc)
