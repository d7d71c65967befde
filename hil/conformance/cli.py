"""``flexlink conformance``: the conformance kit on the command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``conformance`` sub-command."""
    p = subparsers.add_parser(
        "conformance",
        help="check a rig or a controller against the CAN protocol's rules (PASS/FAIL per rule, JUnit XML)",
        description=(
            "Play the scenarios of the conformance kit against a device under test (DUT) on a python-can bus and "
            "judge every rule of docs/can_protocol.md: --role rig checks a rig (the kit is the controller), "
            "--role controller checks a controller (the kit is the rig). Each scenario needs a fresh session of "
            "the DUT: give --dut-command to let the kit start it per scenario ({bus} is replaced by "
            "--interface/--channel/...), or restart it yourself when asked. --virtual runs everything on "
            "python-can-remote servers on 127.0.0.1 against our own rig or controller. Exit status 1 when a "
            "rule fails."
        ),
    )
    p.add_argument("--role", required=True, choices=["rig", "controller"], help="what the DUT is")
    p.add_argument("--interface", help="python-can interface (socketcan, pcan, kvaser, vector, remote ...)")
    p.add_argument("--channel", help="channel (can0, PCAN_USBBUS1, ws://127.0.0.1:PORT/ ...)")
    p.add_argument("--bitrate", type=int, help="bit rate [bit/s]")
    p.add_argument("--bus-option", action="append", metavar="K=V", help="any other python-can bus keyword")
    p.add_argument("--fd", action="store_true", help="CAN FD layout (--role controller; a rig DUT's layout is "
                                                     "read from its heartbeat)")
    p.add_argument("--virtual", action="store_true",
                   help="a python-can-remote server on 127.0.0.1 per scenario; default DUT: our own rig "
                        "(flexlink2dof, real time) or controller (foc)")
    p.add_argument("--dut-command", metavar="CMD",
                   help="start the DUT for each scenario with this command ({bus} -> the bus arguments)")
    p.add_argument("--scenario", action="append", metavar="NAME", help="run only these scenarios (repeatable)")
    p.add_argument("--jobs", type=int, default=1, help="scenarios side by side (--virtual only)")
    p.add_argument("--junit", type=Path, metavar="FILE", help="write a JUnit XML report here")
    p.add_argument("--trace-dir", type=Path, metavar="DIR", help="write every scenario's frames here")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--wait", type=float, default=30.0, help="wait this long for the DUT's heartbeat [s]")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep",
                   help="--role controller: the kit's rig paces lock-step (default) or real time")
    p.add_argument("--sample-time", type=float, default=0.002, help="--role controller: Ts of the kit's rig [s]")
    p.add_argument("--channels", type=int, choices=[1, 2], default=2,
                   help="--role controller: 1-channel (1-DOF) or 2-channel (2-DOF) rig")
    p.add_argument("--dut-timeout", metavar="T",
                   help="the DUT's command (rig) or sensor (controller) timeout if not the default (25p, 50ms, 0.05)")
    p.add_argument("--dut-heartbeat-timeout", metavar="T", help="the DUT's heartbeat timeout if not the default")
    p.set_defaults(handler=conformance_command)


def conformance_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink conformance``."""
    from hil.cli import _bus_options
    from hil.conformance.junit import write_junit
    from hil.conformance.player import KitOptions
    from hil.conformance.runner import BusSpec, run_conformance
    from hil.errors import ProtocolError
    from hil.timeouts import parse_timeout

    if args.virtual and (args.interface or args.channel):
        raise ProtocolError("--virtual chooses the buses itself: drop --interface/--channel")
    options = KitOptions(
        wait=args.wait, mode=args.mode, sample_time=args.sample_time, channels=args.channels,
        layout="fd" if args.fd else "classic",
        data_timeout=parse_timeout(args.dut_timeout, "--dut-timeout") if args.dut_timeout else None,
        heartbeat_timeout=(parse_timeout(args.dut_heartbeat_timeout, "--dut-heartbeat-timeout")
                           if args.dut_heartbeat_timeout else None),
    )
    bus = None if args.virtual else BusSpec(args.interface, args.channel, args.bitrate, _bus_options(args))
    report = run_conformance(args.role, bus=bus, dut_command=args.dut_command, scenarios=args.scenario,
                             options=options, virtual=args.virtual, jobs=args.jobs, trace_dir=args.trace_dir,
                             announce=lambda line: print(line, file=sys.stderr, flush=True))
    if args.junit is not None:
        write_junit(report, args.junit)
    print(json.dumps(report.as_dict(), indent=2) if args.json else report.text())
    return 0 if report.ok else 1
