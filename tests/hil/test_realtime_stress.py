"""Real time at 500 Hz for 10 s over python-can-remote with two CPU-bound processes beside it, the
documented defaults only (no --rt-priority, no timeout option): the session completes without a
safe stop, the positioning task succeeds, and every late frame is counted and reported.

Before the timeouts were chosen from measured jitter (3 periods = 6 ms), 5 of 5 such sessions
safe-stopped on their own within 0.1-3.1 s (issue 14). The late frames of the run are recorded as
JUnit properties (``record_property``) and in the rig's link.json.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from hil_session import finish
from cosim.recording import load_run

HOG = "while True: pass"


def test_realtime_500hz_10s_defaults_survive_two_cpu_hogs(session, record_property) -> None:
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(2)]
    try:
        ctrl = session.start("controller", "--link", "can", "--controller", "foc")
        rig = session.start("rig", "--system", "flexlink2dof", "--mode", "realtime", "--duration", "10",
                            "--out", str(session.tmp / "rig"))
        rig_status, rig_report, rig_err = finish(rig, timeout=120)
        ctrl_status, ctrl_report, ctrl_err = finish(ctrl, timeout=30)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert rig_report is not None, rig_err
    figures = {
        "deadline_misses": rig_report["deadline_misses"],
        "deadline_miss_rate": rig_report["deadline_miss_rate"],
        "longest_miss_run_ms": rig_report["longest_miss_run_ms"],
        "late_commands": rig_report["late_commands"],
        "loop_overruns": rig_report["loop_overruns"],
        "time_slip_s": rig_report["time_slip_s"],
        "command_latency": rig_report["command_latency"],
        "controller_late_syncs": (ctrl_report or {}).get("late_syncs"),
        "controller_max_sync_gap_ms": (ctrl_report or {}).get("max_sync_gap_ms"),
    }
    for k, v in figures.items():
        record_property(k, json.dumps(v))
    print("stress figures:", json.dumps(figures))
    assert rig_status == 0 and rig_report["ok"], (rig_report["reason"], figures, rig_err[-2000:])
    assert ctrl_status == 0 and ctrl_report["ok"], (ctrl_report["reason"], figures)
    assert rig_report["safe_stop_step"] is None and rig_report["code"] == "NONE"
    # the documented defaults were used
    assert rig_report["command_timeout_s"] == 0.2 and rig_report["command_timeout_periods"] == 100
    assert ctrl_report["sensor_timeout_s"] == 0.2 and ctrl_report["heartbeat_timeout_s"] == 0.5
    assert rig_report["steps"] == 5001
    # every step either got its command in time (a latency sample) or is a counted miss
    assert rig_report["command_latency"]["n"] + rig_report["deadline_misses"] == 5001, rig_report
    assert rig_report["longest_miss_run"] < rig_report["command_timeout_periods"]
    run = load_run(session.tmp / "rig")
    last = run.time >= 9.0
    # paper 1's rest-to-rest move of the default trajectory: tip to (0.3, pi/8) rad by t = 2 s
    assert np.max(np.abs(run["plant.phi1"][last] - 0.3)) < 0.01
    assert np.max(np.abs(run["plant.phi2"][last] - math.pi / 8)) < 0.01
    wall = run.metadata["wall_time_s"]
    # paced by the wall clock (as fast as possible it takes ~1 s); host stalls let the rig slip
    assert 9.9 < wall < 10.0 + 5.0 + rig_report["time_slip_s"], wall
