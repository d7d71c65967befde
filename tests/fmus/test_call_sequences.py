"""Randomised FMI call sequences (hypothesis): no sequence may crash or hang an FMU, and no
successful get may return a non-finite Float64.

Two modes: the suite runs a fixed set of sequences (``derandomize=True``: the same every run) and
a fresh-seed pass with model-based properties (a seed drawn for each run, printed on failure and
reusable with ``FLEXLINK_FUZZ_SEED=<seed>``): a successful get of an input or parameter right after
a successful set of it returns the value set, bit for bit; a call the FMU rejects leaves every
readable value unchanged.

Each FMU runs in a worker subprocess (this file run as a script), so a segfault is a test failure,
not a dead pytest. Hypothesis generates >= 1,000 sequences per FMU (every built model, FMI 2 and
3; 100 per runtime test model of tests/fmu_models, co-simulation): random set/get of random value references (valid, wrong-type and unknown) with random values
(NaN, +-Inf, huge, out of range, valid), doStep with random step sizes (0, negative, huge, NaN)
and communication points, reset, get/set/free FMU state, (de)serialisation including corrupted
bytes, terminate, mode changes in any order. A crash or a hang restarts the worker and fails the
example (hypothesis then shrinks it to a minimal sequence).
"""

from __future__ import annotations

import json
import math
import os
import select
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

N_SEQUENCES = int(os.environ.get("FLEXLINK_CALL_SEQUENCES", "1000"))
SEQUENCE_TIMEOUT = 20.0  # seconds for one sequence before it counts as a hang

HERE = Path(__file__).resolve().parent
for _path in (str(HERE), str(HERE.parents[1])):  # also when run as the worker script
    if _path not in sys.path:
        sys.path.insert(0, _path)


# ---- worker (runs in the subprocess) -------------------------------------------------------------


