"""Open, check and describe one ``.fmu`` archive before anything is instantiated.

Checks, each with an error that names the file and the fix: the file exists and is a zip archive;
no member escapes the extraction folder (absolute paths, ``..`` components, drive letters,
backslashes: zip-slip); ``modelDescription.xml`` parses; the FMU is FMI 2.0 or 3.0 with a
co-simulation or model-exchange interface (an FMU offering only scheduled execution is refused,
saying so); it carries a binary for this platform for at least one of those interfaces.
"""

from __future__ import annotations

import hashlib
import logging
import posixpath
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
from fmpy.model_description import ModelDescription, read_model_description

from cosim.errors import FmuFileError
from cosim.fmi_types import FMI2_NAMES, TYPES

logger = logging.getLogger(__name__)

#: The two interfaces the master can drive, as written in system files.
CO_SIMULATION = "co-simulation"
MODEL_EXCHANGE = "model-exchange"
INTERFACES = (CO_SIMULATION, MODEL_EXCHANGE)


@dataclass(frozen=True)
class VariableInfo:
    """What the master needs to know about one FMU variable.

    Attributes
    ----------
    name, vr, type, causality, variability
        As declared; ``type`` uses FMI 3 names (FMI 2 ``Real`` -> ``Float64``, ``Integer`` ->
        ``Int32``; ``Enumeration`` in both, see `cosim.fmi_types`).
    unit : str or None
        Unit name (declared on the variable or its type).
    base_unit : dict or None
        SI exponents and factor/offset of the unit when the FMU declares them
        (``{"kg": 1, "m": 2, "s": -2, "factor": 1.0, "offset": 0.0}``).
    start : object
        Declared start value (may be None).
    depends_on : tuple of str or None
        For outputs: the inputs it depends on directly (direct feedthrough); None = not declared,
        which FMI defines as "depends on every input".
    """

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    unit: str | None
    base_unit: dict[str, float] | None
    start: object
    depends_on: tuple[str, ...] | None
    description: str = ""
    #: FMI 3 array dimensions: one ``(fixed size, None)`` or ``(None, structural parameter vr)``
    #: per dimension; ``()`` for a scalar.
    dimensions: tuple[tuple[int | None, int | None], ...] = ()
    #: Name of the declared type (TypeDefinitions), e.g. of an Enumeration.
    declared_type: str | None = None
    #: Enumeration items ``(name, value)`` of the declared type.
    enum_items: tuple[tuple[str, int], ...] | None = None
    #: Declared ``min`` / ``max`` (numbers), None when not declared.
    min: float | int | None = None
    max: float | int | None = None
    #: FMI 3: the variable belongs to a clocked partition (``clocks`` attribute).
    clocked: bool = False

    @property
    def is_array(self) -> bool:
        """True for an FMI 3 array variable."""
        return bool(self.dimensions)


