"""Verdicts of the rules that apply to every node: the frames themselves (E2E-1 to E2E-4) and the
heartbeats (HB-1, HB-2), judged on the DUT's frames of every scenario."""

from __future__ import annotations

import statistics
from collections.abc import Callable, Iterable

from hil.conformance.rules import RULES_BY_ID, Verdict
from hil.conformance.trace import Seen, Trace
from hil.protocol import COMMAND_FD, LAYOUTS, PROTOCOL_VERSION, STATE_NAMES, STEP_FD

#: Order of the heartbeat states in a session (a state never goes back; the last group is final).
STATE_RANK = {"INIT": 0, "READY": 1, "RUNNING": 2, "SAFE_STOP": 3, "FAULT": 3, "FINISHED": 3}
HB_MEDIAN = (0.080, 0.120)
HB_MAX_GAP = 0.500
"""A longer gap trips the peer's heartbeat timeout (500 ms)."""
SHOWN = 8


def verdict(rule_id: str) -> Verdict:
    """A fresh PASS verdict of ``rule_id``."""
    return Verdict(RULES_BY_ID[rule_id])


def first(trace: Trace, pred: Callable[[Seen], bool], after: float | None = None,
          dut: bool = True) -> Seen | None:
    """The first frame (of the DUT, or the kit with ``dut=False``) satisfying ``pred`` after ``after``."""
    for f in trace.frames:
        if f.sent == dut:
            continue
        if after is not None and f.t < after:
            continue
        if pred(f):
            return f
    return None


def frame_rules(traces: Iterable[Trace]) -> list[Verdict]:
    """E2E-1 (length), E2E-2 (CRC), E2E-3 (alive counter), E2E-4 (ranges, stray bits) over every
    frame the DUT sent in every scenario."""
    e1, e2, e3, e4 = (verdict(r) for r in ("E2E-1", "E2E-2", "E2E-3", "E2E-4"))
    n = 0
    for trace in traces:
        bad1: list[Seen] = []
        bad2: list[Seen] = []
        bad4: list[Seen] = []
        last: dict[str, Seen] = {}
        bad3: list[tuple[Seen, str]] = []
        for f in trace.dut():
            if f.name.startswith("0x"):
                continue
            n += 1
            if not f.length_ok:
                bad1.append(f)
            elif not f.crc_ok:
                bad2.append(f)
            if f.out_of_range or f.stray_bits:
                bad4.append(f)
            prev = last.get(f.name)
            if prev is None:
                if trace.dut_started_by_kit and f.counter != 0:
                    bad3.append((f, f"the first {f.name} of the session has counter {f.counter}, not 0"))
            elif f.counter != (prev.counter + 1) % 16:
                bad3.append((f, f"{f.name} counter {f.counter} after {prev.counter} (expected "
                                f"{(prev.counter + 1) % 16})"))
            last[f.name] = f
        if bad1:
            e1.fail(f"{len(bad1)} frame(s) of the wrong length in scenario {trace.scenario}",
                    trace.lines(bad1, SHOWN), trace.scenario)
        if bad2:
            e2.fail(f"{len(bad2)} frame(s) with a wrong CRC in scenario {trace.scenario} (first: {bad2[0].name} "
                    f"counter {bad2[0].counter}: CRC 0x{bad2[0].data[0]:02x}, expected "
                    f"0x{bad2[0].crc_expected:02x} with data_id 0x{(bad2[0].frame_id + 0x11 * bad2[0].counter) & 0xFF:02x})",
                    trace.lines(bad2, SHOWN), trace.scenario)
        if bad3:
            e3.fail(f"{len(bad3)} alive-counter error(s) in scenario {trace.scenario}: {bad3[0][1]}",
                    trace.lines([f for f, _ in bad3], SHOWN), trace.scenario)
        if bad4:
            e4.fail(f"{len(bad4)} frame(s) with a value out of range or stray bits in scenario {trace.scenario}",
                    trace.lines(bad4, SHOWN), trace.scenario)
    for v in (e1, e2, e3, e4):
        if v.status == "PASS":
            v.reason = f"{n} frames of the DUT checked"
    return [e1, e2, e3, e4]


