"""Real-time CAN link: deadline misses and command latency, per transport, layout and scheduling.

The virtual rig (``flexlink rig --mode realtime``) and the controller (``flexlink controller --link
can``) run as two separate OS processes, as in production, on

* ``remote``: a python-can-remote server on 127.0.0.1 (``python -m can_remote --interface=virtual
  -H 127.0.0.1``, a third process; clients ``--interface remote --channel ws://127.0.0.1:PORT/``);
* ``udp``: python-can's ``udp_multicast`` interface, which flexlink keeps on the loopback interface
  (`hil.bus.LoopbackUdpMulticastBus`: TTL 0, IP_MULTICAST_IF 127.0.0.1, group joined on ``lo``
  only); checked before the runs and while each runs (``/proc/net/igmp``), printed.

Configurations: 500 Hz (2-DOF robot, ``foc``) and 1 kHz (1-DOF robot, ``dalpha``) x transport x
layout (classic CAN, CAN FD) x scheduling (normal, ``--rt-priority N`` = SCHED_RR for the rig, the
controller and the bus server) x pinning (none, or ``--cpu``: rig on one CPU, controller and bus
server on the other by default, ``--pin-plan``). Each configuration runs ``--repeat`` times; one line
per configuration gives the best run (fewest misses) and the spread over the runs:

    deadline misses (% of steps whose command did not reach the rig in time) best (min-max),
    command latency (SYNC sent -> command received at the rig) p50 / p99 / max of the best run,
    p99 min-max over the runs.

The timeouts are widened to 1 s (this measures the link: a host stall must not end a run). Targets on
an idle machine: 500 Hz <= 0.5 % misses and p99 <= 1 ms; 1 kHz (1-DOF) <= 1 % misses. On a shared
host the figures vary by a factor of several from run to run: compare best and spread, and re-measure
on a quiet machine.

Run: ``python bench/can_realtime.py [--duration S] [--repeat N] [--rates 500,1000]
[--transports remote,udp] [--layouts classic,fd] [--sched normal,rt] [--pin no,yes]
[--rt-priority N] [--pin-plan rig=0,ctrl=1,server=1] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hil.bus import (DEFAULT_MULTICAST_GROUP, RemoteBusServer, free_port, igmp_devices,  # noqa: E402
                     loopback_check, open_bus)
from hil.lockstep import child_env  # noqa: E402
from hil.pacing import set_cpu_affinity  # noqa: E402

FLEXLINK = [sys.executable, "-m", "flexlink.cli"]
RATES = {500: ("flexlink2dof", "foc", "2-DOF"), 1000: ("flexlink1dof", "dalpha", "1-DOF")}
TARGETS = {500: (0.5, 1.0), 1000: (1.0, None)}


def _plan(text: str) -> dict[str, str]:
    """``"rig=0/ctrl=1/server=1"`` -> ``{"rig": "0", "ctrl": "1", "server": "1"}`` (CPU lists in
    ``taskset -c`` form; a role left out is not pinned)."""
    out = {}
    for part in text.split("/"):
        if part.strip():
            key, _, cpus = part.partition("=")
            if key.strip() not in ("rig", "ctrl", "server"):
                raise SystemExit(f"--pin-plan {text!r}: roles are rig, ctrl, server")
            out[key.strip()] = cpus.strip()
    return out


def rt_allowed(priority: int) -> bool:
    """True when this host lets us use SCHED_RR at ``priority``."""
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError, AttributeError):
        return False
    return True


def run_once(rate: int, transport: str, layout: str, priority: int, pin: dict[str, str] | None,
             duration: float) -> dict[str, Any]:
    """One real-time session; returns the rig's report (plus ``igmp`` for udp)."""
    system, law, _ = RATES[rate]
    common = ["--rt-priority", str(priority)] + (["--fd"] if layout == "fd" else [])
    server = None
    if transport == "remote":  # the server's threads inherit its policy; pinned like the controller
        server = RemoteBusServer(rt_priority=priority)
        if pin and pin.get("server"):
            set_cpu_affinity(pin["server"], server.process.pid)
        bus = server.cli_args()
        group = None
    else:
        group = DEFAULT_MULTICAST_GROUP
        bus = ["--interface", "udp_multicast", "--channel", group, "--bus-option",
               f"port={free_port(socket.SOCK_DGRAM)}"]
    ctrl_pin = ["--cpu", pin["ctrl"]] if pin and pin.get("ctrl") else []
    rig_pin = ["--cpu", pin["rig"]] if pin and pin.get("rig") else []
    try:
        with tempfile.TemporaryDirectory(prefix="flxrt") as d:
            ctrl = subprocess.Popen([*FLEXLINK, "controller", "--link", "can", "--controller", law,
                                     "--sensor-timeout", "1", *common, *ctrl_pin, *bus],
                                    env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            rig = subprocess.Popen([*FLEXLINK, "rig", "--system", system, "--mode", "realtime", "--duration",
                                    str(duration), "--command-timeout", "1", "--out", d, *common, *rig_pin, *bus],
                                   env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            joined: set[str] = set()
            if group is not None:  # while the session runs: where is the group joined?
                t_end = time.monotonic() + duration + 60
                while rig.poll() is None and time.monotonic() < t_end:
                    joined.update(igmp_devices(group))
                    time.sleep(0.5)
            out, err = rig.communicate(timeout=duration + 120)
            ctrl.communicate(timeout=30)
    finally:
        if server is not None:
            server.stop()
    if rig.returncode != 0:
        raise RuntimeError(f"rig failed ({rate} Hz {transport} {layout}): {err[-2000:]}")
    report = json.loads(out)
    if group is not None:
        report["igmp"] = sorted(joined)
    return report


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    misses = [100 * r["deadline_miss_rate"] for r in runs]
    p99 = [r["command_latency"]["p99_ms"] for r in runs]
    best = min(range(len(runs)), key=lambda i: (misses[i], p99[i]))
    lat = runs[best]["command_latency"]
    return {"runs": len(runs), "misses_pct": misses, "p99_ms": p99, "best": best,
            "best_misses_pct": misses[best], "best_p50_ms": lat["p50_ms"], "best_p99_ms": lat["p99_ms"],
            "best_max_ms": lat["max_ms"], "steps": runs[best]["steps"],
            "overruns": [r["loop_overruns"] for r in runs]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="run length [s]")
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration")
    ap.add_argument("--rates", default="500,1000", help="500 (2-DOF, foc) and/or 1000 (1-DOF, dalpha)")
    ap.add_argument("--transports", default="remote,udp", help="remote (python-can-remote) and/or udp")
    ap.add_argument("--layouts", default="classic", help="classic and/or fd")
    ap.add_argument("--sched", default="normal,rt", help="normal and/or rt (SCHED_RR --rt-priority)")
    ap.add_argument("--pin", default="no,yes", help="no and/or yes (--cpu per process, see --pin-plan)")
    ap.add_argument("--rt-priority", type=int, default=5)
    ap.add_argument("--pin-plan", default="rig=0/ctrl=1/server=1",
                    help="CPUs of the rig, the controller and the python-can-remote server when pinned")
    ap.add_argument("--json", type=Path, help="also write every run's figures here")
    args = ap.parse_args()

    rates = [int(r) for r in args.rates.split(",")]
    transports = args.transports.split(",")
    layouts = args.layouts.split(",")
    scheds = args.sched.split(",")
    pins = args.pin.split(",")
    plan = _plan(args.pin_plan)
    if "rt" in scheds and not rt_allowed(args.rt_priority):
        print(f"SCHED_RR {args.rt_priority} refused on this host: the rt series is skipped")
        scheds = [s for s in scheds if s != "rt"]
    print(f"real-time CAN link, {args.duration:g} s per run, {args.repeat} runs per configuration, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    if "udp" in transports:
        port = free_port(socket.SOCK_DGRAM)
        with open_bus("udp_multicast", DEFAULT_MULTICAST_GROUP, port=port) as probe:
            c = loopback_check(probe)
        print(f"  udp_multicast confinement: group {c['group']} port {port}, IP_MULTICAST_IF {c['multicast_if']}, "
              f"TTL {c['ttl']}, bound to {c['bound_to'][0]}, joined on {c['joined_on']}")
        if c["multicast_if"] != "127.0.0.1" or c["ttl"] != 0 or c["joined_on"] != ["lo"]:
            raise SystemExit("udp_multicast is not confined to the loopback interface: not running it")
    every: list[dict[str, Any]] = []
    for rate, transport, layout, sched, pin in itertools.product(rates, transports, layouts, scheds, pins):
        prio = args.rt_priority if sched == "rt" else 0
        pin_plan = plan if pin == "yes" else None
        runs = []
        for _ in range(args.repeat):
            try:
                runs.append(run_once(rate, transport, layout, prio, pin_plan, args.duration))
            except (RuntimeError, subprocess.TimeoutExpired, json.JSONDecodeError) as exc:
                print(f"    run failed: {exc}", flush=True)
        system, law, robot = RATES[rate]
        shown = {k: v for k, v in (pin_plan or {}).items() if transport == "remote" or k != "server"}
        label = (f"{rate:4d} Hz {robot} {law:6s} {transport:6s} {layout:7s} "
                 f"{('SCHED_RR ' + str(prio)) if prio else 'normal':10s} "
                 f"{('cpu ' + '/'.join(f'{k}={v}' for k, v in shown.items())) if shown else 'unpinned':28s}")
        if not runs:
            print(f"  {label} no run completed", flush=True)
            continue
        s = summarize(runs)
        lo_m, hi_m = min(s["misses_pct"]), max(s["misses_pct"])
        lo_p, hi_p = min(s["p99_ms"]), max(s["p99_ms"])
        miss_target, p99_target = TARGETS[rate]
        target = f"[targets: misses <= {miss_target:g} %" + (f", p99 <= {p99_target:g} ms]" if p99_target else "]")
        igmp = ""
        if transport == "udp":
            devices = sorted({d for r in runs for d in r.get("igmp", [])})
            igmp = f"  group on {','.join(devices) or '-'}"
        print(f"  {label} misses best {s['best_misses_pct']:.2f} % ({lo_m:.2f}-{hi_m:.2f})  "
              f"p50 {s['best_p50_ms']:.3f}  p99 {s['best_p99_ms']:.3f} ({lo_p:.3f}-{hi_p:.3f})  "
              f"max {s['best_max_ms']:.2f} ms  runs {s['runs']}{igmp}  {target}", flush=True)
        every.append({"rate_hz": rate, "system": system, "law": law, "transport": transport, "layout": layout,
                      "rt_priority": prio, "pin": pin_plan, **s,
                      "runs_detail": [{"deadline_miss_rate": r["deadline_miss_rate"],
                                       "command_latency": r["command_latency"], "loop_overruns": r["loop_overruns"],
                                       "steps": r["steps"]} for r in runs]})
    if args.json is not None:
        args.json.write_text(json.dumps(every, indent=2))


if __name__ == "__main__":
    main()
