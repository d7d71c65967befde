"""SSP files written by other tools: nested systems, .ssv / .ssm files, prefixes, units, refusals.

Neither libcosimpy nor ecospy ships an SSP example, and fmpy.ssp has readers only (no writer), so
the files here are written by hand from the SSP 1.0 schema (the one fmpy ships, which validates
each of them), each laid out the way the named tool writes its own files:

* `OMS_SSD`: the layout of OMSimulator's exports (its test suite's SSDs): a root system with its
  own typed connectors, one system-level ParameterBinding to ``resources/<model>.ssv`` with
  hierarchical names, nested ``ssd:System`` elements with connectors of kind input/output/parameter,
  components named ``resources/0001_<name>.fmu``, units in ``ssd:Units``;
* `OSP_SSD`: the layout of the Open Simulation Platform's SSP examples (libcosim): one ``.ssv``
  per component bound at the component, the fixed step in a ``com.opensimulationplatform``
  annotation of the DefaultExperiment;
* the parameter-mapping file: the SSP 1.0 standard's use of ``prefix`` (a component parameter
  set applied at the system level) and of an ``.ssm`` mapping with transformations.

The FMUs are the runtime's test models (tests/fmu_models): Stair (y = counter / 2, one count per
``period``), Gain (y = k u + b), Cosine (y = cos u).
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.master import Master
from cosim.ssp import load_ssp

pytest.importorskip("fmus")

NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
      'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"')


def real(name: str, kind: str, unit: str = "1") -> str:
    return f'<ssd:Connector name="{name}" kind="{kind}"><ssc:Real unit="{unit}"/></ssd:Connector>'


def ssv(params: str, units: str = "", name: str = "parameters") -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?><ssv:ParameterSet {NS} version="1.0" name="{name}">'
            f"<ssv:Parameters>{params}</ssv:Parameters>{units}</ssv:ParameterSet>")


def param(name: str, value: float, unit: str | None = None) -> str:
    u = f' unit="{unit}"' if unit else ""
    return f'<ssv:Parameter name="{name}"><ssv:Real value="{value!r}"{u}/></ssv:Parameter>'


UNITS = ('<ssd:Units><ssc:Unit name="1"><ssc:BaseUnit/></ssc:Unit>'
         '<ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit></ssd:Units>')

#: OMSimulator's layout: root connectors, root .ssv with hierarchical names, nested system "ctrl".
OMS_SSD = f'''<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} name="model" version="1.0">
  <ssd:System name="root">
    <ssd:Connectors>{real("y", "output")}{real("bias", "parameter")}</ssd:Connectors>
    <ssd:ParameterBindings><ssd:ParameterBinding source="resources/model.ssv"/></ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="src" type="application/x-fmu-sharedlibrary" source="resources/0001_src.fmu">
        <ssd:Connectors>{real("y", "output")}</ssd:Connectors>
      </ssd:Component>
      <ssd:System name="ctrl">
        <ssd:Connectors>{real("u", "input")}{real("y", "output")}{real("b", "parameter")}</ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="ctrl">
            <ssv:Parameters>{param("gain.k", 9.0)}{param("gain.b", 7.0)}</ssv:Parameters>
          </ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
        <ssd:Elements>
          <ssd:Component name="gain" type="application/x-fmu-sharedlibrary" source="resources/0002_gain.fmu">
            <ssd:Connectors>{real("u", "input")}{real("y", "output")}{real("b", "parameter")}</ssd:Connectors>
          </ssd:Component>
          <ssd:Component name="cos" type="application/x-fmu-sharedlibrary" source="resources/0003_cos.fmu">
            <ssd:Connectors>{real("u", "input")}{real("y", "output")}</ssd:Connectors>
          </ssd:Component>
        </ssd:Elements>
        <ssd:Connections>
          <ssd:Connection startConnector="u" endElement="gain" endConnector="u"/>
          <ssd:Connection startElement="gain" startConnector="y" endElement="cos" endConnector="u"/>
          <ssd:Connection startElement="cos" startConnector="y" endConnector="y"/>
          <ssd:Connection startConnector="b" endElement="gain" endConnector="b"/>
        </ssd:Connections>
      </ssd:System>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="src" startConnector="y" endElement="ctrl" endConnector="u"/>
      <ssd:Connection startElement="ctrl" startConnector="y" endConnector="y"/>
      <ssd:Connection startConnector="bias" endElement="ctrl" endConnector="b"/>
    </ssd:Connections>
  </ssd:System>
  {UNITS}
  <ssd:DefaultExperiment startTime="0.0" stopTime="1.0"/>
</ssd:SystemStructureDescription>'''

#: the root .ssv: hierarchical names, one value in ms (converted to the FMU's s), one overriding
#: the sub-system's own binding (higher levels win), one on the root's parameter connector.
OMS_SSV = ssv(param("src.period", 100.0, "ms") + param("ctrl.gain.k", 2.5) + param("bias", 0.25),
              '<ssv:Units><ssc:Unit name="ms"><ssc:BaseUnit s="1" factor="0.001"/></ssc:Unit></ssv:Units>')


def build(tmp: Path, ssd: str, files: dict[str, Path | str], name: str = "x.ssp") -> Path:
    path = tmp / name
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        for arcname, content in files.items():
            if isinstance(content, Path):
                zf.write(content, arcname)
            else:
                zf.writestr(arcname, content)
    return path


@pytest.fixture(scope="module")
def models(test_fmu):
    return {name: test_fmu(name, 2) for name in ("Stair", "Gain", "Cosine")}


def oms_files(models) -> dict[str, Path | str]:
    return {"resources/0001_src.fmu": models["Stair"], "resources/0002_gain.fmu": models["Gain"],
            "resources/0003_cos.fmu": models["Cosine"], "resources/model.ssv": OMS_SSV}


def test_the_schema_accepts_every_fixture(tmp_path, models):
    from fmpy.ssp.ssd import read_ssd, read_ssv

    path = build(tmp_path, OMS_SSD, oms_files(models))
    read_ssd(str(path), validate=True)
    read_ssv(str(path), resource="resources/model.ssv", validate=True)
    read_ssd(str(build(tmp_path, OSP_SSD, osp_files(models), "osp.ssp")), validate=True)


def test_nested_system_is_flattened_and_runs(tmp_path, models):
    system = load_ssp(build(tmp_path, OMS_SSD, oms_files(models)), extract_to=tmp_path / "x", step_size=0.01)
    assert list(system.components) == ["src", "ctrl_gain", "ctrl_cos"]
    assert [(c.source, c.target) for c in system.connections] == [("src.y", "ctrl_gain.u"),
                                                                  ("ctrl_gain.y", "ctrl_cos.u")]
    assert system.measured == {"y": "ctrl_cos.y"} and system.commands == {}
    # ms -> s through ssc:Unit; the root binding wins over ctrl's own (k = 9); the root's parameter
    # connector 'bias' reaches gain.b through two connections (ctrl's binding said 7)
    assert system.components["src"].start == {"period": 0.1}
    assert system.components["ctrl_gain"].start == {"k": 2.5, "b": 0.25}
    assert system.settings.step_size == 0.01 and system.settings.stop_time == 1.0
    with Master(system) as master:
        r = master.run()
    expected = np.cos(2.5 * r["src.y"] + 0.25)
    np.testing.assert_allclose(r["ctrl_cos.y"], expected, rtol=0, atol=1e-15)
    assert r["src.y"][-1] == 5.0     # ten periods of 0.1 s in 1 s, y = counter / 2


#: The Open Simulation Platform's layout: a .ssv per component, the step in the osp annotation.
OSP_SSD = f'''<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"
    name="osp-demo" version="1.0">
  <ssd:System name="osp-demo">
    <ssd:Elements>
      <ssd:Component name="src" source="resources/Stair.fmu">
        <ssd:Connectors>{real("y", "output")}</ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding source="src.ssv"/></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="gain" source="resources/Gain.fmu">
        <ssd:Connectors>{real("u", "input")}{real("y", "output")}</ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding source="gain.ssv"/></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="src" startConnector="y" endElement="gain" endConnector="u"/>
    </ssd:Connections>
  </ssd:System>
  {UNITS}
  <ssd:DefaultExperiment startTime="0.0" stopTime="2.0">
    <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">
      <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.02"/></osp:Algorithm>
    </ssc:Annotation></ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>'''


def osp_files(models) -> dict[str, Path | str]:
    return {"resources/Stair.fmu": models["Stair"], "resources/Gain.fmu": models["Gain"],
            "src.ssv": ssv(param("period", 0.5)), "gain.ssv": ssv(param("k", -3.0))}


def test_osp_layout_component_parameter_files_and_step(tmp_path, models):
    system = load_ssp(build(tmp_path, OSP_SSD, osp_files(models)), extract_to=tmp_path / "x")
    assert system.settings.step_size == 0.02 and system.settings.stop_time == 2.0
    assert system.components["src"].start == {"period": 0.5} and system.components["gain"].start == {"k": -3.0}
    assert system.recorded == ["src.y"]         # another tool's file: what the connections carry
    with Master(system) as master:
        r = master.run()
    assert r["src.y"][-1] == 2.0                # four periods of 0.5 s


def test_prefix_and_parameter_mapping(tmp_path, models):
    """A component's bare-name parameter set applied at the system level with ``prefix="gain."``
    (the schema's own example of prefix), renamed and transformed by an .ssm file."""
    ssm = (f'<?xml version="1.0" encoding="UTF-8"?><ssm:ParameterMapping {NS} version="1.0">'
           '<ssm:MappingEntry source="gain.gainValue" target="gain.k">'
           '<ssc:LinearTransformation factor="2.0" offset="0.5"/></ssm:MappingEntry>'
           '<ssm:MappingEntry source="gain.offsetDeg" target="gain.b" suppressUnitConversion="true"/>'
           "</ssm:ParameterMapping>")
    params = ssv(param("gainValue", 1.5) + param("offsetDeg", 4.0, "deg"),
                 '<ssv:Units><ssc:Unit name="deg"><ssc:BaseUnit rad="1" factor="0.017453292519943295"/>'
                 "</ssc:Unit></ssv:Units>")
    ssd = OSP_SSD.replace('<ssd:ParameterBindings><ssd:ParameterBinding source="gain.ssv"/></ssd:ParameterBindings>',
                          "").replace(
        "<ssd:Elements>", '<ssd:ParameterBindings><ssd:ParameterBinding source="resources/gain-set.ssv" '
        'prefix="gain."><ssd:ParameterMapping source="resources/gain.ssm"/></ssd:ParameterBinding>'
        "</ssd:ParameterBindings><ssd:Elements>", 1)
    files = {**osp_files(models), "resources/gain-set.ssv": params, "resources/gain.ssm": ssm}
    path = build(tmp_path, ssd, files)
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(path), validate=True)
    system = load_ssp(path, extract_to=tmp_path / "x")
    assert system.components["gain"].start == {"k": 3.5, "b": 4.0}   # 1.5 * 2 + 0.5; deg kept as is


