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
