"""``modelDescription.xml`` (FMI 2.0 and 3.0, co-simulation and model exchange) and
``buildDescription.xml``.

Pure text generation from a :class:`fmus.variable_table.ModelTable`: no timestamps, so two
generations of the same table are byte-identical (the staleness tests rely on it).
"""

from __future__ import annotations

from collections.abc import Sequence
from xml.sax.saxutils import quoteattr

from fmus.model_variables_xml import attrs, fmi2_variable, fmi3_variable, initial_unknowns, type_definitions_xml
from fmus.variable_table import ModelTable, format_number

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


_attrs = attrs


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
    experiment = _attrs([
        ("startTime", repr(table.start_time)),
        ("stopTime", None if table.stop_time is None else repr(table.stop_time)),
        ("stepSize", None if table.step_size is None else repr(table.step_size)),
    ])
    return [f"{indent}<DefaultExperiment {experiment}/>"]


def _fmi2_interfaces(table: ModelTable, source_files: Sequence[str]) -> list[str]:
    common = [
        ("modelIdentifier", table.name), ("needsExecutionTool", False),
    ]
    flags = [
        ("canBeInstantiatedOnlyOncePerProcess", False), ("canNotUseMemoryManagementFunctions", True),
        ("canGetAndSetFMUstate", table.can_get_set_state),
        ("canSerializeFMUstate", table.can_get_set_state),
        ("providesDirectionalDerivative", False),
    ]
    files = ["    <SourceFiles>", *[f"      <File name={quoteattr(f)}/>" for f in source_files], "    </SourceFiles>"]
    lines = []
    if table.model_exchange:
        me = _attrs(common + [("completedIntegratorStepNotNeeded", True)] + flags)
        lines += [f"  <ModelExchange {me}>", *files, "  </ModelExchange>"]
    if table.co_simulation:
        cs = _attrs(common + [
            ("canHandleVariableCommunicationStepSize", True), ("canInterpolateInputs", False),
            ("maxOutputDerivativeOrder", 0), ("canRunAsynchronuously", False)] + flags)
        lines += [f"  <CoSimulation {cs}>", *files, "  </CoSimulation>"]
    return lines


def _fmi2_xml(table: ModelTable, token: str, source_files: Sequence[str]) -> str:
    outputs = [v for v in table.variables if v.causality == "output"]
    n_indicators = sum(table.capacity(v) for v in table.event_indicators())
    head = _attrs([
        ("fmiVersion", "2.0"), ("modelName", table.name), ("guid", token),
        ("description", table.description or None), ("version", table.version),
        ("generationTool", GENERATION_TOOL), ("variableNamingConvention", "structured"),
        ("numberOfEventIndicators", n_indicators),
    ])
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<fmiModelDescription {head}>"]
    lines += _fmi2_interfaces(table, source_files)
    lines += _units_xml(table, "  ")
    lines += type_definitions_xml(table, 2, "  ")
    lines += _log_categories_xml("  ")
    lines += _default_experiment_xml(table, "  ")
    lines.append("  <ModelVariables>")
    # No explicit "time" variable in FMI 2: the FMI Library (libcosim) rejects an independent
    # variable without start. The runtime still answers value reference 0 with the time.
    index = {v.name: i + 1 for i, v in enumerate(table.variables)}
    for v in table.variables:
        lines += fmi2_variable(table, v, index)
    lines.append("  </ModelVariables>")
    lines.append("  <ModelStructure>")
    if outputs:
        lines.append("    <Outputs>")
        for v in outputs:
            deps = None if v.depends_on is None else " ".join(str(index[d]) for d in v.depends_on)
            lines.append(f"      <Unknown {_attrs([('index', index[v.name]), ('dependencies', deps)])}/>")
        lines.append("    </Outputs>")
    states = table.states()
    if states:
        lines.append("    <Derivatives>")
        lines += [f"      <Unknown index=\"{index[d.name]}\"/>" for _, d in states]
        lines.append("    </Derivatives>")
    unknowns = initial_unknowns(table)
    if unknowns:
        lines.append("    <InitialUnknowns>")
        lines += [f"      <Unknown index=\"{index[v.name]}\"/>" for v in unknowns]
        lines.append("    </InitialUnknowns>")
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def _fmi3_xml(table: ModelTable, token: str) -> str:
    outputs = [v for v in table.variables if v.causality == "output"]
    head = _attrs([
        ("fmiVersion", "3.0"), ("modelName", table.name), ("instantiationToken", token),
        ("description", table.description or None), ("version", table.version),
        ("generationTool", GENERATION_TOOL), ("variableNamingConvention", "structured"),
    ])
    common = [
        ("modelIdentifier", table.name), ("needsExecutionTool", False),
        ("canBeInstantiatedOnlyOncePerProcess", False),
        ("canGetAndSetFMUState", table.can_get_set_state),
        ("canSerializeFMUState", table.can_get_set_state),
        ("providesDirectionalDerivatives", False), ("providesAdjointDerivatives", False),
        ("providesPerElementDependencies", False),
    ]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<fmiModelDescription {head}>"]
    if table.model_exchange:
        me = _attrs(common + [("needsCompletedIntegratorStep", False), ("providesEvaluateDiscreteStates", False)])
        lines.append(f"  <ModelExchange {me}/>")
    if table.co_simulation:
        cs = _attrs(common + [
            ("canHandleVariableCommunicationStepSize", True), ("maxOutputDerivativeOrder", 0),
            ("providesIntermediateUpdate", False), ("mightReturnEarlyFromDoStep", False),
            ("canReturnEarlyAfterIntermediateUpdate", False), ("hasEventMode", False),
            ("providesEvaluateDiscreteStates", False),
        ])
        lines.append(f"  <CoSimulation {cs}/>")
    lines += _units_xml(table, "  ")
    lines += type_definitions_xml(table, 3, "  ")
    lines += _log_categories_xml("  ")
    lines += _default_experiment_xml(table, "  ")
    lines.append("  <ModelVariables>")
    lines.append("    <Float64 name=\"time\" valueReference=\"0\" causality=\"independent\" "
                 "variability=\"continuous\" unit=\"s\" description=\"Simulation time\"/>")
    for v in table.variables:
        lines += fmi3_variable(table, v)
    lines.append("  </ModelVariables>")
    lines.append("  <ModelStructure>")
    by_name = {v.name: v for v in table.variables}
    for v in outputs:
        deps = None if v.depends_on is None else " ".join(str(by_name[d].vr) for d in v.depends_on)
        lines.append(f"    <Output {_attrs([('valueReference', v.vr), ('dependencies', deps)])}/>")
    for _, d in table.states():
        lines.append(f"    <ContinuousStateDerivative valueReference=\"{d.vr}\"/>")
    for v in initial_unknowns(table):
        lines.append(f"    <InitialUnknown valueReference=\"{v.vr}\"/>")
    for v in table.event_indicators():
        lines.append(f"    <EventIndicator valueReference=\"{v.vr}\"/>")
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def model_description_xml(table: ModelTable, fmi_version: int, token: str,
                          source_files: Sequence[str]) -> str:
    """Text of the ``modelDescription.xml`` of ``table`` for FMI ``fmi_version`` (2 or 3).

    Raises
    ------
    ValueError
        If ``fmi_version`` is not 2 or 3.
    VariableTableError
        If ``fmi_version`` is 2 and the table uses an FMI-3-only feature.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, not {fmi_version!r}")
    table.check_fmi_version(fmi_version)
    if fmi_version == 2:
        return _fmi2_xml(table, token, source_files)
    return _fmi3_xml(table, token)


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