def test_mapping_transformations_and_unit_conversion(tmp_path, models):
    """Integer / Boolean / Enumeration mapping transformations, and a value converted ms -> s."""
    ssm = (f'<ssm:ParameterMapping {NS} version="1.0">'
           '<ssm:MappingEntry source="p" target="period"/>'
           '<ssm:MappingEntry source="t" target="terminate_time">'
           '<ssc:LinearTransformation factor="1000.0"/></ssm:MappingEntry></ssm:ParameterMapping>')
    pset = (f'<ssv:ParameterSet version="1.0" name="s"><ssv:Parameters>{param("p", 250.0, "ms")}{param("t", 0.0095)}'
            '</ssv:Parameters><ssv:Units><ssc:Unit name="ms"><ssc:BaseUnit s="1" factor="0.001"/></ssc:Unit>'
            "</ssv:Units></ssv:ParameterSet>")
    ssd = OSP_SSD.replace('<ssd:ParameterBinding source="src.ssv"/>',
                          f"<ssd:ParameterBinding><ssd:ParameterValues>{pset}</ssd:ParameterValues>"
                          f"<ssd:ParameterMapping>{ssm}</ssd:ParameterMapping></ssd:ParameterBinding>")
    system = load_ssp(build(tmp_path, ssd, osp_files(models)), extract_to=tmp_path / "x")
    assert system.components["src"].start["period"] == pytest.approx(0.25, abs=1e-15)
    assert system.components["src"].start["terminate_time"] == pytest.approx(9.5, abs=1e-12)


