"""Verdicts of the role rules: a rig under test (`judge_rig`) and a controller under test
(`judge_controller`), from the traces of their scenarios (see `hil.conformance.rules`)."""

from __future__ import annotations

import bisect
import statistics
from typing import Any

from hil.conformance.judge_common import SHOWN, first, frame_rules, heartbeat_rules, reaction, verdict
from hil.conformance.player import KitOptions
from hil.conformance.rules import Verdict, rules_for
from hil.conformance.trace import Seen, Trace
from hil.protocol import (ANGLES, COMMAND, COMMAND_FD, CTRL_FAULT, CTRL_HEARTBEAT, FAULT_NAMES, RIG_FAULT,
                          RIG_HEARTBEAT, SENSORS1, STATE_NAMES, STEP_FD, SYNC, TORQUES, extend_step)
from hil.timeouts import LOCKSTEP_TIMEOUT_S, default_data_timeout

RIG_STEP = {TORQUES, SENSORS1, STEP_FD}
TOLERANCE = 0.3
"""Allowance on every reaction time the kit measures [s] (scheduling of the kit, the bus)."""
SLIP_ALLOWANCE = 2.0
"""Real time: wall-clock allowance on a timeout counted in the rig's periods [s] (host stalls)."""


def _ordered(role: str, verdicts: list[Verdict]) -> list[Verdict]:
    by_id = {v.rule.id: v for v in verdicts}
    return [by_id[r.id] for r in rules_for(role) if r.id in by_id]


def _state(f: Seen) -> str:
    return STATE_NAMES.get(int(f.get("State")), "?")


def _rejected_increase(trace: Trace, heartbeat: str) -> int:
    hbs = trace.dut(heartbeat)
    return (max(int(f.get("Rejected")) for f in hbs) - int(hbs[0].get("Rejected"))) if hbs else 0


def _timing_of_rig(traces: dict[str, Trace]) -> tuple[str, float]:
    """(mode, Ts) of the rig under test, from its timebase or FD step frames."""
    for trace in traces.values():
        for f in trace.dut():
            if f.name in (SYNC, STEP_FD) and f.get("Period") > 0:
                return ("realtime" if int(f.get("Mode")) == 1 else "lockstep"), f.get("Period") * 1e-6
    return "lockstep", 0.002


def _rig_steps(trace: Trace) -> list[tuple[int, Seen]]:
    """(full step, frame) of the rig's step frames (SYNCs) in a trace."""
    out: list[tuple[int, Seen]] = []
    nxt: int | None = None
    for f in trace.dut():
        if f.name == SYNC:
            nxt = int(f.get("Step"))
        elif f.name == STEP_FD:
            out.append((int(f.get("Step")), f))
            nxt = out[-1][0] + 1
        elif f.name in (TORQUES, SENSORS1) and nxt is not None:
            k = extend_step(nxt, int(f.get("Step")))
            if k is not None:
                out.append((k, f))
                nxt = k + 1
    return out


