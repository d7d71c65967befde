"""Names and value conversions shared by the SSP writer (`cosim.ssp_export`) and reader
(`cosim.ssp_import`).

SSP 1.0 keeps values in four XML vocabularies, each in its own namespace: the System Structure
Description (``ssd:``), its common types (``ssc:``), parameter values (``ssv:``) and parameter
mappings (``ssm:``). libcosim and ecos match element names *with their prefix* (``"ssd:System"``),
so the prefixes written here are exactly those of the standard's examples.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Any

from cosim.errors import SystemDefinitionError
from cosim.fmi_types import TYPES

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "flx": "https://github.com/flexlink-cosim/ssp-annotations",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
#: ``ssc:Annotation@type`` of our master settings (step, algorithm, recording, controller map).
ANNOTATION_TYPE = "org.flexlink-cosim.master"
#: ``ssc:Annotation@type`` libcosim reads its fixed step from (``osp:FixedStepAlgorithm@baseStepSize``).
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSV_TYPE = "application/x-ssp-parameter-set"
SSM_TYPE = "application/x-ssp-parameter-mapping"
#: Name of every parameter set we write (the system-level .ssv and the inline per-component sets):
#: ecos applies the sets of that one name, so pass it to ``EcosSimulation.init(parameter_set=...)``.
PARAMETER_SET_NAME = "start-values"
#: SI base units of ``ssc:BaseUnit``, in the schema's order.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: cosim interface names <-> SSP 1.0 ``ssd:Component@implementation``.
IMPLEMENTATION = {"co-simulation": "CoSimulation", "model-exchange": "ModelExchange"}

_INT32 = (-(2**31), 2**31 - 1)

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def q(tag: str) -> str:
    """``"ssd:System"`` -> ``"{http://ssp-standard.org/SSP1/SystemStructureDescription}System"``."""
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


def local(tag: str) -> str:
    """The local name of a namespaced tag (``"{...}Real"`` -> ``"Real"``)."""
    return tag.rsplit("}", 1)[-1]


def prefixed(tag: str) -> str:
    """A namespaced tag as it appears in a file (``"ssd:Component"``), for messages."""
    if tag.startswith("{"):
        uri, name = tag[1:].split("}", 1)
        for prefix, known in NS.items():
            if known == uri:
                return f"{prefix}:{name}"
        return name
    return tag


def float_text(x: float) -> str:
    """An xs:double that reads back to exactly ``x`` (``repr``; INF, -INF and NaN as XML spells them)."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x)


def parse_float(text: str, what: str) -> float:
    """Read an xs:double (``INF``, ``-INF``, ``NaN`` included)."""
    try:
        return float(text.strip())
    except (AttributeError, ValueError):
        raise SystemDefinitionError(f"{what}: {text!r} is not a number") from None


def parse_bool(text: str, what: str) -> bool:
    """Read an xs:boolean (``true``/``false``/``1``/``0``)."""
    value = (text or "").strip().lower()
    if value in ("true", "1"):
        return True
    if value in ("false", "0"):
        return False
    raise SystemDefinitionError(f"{what}: {text!r} is not an xs:boolean (true/false)")


def parse_int(text: str, what: str) -> int:
    """Read an xs:int / xs:long."""
    try:
        return int((text or "").strip())
    except ValueError:
        raise SystemDefinitionError(f"{what}: {text!r} is not an integer") from None


def connector_type_tag(fmi_type: str) -> str:
    """The ``ssc:`` type element of a connector for an FMI 3 type name (``Float64`` -> ``Real``)."""
    kind = TYPES[fmi_type].kind if fmi_type in TYPES else ""
    if fmi_type == "Enumeration":
        return "Enumeration"
    return {"float": "Real", "int": "Integer", "bool": "Boolean", "string": "String",
            "binary": "Binary"}.get(kind, "")


def ssv_value(value: Any, fmi_type: str, enum_items: tuple[tuple[str, int], ...] | None = None,
              declared_type: str | None = None) -> ET.Element | None:
    """The ``ssv:`` value element of a start value of an FMI variable type, None when SSV 1.0 has none.

    SSV 1.0 holds Real (xs:double), Integer (xs:int, 32 bits), Boolean, String, Enumeration (item
    name) and Binary (hex); arrays and integers outside the 32-bit range have no SSV 1.0 form.
    """
    if isinstance(value, (list, tuple)):
        return None
    kind = TYPES[fmi_type].kind if fmi_type in TYPES else ""
    if fmi_type == "Enumeration":
        names = {v: n for n, v in (enum_items or ())}
        name = value if isinstance(value, str) else names.get(value)
        if name is None:
            return None
        el = ET.Element(q("ssv:Enumeration"), value=str(name))
        if declared_type:
            el.set("name", declared_type)
        return el
    if kind == "float" and not isinstance(value, bool) and isinstance(value, (int, float)):
        return ET.Element(q("ssv:Real"), value=float_text(value))
    if kind == "int" and not isinstance(value, bool) and isinstance(value, int):
        if not _INT32[0] <= value <= _INT32[1]:
            return None
        return ET.Element(q("ssv:Integer"), value=str(int(value)))
    if kind == "bool" and isinstance(value, bool):
        return ET.Element(q("ssv:Boolean"), value="true" if value else "false")
    if kind == "string" and isinstance(value, str):
        return ET.Element(q("ssv:String"), value=value)
    if kind == "binary":
        if isinstance(value, (bytes, bytearray)):
            text = bytes(value).hex()
        elif isinstance(value, str):
            text = value[2:] if value.lower().startswith("0x") else value
            text = text.lower()
        else:
            return None
        return ET.Element(q("ssv:Binary"), value=text)
    return None


def read_ssv_value(el: ET.Element, what: str) -> tuple[str, Any, str | None]:
    """``(kind, value, unit)`` of an ``ssv:Parameter`` (kind: Real, Integer, Boolean, String,
    Enumeration, Binary); the value in Python form (Binary as a hex string)."""
    for child in el:
        kind = local(child.tag)
        if kind == "Annotations":
            continue
        text = child.get("value")
        if text is None:
            raise SystemDefinitionError(f"{what}: ssv:{kind} has no value attribute")
        if kind == "Real":
            return kind, parse_float(text, what), child.get("unit")
        if kind == "Integer":
            return kind, parse_int(text, what), None
        if kind == "Boolean":
            return kind, parse_bool(text, what), None
        if kind in ("String", "Enumeration"):
            return kind, text, None
        if kind == "Binary":
            return kind, text.strip().lower(), None
        raise SystemDefinitionError(f"{what}: value element ssv:{kind} is not an SSP 1.0 parameter type")
    raise SystemDefinitionError(f"{what}: no value element (ssv:Real, ssv:Integer, ssv:Boolean, ...)")


__all__ = [
    "NS", "ANNOTATION_TYPE", "OSP_ANNOTATION_TYPE", "FMU_TYPE", "SSV_TYPE", "SSM_TYPE", "PARAMETER_SET_NAME",
    "BASE_UNITS", "IMPLEMENTATION", "q", "local", "prefixed", "float_text", "parse_float", "parse_bool",
    "parse_int", "connector_type_tag", "ssv_value", "read_ssv_value",
]
