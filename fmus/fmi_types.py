"""The FMI variable types of the variable tables: storage, C names, value ranges, value checks.

One :class:`FmiType` per ``type = "..."`` of ``variables.toml``. The generator uses it for the
storage arrays and index prefixes of ``variables.h`` (``m->f64[F_x]``, ``m->u64[U64_n]`` ...), the
runtime table (``FLX_FLOAT64`` ...), the XML element names and the range checks of start, min
and max values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

FLOAT32_MAX = 3.4028234663852886e38


@dataclass(frozen=True)
class FmiType:
    """One variable type of the tables.

    Attributes
    ----------
    name
        Type name in ``variables.toml`` and the FMI 3 element name.
    kind
        ``"float"``, ``"int"``, ``"bool"``, ``"string"``, ``"binary"`` or ``"enum"``.
    prefix
        Storage-index prefix in ``variables.h`` (``F`` gives ``F_x``).
    member
        Member of ``ModelData`` holding the storage array (``f64``).
    count_macro
        Macro with the storage size (``N_FLOAT64``).
    flx
        Runtime enumerator (``FLX_FLOAT64``).
    fmi2
        FMI 2 element (``Real``), ``None`` for FMI-3-only types.
    low, high
        Representable range of integer types (``None`` for the others).
    """

    name: str
    kind: str
    prefix: str
    member: str
    count_macro: str
    flx: str
    fmi2: str | None
    low: int | None = None
    high: int | None = None

    @property
    def numeric(self) -> bool:
        """Float, integer or enumeration (min/max and arrays make sense)."""
        return self.kind in ("float", "int", "enum")

    @property
    def unsigned(self) -> bool:
        """True for the UInt types."""
        return self.kind == "int" and self.low == 0


def _int(name: str, prefix: str, member: str, bits: int, signed: bool, fmi2: str | None = None) -> FmiType:
    low, high = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    return FmiType(name, "int", prefix, member, f"N_{name.upper()}", f"FLX_{name.upper()}", fmi2, low, high)


#: Every type, in the order of the storage arrays in ``ModelData``.
TYPES: dict[str, FmiType] = {t.name: t for t in (
    FmiType("Float64", "float", "F", "f64", "N_FLOAT64", "FLX_FLOAT64", "Real"),
    FmiType("Float32", "float", "F32", "f32", "N_FLOAT32", "FLX_FLOAT32", None),
    _int("Int8", "I8", "i8", 8, True),
    _int("UInt8", "U8", "u8", 8, False),
    _int("Int16", "I16", "i16", 16, True),
    _int("UInt16", "U16", "u16", 16, False),
    _int("Int32", "I", "i32", 32, True, "Integer"),
    _int("UInt32", "U32", "u32", 32, False),
    _int("Int64", "I64", "i64", 64, True),
    _int("UInt64", "U64", "u64", 64, False),
    FmiType("Boolean", "bool", "B", "b", "N_BOOLEAN", "FLX_BOOLEAN", "Boolean"),
    FmiType("String", "string", "S", "str", "N_STRING", "FLX_STRING", "String"),
    FmiType("Binary", "binary", "BIN", "bin", "N_BINARY", "FLX_BINARY", None),
    FmiType("Enumeration", "enum", "E", "enm", "N_ENUMERATION", "FLX_ENUMERATION", "Enumeration",
            -(2**63), 2**63 - 1),
)}
#: Types that FMI 2.0 cannot express (a table using one builds for FMI 3 only).
FMI3_ONLY_TYPES = tuple(name for name, t in TYPES.items() if t.fmi2 is None)
#: Range of FMI 2 enumerations (accessed with fmi2Get/SetInteger).
FMI2_ENUM_RANGE = (-(2**31), 2**31 - 1)
#: Default and largest storage of a Binary variable (bytes).
BINARY_DEFAULT_MAX_SIZE = 1024
BINARY_LIMIT = 1 << 20
#: Storage of a String variable (bytes, including the terminating NUL); FLX_STRING_MAX in model.h.
STRING_MAX = 1024


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def check_value(type_: FmiType, value: Any) -> Any:
    """Type-check one start/min/max value; return it normalised.

    Raises
    ------
    ValueError
        With a message ``"= <value> must be ..."`` that the caller prefixes with the key.
    """
    if type_.kind == "float":
        if not _is_number(value) or not math.isfinite(float(value)):
            raise ValueError(f"= {value!r} must be a finite number ({type_.name})")
        if type_.name == "Float32" and abs(float(value)) > FLOAT32_MAX:
            raise ValueError(f"= {value!r} does not fit in Float32 (|x| <= {FLOAT32_MAX:.9g})")
        return float(value)
    if type_.kind in ("int", "enum"):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"= {value!r} must be an integer ({type_.name})")
        if not type_.low <= value <= type_.high:  # type: ignore[operator]
            raise ValueError(f"= {value} does not fit in {type_.name} ({type_.low} .. {type_.high})")
        return value
    if type_.kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"= {value!r} must be true or false (Boolean)")
        return value
    if type_.kind == "binary":
        if not isinstance(value, str):
            raise ValueError(f"= {value!r} must be a hexadecimal string like \"0a1b2c\" (Binary)")
        try:
            data = bytes.fromhex(value)
        except ValueError:
            raise ValueError(f"= {value!r} is not hexadecimal: write the bytes as \"0a1b2c\"") from None
        return data.hex()
    if not isinstance(value, str):
        raise ValueError(f"= {value!r} must be a string (String)")
    if len(value.encode()) >= STRING_MAX:
        raise ValueError(f"is {len(value.encode())} bytes long: at most {STRING_MAX - 1} fit (FLX_STRING_MAX)")
    return value
