"""JUnit XML of a kit run, for the firmware team's CI: one test case per rule."""

from __future__ import annotations

import datetime
import xml.etree.ElementTree as ET
from pathlib import Path

from hil.conformance.runner import Report
from hil.node import write_text_atomic


def junit_xml(report: Report) -> str:
    """The report as JUnit XML (a ``testsuite`` of one ``testcase`` per rule; FAIL -> ``failure``
    with the frames that broke the rule, SKIP -> ``skipped``)."""
    n = {s: sum(v.status == s for v in report.verdicts) for s in ("PASS", "FAIL", "SKIP")}
    suite = ET.Element("testsuite", {
        "name": f"flexlink-conformance-{report.role}", "tests": str(len(report.verdicts)),
        "failures": str(n["FAIL"]), "errors": "0", "skipped": str(n["SKIP"]), "time": f"{report.duration:.3f}",
        "timestamp": datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat(),
    })
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", {"name": "role", "value": report.role})
    ET.SubElement(props, "property", {"name": "scenarios", "value": ",".join(report.scenarios)})
    ET.SubElement(props, "property", {"name": "dut", "value": report.dut})
    for v in report.verdicts:
        case = ET.SubElement(suite, "testcase", {"classname": f"flexlink.conformance.{report.role}",
                                                 "name": f"{v.rule.id} {v.rule.title}", "time": "0"})
        if v.status == "FAIL":
            failure = ET.SubElement(case, "failure", {"message": v.reason, "type": v.rule.id})
            failure.text = "\n".join([f"scenario: {v.scenario}", *v.frames])
        elif v.status == "SKIP":
            ET.SubElement(case, "skipped", {"message": v.reason})
        elif v.reason:
            ET.SubElement(case, "system-out").text = v.reason
    notes = [f"{name}: {note}" for name, t in report.traces.items() for note in t.notes]
    if notes:
        ET.SubElement(suite, "system-out").text = "\n".join(notes)
    ET.indent(suite)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(suite, encoding="unicode") + "\n"


def write_junit(report: Report, path: str | Path) -> Path:
    """Write `junit_xml` to ``path`` (atomically)."""
    return write_text_atomic(path, junit_xml(report))