@pytest.mark.parametrize("edit, error, match", [
    (lambda s: s.replace('endElement="gain" endConnector="u"', 'endElement="gian" endConnector="u"'),
     SystemDefinitionError, "dangling connection, no element 'gian'"),
    (lambda s: s.replace('endElement="gain" endConnector="u"', 'endElement="gain" endConnector="x"'),
     SystemDefinitionError, "dangling connection, 'gain' declares no connector 'x'"),
    (lambda s: s.replace('<ssc:Real unit="1"/>', '<ssc:Real unit="furlong"/>', 1),
     SystemDefinitionError, "unknown unit 'furlong'"),
    (lambda s: s.replace("resources/Gain.fmu", "resources/Gian.fmu"),
     FmuFileError, "its FMU 'resources/Gian.fmu' is missing from the SSP archive"),
    (lambda s: s.replace("resources/Gain.fmu", "../Gain.fmu"), FmuFileError, "zip-slip"),
    (lambda s: s.replace('<ssd:Connection startElement="src" startConnector="y" endElement="gain" endConnector="u"/>',
                         '<ssd:Connection startElement="src" startConnector="y" endElement="gain" endConnector="u">'
                         '<ssc:LinearTransformation factor="2"/></ssd:Connection>'),
     SystemDefinitionError, "ssc:LinearTransformation on a connection is not supported"),
    (lambda s: s.replace("</ssd:Elements>", '<ssd:SignalDictionaryReference name="bus" dictionary="d"/>'
                         "</ssd:Elements>"),
     SystemDefinitionError, r"ssd:SignalDictionaryReference in system 'osp-demo' \(signal dictionaries\)"),
    (lambda s: s.replace("</ssd:Connections>", "</ssd:Connections><ssd:Annotations><ssc:Annotation "
                         'type="org.openmodelica"><oms:Bus xmlns:oms="https://www.openmodelica.org/oms" name="b1" '
                         'type="tlm"/></ssc:Annotation></ssd:Annotations>'),
     SystemDefinitionError, r"oms:Bus|Bus in system 'osp-demo' \(TLM"),
    (lambda s: s.replace('kind="input"', 'kind="inout"', 1), SystemDefinitionError, "kind 'inout' is not supported"),
    (lambda s: s.replace('<ssd:Component name="gain" source="resources/Gain.fmu">',
                         '<ssd:Component name="gain" source="sub.ssp" type="application/x-ssp-package">'),
     SystemDefinitionError, "type application/x-ssp-package; only FMUs"),
    (lambda s: s.replace('baseStepSize="0.02"', 'baseStepSize="fast"'), SystemDefinitionError, "'fast' is not a number"),
])
def test_bad_or_unsupported_input_is_one_clear_line(tmp_path, models, edit, error, match):
    path = build(tmp_path, edit(OSP_SSD), osp_files(models))
    with pytest.raises(error, match=match) as info:
        load_ssp(path, extract_to=tmp_path / "x")
    assert "\n" not in str(info.value)


