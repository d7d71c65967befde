"""Randomised model-exchange call sequences (hypothesis): no sequence may crash or hang an FMU,
and no successful call may return a non-finite state, derivative or event indicator.

Like test_call_sequences.py (whose Worker runs this file as the worker script): each FMU runs in a
subprocess; sequences mix mode changes in any order, SetTime (backwards, NaN), state vectors of the
wrong size or with NaN, event updates, completed integrator steps, gets of every kind, FMU state and
reset, for the model-exchange test models (BouncingBall, Stair FMI 2 and 3, StateSpace FMI 3).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
for _path in (str(HERE), str(HERE.parents[1])):  # also when run as the worker script
    if _path not in sys.path:
        sys.path.insert(0, _path)

N_SEQUENCES = max(int(os.environ.get("FLEXLINK_CALL_SEQUENCES", "1000")) // 10, 1)
CASES = [pytest.param(m, v, id=f"{m}-fmi{v}") for m, v in
         (("BouncingBall", 2), ("BouncingBall", 3), ("Stair", 2), ("StateSpace", 3))]


def _finite(values: list[float]) -> bool:
    return all(math.isfinite(x) for x in values)


def _apply(me: Any, op: list[Any], violations: list[str]) -> None:
    kind = op[0]
    raw = me.raw
    if kind == "init":
        me.enter_initialization(op[1])
    elif kind == "exit_init":
        raw.exitInitializationMode()
    elif kind == "event":
        raw.enterEventMode()
    elif kind == "ct":
        raw.enterContinuousTimeMode()
    elif kind == "update":
        info = me.update_discrete_states()
        if not math.isfinite(info[5]):
            violations.append(f"next event time {info[5]}")
    elif kind == "time":
        raw.setTime(op[1])
    elif kind == "cis":
        raw.completedIntegratorStep()
    elif kind == "set_x":
        me.set_states(op[1], op[2])
    elif kind in ("x", "dx", "z"):
        n = op[1]
        method = {"x": "getContinuousStates", "z": "getEventIndicators",
                  "dx": "getContinuousStateDerivatives" if me.fmi == 3 else "getDerivatives"}[kind]
        values = me._vector(method, n)
        if not _finite(values):
            violations.append(f"{method} returned {values}")
    elif kind == "get":
        values = me.raw.getFloat64([op[1]]) if me.fmi == 3 else me.raw.getReal([op[1]])
        if not _finite(values):
            violations.append(f"get vr {op[1]} returned {values}")
    elif kind == "set":
        if me.fmi == 3:
            me.raw.setFloat64([op[1]], [op[2]])
        else:
            me.raw.setReal([op[1]], [op[2]])
    elif kind == "state":
        me.saved.append(me.get_state())
    elif kind == "restore" and me.saved:
        me.set_state(me.saved[op[1] % len(me.saved)])
    elif kind == "reset":
        raw.reset()
    elif kind == "terminate":
        raw.terminate()


def _worker_main(fmu: str) -> None:
    from fmu_harness import FMICallException
    from me_harness import MEInstance

    out = sys.stdout
    out.write(json.dumps({"ready": True}) + "\n")
    out.flush()
    for line in sys.stdin:
        ops = json.loads(line)
        violations: list[str] = []
        statuses: list[str] = []
        me = MEInstance(Path(fmu), logging_on=False)
        me.saved = []  # type: ignore[attr-defined]
        for op in ops:
            try:
                _apply(me, op, violations)
                statuses.append("ok")
            except FMICallException:
                statuses.append("error")
            except Exception as exc:  # noqa: BLE001 - harness errors are reported, not fatal
                statuses.append(f"exception {type(exc).__name__}: {exc}")
        for state in me.saved:  # type: ignore[attr-defined]
            try:
                me.free_state(state)
            except FMICallException:
                pass
        me.close()
        out.write(json.dumps({"violations": violations, "statuses": statuses}) + "\n")
        out.flush()


def _strategies(nx: int, nz: int, vrs: list[int]):
    from hypothesis import strategies as st

    floats = st.one_of(st.sampled_from([0.0, 1.0, -1.0, 0.5, math.nan, math.inf, -1e308]),
                       st.floats(min_value=-5.0, max_value=5.0))
    times = st.one_of(st.sampled_from([0.0, 0.1, 0.5, 1.0, -1.0, math.nan, math.inf]),
                      st.floats(min_value=0.0, max_value=10.0))
    sizes = st.one_of(st.just(-1), st.integers(0, nx + 2))
    vector = st.lists(floats, min_size=0, max_size=nx + 2)
    op = st.one_of(
        st.tuples(st.just("init"), st.sampled_from([0.0, 1.0])).map(list),
        st.just(["exit_init"]), st.just(["event"]), st.just(["ct"]), st.just(["update"]), st.just(["cis"]),
        st.tuples(st.just("time"), times).map(list), st.tuples(st.just("time"), times).map(list),
        st.tuples(st.just("set_x"), vector, sizes).map(lambda t: [t[0], t[1], len(t[1]) if t[2] < 0 else t[2]]),
        st.tuples(st.sampled_from(["x", "dx"]), st.one_of(st.just(nx), st.integers(0, nx + 1))).map(list),
        st.tuples(st.just("z"), st.one_of(st.just(nz), st.integers(0, nz + 1))).map(list),
        st.tuples(st.just("get"), st.sampled_from(vrs + [0, 9999])).map(list),
        st.tuples(st.just("set"), st.sampled_from(vrs + [0]), floats).map(list),
        st.just(["state"]), st.tuples(st.just("restore"), st.integers(0, 3)).map(list),
        st.just(["reset"]), st.just(["terminate"]),
    )
    prologue = st.sampled_from([[], [["init", 0.0], ["exit_init"]],
                                [["init", 0.0], ["exit_init"], ["update"], ["ct"], ["time", 0.1]]])
    return st.tuples(prologue, st.lists(op, min_size=1, max_size=25)).map(lambda p: p[0] + p[1])


@pytest.mark.slow
@pytest.mark.parametrize("model, fmi", CASES)
def test_random_model_exchange_sequences_never_crash(model: str, fmi: int, test_fmu) -> None:
    from hypothesis import HealthCheck, given, settings

    from me_harness import MEInstance
    from test_call_sequences import Worker

    path = test_fmu(model, fmi)
    probe = MEInstance(path, logging_on=False)
    nx, nz = probe.nx, probe.nz
    vrs = [v.valueReference for v in probe.description.modelVariables
           if v.type in ("Real", "Float64") and v.valueReference != 0]
    probe.close()
    worker = Worker(path, script=__file__)
    reached = {"ok": 0, "errors": 0}

    @settings(max_examples=N_SEQUENCES, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(_strategies(nx, nz, vrs))
    def check(ops: list[list[Any]]) -> None:
        result = worker.run(ops)
        assert result not in ("crash", "hang"), f"{model} FMI {fmi}: worker {result} on {ops}"
        assert not result["violations"], f"{model} FMI {fmi}: {result['violations']} on {ops}"
        harness = [s for s in result["statuses"] if s.startswith("exception")]
        assert not harness, f"{model} FMI {fmi}: {harness} on {ops}"
        reached["ok"] += result["statuses"].count("ok")
        reached["errors"] += result["statuses"].count("error")

    try:
        check()
    finally:
        worker.stop()
    assert reached["ok"] >= N_SEQUENCES and reached["errors"] >= N_SEQUENCES // 5, reached


if __name__ == "__main__":
    _worker_main(sys.argv[1])