def _worker_main(fmu: str) -> None:
    from fmu_harness import FMICallException, Slave

    template = Slave(Path(fmu))
    unzip = template.unzip_dir
    out = sys.stdout
    out.write(json.dumps({"ready": True}) + "\n")
    out.flush()
    settable = {(v.type, v.vr): v for v in template.variables if v.causality in ("input", "parameter")
                and not getattr(v, "shape", None)}
    for line in sys.stdin:
        request = json.loads(line)
        properties = isinstance(request, dict) and request.get("properties", False)
        ops = request["ops"] if isinstance(request, dict) else request
        expected: dict[tuple[str, int], Any] = {}   # (type, vr) -> value set and not changed since
        mode = "instantiated"  # our runtime allows gets in every mode but Instantiated
        checked = {"gets": 0, "rejections": 0}
        saved_modes: list[str] = []
        slave = Slave(Path(fmu), unzip_dir=unzip)
        violations: list[str] = []
        statuses: list[str] = []
        states: list[Any] = []
        serialized: list[bytes] = []
        t = 0.0
        saved_t: list[float] = []
        try:
            slave.instantiate()
        except Exception as exc:  # noqa: BLE001
            out.write(json.dumps({"violations": [f"instantiate failed: {exc}"], "statuses": []}) + "\n")
            out.flush()
            continue
        for op in ops:
            kind = op[0]
            readable = mode != "instantiated"
            before = _snapshot(slave) if properties and readable and kind not in ("get", "get_all") else None
            try:
                if kind in ("set", "setget"):
                    _, type_, vr, value = op
                    slave.set_vr(type_, [vr], [value])
                    if (type_, vr) in settable:
                        expected[(type_, vr)] = _as_stored(type_, value)
                    if kind == "setget" and properties and readable and (type_, vr) in settable:
                        got = slave.get_vr(type_, [vr])[0]
                        checked["gets"] += 1
                        if not _same(got, expected[(type_, vr)]):
                            violations.append(f"get {type_} vr {vr} right after set returned {got!r}, "
                                              f"expected {expected[(type_, vr)]!r}")
                elif kind == "get":
                    _, type_, vr = op
                    values = slave.get_vr(type_, [vr])
                    if type_ == "Float64" and not all(math.isfinite(x) for x in values):
                        violations.append(f"get Float64 vr {vr} returned {values}")
                    if properties and (type_, vr) in expected:
                        checked["gets"] += 1
                    if properties and (type_, vr) in expected and not _same(values[0], expected[(type_, vr)]):
                        violations.append(f"get {type_} vr {vr} after set returned {values[0]!r}, "
                                          f"expected {expected[(type_, vr)]!r}")
                elif kind == "get_all":
                    values = slave.read_all()
                    bad = {k: v for k, v in values.items() if isinstance(v, float) and not math.isfinite(v)}
                    if bad:
                        violations.append(f"non-finite outputs {bad}")
                elif kind == "enter_init":
                    slave.enter_initialization(op[1], op[2])
                    t = op[1]
                elif kind == "exit_init":
                    slave.exit_initialization()
                elif kind == "step":
                    _, h, offset = op
                    slave.step(t + offset, h)
                    t = t + offset + h
                elif kind == "reset":
                    slave.reset()
                    t = 0.0
                elif kind == "terminate":
                    slave.terminate()
                elif kind == "get_state":
                    states.append(slave.get_state())
                    saved_t.append(t)
                elif kind == "set_state" and states:
                    i = op[1] % len(states)
                    slave.set_state(states[i])
                    t = saved_t[i]
                elif kind == "free_state" and states:
                    i = op[1] % len(states)
                    slave.free_state(states.pop(i))
                    saved_t.pop(i)
                elif kind == "serialize" and states:
                    serialized.append(slave.serialize(states[op[1] % len(states)]))
                elif kind == "deserialize" and serialized:
                    data = bytearray(serialized[op[1] % len(serialized)])
                    if op[2] is not None and data:  # corrupt one byte
                        data[op[2] % len(data)] ^= 0x5A
                    states.append(slave.deserialize(bytes(data)))
                    saved_t.append(t)
                elif kind == "logging":
                    f = slave.raw.fmi3SetDebugLogging if slave.fmi == 3 else slave.raw.fmi2SetDebugLogging
                    f(slave.raw.component, op[1], 0, None)
                statuses.append("ok")
                if kind not in ("set", "setget", "get", "get_all", "get_state", "serialize", "free_state", "logging"):
                    expected.clear()  # the call may change inputs and parameters (reset, state, init ...)
                if kind == "get_state":
                    saved_modes.append(mode)
                elif kind == "free_state" and saved_modes:
                    saved_modes.pop(op[1] % len(saved_modes))
                elif kind == "set_state" and saved_modes:
                    mode = saved_modes[op[1] % len(saved_modes)]
                elif kind == "deserialize":
                    saved_modes.append("unknown")
                mode = {"enter_init": "init", "exit_init": "step", "reset": "instantiated",
                        "terminate": "terminated"}.get(kind, mode)
                if mode == "unknown":
                    mode = "instantiated"  # treat as not readable
            except FMICallException:
                statuses.append("error")
                if mode != "instantiated":
                    mode = "error"
                if before is not None:
                    after = _snapshot(slave)
                    checked["rejections"] += after is not None
                    if after is not None and not _same_snapshot(before, after):
                        changed = sorted(k for k in before if not _same(before[k], after.get(k)))
                        violations.append(f"rejected {kind} changed {changed}")
            except Exception as exc:  # noqa: BLE001 - harness errors are reported, not fatal
                statuses.append(f"exception {type(exc).__name__}: {exc}")
        for state in states:
            try:
                slave.free_state(state)
            except FMICallException:
                pass
        slave.free()
        out.write(json.dumps({"violations": violations, "statuses": statuses, "checked": checked}) + "\n")
        out.flush()


def _snapshot(slave: Any) -> dict[str, Any] | None:
    """Every readable output and local, or None when the mode allows no get."""
    try:
        return slave.read_all()
    except Exception:  # noqa: BLE001 (gets are not allowed in every mode)
        return None


def _as_stored(type_: str, value: Any) -> Any:
    """What a get returns after a set of ``value`` (Float32 is rounded once)."""
    import struct

    if type_ == "Float32":
        return struct.unpack("<f", struct.pack("<f", value))[0]
    return value