# -- a rig under test ---------------------------------------------------------------------------------
def judge_rig(traces: dict[str, Trace], players: dict[str, Any], options: KitOptions) -> list[Verdict]:
    """Every rule of ``--role rig`` from the scenarios' traces."""
    mode, ts = _timing_of_rig(traces)
    data_t = (options.data_timeout or default_data_timeout(mode, ts))
    t_data = data_t.in_periods(ts) * ts if mode == "realtime" else data_t.in_seconds(ts)
    t_hb = options.heartbeat_timeout.in_seconds(ts) if options.heartbeat_timeout else max(0.5, t_data)
    out = frame_rules(traces.values()) + heartbeat_rules(traces.values(), RIG_HEARTBEAT)
    nominal = traces.get("nominal")

    s1, st1, t1, t2 = verdict("START-1"), verdict("STEP-1"), verdict("TIME-1"), verdict("TIME-2")
    for trace in traces.values():
        steps = _rig_steps(trace)
        ready = trace.marks.get("kit_ready")
        firsts = [f for f in trace.dut() if f.name in RIG_STEP | {ANGLES}]
        if firsts and ready is not None and firsts[0].t < ready:
            s1.fail(f"scenario {trace.scenario}: a step frame before the kit's READY heartbeat",
                    trace.lines(trace.around(firsts[0])), trace.scenario)
        if firsts:
            hb = [f for f in trace.dut(RIG_HEARTBEAT) if f.index < firsts[0].index]
            if not hb or _state(hb[-1]) != "READY":
                s1.fail(f"scenario {trace.scenario}: the rig's last heartbeat before step 0 is "
                        f"{_state(hb[-1]) if hb else 'missing'}, not READY", trace.lines(trace.around(firsts[0])),
                        trace.scenario)
            if firsts[0].name != STEP_FD:
                sync0 = [f for f in trace.dut(SYNC) if f.index < firsts[0].index]
                if not sync0 or int(sync0[-1].get("Step")) != 0:
                    s1.fail(f"scenario {trace.scenario}: no FLX_Sync(Step = 0) before the first step frame",
                            trace.lines(trace.around(firsts[0])), trace.scenario)
        if steps and steps[0][0] != 0:
            s1.fail(f"scenario {trace.scenario}: the first step is {steps[0][0]}, not 0", trace.lines([steps[0][1]]),
                    trace.scenario)
        # STEP-1: consecutive steps, frames of a step in order, timebase announcing the next step, fixed Mode/Period
        for (a, fa), (b, fb) in zip(steps, steps[1:]):
            if b != a + 1:
                st1.fail(f"scenario {trace.scenario}: step {b} after step {a}", trace.lines(trace.around(fb)),
                         trace.scenario)
                break
        dut = trace.dut()
        for i, f in enumerate(dut):
            if f.name == TORQUES and (i == 0 or dut[i - 1].name != ANGLES or
                                      int(dut[i - 1].get("Step")) != int(f.get("Step"))):
                st1.fail(f"scenario {trace.scenario}: FLX_Torques of step {int(f.get('Step'))} not right after "
                         "FLX_Angles of the same step", trace.lines(trace.around(f)), trace.scenario)
                break
        last_step = None
        for f in dut:
            if f.name in RIG_STEP:
                last_step = f
            elif f.name == SYNC and last_step is not None:
                expect = (int(last_step.get("Step")) + 1) % (4096 if last_step.name != STEP_FD else 1 << 32)
                if int(f.get("Step")) % 4096 != expect % 4096:
                    st1.fail(f"scenario {trace.scenario}: FLX_Sync announces step {int(f.get('Step'))} after the "
                             f"frames of step {int(last_step.get('Step'))} (mod 4096)", trace.lines(trace.around(f)),
                             trace.scenario)
                    break
        periods = {(int(f.get("Mode")), int(f.get("Period"))) for f in dut if f.name in (SYNC, STEP_FD)}
        if len(periods) > 1:
            st1.fail(f"scenario {trace.scenario}: Mode/Period changed during the session: {sorted(periods)}", [],
                     trace.scenario)
    if nominal is not None:
        steps = _rig_steps(nominal)
        cmds: dict[int, Seen] = {}
        for f in nominal.frames:  # the first valid command of each echo (not the kit's replayed copies)
            if f.sent and f.name in (COMMAND, COMMAND_FD) and f.crc_ok and f.length_ok and not f.out_of_range:
                cmds.setdefault(int(f.get("StepEcho")), f)
        fd = any(f.name == STEP_FD for _, f in steps)
        if mode == "lockstep":
            firsts: dict[int, Seen] = {}
            pending: list[Seen] = []
            for f in nominal.dut():  # the first frame of each step (FLX_Angles, or the step frame itself)
                if f.name == ANGLES:
                    pending.append(f)
                elif f.name in RIG_STEP:
                    k = next((k for k, g in steps if g is f), None)
                    if k is not None:
                        firsts.setdefault(k, pending[0] if pending else f)
                    pending = []
            for k, f in sorted(firsts.items()):
                prev = cmds.get((k - 1) if fd else (k - 1) % 4096)
                if k > 0 and (prev is None or prev.index > f.index):
                    t1.fail(f"lock-step: step {k} sent before the command of step {k - 1}",
                            nominal.lines(nominal.around(f)), "nominal")
                    break
            t1.reason = t1.reason or f"lock-step: {len(firsts)} steps each after the previous command"
        else:
            gaps = [b.stamp - a.stamp for (_, a), (_, b) in zip(steps, steps[1:])]
            if len(gaps) >= 10:
                med = statistics.median(gaps)
                if abs(med - ts) > 0.05 * ts:
                    t1.fail(f"real time: median SYNC interval {med * 1e3:.3f} ms, Period {ts * 1e6:.0f} us (5 %)",
                            nominal.lines([f for _, f in steps[:SHOWN]]), "nominal")
                else:
                    t1.reason = f"real time: median SYNC interval {med * 1e3:.3f} ms for Period {ts * 1e6:.0f} us"
        limit = default_data_timeout(mode, ts).in_seconds(ts)
        gaps2 = [(b.stamp - a.stamp, a, b) for (_, a), (_, b) in zip(steps, steps[1:])]
        if gaps2:
            g, a, b = max(gaps2, key=lambda x: x[0])
            if g > limit:
                t2.fail(f"{mode}: a SYNC gap of {g * 1e3:.0f} ms (longest allowed {limit * 1e3:.0f} ms)",
                        nominal.lines([a, b]), "nominal")
            else:
                t2.reason = f"{mode}: longest SYNC gap {g * 1e3:.1f} ms (allowed {limit * 1e3:.0f} ms)"
    out += [s1, st1, t1, t2]

    # E2E-5: the injected bad commands
    e5 = verdict("E2E-5")
    if nominal is not None and "nominal" in players:
        injected = players["nominal"].injected
        got = _rejected_increase(nominal, RIG_HEARTBEAT)
        if got < injected:
            e5.fail(f"the kit injected {injected} bad commands, the rig's heartbeat Rejected rose by {got}",
                    nominal.lines(nominal.dut(RIG_HEARTBEAT)[-3:]), "nominal")
        for kind in ("crc", "length", "range", "repeated", "replay"):
            t_in, t_gen = nominal.marks.get(f"inject_{kind}"), nominal.marks.get(f"genuine_{kind}")
            if t_in is None:
                e5.fail(f"the rig ended before the {kind} injection (its session needs 100 steps)", [], "nominal")
                continue
            acted = first(nominal, lambda f: f.name in RIG_STEP | {ANGLES}, after=t_in)
            if mode == "lockstep" and acted is not None and t_gen is not None and acted.t < t_gen:
                e5.fail(f"lock-step: the rig stepped on after the injected {kind} command, before the genuine one",
                        nominal.lines(nominal.around(acted, 6, 1)), "nominal")
            if t_gen is not None and acted is None:
                e5.fail(f"the rig did not step on after the genuine command that followed the {kind} injection",
                        nominal.lines([f for f in nominal.frames if f.t >= t_in][:SHOWN]), "nominal")
        if e5.status == "PASS":
            e5.reason = (f"{injected} bad commands injected, Rejected rose by {got}"
                         + ("" if mode == "lockstep" else "; real time: 'never acted on' is not observable on the bus"))
    else:
        e5.skip("no nominal scenario")
    out.append(e5)

    # the safety reactions
    safe1, safe2, hb3, rs1 = verdict("SAFE-1"), verdict("SAFE-2"), verdict("HB-3"), verdict("RESTART-1")
    tol = max(TOLERANCE, 5 * ts)
    # real time: the command timeout counts the rig's own periods (a host stall lets them slip), so
    # its wall-clock window is wide and the number of unanswered steps is checked instead
    n_data = data_t.in_periods(ts)
    safe1_high = t_data + tol if mode == "lockstep" else t_data + SLIP_ALLOWANCE
    checks = (
        (safe1, "command_timeout", ("COMMAND_TIMEOUT",), "stopped_answering", 0.5 * t_data, safe1_high,
         f"no command for {t_data * 1e3:.0f} ms" + (f" ({n_data} periods)" if mode == "realtime" else "")),
        (safe2, "peer_fault", ("PEER_FAULT",), "fault_sent", 0.0, TOLERANCE, "a controller fault frame"),
        (hb3, "heartbeat_timeout", ("HEARTBEAT_TIMEOUT",), "heartbeats_stopped", 0.5 * t_hb, t_hb + tol,
         f"no controller heartbeat for {t_hb * 1e3:.0f} ms"),
        (rs1, "restart", ("PEER_FAULT", "E2E_ERROR"), "restarted", 0.0, 1.0, "a restarted controller"),
    )
    for v, scenario, codes, mark, low, high, what in checks:
        trace = traces.get(scenario)
        if trace is None:
            v.skip(f"scenario {scenario} not run")
            continue
        got = reaction(trace, v, RIG_FAULT, codes, RIG_HEARTBEAT, mark, low, high, what)
        if got is not None:
            after = [f for f in trace.dut() if f.index > got.index and f.name in RIG_STEP | {ANGLES}]
            if after:
                v.fail(f"{what}: step frames after the rig's fault frame", trace.lines(after[:3]), scenario)
            if v is safe1 and mode == "realtime":
                unanswered = _unanswered_run(trace, got.t)
                if not n_data - 1 <= unanswered <= n_data + 1:
                    v.fail(f"{what}: COMMAND_TIMEOUT after {unanswered} unanswered steps, expected {n_data}",
                           trace.lines(trace.around(got)), scenario)
            if v.status == "PASS":
                v.reason = f"{what}: {FAULT_NAMES.get(int(got.get('Code')))} after {(got.t - trace.marks[mark]) * 1e3:.0f} ms"
    out += [safe1, safe2, hb3, rs1]
    out.append(_finished(nominal, RIG_HEARTBEAT, RIG_FAULT, rig=True))
    return _ordered("rig", out)


