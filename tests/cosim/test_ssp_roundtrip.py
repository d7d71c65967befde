"""Round trips keep every start value (every type our systems use) and every connection:
TOML -> SSP -> TOML, SSP (another tool's layout) -> our master -> SSP, and the FMI 3 types."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.builtin import builtin_system, system_path
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.ssp import PARAMETER_SET_NAME, export_ssp, load_ssp
from cosim.system import System
from cosim.system_toml import dump_system, load_system, system_to_dict

pytest.importorskip("fmus")


def _without_fmus(data: dict) -> dict:
    """System TOML data without the FMU locations (built-in names become archive paths)."""
    out = {k: v for k, v in data.items()}
    out["fmus"] = {name: {k: v for k, v in t.items() if k not in ("fmu", "fmi")} for name, t in data["fmus"].items()}
    return out


@pytest.mark.parametrize("name", ["flexlink2dof", "flexlink1dof"])
@pytest.mark.parametrize("open_loop", [False, True])
def test_toml_ssp_toml_keeps_everything(tmp_path, name, open_loop):
    original = load_system(system_path(name), check=False)
    back = load_ssp(export_ssp(original, tmp_path / "x.ssp", open_loop=open_loop), extract_to=tmp_path / "x")
    a, b = system_to_dict(original), system_to_dict(back)
    assert _without_fmus(b) == _without_fmus(a)
    for comp in original.components.values():   # exact values and Python types (int stays int, bool bool)
        assert [(k, v, type(v)) for k, v in back.components[comp.name].start.items()] == \
               [(k, v, type(v)) for k, v in comp.start.items()]
    # and the TOML written from the SSP loads and runs like the original
    again = load_system(dump_system(back, tmp_path / "again.toml"))
    held = {"flexlink2dof": [0.6, -0.3], "flexlink1dof": [0.6]}[name]
    results = []
    for s in (original, again):
        with Master(s) as m:
            results.append(m.run(OpenLoopPort(list(s.commands), lambda t: held, list(s.measured)), duration=0.2))
    assert np.array_equal(results[0].data, results[1].data)


def test_default_scenario_disturbances_and_held_commands(tmp_path):
    from cosim.scenario import default_system

    s = default_system()       # Fig. 9 on sg1: Int32, Boolean and Float64 start values
    path = export_ssp(s, tmp_path / "fig9.ssp", open_loop=True, commands={"q1": 0.25, "q2": -0.5})
    back = load_ssp(path, extract_to=tmp_path / "x")
    assert back.components["sg1"].start == s.components["sg1"].start
    assert back.components["amp1"].start["u"] == 0.25 and back.components["amp2"].start["u"] == -0.5
    assert back.measured == s.measured and back.commands == s.commands   # from the annotation
    from fmpy.ssp.ssd import read_ssd, read_ssv

    read_ssd(str(path), validate=True)
    pset = read_ssv(str(path), resource=f"resources/{s.name}.ssv", validate=True)
    assert pset.name == PARAMETER_SET_NAME
    assert {p.name: p.value for p in pset.parameters}["sg1.ramp_end"] == "0.045"


def test_system_level_parameter_set_wins(tmp_path):
    """The same values are written twice (system-level .ssv and inline per component); a reader
    applies the higher level last (SSP 1.0), so an edited .ssv takes effect."""
    s = builtin_system("flexlink1dof")
    path = export_ssp(s, tmp_path / "a.ssp")
    edited = tmp_path / "b.ssp"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(edited, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "resources/flexlink1dof.ssv":
                data = data.replace(b'name="sg.kappa">\n      <ssv:Real value="0.5686"',
                                    b'name="sg.kappa">\n      <ssv:Real value="0.75"')
                assert b'"0.75"' in data
            zout.writestr(info, data)
    assert load_ssp(edited, extract_to=tmp_path / "x").components["sg"].start["kappa"] == 0.75


def test_third_party_ssp_through_master_and_back(tmp_path, test_fmu):
    """An SSP in another tool's layout (nested system, root .ssv, parameter connector; see
    test_ssp_import.py) -> our master -> our SSP -> the same system and the same numbers."""
    from test_ssp_import import OMS_SSD, build, oms_files

    models = {name: test_fmu(name, 2) for name in ("Stair", "Gain", "Cosine")}
    first = load_ssp(build(tmp_path, OMS_SSD, oms_files(models)), extract_to=tmp_path / "a", step_size=0.01)
    with Master(first) as m:
        r1 = m.run()
    second = load_ssp(export_ssp(first, tmp_path / "ours.ssp"), extract_to=tmp_path / "b")
    assert {n: c.start for n, c in second.components.items()} == {n: c.start for n, c in first.components.items()}
    assert second.connections == first.connections and second.measured == first.measured
    assert second.recorded == first.recorded and second.settings == first.settings
    with Master(second) as m:
        r2 = m.run()
    assert r1.columns == r2.columns and np.array_equal(r1.data, r2.data)


def test_every_fmi3_type_survives(tmp_path, test_fmu):
    fmu = test_fmu("AllTypes", 3)
    numeric = ["Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
               "Boolean", "Enumeration"]
    start = {"Int64_in": -(2**62) - 7, "UInt64_in": 2**64 - 2, "UInt32_in": 4_200_000_000, "Int8_in": -120,
             "Enumeration_in": "green", "Boolean_in": False, "Float32_in": 0.1, "Float64_in": -0.0,
             "vec_in": [1e300, -0.0, 5e-324], "mat": [[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]], "label": "héllo",
             "blob": "deadbeef00", "UInt16_in": 65000, "Int16_in": -32000}
    s = System("types", 0.1, 0.5).add_fmu("a", fmu, start=start).add_fmu("b", fmu)
    for t in numeric:
        s.connect(f"a.{t}_out", f"b.{t}_in").record(f"b.{t}_out")
    s.connect("a.vec_out", "b.vec_in").record("b.vec_out", "a.mat_out")
    path = export_ssp(s, tmp_path / "types.ssp")
    back = load_ssp(path, extract_to=tmp_path / "x")
    assert back.components["a"].start == start
    assert str(back.components["a"].start["Float64_in"]) == "-0.0"
    assert s.check().starts == back.check().starts
    assert back.connections == s.connections
    with Master(s) as m1, Master(back) as m2:
        r1, r2 = m1.run(), m2.run()
    assert r1.columns == r2.columns and all(np.array_equal(r1[c], r2[c]) for c in r1.columns)
    ssd = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    assert '<ssv:Enumeration value="green" name="Color"' in ssd and '<ssc:Integer' in ssd
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(path), validate=True)


def test_typed_connectors_and_units(tmp_path):
    import xml.etree.ElementTree as ET

    from cosim.ssp import NS

    path = export_ssp(builtin_system("flexlink2dof"), tmp_path / "r.ssp")
    root = ET.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    units = {u.get("name"): u.find("ssc:BaseUnit", NS).attrib for u in root.findall("ssd:Units/ssc:Unit", NS)}
    assert units["N.m"] == {"kg": "1", "m": "2", "s": "-2"} and units["rad"] == {"rad": "1"}
    for c in root.iter(f"{{{NS['ssd']}}}Connector"):
        types = [e for e in c if e.tag.startswith(f"{{{NS['ssc']}}}")]
        assert len(types) == 1, c.get("name")
    plant = root.find("ssd:System/ssd:Elements/ssd:Component[@name='plant']", NS)
    tau1 = plant.find("ssd:Connectors/ssd:Connector[@name='tau1']/ssc:Real", NS)
    assert tau1.get("unit") == "N.m"
    q1 = root.find("ssd:System/ssd:Connectors/ssd:Connector[@name='q1']", NS)
    assert q1.get("kind") == "input" and q1.find("ssc:Real", NS).get("unit") == "V"
    # every link to a system connector omits the system's side (SSP 1.0); open loop has none
    links = root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)
    assert sum(1 for c in links if c.get("startElement") is None or c.get("endElement") is None) == 6
    ol = ET.fromstring(zipfile.ZipFile(export_ssp(builtin_system("flexlink2dof"), tmp_path / "o.ssp",
                                                  open_loop=True)).read("SystemStructure.ssd"))
    assert ol.find("ssd:System/ssd:Connectors", NS) is None
    assert all(c.get("startElement") and c.get("endElement") for c in ol.iter(f"{{{NS['ssd']}}}Connection"))


def test_export_refuses_unknown_held_command(tmp_path):
    from cosim.errors import SystemDefinitionError

    with pytest.raises(SystemDefinitionError, match="held command value for 'q3'"):
        export_ssp(builtin_system("flexlink2dof"), tmp_path / "x.ssp", open_loop=True, commands={"q3": 1.0})
    assert not Path(tmp_path / "x.ssp").exists()