def heartbeat_rules(traces: Iterable[Trace], heartbeat: str) -> list[Verdict]:
    """HB-1 (period) and HB-2 (content) of the DUT's heartbeat ``heartbeat`` in every scenario."""
    h1, h2 = verdict("HB-1"), verdict("HB-2")
    total = 0
    medians = []
    for trace in traces:
        hbs = trace.dut(heartbeat)
        total += len(hbs)
        if not hbs:
            if trace.dut():
                h1.fail(f"scenario {trace.scenario}: no {heartbeat} from the DUT", [], trace.scenario)
            continue
        gaps = [(b.stamp - a.stamp, a, b) for a, b in zip(hbs, hbs[1:])]
        if len(gaps) >= 4:
            med = statistics.median(g for g, _, _ in gaps)
            medians.append(med)
            if not HB_MEDIAN[0] <= med <= HB_MEDIAN[1]:
                h1.fail(f"scenario {trace.scenario}: median heartbeat interval {med * 1e3:.1f} ms (80-120 ms)",
                        trace.lines(hbs, SHOWN), trace.scenario)
        long = [(g, a, b) for g, a, b in gaps if g > HB_MAX_GAP]
        if long:
            g, a, b = max(long, key=lambda x: x[0])
            h1.fail(f"scenario {trace.scenario}: {len(long)} heartbeat gap(s) above {HB_MAX_GAP * 1e3:.0f} ms, "
                    f"longest {g * 1e3:.0f} ms", trace.lines([a, b]), trace.scenario)
        # HB-2: content
        layout = LAYOUTS["fd"] if any(f.name in (STEP_FD, COMMAND_FD) for f in trace.dut()) else None
        rank, final, rejected = -1, None, 0
        for f in hbs:
            state = STATE_NAMES.get(int(f.get("State")), "?")
            if int(f.get("Version")) != PROTOCOL_VERSION:
                h2.fail(f"heartbeat Version {int(f.get('Version'))}, expected {PROTOCOL_VERSION}", trace.lines([f]),
                        trace.scenario)
            if layout is not None and int(f.get("Layout")) != layout:
                h2.fail(f"heartbeat Layout {int(f.get('Layout'))} but the DUT sends FD frames", trace.lines([f]),
                        trace.scenario)
            if state not in STATE_RANK:
                h2.fail(f"heartbeat State {int(f.get('State'))} is not a state of the contract", trace.lines([f]),
                        trace.scenario)
                continue
            r = STATE_RANK[state]
            if r < rank or (final is not None and state != final):
                h2.fail(f"scenario {trace.scenario}: heartbeat State {state} after "
                        f"{final or 'a later state'} (states go INIT, READY, RUNNING, then one final state)",
                        trace.lines(trace.around(f)), trace.scenario)
            rank = max(rank, r)
            if r == 3:
                final = final or state
            if int(f.get("Rejected")) < rejected:
                h2.fail(f"heartbeat Rejected went down from {rejected} to {int(f.get('Rejected'))}",
                        trace.lines([f]), trace.scenario)
            rejected = max(rejected, int(f.get("Rejected")))
    if h1.status == "PASS":
        h1.reason = (f"{total} heartbeats; median interval {statistics.median(medians) * 1e3:.1f} ms"
                     if medians else f"{total} heartbeats")
    if h2.status == "PASS":
        h2.reason = f"{total} heartbeats checked"
    return [h1, h2]


def reaction(trace: Trace, v: Verdict, fault: str, codes: tuple[str, ...], hb: str, mark: str, low: float,
             high: float, what: str) -> Seen | None:
    """Common check of a safety reaction: after the kit's action (``trace.marks[mark]``) the DUT
    sends ``fault`` with one of ``codes`` between ``low`` and ``high`` seconds later, and a
    SAFE_STOP heartbeat after it. Returns the fault frame (None after a failure)."""
    from hil.protocol import FAULT_NAMES

    t0 = trace.marks.get(mark)
    if t0 is None:
        v.skip(f"scenario {trace.scenario} did not get to its fault ({'; '.join(trace.notes) or 'see its trace'})")
        return None
    got = first(trace, lambda f: f.name == fault, after=t0 - 1.0)
    if got is None:
        frames = [f for f in trace.frames if f.t >= t0][-SHOWN:]
        v.fail(f"{what}: no {fault} from the DUT within {high:.3g} s", trace.lines(frames), trace.scenario)
        return None
    code = FAULT_NAMES.get(int(got.get("Code")), str(got.get("Code")))
    delay = got.t - t0
    if code not in codes:
        v.fail(f"{what}: {fault} with Code {code}, expected {' or '.join(codes)}", trace.lines(trace.around(got)),
               trace.scenario)
    if not low <= delay <= high:
        v.fail(f"{what}: {fault} {delay * 1e3:.0f} ms after the kit's action (expected {low * 1e3:.0f}-"
               f"{high * 1e3:.0f} ms)", trace.lines(trace.around(got)), trace.scenario)
    stop_hb = first(trace, lambda f: f.name == hb and STATE_NAMES.get(int(f.get("State"))) == "SAFE_STOP",
                    after=got.t - 0.5)
    if stop_hb is None:
        v.fail(f"{what}: no SAFE_STOP heartbeat after the fault frame", trace.lines(trace.around(got)), trace.scenario)
    return got