@dataclass
class FmuFile:
    """A checked ``.fmu`` archive: path, checksum, FMI version and variable table.

    Use `FmuFile.open`; the constructor does no checking.
    """

    path: Path
    sha256: str
    model_description: ModelDescription
    variables: dict[str, VariableInfo] = field(default_factory=dict)

    @property
    def fmi_version(self) -> int:
        """2 or 3."""
        return int(self.model_description.fmiVersion[0])

    #: Interfaces with a binary for this platform, in order of preference.
    interfaces: tuple[str, ...] = ()

    @property
    def model_identifier(self) -> str:
        """The model identifier (shared-library name) of the preferred interface."""
        return self.identifier(self.interfaces[0] if self.interfaces else CO_SIMULATION)

    def identifier(self, interface: str) -> str:
        """The model identifier of ``interface`` (``"co-simulation"`` or ``"model-exchange"``)."""
        md = self.model_description
        element = md.coSimulation if interface == CO_SIMULATION else md.modelExchange
        if element is None:
            raise FmuFileError(f"FMU {self.path.name} has no {interface} interface")
        return element.modelIdentifier

    @property
    def number_of_states(self) -> int:
        """Continuous states (model exchange)."""
        return int(self.model_description.numberOfContinuousStates or 0)

    @property
    def number_of_event_indicators(self) -> int:
        """Event indicators (model exchange)."""
        return int(self.model_description.numberOfEventIndicators or 0)

    @property
    def clock_variables(self) -> list[str]:
        """Names of the FMI 3 Clock variables (this master does not support clocks)."""
        return [v.name for v in self.variables.values() if v.type == "Clock"]

    @property
    def model_name(self) -> str:
        """``modelName`` from the model description."""
        return self.model_description.modelName

    @classmethod
    def open(cls, path: str | Path) -> "FmuFile":
        """Check an FMU archive and read its model description.

        Parameters
        ----------
        path : str or pathlib.Path
            The ``.fmu`` file.

        Returns
        -------
        FmuFile

        Raises
        ------
        FmuFileError
            Missing or corrupt file, unsafe zip member, model-exchange-only FMU, unsupported FMI
            version, no binary for this platform.
        """
        path = Path(path).expanduser().resolve()
        if not path.is_file():
            raise FmuFileError(f"FMU file {path} does not exist; check the path (or build it first)")
        digest = _sha256(path)
        try:
            with zipfile.ZipFile(path) as archive:
                names = archive.namelist()
                bad = archive.testzip()
        except (zipfile.BadZipFile, OSError, zlib.error, EOFError) as exc:
            raise FmuFileError(
                f"FMU file {path} is not a valid zip archive ({exc}); rebuild or re-export the FMU"
            ) from exc
        if bad is not None:
            raise FmuFileError(f"FMU file {path} is corrupt: member {bad!r} fails its CRC check")
        for name in names:
            if _escapes(name):
                raise FmuFileError(
                    f"FMU file {path} contains the unsafe member path {name!r} that would be "
                    "extracted outside the FMU folder (zip-slip); refusing to open it"
                )
        if "modelDescription.xml" not in names:
            raise FmuFileError(f"FMU file {path} has no modelDescription.xml at its root")
        version = _declared_version(path)
        if version is not None and not (version == "2.0" or version.startswith("3.")):
            raise FmuFileError(
                f"FMU {path} is FMI {version}; only FMI 2.0 and 3.0 FMUs are supported (re-export it as FMI 2.0 "
                "or 3.0)"
            )
        try:
            md = read_model_description(str(path), validate=False)
        except Exception as exc:  # fmpy raises bare Exception / lxml errors
            raise FmuFileError(f"cannot read modelDescription.xml of {path}: {exc}") from exc
        if md.fmiVersion not in ("2.0",) and not str(md.fmiVersion).startswith("3."):
            raise FmuFileError(
                f"FMU {path} is FMI {md.fmiVersion}; only FMI 2.0 and 3.0 co-simulation FMUs are "
                "supported"
            )
        offered = [(CO_SIMULATION, md.coSimulation), (MODEL_EXCHANGE, md.modelExchange)]
        offered = [(kind, element) for kind, element in offered if element is not None]
        if not offered:
            needs = ("scheduled execution (the FMI 3 ScheduledExecution interface)"
                     if getattr(md, "scheduledExecution", None) is not None else "no FMI interface at all")
            raise FmuFileError(
                f"FMU {path} ('{md.modelName}') offers {needs}; this master runs co-simulation and "
                "model-exchange FMUs: re-export it with one of those interfaces"
            )
        platforms = fmpy.supported_platforms(str(path))
        if fmpy.platform not in platforms:
            other = ", ".join(p for p in platforms if p != "c-code") or "none"
            hint = " (it has C sources: compile it with `fmpy compile`)" if "c-code" in platforms else ""
            raise FmuFileError(
                f"FMU {path} has no binary for this platform ({fmpy.platform}); binaries for: "
                f"{other}{hint}"
            )
        usable: list[str] = []
        missing: list[str] = []
        for kind, element in offered:
            wanted = _binary_member(md, element.modelIdentifier)
            present = [n for n in wanted if n in names]
            if not present:
                missing.extend(wanted)
                continue
            with zipfile.ZipFile(path) as archive:
                header = archive.open(present[0]).read(20)
            problem = _elf_problem(header)
            if problem:
                raise FmuFileError(
                    f"FMU {path}: binary {present[0]} {problem}; this machine needs an x86-64 Linux "
                    "shared library (wrong-platform binary: rebuild the FMU for linux64)"
                )
            usable.append(kind)
        if not usable:
            raise FmuFileError(
                f"FMU {path} has no shared library {' or '.join(dict.fromkeys(missing))} for its "
                f"model identifier"
            )
        fmu = cls(path=path, sha256=digest, model_description=md, interfaces=tuple(usable))
        fmu.variables = _variables(md, _unsigned_ranges(path) if not md.fmiVersion == "2.0" else {})
        return fmu

    def variable(self, name: str, instance: str) -> VariableInfo:
        """Look up a variable by name, with an error listing close names when it does not exist."""
        try:
            return self.variables[name]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(name, list(self.variables), n=4)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(
                f"FMU instance '{instance}' ({self.path.name}) has no variable '{name}'{hint}"
            ) from None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _elf_problem(header: bytes) -> str:
    """Why ``header`` is not the start of an x86-64 little-endian ELF shared object ('' if it is)."""
    if len(header) < 20 or header[:4] != b"\x7fELF":
        kind = "a Windows DLL" if header[:2] == b"MZ" else ("a Mach-O library" if header[:4] in (
            b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe") else "not an ELF file")
        return f"is {kind}"
    if header[4] != 2:
        return "is a 32-bit ELF file"
    if header[5] != 1:
        return "is a big-endian ELF file"
    machine = int.from_bytes(header[18:20], "little")
    if machine != 0x3E:
        return f"is an ELF file for machine type 0x{machine:x} (not x86-64)"
    return ""


def _escapes(name: str) -> bool:
    """True when a zip member would land outside the extraction folder."""
    if "\\" in name or name.startswith("/") or ":" in name.split("/")[0]:
        return True
    norm = posixpath.normpath(name)
    return norm == ".." or norm.startswith("../")


def _binary_member(md: ModelDescription, identifier: str) -> list[str]:
    if md.fmiVersion == "2.0":
        return [f"binaries/linux64/{identifier}.so"]
    return [f"binaries/x86_64-linux/{identifier}.so"]


def _base_unit(unit) -> dict[str, float] | None:
    if unit is None or unit.baseUnit is None:
        return None
    bu = unit.baseUnit
    out: dict[str, float] = {}
    for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
        value = getattr(bu, key, 0) or 0
        if value:
            out[key] = float(value)
    out["factor"] = float(bu.factor if bu.factor is not None else 1.0)
    out["offset"] = float(bu.offset if bu.offset is not None else 0.0)
    return out


def _number(text: object, kind: str) -> float | int | None:
    if text is None:
        return None
    try:
        return float(text) if kind == "float" else int(text)
    except (TypeError, ValueError):
        return None


def _declared_version(path: Path) -> str | None:
    """The ``fmiVersion`` attribute of modelDescription.xml, read before fmpy parses the rest."""
    import xml.etree.ElementTree as ET  # noqa: PLC0415

    try:
        with zipfile.ZipFile(path) as archive:
            return ET.fromstring(archive.read("modelDescription.xml")).get("fmiVersion")
    except (ET.ParseError, KeyError, OSError, zipfile.BadZipFile):
        return None


def _unsigned_ranges(path: Path) -> dict[str, tuple[int | None, int | None]]:
    """``min``/``max`` of the FMI 3 UInt variables (fmpy 0.3 does not read them for UInt types)."""
    import xml.etree.ElementTree as ET  # noqa: PLC0415

    with zipfile.ZipFile(path) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    out: dict[str, tuple[int | None, int | None]] = {}
    variables = root.find("ModelVariables")
    for el in (variables if variables is not None else []):
        if el.tag.startswith("UInt") and el.get("name"):
            out[el.get("name")] = (_number(el.get("min"), "int"), _number(el.get("max"), "int"))
    return out


def _variables(md: ModelDescription, unsigned: dict[str, tuple[int | None, int | None]]) -> dict[str, VariableInfo]:
    fmi2 = md.fmiVersion == "2.0"
    units = {u.name: u for u in (md.unitDefinitions or [])}
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    deps: dict[str, tuple[str, ...] | None] = {}
    for out in md.outputs:
        if out.dependencies is None:
            deps[out.variable.name] = None
        else:
            deps[out.variable.name] = tuple(d.name for d in out.dependencies if d.name in inputs)
    table: dict[str, VariableInfo] = {}
    for v in md.modelVariables:
        vtype = FMI2_NAMES.get(v.type, v.type) if fmi2 else v.type
        unit = v.unit
        declared = v.declaredType
        if unit is None and declared is not None:
            unit = getattr(declared, "unit", None)
        items = None
        if vtype == "Enumeration" and declared is not None and getattr(declared, "items", None):
            items = tuple((item.name, int(item.value)) for item in declared.items)
        kind = TYPES[vtype].kind if vtype in TYPES else "other"
        low = _number(v.min if v.min is not None else getattr(declared, "min", None), kind)
        high = _number(v.max if v.max is not None else getattr(declared, "max", None), kind)
        if v.name in unsigned:
            low, high = unsigned[v.name]
        dims = tuple((d.start, None) if d.start is not None else (None, d.valueReference)
                     for d in (getattr(v, "dimensions", None) or []))
        table[v.name] = VariableInfo(
            name=v.name,
            vr=int(v.valueReference),
            type=vtype,
            causality=v.causality or "local",
            variability=v.variability or "continuous",
            unit=unit,
            base_unit=_base_unit(units.get(unit)) if unit else None,
            start=v.start,
            depends_on=deps.get(v.name) if v.causality == "output" else (),
            description=v.description or "",
            dimensions=dims,
            declared_type=getattr(declared, "name", None),
            enum_items=items,
            min=low,
            max=high,
            clocked=bool(getattr(v, "clocks", None)),
        )
    return table
