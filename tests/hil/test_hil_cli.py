"""The hil sub-commands: registered, and user errors reported as one clean line."""

from __future__ import annotations

import logging

import pytest

from flexlink.cli import build_parser, main


def test_subcommands_registered() -> None:
    parser = build_parser()
    args = parser.parse_args(["controller", "--link", "can", "--controller", "foc", "--interface", "virtual",
                              "--channel", "x", "--param", "phi_m_deg=60"])
    assert callable(args.handler)
    assert parser.parse_args(["rig", "--system", "flexlink1dof", "--mode", "lockstep"]).mode == "lockstep"
    assert parser.parse_args(["replay", "log.blf", "--torques-csv", "t.csv"]).channel_index == 1


@pytest.mark.parametrize("argv,message", [
    (["controller", "--link", "lockstep", "--controller", "foc"], "needs --socket"),
    (["controller", "--link", "lockstep", "--controller", "nope", "--socket", "unused.sock"], "unknown control law"),
    (["controller", "--link", "lockstep", "--controller", "foc", "--param", "phi_m_deg", "--socket", "unused.sock"],
     "NAME=VALUE"),
    (["rig", "--system", "no-such-system", "--interface", "virtual", "--channel", "x"], "neither a TOML file"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "no-such-interface"],
     "cannot open CAN bus"),
    (["replay", "does-not-exist.blf", "--controller", "foc"], "does not exist"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "virtual", "--channel", "x",
      "--sensor-timeout", "3x"], "--sensor-timeout '3x': give e.g. 3p (periods), 40ms or 0.04 (seconds)"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "virtual", "--channel", "x",
      "--heartbeat-timeout", "0ms"], "--heartbeat-timeout '0ms': it must be a positive"),
    (["rig", "--system", "flexlink1dof", "--interface", "virtual", "--channel", "x", "--command-timeout", "2.5p"],
     "--command-timeout '2.5p': a whole number of periods"),
    (["controller", "--link", "can", "--controller", "foc", "--param", "phi_m_dge=60", "--interface", "virtual",
      "--channel", "x"], "did you mean"),
])
def test_user_errors_are_one_line(argv, message, caplog) -> None:
    with caplog.at_level(logging.ERROR):
        status = main(argv)
    assert status == 1
    assert any(message in r.getMessage() for r in caplog.records), caplog.text


def test_controller_on_virtual_bus_times_out_cleanly(capsys) -> None:
    """No rig on the bus: the controller says so and exits non-zero (python-can's own virtual bus)."""
    status = main(["controller", "--link", "can", "--controller", "pd65", "--interface", "virtual",
                   "--channel", "flexlink-test-empty", "--start-timeout", "0.3"])
    assert status == 1
    assert "no SYNC from the rig within 0.3 s" in capsys.readouterr().out


def test_open_bus_honours_python_can_environment(monkeypatch) -> None:
    """No --interface/--channel: python-can's own configuration (here the environment) decides."""
    from hil.bus import open_bus

    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "flexlink-env-test")
    with open_bus() as a, open_bus() as b:
        import can

        a.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
        msg = b.recv(1.0)
    assert msg is not None and msg.arbitration_id == 0x100
    assert "flexlink-env-test" in a.description


@pytest.mark.parametrize("argv,message", [
    (["controller", "--link", "can", "--controller", "foc", "--interface", "virtual", "--channel", "x",
      "--cpu", "7"], "CPU 7 not available to this process"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "virtual", "--channel", "x",
      "--cpu", "zero"], "give a CPU list"),
    (["rig", "--system", "flexlink1dof", "--interface", "virtual", "--channel", "x", "--cpu", "1-0"],
     "give a CPU list"),
    (["rig", "--system", "flexlink1dof", "--interface", "virtual", "--channel", "x", "--cpu", "0,64"],
     "CPU 64 not available"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "virtual", "--channel", "x",
      "--rt-priority", "100"], "priorities are 1..99"),
    (["rig", "--system", "flexlink1dof", "--interface", "virtual", "--channel", "x", "--bus-option", "port"],
     "--bus-option 'port'"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "udp_multicast", "--channel",
      "192.0.2.7"], "IPv4 multicast group"),
    (["controller", "--link", "can", "--controller", "foc", "--interface", "udp_multicast", "--bus-option",
      "hop_limit=1"], "TTL 0"),
])
def test_scheduling_and_bus_errors_are_one_line(argv, message, caplog) -> None:
    with caplog.at_level(logging.ERROR):
        status = main(argv)
    assert status == 1
    assert any(message in r.getMessage() for r in caplog.records), caplog.text


def test_cpu_pinning_applies(capsys) -> None:
    """``--cpu`` pins the process (here the test process itself, through the controller command)."""
    import os

    before = os.sched_getaffinity(0)
    cpu = min(before)
    try:
        status = main(["controller", "--link", "can", "--controller", "pd65", "--interface", "virtual",
                       "--channel", "flexlink-test-cpu", "--start-timeout", "0.2", "--cpu", str(cpu)])
        assert os.sched_getaffinity(0) == {cpu}
    finally:
        os.sched_setaffinity(0, before)
    assert status == 1  # no rig: the start timeout, after pinning
    assert "no SYNC from the rig" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["controller", "rig"])
def test_refused_rt_priority_is_one_clear_line(command) -> None:
    """The kernel refuses SCHED_RR (no CAP_SYS_NICE, RLIMIT_RTPRIO 0): one line, exit 1, no traceback.
    As root the capability is dropped with setpriv for the child."""
    import os
    import shutil
    import subprocess
    import sys

    from hil.lockstep import child_env

    args = {"controller": ["controller", "--link", "can", "--controller", "foc"],
            "rig": ["rig", "--system", "flexlink1dof"]}[command]
    cmd = [sys.executable, "-m", "flexlink.cli", *args, "--interface", "virtual", "--channel", "x",
           "--rt-priority", "5"]
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root without setpriv: cannot make the kernel refuse SCHED_RR")
        cmd = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", *cmd]
    env = child_env()
    p = subprocess.run(["prlimit", "--rtprio=0", *cmd] if shutil.which("prlimit") else cmd, env=env,
                       capture_output=True, text=True, timeout=60)
    if p.stderr.startswith(("setpriv:", "prlimit:")):
        pytest.skip(f"cannot drop the capability here: {p.stderr.strip()}")
    assert p.returncode == 1, (p.stdout, p.stderr)
    assert "cannot set SCHED_RR priority 5" in p.stderr and "Operation not permitted" in p.stderr
    assert "Traceback" not in p.stderr
    assert len([line for line in p.stderr.splitlines() if line.strip()]) == 1, p.stderr
