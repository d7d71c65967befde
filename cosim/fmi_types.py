"""The FMI variable types the master handles: one table, used by every module of :mod:`cosim`.

Types are named as in FMI 3.0 (``Float64``, ``Int8`` ... ``UInt64``, ``Boolean``, ``String``,
``Binary``, ``Enumeration``, ``Clock``); FMI 2.0 ``Real`` is ``Float64``, ``Integer`` is ``Int32``
and ``Enumeration`` stays ``Enumeration`` (accessed with ``fmi2Get/SetInteger``; in FMI 3 with
``fmi3Get/SetInt64``, as the standards say).

For each type the table gives the ctypes element type and the FMI function names per FMI version,
the Python coercion and range of start values, the numpy dtype of an exact recording, and whether
a value survives the master's float64 signal bus exactly (every type but the 64-bit integers,
which travel through a parallel int64 bus, see `cosim.master`).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class FmiType:
    """How the master reads, writes, checks and records one FMI type.

    Attributes
    ----------
    name : str
        FMI 3 name.
    kind : str
        ``"float"``, ``"int"``, ``"bool"``, ``"string"``, ``"binary"`` or ``"clock"``.
    ctype2, ctype3 : ctypes type or None
        Element type of the value arrays of ``fmi2Get/Set...`` / ``fmi3Get/Set...`` (None: the type
        does not exist in that FMI version).
    access2, access3 : str or None
        Suffix of the FMI functions (``fmi2GetReal`` -> ``"Real"``, ``fmi3GetInt64`` -> ``"Int64"``).
    low, high : int or None
        Range of integer values.
    dtype : numpy dtype
        Dtype of an exactly recorded column.
    exact_in_float64 : bool
        Every value of the type is exactly representable as a float64.
    """

    name: str
    kind: str
    ctype2: Any
    ctype3: Any
    access2: str | None
    access3: str | None
    low: int | None = None
    high: int | None = None
    dtype: Any = np.float64
    exact_in_float64: bool = True

    @property
    def is_signal(self) -> bool:
        """Numeric, Boolean and Enumeration values can be connected, measured and recorded."""
        return self.kind in ("float", "int", "bool")

    def ctype(self, fmi: int) -> Any:
        """The ctypes element type for FMI version ``fmi``."""
        return self.ctype2 if fmi == 2 else self.ctype3

    def function(self, fmi: int, direction: str) -> str:
        """The FMI function name, e.g. ``function(2, "Get")`` -> ``"fmi2GetReal"``."""
        access = self.access2 if fmi == 2 else self.access3
        if access is None:
            raise KeyError(f"{self.name} does not exist in FMI {fmi}")
        return f"fmi{fmi}{direction}{access}"


def _int(name: str, bits: int, signed: bool, ctype: Any, dtype: Any) -> FmiType:
    low = -(2 ** (bits - 1)) if signed else 0
    high = 2 ** (bits - 1) - 1 if signed else 2**bits - 1
    return FmiType(name, "int", None, ctype, None, name, low, high, dtype, exact_in_float64=bits <= 32)


#: Every type, by FMI 3 name.
TYPES: dict[str, FmiType] = {
    "Float64": FmiType("Float64", "float", ctypes.c_double, ctypes.c_double, "Real", "Float64"),
    "Float32": FmiType("Float32", "float", None, ctypes.c_float, None, "Float32", dtype=np.float32),
    "Int8": _int("Int8", 8, True, ctypes.c_int8, np.int8),
    "UInt8": _int("UInt8", 8, False, ctypes.c_uint8, np.uint8),
    "Int16": _int("Int16", 16, True, ctypes.c_int16, np.int16),
    "UInt16": _int("UInt16", 16, False, ctypes.c_uint16, np.uint16),
    "Int32": FmiType("Int32", "int", ctypes.c_int, ctypes.c_int32, "Integer", "Int32",
                     -(2**31), 2**31 - 1, np.int32),
    "UInt32": _int("UInt32", 32, False, ctypes.c_uint32, np.uint32),
    "Int64": _int("Int64", 64, True, ctypes.c_int64, np.int64),
    "UInt64": _int("UInt64", 64, False, ctypes.c_uint64, np.uint64),
    "Boolean": FmiType("Boolean", "bool", ctypes.c_int, ctypes.c_bool, "Boolean", "Boolean", dtype=np.bool_),
    # FMI 2: fmi2Get/SetInteger (int); FMI 3: fmi3Get/SetInt64 (FMI 3.0 section 2.4.7.3)
    "Enumeration": FmiType("Enumeration", "int", ctypes.c_int, ctypes.c_int64, "Integer", "Int64",
                           -(2**63), 2**63 - 1, np.int64, exact_in_float64=False),
    "String": FmiType("String", "string", ctypes.c_char_p, ctypes.c_char_p, "String", "String", dtype=object),
    "Binary": FmiType("Binary", "binary", None, ctypes.c_void_p, None, "Binary", dtype=object),
    "Clock": FmiType("Clock", "clock", None, ctypes.c_bool, None, "Clock", dtype=np.bool_),
}

#: FMI 2 element names -> our type names.
FMI2_NAMES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Enumeration"}

#: Types that can be connected, measured and recorded.
SIGNAL_TYPES: tuple[str, ...] = tuple(n for n, t in TYPES.items() if t.is_signal)


def fmi_type(name: str) -> FmiType:
    """The `FmiType` called ``name`` (FMI 3 spelling)."""
    return TYPES[name]


def exact_in_float64(name: str, fmi: int) -> bool:
    """True when every value of type ``name`` in FMI version ``fmi`` survives a float64 exactly.

    FMI 2 Enumerations are 32-bit (fmi2Integer); FMI 3 Enumerations are 64-bit.
    """
    if name == "Enumeration":
        return fmi == 2
    return TYPES[name].exact_in_float64


__all__ = ["FmiType", "TYPES", "FMI2_NAMES", "SIGNAL_TYPES", "fmi_type", "exact_in_float64"]