def _same(a: Any, b: Any) -> bool:
    """Bit-for-bit equality (NaN equals NaN, -0.0 differs from 0.0)."""
    import struct

    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, bytes) and isinstance(b, str):
        a = a.decode()
    if isinstance(b, bytes) and isinstance(a, str):
        b = b.decode()
    return a == b


def _same_snapshot(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)


# ---- the test (runs in pytest) --------------------------------------------------------------------


class Worker:
    """A subprocess running one FMU; restarted after a crash or a hang."""

    def __init__(self, fmu: Path, script: str = __file__) -> None:
        self.fmu = fmu
        self.script = script  # the worker script (this file, or another with its own _worker_main)
        self.proc: subprocess.Popen[str] | None = None
        self.crashes = 0

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, self.script, str(self.fmu)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        ready = self._read(60.0)
        if ready != {"ready": True}:
            raise RuntimeError(f"worker for {self.fmu} did not start: {ready}")

    def _read(self, timeout: float) -> Any:
        assert self.proc and self.proc.stdout
        readable, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not readable:
            return "hang"
        line = self.proc.stdout.readline()
        return json.loads(line) if line else "crash"

    def run(self, ops: list[list[Any]], properties: bool = False) -> Any:
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        assert self.proc and self.proc.stdin
        request: Any = {"ops": ops, "properties": True} if properties else ops
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            result: Any = "crash"
        else:
            result = self._read(SEQUENCE_TIMEOUT)
        if result in ("crash", "hang"):
            self.crashes += 1
            self.stop()
        return result

    def stop(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            self.proc = None


def _strategies(variables: list[Any], fmi: int):
    from hypothesis import strategies as st

    floats = st.one_of(
        st.sampled_from([0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, 1e6, -1e6]),
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(min_value=-10.0, max_value=10.0),
    )
    ints = st.one_of(st.sampled_from([0, 1, -1, 2, 3, 2**31 - 1, -(2**31)]), st.integers(-(2**31), 2**31 - 1))
    strings = st.one_of(st.sampled_from(["", "x", "nonexistent.csv", "%s%n%d", "#r1#"]),
                        st.text(max_size=30), st.just("y" * 1500))
    values = {"Float64": floats, "Int32": ints, "Boolean": st.booleans(), "String": strings, "Float32": floats}
    for name, bits, signed in (("Int8", 8, True), ("UInt8", 8, False), ("Int16", 16, True), ("UInt16", 16, False),
                               ("UInt32", 32, False), ("Int64", 64, True), ("UInt64", 64, False)):
        low, high = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
        values[name] = st.one_of(st.sampled_from([low, high, 0, 1]), st.integers(low, high))
    variables = [v for v in variables if v.type in values]  # (no Binary sets)
    vrs = [v.vr for v in variables] or [1]
    some_vr = st.one_of(st.sampled_from(vrs), st.sampled_from([0, 9999, 2**32 - 1]))

    def set_op(type_):
        return st.tuples(st.just("set"), st.just(type_), some_vr, values[type_]).map(list)

    # Sets usually target a variable of the matching type (so they get past the type check);
    # "setget" sets a value inside the declared range (so that it is accepted) and reads it back.
    matching = [st.tuples(st.just("set"), st.just(v.type), st.just(v.vr), values[v.type]).map(list)
                for v in variables]
    matching += [st.tuples(st.just("setget"), st.just(v.type), st.just(v.vr), _valid(v, values)).map(list)
                 for v in variables if v.causality in ("input", "parameter")]
    steps = st.tuples(st.just("step"),
                      st.one_of(st.sampled_from([1e-3, 2e-3, 0.0, -1e-3, 0.05, 1.0, 1e3, 1e300, math.nan, math.inf]),
                                st.floats(min_value=-1.0, max_value=2.0, allow_nan=False)),
                      st.one_of(st.just(0.0), st.just(0.0), st.sampled_from([1e-3, -0.5, math.nan]))).map(list)
    op = st.one_of(
        st.one_of(*matching) if matching else set_op("Float64"),
        st.sampled_from(["Float64", "Int32", "Boolean", "String"]).flatmap(set_op),
        st.tuples(st.just("get"), st.sampled_from(["Float64", "Int32", "Boolean", "String"]), some_vr).map(list),
        st.just(["get_all"]),
        st.tuples(st.just("enter_init"), st.sampled_from([0.0, 1.0, -2.0]),
                  st.sampled_from([None, 0.5, 10.0])).map(list),
        st.just(["exit_init"]),
        steps, steps, steps,
        st.just(["reset"]),
        st.just(["terminate"]),
        st.just(["get_state"]),
        st.tuples(st.just("set_state"), st.integers(0, 3)).map(list),
        st.tuples(st.just("free_state"), st.integers(0, 3)).map(list),
        st.tuples(st.just("serialize"), st.integers(0, 3)).map(list),
        st.tuples(st.just("deserialize"), st.integers(0, 3), st.one_of(st.none(), st.integers(0, 10**6))).map(list),
        st.tuples(st.just("logging"), st.booleans()).map(list),
    )
    # Most sequences start the usual way so that deep states (step mode) are reached often.
    prologue = st.sampled_from([[], [["enter_init", 0.0, None], ["exit_init"]],
                                [["enter_init", 0.0, None], ["exit_init"], ["step", 1e-3, 0.0]]])
    return st.tuples(prologue, st.lists(op, min_size=1, max_size=25)).map(lambda p: p[0] + p[1])


def _property_strategies(variables: list[Any], fmi: int):
    """Sequences for the property pass: mostly accepted calls (so that set-then-get is reached in
    every mode), then some abusive ones (so that rejections are reached)."""
    from hypothesis import strategies as st

    abusive = _strategies(variables, fmi)
    plain = [v for v in variables if v.causality in ("input", "parameter") and v.type in
             ("Float64", "Float32", "Int32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "Boolean")]
    if not plain:
        return abusive
    base = {"Boolean": st.booleans()}
    params = [v for v in plain if v.causality == "parameter"]
    inputs = [v for v in plain if v.causality == "input"] or plain

    def setget(vs):
        return st.one_of(*[st.tuples(st.just("setget"), st.just(v.type), st.just(v.vr), _valid(v, base)).map(list)
                           for v in vs])

    prologue = st.tuples(st.just([["enter_init", 0.0, None]]), st.lists(setget(params or plain), max_size=4),
                         st.just([["exit_init"]])).map(lambda p: p[0] + p[1] + p[2])
    good = st.one_of(setget(inputs), setget(inputs), st.just(["step", 1e-3, 0.0]), st.just(["get_state"]),
                     st.tuples(st.just("set_state"), st.integers(0, 3)).map(list))
    tail = abusive.map(lambda ops: ops[-3:])
    return st.tuples(prologue, st.lists(good, min_size=1, max_size=15), tail).map(lambda p: p[0] + p[1] + p[2])


def _valid(v: Any, values: dict[str, Any]) -> Any:
    """Values a variable accepts: inside its declared [min, max] (the start value always)."""
    from hypothesis import strategies as st

    if v.type in ("Float64", "Float32"):
        low = -1e6 if v.min is None else v.min
        high = 1e6 if v.max is None else v.max
        inside = st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False,
                           width=32 if v.type == "Float32" else 64)
        return st.one_of(inside, st.just(v.start)) if isinstance(v.start, float) else inside
    if v.type in ("Int32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64"):
        if v.min is not None and v.max is not None:
            return st.integers(int(v.min), int(v.max))
        return st.just(v.start) if isinstance(v.start, int) else values[v.type]
    return values.get(v.type, st.nothing())


def _fmu_cases() -> list[Any]:
    from fmu_harness import MODEL_FMI

    return MODEL_FMI


#: The runtime test models (tests/fmu_models) in co-simulation: fewer sequences each.
TEST_MODEL_CASES = [pytest.param(m, v, id=f"{m}-fmi{v}") for m, v in
                    (("BouncingBall", 2), ("Stair", 3), ("StateSpace", 3), ("AllTypes", 3))]


@pytest.mark.slow
@pytest.mark.parametrize("model, fmi", _fmu_cases())
def test_random_call_sequences_never_crash(model: str, fmi: int, built_fmu) -> None:
    _check_random_sequences(built_fmu(model, fmi), model, fmi, N_SEQUENCES)


@pytest.mark.slow
@pytest.mark.parametrize("model, fmi", TEST_MODEL_CASES)
def test_random_call_sequences_of_the_test_models_never_crash(model: str, fmi: int, test_fmu) -> None:
    _check_random_sequences(test_fmu(model, fmi), model, fmi, max(N_SEQUENCES // 10, 1))


#: Models of the fresh-seed property pass (one per runtime feature: plain CS, every FMI 3 type).
PROPERTY_CASES = [pytest.param("Passthrough", 2, id="Passthrough-fmi2"),
                  pytest.param("MotorAmplifier", 3, id="MotorAmplifier-fmi3"),
                  pytest.param("FlexLink1DOF", 2, id="FlexLink1DOF-fmi2")]
N_PROPERTY_SEQUENCES = int(os.environ.get("FLEXLINK_PROPERTY_SEQUENCES", "150"))


@pytest.mark.parametrize("model, fmi", PROPERTY_CASES)
def test_fresh_seed_model_properties(model: str, fmi: int, built_fmu) -> None:
    """New sequences every run (seed printed on failure): set-then-get returns the value set, a
    rejected call changes nothing readable."""
    import random

    seed = int(os.environ.get("FLEXLINK_FUZZ_SEED", random.randrange(2**32)))
    try:
        _check_random_sequences(built_fmu(model, fmi), model, fmi, N_PROPERTY_SEQUENCES, seed=seed, properties=True)
    except BaseException as exc:
        raise AssertionError(f"{exc}\n-- reproduce with FLEXLINK_FUZZ_SEED={seed}") from exc


def test_the_property_checks_can_fail() -> None:
    """The comparison the properties use is strict (or the property test could never fail)."""
    assert not _same(0.0, -0.0) and _same(math.nan, math.nan) and not _same(1.0, 1.0 + 2**-52)
    assert _same_snapshot({"a": 1.0}, {"a": 1.0}) and not _same_snapshot({"a": 1.0}, {"a": 2.0})
    assert _as_stored("Float32", 0.1) != 0.1 and _as_stored("Float64", 0.1) == 0.1


def _check_random_sequences(path: Path, model: str, fmi: int, n_sequences: int, seed: int | None = None,
                            properties: bool = False) -> None:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as with_seed

    from fmu_harness import Slave

    probe = Slave(path)
    variables = probe.variables
    probe.close()
    worker = Worker(path)
    reached = {"sequences": 0, "steps_ok": 0, "errors": 0, "gets": 0, "rejections": 0}

    @settings(max_examples=n_sequences, deadline=None, database=None, derandomize=seed is None,
              suppress_health_check=list(HealthCheck))
    @given(_property_strategies(variables, fmi) if properties else _strategies(variables, fmi))
    def check(ops: list[list[Any]]) -> None:
        result = worker.run(ops, properties)
        assert result not in ("crash", "hang"), f"{model} FMI {fmi}: worker {result} on {ops}"
        assert not result["violations"], f"{model} FMI {fmi}: {result['violations']} on {ops}"
        harness = [s for s in result["statuses"] if s.startswith("exception")]
        assert not harness, f"{model} FMI {fmi}: {harness} on {ops}"
        reached["sequences"] += 1
        reached["steps_ok"] += sum(1 for op, s in zip(ops, result["statuses"]) if op[0] == "step" and s == "ok")
        reached["errors"] += result["statuses"].count("error")
        for key in ("gets", "rejections"):
            reached[key] += result.get("checked", {}).get(key, 0)

    if seed is not None:
        check = with_seed(seed)(check)
    try:
        check()
    finally:
        worker.stop()
    # the generator must actually reach step mode and provoke errors, or the test proves little
    assert reached["sequences"] >= n_sequences
    assert reached["steps_ok"] >= n_sequences // 5, reached
    assert reached["errors"] >= n_sequences // 5, reached
    if properties:  # the properties were actually exercised
        assert reached["gets"] >= n_sequences // 10 and reached["rejections"] >= n_sequences // 5, reached


if __name__ == "__main__":
    _worker_main(sys.argv[1])
