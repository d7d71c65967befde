"""``flexlink controller``, ``flexlink rig`` and ``flexlink replay``: the hil sub-commands."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any


logger = logging.getLogger(__name__)


def _add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("CAN bus (python-can configuration; unset options come from can.rc / "
                             "CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE)")
    g.add_argument("--interface", help="python-can interface (socketcan, pcan, kvaser, vector, remote ...)")
    g.add_argument("--channel", help="channel (can0, PCAN_USBBUS1, ws://127.0.0.1:PORT/ ...)")
    g.add_argument("--bitrate", type=int, help="bit rate [bit/s]")
    g.add_argument("--log", type=Path, help="record every frame to this .blf or .asc file")
    g.add_argument("--bus-option", action="append", metavar="K=V",
                   help="any other python-can bus keyword (repeatable), e.g. port=43114 for udp_multicast, "
                        "data_bitrate=2000000")
    g.add_argument("--fd", action="store_true",
                   help="CAN FD layout: one FLX_StepFD frame per step, answered by FLX_CommandFD (both sides "
                        "need it; opens the bus with fd=True). Default: the classic CAN layout")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run under SCHED_RR priority N (1..99) for steadier real-time timing (default: no)")
    p.add_argument("--cpu", metavar="LIST",
                   help="pin this process to these CPUs (taskset -c form: 1, 0,1, 0-1; default: no pinning)")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``controller``, ``rig`` and ``replay`` sub-commands."""
    p = subparsers.add_parser(
        "controller",
        help="run a control law as its own process behind a lock-step or CAN link",
        description=(
            "Run a control law (any name of the controller registry) as its own OS process. "
            "--link lockstep serves a co-simulation master over a Unix socket (bit-identical to "
            "running the law in the master's process); --link can talks the flexlink CAN protocol "
            "(hil/flexlink.dbc, docs/can_protocol.md) to the virtual rig or the real robot."
        ),
    )
    p.add_argument("--link", choices=["lockstep", "can"], required=True)
    p.add_argument("--controller", required=True, help="control-law name (e.g. foc, pd65, dalpha)")
    p.add_argument("--param", action="append", metavar="K=V", help="make_law keyword (repeatable)")
    p.add_argument("--robot", help="2dof or 1dof (default: the law's robot)")
    p.add_argument("--sample-time", type=float, help="Ts [s] (default: the law's)")
    p.add_argument("--socket", type=Path, help="lock-step: Unix socket path to listen on")
    p.add_argument("--accept-timeout", type=float, default=30.0, help="lock-step: wait for the master [s]")
    p.add_argument("--sensor-timeout", metavar="T",
                   help="CAN: stale-sensor timeout: periods (25p), milliseconds (50ms) or seconds (0.05); default "
                        "200 ms (at least 3 periods) in real time, 2 s in lock-step")
    p.add_argument("--heartbeat-timeout", metavar="T",
                   help="CAN: stop after this long without a rig heartbeat (same forms; default 500 ms, at least "
                        "the sensor timeout)")
    p.add_argument("--start-timeout", type=float, default=30.0, help="CAN: wait for the first SYNC [s]")
    _add_bus_arguments(p)
    p.set_defaults(handler=controller_command)

    r = subparsers.add_parser(
        "rig",
        help="run the FMU co-simulation of a robot behind the flexlink CAN protocol (virtual rig)",
        description=(
            "Run the co-simulation of SYSTEM (built-in name or TOML file) as a virtual rig: it sends "
            "the measured encoder angles and strain-gauge torques on CAN and applies the voltage "
            "commands it receives, paced by the wall clock (--mode realtime) or waiting for every "
            "command (--mode lockstep). Missing commands for --command-timeout -> 0 V."
        ),
    )
    r.add_argument("--system", required=True, help="built-in system name or system TOML file")
    r.add_argument("--mode", choices=["lockstep", "realtime"], default="realtime")
    r.add_argument("--duration", type=float, help="run length [s] (default: the system's stop_time)")
    r.add_argument("--out", type=Path, help="save results.npz/run.json and the link report here")
    r.add_argument("--command-timeout", metavar="T",
                   help="0 V and stop after this long without a command: periods (25p), milliseconds (50ms) or "
                        "seconds (0.05); default 200 ms (at least 3 periods) in real time, 2 s in lock-step")
    r.add_argument("--heartbeat-timeout", metavar="T",
                   help="0 V and stop after this long without a controller heartbeat (same forms; default 500 ms, "
                        "at least the command timeout)")
    r.add_argument("--wait-controller", type=float, default=30.0,
                   help="wait this long for the controller's heartbeat before starting [s]")
    r.add_argument("--start-remote-server", type=int, metavar="PORT",
                   help="machines without SocketCAN: start a python-can-remote server on 127.0.0.1:PORT "
                        "for the session and use it (the controller joins with --interface remote "
                        "--channel ws://127.0.0.1:PORT/)")
    _add_bus_arguments(r)
    r.set_defaults(handler=rig_command)

    y = subparsers.add_parser(
        "replay",
        help="replay a recorded CAN log against a controller offline, or extract rest torques",
        description=(
            "Replay the sensor frames of a BLF/ASC log (recorded by 'flexlink rig/controller --log') "
            "against a control law in this process and compare its commands with the logged ones; "
            "or, with --torques-csv, turn the strain-gauge torques of a log taken at rest into a "
            "playback file for the StrainGauge FMU."
        ),
    )
    y.add_argument("log", type=Path, help=".blf or .asc log")
    y.add_argument("--controller", help="control-law name to replay against (default: none)")
    y.add_argument("--param", action="append", metavar="K=V", help="make_law keyword (repeatable)")
    y.add_argument("--robot", help="2dof or 1dof")
    y.add_argument("--sample-time", type=float, help="Ts [s] (default: the SYNC period of the log)")
    y.add_argument("--torques-csv", type=Path, help="write the logged torques here (StrainGauge playback_file)")
    y.add_argument("--channel-index", type=int, choices=[1, 2], default=1, help="torque channel for the CSV")
    y.add_argument("--json", action="store_true", help="print the report as JSON")
    y.set_defaults(handler=replay_command)


