"""The conformance kit: the rules of docs/can_protocol.md checked against a rig or a controller
under test on any python-can bus (``flexlink conformance``).

`run_conformance` plays scenarios against the device under test -- the kit is a correct peer that
misbehaves on purpose (`hil.conformance.play_controller` against a rig, `hil.conformance.play_rig`
against a controller) --, records every frame (`hil.conformance.trace`) and judges each rule
(`hil.conformance.rules`, `hil.conformance.judge`): PASS, FAIL with the frames that broke it, or
SKIP with the reason; `hil.conformance.junit` writes the JUnit XML report.
"""