def _unanswered_run(trace: Trace, until: float) -> int:
    """Steps of the rig before ``until`` that ended the run of steps without a command in time.

    A step is answered in time when a command of the kit is on the bus between the rig's frames of
    that step and those of its next step (its deadline, within the kit's view of the bus); a
    command that comes late is a missed period for the rig too, so the run that ends in
    COMMAND_TIMEOUT may start before the kit stopped answering (a loaded host delays the kit's last
    commands).
    """
    starts: dict[int, float] = {}
    for f in trace.dut():
        if f.name in RIG_STEP and f.t < until:
            starts.setdefault(int(f.get("Step")), f.t)
    times = sorted(starts.values())
    sent = sorted(f.t for f in trace.frames if f.sent and f.name in (COMMAND, COMMAND_FD))
    run = 0
    for i in range(len(times) - 1, -1, -1):
        deadline = times[i + 1] if i + 1 < len(times) else until
        j = bisect.bisect_left(sent, times[i])
        if j < len(sent) and sent[j] < deadline:
            break
        run += 1
    return run


def _finished(trace: Trace | None, heartbeat: str, fault: str, rig: bool) -> Verdict:
    """FIN-1 on the nominal trace."""
    v = verdict("FIN-1")
    if trace is None:
        return v.skip("no nominal scenario")
    faults = trace.dut(fault)
    if faults:
        v.fail(f"fault frame(s) in the nominal session: {FAULT_NAMES.get(int(faults[0].get('Code')))}",
               trace.lines(trace.around(faults[0])), trace.scenario)
    fin = first(trace, lambda f: f.name == heartbeat and _state(f) == "FINISHED")
    if fin is None:
        return v.fail("no FINISHED heartbeat from the DUT", trace.lines(trace.frames[-SHOWN:]), trace.scenario)
    after = [f for f in trace.dut() if f.index > fin.index and (f.name != heartbeat or _state(f) != "FINISHED")]
    if after:
        v.fail("frames other than FINISHED heartbeats after FINISHED", trace.lines(after[:SHOWN]), trace.scenario)
    if not rig:
        t0 = trace.marks.get("kit_finished")
        if t0 is not None and fin.t - t0 > TOLERANCE:
            v.fail(f"the controller answered FINISHED after {(fin.t - t0) * 1e3:.0f} ms (300 ms)",
                   trace.lines(trace.around(fin)), trace.scenario)
    if v.status == "PASS":
        v.reason = "FINISHED handshake complete, no fault frame"
    return v