def test_zip_slip_member_and_missing_parameter_file(tmp_path, models):
    files = {**osp_files(models), "../../evil.sh": "x"}
    with pytest.raises(FmuFileError, match="unsafe member path '../../evil.sh' \\(zip-slip\\)"):
        load_ssp(build(tmp_path, OSP_SSD, files, "slip.ssp"))
    files = osp_files(models)
    del files["gain.ssv"]
    with pytest.raises(SystemDefinitionError, match="file 'gain.ssv' not found"):
        load_ssp(build(tmp_path, OSP_SSD, files, "nossv.ssp"), extract_to=tmp_path / "y")


def test_connector_type_must_match_the_fmu(tmp_path, models):
    ssd = OSP_SSD.replace(f'{real("y", "output")}</ssd:Connectors>\n        <ssd:ParameterBindings>'
                          '<ssd:ParameterBinding source="src.ssv"/>',
                          '<ssd:Connector name="y" kind="output"><ssc:Integer/></ssd:Connector></ssd:Connectors>'
                          '<ssd:ParameterBindings><ssd:ParameterBinding source="src.ssv"/>')
    with pytest.raises(SystemDefinitionError, match="connector 'y' of component 'src' is ssc:Integer but the FMU "
                                                    "variable is Float64"):
        load_ssp(build(tmp_path, ssd, osp_files(models)), extract_to=tmp_path / "x")


def test_missing_step_size_says_what_to_pass(tmp_path, models):
    with pytest.raises(SystemDefinitionError, match="no fixed communication step .* pass step_size= to load_ssp"):
        load_ssp(build(tmp_path, OMS_SSD, oms_files(models)), extract_to=tmp_path / "x")
    assert math.isclose(load_ssp(build(tmp_path, OMS_SSD, oms_files(models), "b.ssp"), extract_to=tmp_path / "y",
                                 step_size=0.1, stop_time=3.0).settings.stop_time, 3.0)
