"""Hot-path closures that move values between the master's signal bus and one FMU instance.

Each closure makes exactly one ``fmiSet<Type>`` or ``fmiGet<Type>`` call through the raw ctypes
function pointer fmpy loaded, with value-reference and value buffers allocated once. The bus is a
float64 array with one slot per scalar value (an FMI 3 array takes consecutive slots, row-major);
64-bit integers (Int64, UInt64, FMI 3 Enumeration) additionally travel exactly through a parallel
64-bit bus (``bus64``, same slot numbers; UInt64 through its unsigned view), because a float64 holds
integers exactly only up to 2^53.

Float64 outputs of one instance occupy consecutive bus slots and are read in place (no copy).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from ctypes import c_double, c_uint
from dataclasses import dataclass, field
from typing import Any

from cosim.fmi_types import TYPES, exact_in_float64

#: One item of a set/get plan: (value reference, number of values, first bus slot).
Item = tuple[int, int, int]


class CallFailed(Exception):
    """Internal: an FMI call returned a status worse than warning (converted to StepError)."""

    def __init__(self, instance: str, function: str, status: int) -> None:
        super().__init__(f"{instance}: {function} returned {status}")
        self.instance = instance
        self.function = function
        self.status = status


@dataclass
class OpSpec:
    """What a hot-path closure does, for the C step kernel (`cosim.kernel`) to do the same.

    Attributes
    ----------
    kind : str
        ``"set"``, ``"get"`` or ``"dostep"``.
    fmi : int
    vtype : str
        Variable type (set/get).
    fn : ctypes function
        The raw FMI function the closure calls.
    comp : object
        The component handle.
    vrs, buf : ctypes arrays
        Value references and the value buffer (a Float64 get: the bus itself).
    n_values : int
    slots : list of int
        Bus slot of every value.
    wide : bool
        The values live exactly in the 64-bit bus.
    in_place : bool
        A Float64 get straight into the bus.
    instance, function : str
        For error messages.
    step, substeps, status_functions
        dostep: the communication step, doSteps per step, (fmi2GetBooleanStatus, fmi2GetRealStatus).
    """

    kind: str
    fmi: int
    instance: str
    function: str
    fn: Any
    comp: Any
    vtype: str = "Float64"
    vrs: Any = None
    buf: Any = None
    n_values: int = 0
    slots: list[int] = field(default_factory=list)
    wide: bool = False
    in_place: bool = False
    step: float = 0.0
    substeps: int = 1
    status_functions: tuple[Any, Any] | None = None
    keep: tuple[Any, ...] = ()


class Bus64:
    """The exact 64-bit side of the signal bus: one buffer, a signed and an unsigned view."""

    def __init__(self, n: int) -> None:
        self.signed = (ctypes.c_int64 * max(n, 1))()
        self.unsigned = (ctypes.c_uint64 * max(n, 1)).from_buffer(self.signed)

    def view(self, vtype: str) -> ctypes.Array:
        """The view a type's values are kept in."""
        return self.unsigned if vtype == "UInt64" else self.signed


def _slots(items: Sequence[Item]) -> list[int]:
    return [slot + k for _, size, slot in items for k in range(size)]


def _converter(vtype: str) -> Callable[[float], object]:
    kind = TYPES[vtype].kind
    if kind == "float":
        return float
    if kind == "bool":
        return lambda x: x != 0.0
    return lambda x: int(round(x))


