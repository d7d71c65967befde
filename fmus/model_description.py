"""``modelDescription.xml`` (FMI 2.0 and 3.0, co-simulation) and ``buildDescription.xml``.

Pure text generation from a :class:`fmus.variable_table.ModelTable`: no timestamps, so two
generations of the same table are byte-identical (the staleness tests rely on it).
"""

from __future__ import annotations

from collections.abc import Sequence
from xml.sax.saxutils import quoteattr

from fmus.variable_table import ModelTable, Variable, format_number

GENERATION_TOOL = "flexlink-cosim fmus.codegen"

#: Log categories understood by the runtime (instance.c), with their meaning.
LOG_CATEGORIES: tuple[tuple[str, str], ...] = (
    ("logEvents", "Instantiation, initialization and model events (needs logging on)"),
    ("logStatusWarning", "Warnings (needs logging on)"),
    ("logStatusDiscard", "Discarded steps (needs logging on)"),
    ("logStatusError", "Errors: invalid values and calls, failed steps (always reported)"),
    ("logStatusFatal", "Fatal errors (always reported)"),
    ("logAll", "All of the above"),
)


def _attrs(pairs: Sequence[tuple[str, object]]) -> str:
    parts = []
    for key, value in pairs:
        if value is None:
            continue
        if isinstance(value, bool):
            value = "true" if value else "false"
        parts.append(f"{key}={quoteattr(str(value))}")
    return " ".join(parts)


def _number(value: float | int, type_: str) -> str:
    if type_ == "Float64":
        return repr(float(value))
    return str(int(value))


def _description(v: Variable) -> str | None:
    text = v.description
    bounded = v.enum is not None or v.min is not None or v.max is not None
    if bounded:
        suffix = f"[allowed: {v.range_text()}]"
        text = f"{text} {suffix}" if text else suffix
    return text or None


def _units_xml(table: ModelTable, indent: str) -> list[str]:
    lines = [f"{indent}<UnitDefinitions>"]
    for name, unit in sorted(table.units.items()):
        base = _attrs([(k, format_number(v)) for k, v in unit.base.items()])
        lines.append(f"{indent}  <Unit name={quoteattr(name)}>")
        lines.append(f"{indent}    <BaseUnit{(' ' + base) if base else ''}/>")
        lines.append(f"{indent}  </Unit>")
    lines.append(f"{indent}</UnitDefinitions>")
    return lines


def _log_categories_xml(indent: str) -> list[str]:
    lines = [f"{indent}<LogCategories>"]
    for name, description in LOG_CATEGORIES:
        lines.append(f"{indent}  <Category {_attrs([('name', name), ('description', description)])}/>")
    lines.append(f"{indent}</LogCategories>")
    return lines


def _default_experiment_xml(table: ModelTable, indent: str) -> list[str]:
    attrs = _attrs([
        ("startTime", repr(table.start_time)),
        ("stopTime", None if table.stop_time is None else repr(table.stop_time)),
        ("stepSize", None if table.step_size is None else repr(table.step_size)),
    ])
    return [f"{indent}<DefaultExperiment {attrs}/>"]


def _has_start_in_xml(v: Variable) -> bool:
    # outputs and locals are "calculated": their start values are not published
    return v.start is not None and v.causality in ("parameter", "input")


def _fmi2_variable(v: Variable) -> list[str]:
    head = _attrs([("name", v.name), ("valueReference", v.vr), ("description", _description(v)),
                   ("causality", v.causality), ("variability", v.variability)])
    element = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}[v.type]
    attrs: list[tuple[str, object]] = []
    if v.type == "Float64" and v.unit:
        attrs.append(("unit", v.unit))
    if v.type in ("Float64", "Int32"):
        if v.min is not None:
            attrs.append(("min", _number(v.min, v.type)))
        if v.max is not None:
            attrs.append(("max", _number(v.max, v.type)))
    if _has_start_in_xml(v):
        if v.type in ("Float64", "Int32"):
            attrs.append(("start", _number(v.start, v.type)))  # type: ignore[arg-type]
        else:
            attrs.append(("start", v.start))
    body = _attrs(attrs)
    return [f"    <ScalarVariable {head}>", f"      <{element}{(' ' + body) if body else ''}/>",
            "    </ScalarVariable>"]


def _fmi3_variable(v: Variable) -> list[str]:
    attrs: list[tuple[str, object]] = [
        ("name", v.name), ("valueReference", v.vr), ("description", _description(v)),
        ("causality", v.causality), ("variability", v.variability),
    ]
    if v.type == "Float64" and v.unit:
        attrs.append(("unit", v.unit))
    if v.type in ("Float64", "Int32"):
        if v.min is not None:
            attrs.append(("min", _number(v.min, v.type)))
        if v.max is not None:
            attrs.append(("max", _number(v.max, v.type)))
    if v.type == "String":
        if _has_start_in_xml(v):
            return [f"    <String {_attrs(attrs)}>", f"      <Start value={quoteattr(str(v.start))}/>",
                    "    </String>"]
        return [f"    <String {_attrs(attrs)}/>"]
    if _has_start_in_xml(v):
        attrs.append(("start", v.start if v.type == "Boolean" else _number(v.start, v.type)))  # type: ignore[arg-type]
    return [f"    <{v.type} {_attrs(attrs)}/>"]