# -- a controller under test ----------------------------------------------------------------------------
def judge_controller(traces: dict[str, Trace], players: dict[str, Any], options: KitOptions) -> list[Verdict]:
    """Every rule of ``--role controller`` from the scenarios' traces."""
    ts, mode = options.sample_time, options.mode
    data_t = options.data_timeout or default_data_timeout(mode, ts)
    t_data = data_t.in_seconds(ts)
    t_hb = options.heartbeat_timeout.in_seconds(ts) if options.heartbeat_timeout else max(0.5, t_data)
    out = frame_rules(traces.values()) + heartbeat_rules(traces.values(), CTRL_HEARTBEAT)
    nominal = traces.get("nominal")
    commands = (COMMAND, COMMAND_FD)

    # STEP-2 and TIME-3
    st2, t3 = verdict("STEP-2"), verdict("TIME-3")
    late = total = 0
    for name, trace in traces.items():
        player = players.get(name)
        if player is None:
            continue
        sync_of = {k: frames[-1] for k, frames in player.sent_steps.items()}
        modulo = 1 << 32 if player.steps.name == "fd" else 4096
        by_echo: dict[int, list[int]] = {}
        for k in sorted(sync_of):
            by_echo.setdefault(k % modulo, []).append(k)
        answered: dict[int, Seen] = {}
        dut = trace.dut()
        for i, f in enumerate(dut):
            if f.name not in commands:
                continue
            safe_stop = all(f.get(q) == 0.0 for q in ("Q1", "Q2")) and any(
                g.name == CTRL_FAULT for g in dut[i + 1:i + 3])
            if safe_stop:
                continue
            echo = int(f.get("StepEcho"))
            ks = [k for k in by_echo.get(echo, ()) if sync_of[k].index < f.index]
            if not ks:
                st2.fail(f"scenario {name}: a command answering step {echo}, which the kit has not sent (yet)",
                         trace.lines(trace.around(f)), name)
                continue
            k = max(ks)
            if k in answered:
                st2.fail(f"scenario {name}: two commands answering step {k}", trace.lines([answered[k], f]), name)
            answered[k] = f
            if name == "nominal":
                total += 1
                nxt = sync_of.get(k + 1)
                if mode == "realtime" and nxt is not None and nxt.index < f.index:
                    late += 1
                if f.t - sync_of[k].t > LOCKSTEP_TIMEOUT_S:
                    t3.fail(f"the command of step {k} came {(f.t - sync_of[k].t):.2f} s after its SYNC",
                            trace.lines([sync_of[k], f]), name)
        if name == "nominal" and mode == "lockstep":
            missing = [k for k in sync_of if k not in answered]
            if missing:
                st2.fail(f"lock-step: {len(missing)} step(s) not answered (first: step {missing[0]})",
                         trace.lines(trace.around(sync_of[missing[0]])), name)
    if mode == "realtime" and total and late > 0.01 * total:
        t3.fail(f"real time: {late} of {total} commands came after the next SYNC (at most 1 %)", [], "nominal")
    if t3.status == "PASS":
        t3.reason = f"{total} commands in their window ({mode}; {late} after the next SYNC)"
    if st2.status == "PASS":
        st2.reason = "one command per SYNC, each after it, echoing its step"
    out += [st2, t3]

    # E2E-5
    e5 = verdict("E2E-5")
    if nominal is not None and "nominal" in players:
        player = players["nominal"]
        got = _rejected_increase(nominal, CTRL_HEARTBEAT)
        if got < player.injected:
            e5.fail(f"the kit injected {player.injected} bad SYNCs, the controller's heartbeat Rejected rose by {got}",
                    nominal.lines(nominal.dut(CTRL_HEARTBEAT)[-3:]), "nominal")
        for kind in ("crc", "length", "range", "replay", "repeated"):
            t_in, t_gen = nominal.marks.get(f"inject_{kind}"), nominal.marks.get(f"genuine_{kind}")
            if t_in is None or t_gen is None:
                e5.fail(f"the session ended before the {kind} injection", [], "nominal")
                continue
            early = [f for f in nominal.dut() if f.name in commands and t_in <= f.t < t_gen]
            if early and mode == "lockstep":
                e5.fail(f"a command answered the injected {kind} SYNC", nominal.lines(nominal.around(early[0], 6, 1)),
                        "nominal")
            k = [k for k, fr in player.sent_steps.items() if fr[-1].t >= t_gen]
            if k and min(k) not in {kk for kk in player.commands} and mode == "lockstep":
                e5.fail(f"the genuine SYNC after the {kind} injection (step {min(k)}) was not answered",
                        nominal.lines([f for f in nominal.frames if f.t >= t_gen][:SHOWN]), "nominal")
        if e5.status == "PASS":
            e5.reason = f"{player.injected} bad SYNCs injected, Rejected rose by {got}, none answered"
    else:
        e5.skip("no nominal scenario")
    out.append(e5)

    # refusals at the start
    for rule, scenario, code in (("START-2", "late_join", "PROTOCOL_MISMATCH"),
                                 ("START-3", "period_mismatch", "SAMPLE_TIME_MISMATCH")):
        v = verdict(rule)
        trace = traces.get(scenario)
        if trace is None:
            out.append(v.skip(f"scenario {scenario} not run"))
            continue
        got = first(trace, lambda f: f.name == CTRL_FAULT)
        cmd = [f for f in trace.dut() if f.name in commands]
        if got is None or FAULT_NAMES.get(int(got.get("Code"))) != code:
            v.fail(f"no FLX_CtrlFault({code}) from the controller", trace.lines(trace.frames[-SHOWN:]), scenario)
        elif got.t - trace.marks.get("kit_ready", got.t) > 1.0:
            v.fail(f"FLX_CtrlFault({code}) only after {got.t - trace.marks['kit_ready']:.2f} s (1 s)",
                   trace.lines(trace.around(got)), scenario)
        if cmd:
            v.fail(f"{len(cmd)} command(s) although the controller must refuse the session", trace.lines(cmd[:3]),
                   scenario)
        if not any(f.name == CTRL_HEARTBEAT and _state(f) == "FAULT" for f in trace.dut()):
            v.fail("no FAULT heartbeat", trace.lines(trace.dut(CTRL_HEARTBEAT)[-3:]), scenario)
        if v.status == "PASS":
            v.reason = f"refused with {code}, no command"
        out.append(v)

    # safety reactions
    safe1, safe2, hb3, rs1 = verdict("SAFE-1"), verdict("SAFE-2"), verdict("HB-3"), verdict("RESTART-1")
    checks = (
        (safe1, "sensor_timeout", ("SENSOR_TIMEOUT",), "stopped_stepping", 0.5 * t_data, t_data + TOLERANCE,
         f"no SYNC for {t_data * 1e3:.0f} ms"),
        (safe2, "peer_fault", ("PEER_FAULT",), "fault_sent", 0.0, TOLERANCE, "a rig fault frame"),
        (hb3, "heartbeat_timeout", ("HEARTBEAT_TIMEOUT",), "heartbeats_stopped", 0.5 * t_hb, t_hb + TOLERANCE,
         f"no rig heartbeat for {t_hb * 1e3:.0f} ms"),
        (rs1, "restart", ("PEER_FAULT", "E2E_ERROR"), "restarted", 0.0, 1.0, "a restarted rig"),
    )
    for v, scenario, codes, mark, low, high, what in checks:
        trace = traces.get(scenario)
        if trace is None:
            v.skip(f"scenario {scenario} not run")
            continue
        got = reaction(trace, v, CTRL_FAULT, codes, CTRL_HEARTBEAT, mark, low, high, what)
        if got is not None:
            dut = trace.dut()
            pos = dut.index(got)
            zero = [f for f in dut[max(0, pos - 2):pos + 3] if f.name in commands
                    and f.get("Q1") == 0.0 and f.get("Q2") == 0.0]
            if not zero:
                v.fail(f"{what}: no 0 V command with the fault frame", trace.lines(trace.around(got)), scenario)
            after = [f for f in dut if f.index > got.index and f.name in commands]
            if after:
                v.fail(f"{what}: commands after the controller's fault frame", trace.lines(after[:3]), scenario)
            if v.status == "PASS":
                v.reason = (f"{what}: 0 V, {FAULT_NAMES.get(int(got.get('Code')))} after "
                            f"{(got.t - trace.marks[mark]) * 1e3:.0f} ms")
    out += [safe1, safe2, hb3, rs1]
    out.append(_finished(nominal, CTRL_HEARTBEAT, CTRL_FAULT, rig=False))
    return _ordered("controller", out)