def make_setter(
    fn: Callable[..., int],
    comp: object,
    fmi: int,
    vtype: str,
    items: Sequence[Item],
    bus: ctypes.Array,
    bus64: Bus64 | None,
    instance: str,
    function: str,
    on_change: Callable[[Callable[[], None]], None] | None = None,
) -> Callable[[float], None]:
    """A closure ``set(t)`` that copies bus slots into inputs with one fmiSet<type> call.

    Parameters
    ----------
    fn : ctypes function
        The raw ``fmi2Set...`` / ``fmi3Set...`` pointer.
    comp : object
        The FMU component (instance handle).
    fmi : int
        2 or 3 (FMI 3 passes nValues).
    vtype : str
        Variable type (FMI 3 name).
    items : sequence of (vr, size, slot)
    bus : ctypes array of c_double
    bus64 : Bus64 or None
        Needed when ``vtype`` is a 64-bit integer type.
    instance, function : str
        For error messages.
    on_change : callable, optional
        Model exchange: the values are compared with the previous call and, only when they
        differ, ``on_change(apply)`` is called (``apply()`` makes the FMI call); used to set
        inputs in the right mode and restart the integrator.
    """
    n_vr = len(items)
    n = sum(size for _, size, _ in items)
    vrs = (c_uint * n_vr)(*[vr for vr, _, _ in items])
    buf = (TYPES[vtype].ctype(fmi) * n)()
    extra = () if fmi == 2 else (n,)  # FMI 3 also passes nValues
    slots = _slots(items)
    idx = list(enumerate(slots))

    def apply() -> None:
        st = fn(comp, vrs, n_vr, buf, *extra)
        if st > 1:
            raise CallFailed(instance, function, st)

    if not exact_in_float64(vtype, fmi):
        assert bus64 is not None, "64-bit integer signals need the exact bus"
        src = bus64.view(vtype)

        def fill() -> None:
            for i, s in idx:
                buf[i] = src[s]
    elif vtype == "Float64" and n == 1 and on_change is None:
        s0 = slots[0]

        def set1(_t: float = 0.0) -> None:
            buf[0] = bus[s0]
            st = fn(comp, vrs, 1, buf, *extra)
            if st > 1:
                raise CallFailed(instance, function, st)

        set1.spec = OpSpec("set", fmi, instance, function, fn, comp, vtype, vrs, buf, n, slots)  # type: ignore[attr-defined]
        return set1
    else:
        conv = _converter(vtype)

        def fill() -> None:
            for i, s in idx:
                buf[i] = conv(bus[s])

    if on_change is not None:
        now = memoryview(buf).cast("B")
        previous = memoryview(bytearray(len(now)))
        first = [True]

        def set_on_change(_t: float = 0.0) -> None:
            fill()
            if first[0] or now != previous:
                previous[:] = now
                first[0] = False
                on_change(apply)

        set_on_change.forget = lambda: first.__setitem__(0, True)  # type: ignore[attr-defined]
        return set_on_change

    def setn(_t: float = 0.0) -> None:
        fill()
        st = fn(comp, vrs, n_vr, buf, *extra)
        if st > 1:
            raise CallFailed(instance, function, st)

    setn.spec = OpSpec("set", fmi, instance, function, fn, comp, vtype, vrs, buf, n, slots,  # type: ignore[attr-defined]
                       wide=not exact_in_float64(vtype, fmi))
    return setn


def make_getter(
    fn: Callable[..., int],
    comp: object,
    fmi: int,
    vtype: str,
    items: Sequence[Item],
    bus: ctypes.Array,
    bus64: Bus64 | None,
    instance: str,
    function: str,
) -> Callable[[float], None]:
    """A closure ``get(t)`` that calls fmiGet<type> once and leaves the values in their bus slots.

    Float64 values must occupy consecutive slots: they are read in place. Other types go through a
    typed buffer; 64-bit integers are also written exactly to ``bus64``.
    """
    n_vr = len(items)
    n = sum(size for _, size, _ in items)
    vrs = (c_uint * n_vr)(*[vr for vr, _, _ in items])
    extra = () if fmi == 2 else (n,)
    slots = _slots(items)
    if vtype == "Float64":
        first = slots[0]
        if slots != list(range(first, first + n)):
            raise AssertionError("Float64 outputs of one instance must use consecutive bus slots")
        view = (c_double * n).from_buffer(bus, first * ctypes.sizeof(c_double))

        def getf(_t: float = 0.0) -> None:
            st = fn(comp, vrs, n_vr, view, *extra)
            if st > 1:
                raise CallFailed(instance, function, st)

        getf.spec = OpSpec("get", fmi, instance, function, fn, comp, vtype, vrs, view, n, slots,  # type: ignore[attr-defined]
                           in_place=True)
        return getf
    buf = (TYPES[vtype].ctype(fmi) * n)()
    idx = list(enumerate(slots))
    if not exact_in_float64(vtype, fmi):
        assert bus64 is not None, "64-bit integer signals need the exact bus"
        dst = bus64.view(vtype)

        def get64(_t: float = 0.0) -> None:
            st = fn(comp, vrs, n_vr, buf, *extra)
            if st > 1:
                raise CallFailed(instance, function, st)
            for i, s in idx:
                value = buf[i]
                dst[s] = value
                bus[s] = value

        get64.spec = OpSpec("get", fmi, instance, function, fn, comp, vtype, vrs, buf, n, slots,  # type: ignore[attr-defined]
                            wide=True)
        return get64

    def getn(_t: float = 0.0) -> None:
        st = fn(comp, vrs, n_vr, buf, *extra)
        if st > 1:
            raise CallFailed(instance, function, st)
        for i, s in idx:
            bus[s] = buf[i]

    getn.spec = OpSpec("get", fmi, instance, function, fn, comp, vtype, vrs, buf, n, slots)  # type: ignore[attr-defined]
    return getn


__all__ = ["Bus64", "CallFailed", "Item", "OpSpec", "make_getter", "make_setter"]
