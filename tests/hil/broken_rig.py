"""A deliberately broken rig for the conformance kit's tests: our rig port with chosen defects, on a
fake plant (no FMU: it starts in a fraction of a second).

Defects (``--defects``, comma-separated):

* ``crc``: the CRC's data ID is the frame id for every counter (the ``+ 0x11 * counter`` term
  forgotten): frames with counter 0 pass, all others fail;
* ``counter``: the alive counter stops at 15 instead of wrapping to 0;
* ``late``: the SYNCs come every 1.3 Ts while ``Period`` announces Ts (real time);
* ``nosafe``: no safe state at all (no fault frame, no SAFE_STOP heartbeat, it steps on).

Run it as ``python tests/hil/broken_rig.py --defects crc,late --interface remote --channel URL``
(the kit's ``--dut-command``), or in a thread with `run_broken_rig`.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hil.bus import LinkBus, open_bus  # noqa: E402
from hil.fastcodec import FastMessage  # noqa: E402
from hil.node import StopSignals  # noqa: E402
from hil.pacing import DeadlineClock  # noqa: E402
from hil.protocol import TxFrame  # noqa: E402
from hil.rig import CanRigPort, RigShutdown  # noqa: E402
from hil.rig_session import finish_handshake  # noqa: E402

logger = logging.getLogger("broken_rig")
DEFECTS = ("crc", "counter", "late", "nosafe")
MEASURED = ("theta1", "theta2", "Gamma1", "Gamma2")
COMMANDS = ("q1", "q2")


class _NoWrap(TxFrame):
    """Alive counter 0, 1, ..., 15, 15, 15 ... (the defect ``counter``)."""

    def encode(self, *values: float):  # noqa: ANN201 - same as TxFrame.encode
        c = self.counter
        self._encode(self.buf, c, *values)
        self.counter = min(c + 1, 15)
        return self.msg


def broken_port(bus: LinkBus, defects: set[str], ts: float, mode: str, stop: StopSignals | None = None) -> CanRigPort:
    """A `CanRigPort` with ``defects`` (see the module docstring)."""
    unknown = defects - set(DEFECTS)
    if unknown:
        raise SystemExit(f"unknown defect(s) {sorted(unknown)}; choose from {', '.join(DEFECTS)}")
    port = CanRigPort(bus, MEASURED, COMMANDS, ts, mode=mode, stop=stop)
    for tx in port.codec._tx.values():
        if "crc" in defects:
            message = port.codec.message(tx.name)
            tx._encode = FastMessage(message, [message.frame_id & 0xFF] * 16).encode_into
        if "counter" in defects:
            tx.__class__ = _NoWrap
    if "late" in defects:
        port.clock = DeadlineClock(1.3 * ts)
    if "nosafe" in defects:
        port._safe_stop = lambda k, code, reason: logger.warning("(no safe state) would stop: %s", reason)
    return port


def run_broken_rig(bus: LinkBus, defects: set[str], ts: float = 0.01, steps: int = 120, mode: str = "realtime",
                   stop: StopSignals | None = None) -> CanRigPort:
    """One session of the broken rig: wait for the controller, ``steps`` steps, FINISHED."""
    port = broken_port(bus, defects, ts, mode, stop)
    port.wait_for_controller(30.0)
    out = np.zeros(2)
    try:
        for k in range(steps):
            port.exchange(k * ts, np.array([0.01 * math.sin(k * ts), 0.0, 0.0, 0.0]), out)
    except RigShutdown:
        return port
    if port.safe_stopped_at is None:
        finish_handshake(port)
    return port


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--defects", default="", help="comma-separated: " + ", ".join(DEFECTS))
    p.add_argument("--ts", type=float, default=0.01)
    p.add_argument("--steps", type=int, default=120)
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="realtime")
    p.add_argument("--interface")
    p.add_argument("--channel")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    defects = {d for d in args.defects.split(",") if d}
    with StopSignals() as stop, open_bus(args.interface, args.channel) as bus:
        run_broken_rig(bus, defects, args.ts, args.steps, args.mode, stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