def _law(args: argparse.Namespace) -> Any:
    """The control law of ``--controller NAME --param K=V ... --robot --sample-time``, built by
    `controller.registry.make_law` (``--param`` read by `controller.params.parse_law_params`; a
    wrong name or keyword raises `controller.errors.ControllerError` with a "did you mean")."""
    from controller.params import parse_law_params
    from controller.registry import make_law

    return make_law(args.controller, robot=args.robot, sample_time=args.sample_time,
                    **parse_law_params(args.param))


def _bus_options(args: argparse.Namespace) -> dict:
    """``--bus-option`` keywords, plus ``fd=True`` with ``--fd``."""
    from hil.errors import ProtocolError

    bad = [o for o in args.bus_option or () if "=" not in o or not o.partition("=")[0].strip()]
    if bad:
        raise ProtocolError(f"--bus-option {bad[0]!r}: write it as NAME=VALUE (e.g. --bus-option port=43114)")
    from controller.params import parse_law_params  # the same NAME=VALUE literal syntax as --param

    options = parse_law_params(args.bus_option)
    if args.fd:
        options.setdefault("fd", True)
    return options


def _scheduling(args: argparse.Namespace) -> None:
    """``--rt-priority`` and ``--cpu`` for this process (a clear error when the host refuses)."""
    from hil.pacing import set_cpu_affinity, set_realtime_priority

    set_realtime_priority(args.rt_priority)
    set_cpu_affinity(args.cpu)


def controller_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink controller``."""
    from hil.errors import ProtocolError

    law = _law(args)
    if args.link == "can":
        _scheduling(args)
    else:
        from hil.pacing import set_cpu_affinity

        set_cpu_affinity(args.cpu)
    if args.link == "lockstep":
        from hil.lockstep import serve_lockstep

        if args.socket is None:
            raise ProtocolError("--link lockstep needs --socket PATH (the Unix socket to listen on)")
        steps = serve_lockstep(law, args.socket, accept_timeout=args.accept_timeout)
        logger.info("served %d steps", steps)
        return 0
    from hil.bus import open_bus
    from hil.can_controller import run_can_controller

    with open_bus(args.interface, args.channel, args.bitrate, log=args.log, **_bus_options(args)) as bus:
        report = run_can_controller(law, bus, sensor_timeout=args.sensor_timeout,
                                    start_timeout=args.start_timeout, layout="fd" if args.fd else "classic",
                                    heartbeat_timeout=args.heartbeat_timeout)
    print(json.dumps(report.as_dict(), indent=2))
    return 0 if report.ok else 1


def rig_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink rig``."""
    from hil.bus import open_bus
    from hil.errors import ProtocolError
    from hil.pacing import set_cpu_affinity, set_realtime_priority
    from hil.rig_session import load_rig_system, run_rig

    system = load_rig_system(args.system)
    set_realtime_priority(args.rt_priority)
    options = _bus_options(args)  # a bad --bus-option before anything starts
    server = None
    interface, channel = args.interface, args.channel
    if args.start_remote_server is not None:
        from hil.bus import RemoteBusServer

        if interface not in (None, "remote") or channel is not None:
            raise ProtocolError("--start-remote-server chooses the bus itself: drop --interface/--channel")
        server = RemoteBusServer(port=args.start_remote_server, rt_priority=args.rt_priority)
        interface, channel = "remote", server.url
        print(f"python-can-remote bus on {server.url}: start the controller with --interface remote "
              f"--channel {server.url}", file=sys.stderr, flush=True)
    try:
        set_cpu_affinity(args.cpu)  # after the server started: it is not pinned with the rig
        with open_bus(interface, channel, args.bitrate, log=args.log, **options) as bus:
            result, report = run_rig(system, bus, mode=args.mode, duration=args.duration,
                                     command_timeout=args.command_timeout,
                                     wait_controller=args.wait_controller, out_dir=args.out,
                                     layout="fd" if args.fd else "classic",
                                     heartbeat_timeout=args.heartbeat_timeout)
    finally:
        if server is not None:
            server.stop()
    print(json.dumps(report.as_dict(), indent=2))
    return 0 if report.ok else 1


def replay_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink replay``."""
    from hil.replay import replay_log, torques_to_csv

    status = 0
    if args.torques_csv is not None:
        n = torques_to_csv(args.log, args.torques_csv, channel=args.channel_index)
        print(f"wrote {n} torque samples to {args.torques_csv}")
    if args.controller is not None:
        law = _law(args)
        report = replay_log(args.log, law)
        if args.json:
            print(json.dumps(report, indent=2))
        else:
            for k, v in report.items():
                print(f"{k}: {v}")
    elif args.torques_csv is None:
        print("nothing to do: give --controller NAME and/or --torques-csv FILE", file=sys.stderr)
        status = 2
    return status
