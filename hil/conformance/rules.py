"""The rules the conformance kit checks, as numbered in docs/can_protocol.md, and their verdicts.

Each `Rule` has the id of the contract (``E2E-2``, ``SAFE-1`` ...), a title, the roles it applies to
(``rig``: the kit plays the controller against a rig; ``controller``: the kit plays the rig against
a controller) and the scenarios whose traces it is judged on. A `Verdict` is PASS, FAIL or SKIP
(a rule that does not apply to what the DUT does, e.g. one about a mode it does not run, says why)
with the reason and the frames that broke it.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Rule:
    """One checked rule of the contract."""

    id: str
    title: str
    roles: tuple[str, ...]


RULES: tuple[Rule, ...] = (
    Rule("E2E-1", "every frame has its DBC length", ("rig", "controller")),
    Rule("E2E-2", "CRC-8/AUTOSAR over bytes 1..n-1 and data_id = (id + 0x11 * counter) mod 256", ("rig", "controller")),
    Rule("E2E-3", "alive counter: 0 on the first frame of each id, +1 per frame, 15 wraps to 0", ("rig", "controller")),
    Rule("E2E-4", "every signal inside its DBC range, bits outside the signals 0", ("rig", "controller")),
    Rule("E2E-5", "receiver: bad CRC, wrong length, out-of-range, repeated and replayed frames are dropped, "
                  "counted in Rejected and never acted on; the next genuine frame is accepted", ("rig", "controller")),
    Rule("HB-1", "heartbeat every 100 ms (median 80-120 ms, every gap below the 500 ms heartbeat timeout) from the first frame to the last",
         ("rig", "controller")),
    Rule("HB-2", "heartbeat content: Version 2, the node's Layout, states in contract order, Rejected "
                 "never decreasing", ("rig", "controller")),
    Rule("HB-3", "no peer heartbeat for the heartbeat timeout during a session: safe stop, fault HEARTBEAT_TIMEOUT",
         ("rig", "controller")),
    Rule("START-1", "rig: READY heartbeats and no step before the controller's READY heartbeat; a READY "
                    "heartbeat, then (classic) FLX_Sync(Step 0), then step 0", ("rig",)),
    Rule("START-2", "controller: a session starts at step 0; a rig first seen at another step is refused "
                    "(FLX_CtrlFault PROTOCOL_MISMATCH, heartbeat FAULT, no command)", ("controller",)),
    Rule("START-3", "controller: a Period other than the law's Ts is refused (SAMPLE_TIME_MISMATCH, "
                    "heartbeat FAULT, no command)", ("controller",)),
    Rule("STEP-1", "rig: steps 0, 1, 2 ... in order, the layout's frames of a step in order with its step "
                   "number, FLX_Sync announcing the next step, Mode and Period fixed", ("rig",)),
    Rule("STEP-2", "controller: exactly one command per accepted SYNC, after it, StepEcho = its step, none "
                   "for a step it did not receive", ("controller",)),
    Rule("TIME-1", "rig pacing: lock-step: step k+1 only after the command of step k; real time: median SYNC "
                   "interval = Period within 5 %", ("rig",)),
    Rule("TIME-2", "rig, real time: no SYNC gap longer than the default sensor timeout (200 ms)", ("rig",)),
    Rule("TIME-3", "controller: every command within its window (lock-step 2 s; real time before the next "
                   "SYNC for at least 99 % of the steps)", ("controller",)),
    Rule("SAFE-1", "data timeout: rig without commands / controller without SYNCs for the timeout: safe stop "
                   "(0 V), fault frame COMMAND_TIMEOUT / SENSOR_TIMEOUT, heartbeat SAFE_STOP, no step or "
                   "command after it", ("rig", "controller")),
    Rule("SAFE-2", "peer fault: a fault frame of the peer: safe stop within 300 ms, fault frame PEER_FAULT, "
                   "heartbeat SAFE_STOP", ("rig", "controller")),
    Rule("RESTART-1", "a peer that restarted during the session (heartbeat READY, counters from 0): safe "
                      "stop within 1 s, fault PEER_FAULT or E2E_ERROR", ("rig", "controller")),
    Rule("FIN-1", "FINISHED handshake: the rig sends FINISHED after its last step and only FINISHED "
                  "heartbeats after it; the controller answers FINISHED within 300 ms and sends nothing else "
                  "after it; no fault frame in a session that finished", ("rig", "controller")),
)
RULES_BY_ID: dict[str, Rule] = {r.id: r for r in RULES}


def rules_for(role: str) -> list[Rule]:
    """The rules checked against a DUT of ``role`` (``"rig"`` or ``"controller"``)."""
    return [r for r in RULES if role in r.roles]


@dataclass
class Verdict:
    """The result of one rule.

    Attributes
    ----------
    rule : Rule
    status : str
        ``"PASS"``, ``"FAIL"`` or ``"SKIP"``.
    reason : str
        One line: what was checked, or what broke it.
    frames : list of str
        The frames that broke it (printed, with their neighbours where that helps).
    scenario : str
        The scenario whose trace shows it.
    """

    rule: Rule
    status: str = "PASS"
    reason: str = ""
    frames: list[str] = field(default_factory=list)
    scenario: str = ""

    def fail(self, reason: str, frames: list[str] | None = None, scenario: str = "") -> "Verdict":
        """Record a failure (the first one found keeps the reason; frames accumulate)."""
        if self.status != "FAIL":
            self.status, self.reason, self.scenario = "FAIL", reason, scenario
        else:
            self.reason += f"; {reason}" if len(self.reason) < 600 else ""
        self.frames.extend(frames or [])
        return self

    def skip(self, reason: str) -> "Verdict":
        """Not applicable to this DUT (says why)."""
        if self.status == "PASS":
            self.status, self.reason = "SKIP", reason
        return self
