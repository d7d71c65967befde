"""Real-time mode at 500 Hz for 10 s over python-can-remote: the positioning task succeeds.

The command and sensor timeouts are widened to 25 periods here: the safety reactions have their own
tests (test_can_link.py), and on a shared 2-core host a single stall of the bus server longer than
3 periods must not end a 10 s positioning run. Deadline misses are counted by the rig and reported
(``record_property`` -> junit XML, and the rig's link.json).
"""

from __future__ import annotations

import json
import math

import numpy as np

from hil_session import finish
from cosim.recording import load_run


def test_realtime_500hz_10s_positioning(session, record_property) -> None:
    ctrl = session.controller("foc", "--sensor-timeout", "0.05")
    rig = session.rig("realtime", 10.0, "rig", "flexlink2dof", "--command-timeout", "0.05")
    rig_status, rig_report, rig_err = finish(rig, timeout=90)
    ctrl_status, ctrl_report, ctrl_err = finish(ctrl, timeout=30)
    assert rig_status == 0, rig_err
    assert ctrl_status == 0, ctrl_err
    misses = rig_report["deadline_misses"]
    record_property("deadline_misses", misses)
    record_property("deadline_miss_rate", rig_report["deadline_miss_rate"])
    record_property("command_latency", json.dumps(rig_report["command_latency"]))
    assert rig_report["steps"] == 5001
    # every step either got its command in time (a latency sample) or is a counted miss
    assert rig_report["command_latency"]["n"] + misses == 5001, rig_report
    assert rig_report["deadline_miss_rate"] == misses / 5001
    run = load_run(session.tmp / "rig")
    last = run.time >= 9.0
    # paper 1's rest-to-rest move of the default trajectory: tip to (0.3, pi/8) rad by t = 2 s
    assert np.max(np.abs(run["plant.phi1"][last] - 0.3)) < 0.01
    assert np.max(np.abs(run["plant.phi2"][last] - math.pi / 8)) < 0.01
    wall = run.metadata["wall_time_s"]
    # paced by the wall clock (as fast as possible it takes ~1 s); host stalls let the rig slip a little
    assert 9.9 < wall < 10.0 + 5.0 + rig_report["time_slip_s"], wall