def model_description_xml(table: ModelTable, fmi_version: int, token: str,
                          source_files: Sequence[str]) -> str:
    """Text of the ``modelDescription.xml`` of ``table`` for FMI ``fmi_version`` (2 or 3)."""
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, not {fmi_version!r}")
    outputs = [v for v in table.variables if v.causality == "output"]
    if fmi_version == 2:
        head = _attrs([
            ("fmiVersion", "2.0"), ("modelName", table.name), ("guid", token),
            ("description", table.description or None), ("version", table.version),
            ("generationTool", GENERATION_TOOL), ("variableNamingConvention", "structured"),
            ("numberOfEventIndicators", 0),
        ])
        cs = _attrs([
            ("modelIdentifier", table.name), ("needsExecutionTool", False),
            ("canHandleVariableCommunicationStepSize", True), ("canInterpolateInputs", False),
            ("maxOutputDerivativeOrder", 0), ("canRunAsynchronuously", False),
            ("canBeInstantiatedOnlyOncePerProcess", False), ("canNotUseMemoryManagementFunctions", True),
            ("canGetAndSetFMUstate", table.can_get_set_state),
            ("canSerializeFMUstate", table.can_get_set_state),
            ("providesDirectionalDerivative", False),
        ])
        lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<fmiModelDescription {head}>",
                 f"  <CoSimulation {cs}>", "    <SourceFiles>"]
        lines += [f"      <File name={quoteattr(f)}/>" for f in source_files]
        lines += ["    </SourceFiles>", "  </CoSimulation>"]
        lines += _units_xml(table, "  ")
        lines += _log_categories_xml("  ")
        lines += _default_experiment_xml(table, "  ")
        lines.append("  <ModelVariables>")
        # No explicit "time" variable in FMI 2: the FMI Library (libcosim) rejects an independent
        # variable without start. The runtime still answers value reference 0 with the time.
        index = {}
        for i, v in enumerate(table.variables):
            index[v.name] = i + 1
            lines += _fmi2_variable(v)
        lines.append("  </ModelVariables>")
        lines.append("  <ModelStructure>")
        if outputs:
            lines.append("    <Outputs>")
            for v in outputs:
                deps = None if v.depends_on is None else " ".join(str(index[d]) for d in v.depends_on)
                lines.append(f"      <Unknown {_attrs([('index', index[v.name]), ('dependencies', deps)])}/>")
            lines.append("    </Outputs>")
            lines.append("    <InitialUnknowns>")
            for v in outputs:
                lines.append(f"      <Unknown index=\"{index[v.name]}\"/>")
            lines.append("    </InitialUnknowns>")
        lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
        return "\n".join(lines)

    head = _attrs([
        ("fmiVersion", "3.0"), ("modelName", table.name), ("instantiationToken", token),
        ("description", table.description or None), ("version", table.version),
        ("generationTool", GENERATION_TOOL), ("variableNamingConvention", "structured"),
    ])
    cs = _attrs([
        ("modelIdentifier", table.name), ("needsExecutionTool", False),
        ("canBeInstantiatedOnlyOncePerProcess", False),
        ("canGetAndSetFMUState", table.can_get_set_state),
        ("canSerializeFMUState", table.can_get_set_state),
        ("providesDirectionalDerivatives", False), ("providesAdjointDerivatives", False),
        ("providesPerElementDependencies", False),
        ("canHandleVariableCommunicationStepSize", True), ("maxOutputDerivativeOrder", 0),
        ("providesIntermediateUpdate", False), ("mightReturnEarlyFromDoStep", False),
        ("canReturnEarlyAfterIntermediateUpdate", False), ("hasEventMode", False),
        ("providesEvaluateDiscreteStates", False),
    ])
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<fmiModelDescription {head}>",
             f"  <CoSimulation {cs}/>"]
    lines += _units_xml(table, "  ")
    lines += _log_categories_xml("  ")
    lines += _default_experiment_xml(table, "  ")
    lines.append("  <ModelVariables>")
    lines.append("    <Float64 name=\"time\" valueReference=\"0\" causality=\"independent\" "
                 "variability=\"continuous\" unit=\"s\" description=\"Simulation time\"/>")
    for v in table.variables:
        lines += _fmi3_variable(v)
    lines.append("  </ModelVariables>")
    lines.append("  <ModelStructure>")
    by_name = {v.name: v for v in table.variables}
    for v in outputs:
        deps = None if v.depends_on is None else " ".join(str(by_name[d].vr) for d in v.depends_on)
        lines.append(f"    <Output {_attrs([('valueReference', v.vr), ('dependencies', deps)])}/>")
    for v in outputs:
        lines.append(f"    <InitialUnknown valueReference=\"{v.vr}\"/>")
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def build_description_xml(model_identifier: str, source_files: Sequence[str],
                          definitions: Sequence[tuple[str, str]]) -> str:
    """Text of ``sources/buildDescription.xml`` (FMI 3.0 schema; fmpy reads it for FMI 3)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<fmiBuildDescription fmiVersion="3.0">',
             f"  <BuildConfiguration modelIdentifier={quoteattr(model_identifier)}>",
             '    <SourceFileSet language="C99">']
    lines += [f"      <SourceFile name={quoteattr(f)}/>" for f in source_files]
    lines += [f"      <PreprocessorDefinition name={quoteattr(n)} value={quoteattr(v)}/>"
              for n, v in definitions]
    lines += ['      <IncludeDirectory name="."/>', "    </SourceFileSet>", "  </BuildConfiguration>",
              "</fmiBuildDescription>", ""]
    return "\n".join(lines)
