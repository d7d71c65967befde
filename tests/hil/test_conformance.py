"""The conformance kit (``flexlink conformance``, issue 16) against real processes on real
inter-process buses (one python-can-remote server on 127.0.0.1 per scenario): our own rig and our
own controller pass every rule, and a deliberately broken rig (``tests/hil/broken_rig.py``) fails
exactly the rules it breaks, with the frames that broke them.
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hil.conformance.rules import rules_for
from hil.conformance.runner import run_conformance, scenarios_of
from hil.lockstep import child_env

FLEXLINK = [sys.executable, "-m", "flexlink.cli"]
BROKEN_RIG = Path(__file__).with_name("broken_rig.py")


def _junit(path: Path) -> dict[str, str]:
    """Rule id -> PASS / FAIL / SKIP from a JUnit XML report of the kit."""
    suite = ET.parse(path).getroot()
    assert suite.tag == "testsuite"
    out = {}
    for case in suite.iter("testcase"):
        rule = case.get("name").split()[0]
        out[rule] = "FAIL" if case.find("failure") is not None else "SKIP" if case.find("skipped") is not None \
            else "PASS"
    assert int(suite.get("tests")) == len(out)
    assert int(suite.get("failures")) == sum(v == "FAIL" for v in out.values())
    return out


def _kit(role: str, tmp_path: Path, *extra: str, timeout: float = 150.0) -> tuple[int, str, dict[str, str]]:
    junit = tmp_path / f"conformance-{role}.xml"
    p = subprocess.run([*FLEXLINK, "conformance", "--role", role, "--virtual", "--junit", str(junit), *extra],
                       env=child_env(), capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout + p.stderr, _junit(junit) if junit.exists() else {}


def test_our_rig_passes_every_rule(tmp_path: Path) -> None:
    """The documented one-command run against the virtual rig: every rule of --role rig PASS."""
    status, out, verdicts = _kit("rig", tmp_path, "--jobs", str(len(scenarios_of("rig"))),
                                 "--trace-dir", str(tmp_path / "traces"))
    assert status == 0, out
    assert verdicts == {r.id: "PASS" for r in rules_for("rig")}, out
    assert f"{len(verdicts)} rules: {len(verdicts)} PASS, 0 FAIL, 0 SKIP" in out
    # every scenario's frames are kept for the firmware writer
    traces = [p for p in (tmp_path / "traces").glob("*.txt") if not p.name.endswith(".dut-stderr.txt")]
    assert sorted(p.stem for p in traces) == sorted(scenarios_of("rig"))
    assert all(" DUT FLX_RigHeartbeat " in p.read_text() for p in traces)


def test_our_controller_passes_every_rule(tmp_path: Path) -> None:
    """Every rule of --role controller PASS for ``flexlink controller`` (the kit plays a lock-step
    rig; the controller's sensor timeout shortened to 300 ms to keep the run short, told to the kit)."""
    dut = " ".join([*FLEXLINK, "controller", "--link", "can", "--controller", "foc", "--sensor-timeout", "300ms",
                    "{bus}"])
    status, out, verdicts = _kit("controller", tmp_path, "--jobs", str(len(scenarios_of("controller"))),
                                 "--dut-command", dut, "--dut-timeout", "300ms")
    assert status == 0, out
    assert verdicts == {r.id: "PASS" for r in rules_for("controller")}, out


ALL_RIG = scenarios_of("rig")


@pytest.mark.parametrize(("defects", "scenarios", "broken"), [
    # the frame defects, judged on the nominal session: the CRC's data id without the + 0x11 *
    # counter term (E2E-2), an alive counter that sticks at 15 (E2E-3), SYNCs every 1.3 Ts while
    # Period says Ts (TIME-1); each alone, then together
    ("crc", ("nominal",), {"E2E-2"}),
    ("counter,late", ("nominal",), {"E2E-3", "TIME-1"}),
    # no safe state at all, every scenario
    ("nosafe", ALL_RIG, {"SAFE-1", "SAFE-2", "HB-3", "RESTART-1"}),
])
def test_broken_rig_fails_exactly_the_rules_it_breaks(defects: str, scenarios: tuple[str, ...],
                                                      broken: set[str]) -> None:
    dut = [sys.executable, str(BROKEN_RIG), "--defects", defects, "{bus}"]
    report = run_conformance("rig", dut_command=dut, scenarios=scenarios, virtual=True, jobs=len(scenarios))
    failed = {v.rule.id for v in report.failed}
    assert failed == broken, report.text()
    for v in report.verdicts:
        if v.rule.id in broken:
            assert v.reason, v
            if v.rule.id in ("E2E-2", "E2E-3"):  # the frames that broke it are shown
                assert v.frames and all(f.startswith("#") and " DUT " in f for f in v.frames[:8]), v.frames
        elif set(scenarios) == set(ALL_RIG):
            assert v.status == "PASS", report.text()
        else:  # rules judged on scenarios that did not run say so
            assert v.status in ("PASS", "SKIP"), report.text()
    assert not report.ok
    if "E2E-2" in broken:
        assert "expected 0x" in " ".join(report.failed[0].frames)


def test_kit_refuses_bad_invocations() -> None:
    from hil.errors import ProtocolError

    with pytest.raises(ProtocolError, match="--scenario nope"):
        run_conformance("rig", virtual=True, scenarios=["nope"])
    with pytest.raises(ProtocolError, match="give the bus"):
        run_conformance("rig")
    with pytest.raises(ProtocolError, match="--role 'robot'"):
        scenarios_of("robot")
