"""SSP import/export: a system loaded from SSP runs bit-identically to the same system from TOML."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.ssp import export_ssp, load_ssp
from cosim.system import System


def _q(t):
    return [0.8 * np.sin(3.0 * t), 0.5 * np.sin(2.0 * t) + 0.3]


def test_ssp_roundtrip_bit_identical_robot(tmp_path):
    pytest.importorskip("fmus")
    from cosim.scenario import default_system

    toml_system = default_system()           # built-in TOML + Fig. 9 start values
    toml_system.settings.algorithm = "jacobi"
    ssp = export_ssp(toml_system, tmp_path / "robot.ssp")
    ssp_system = load_ssp(ssp, extract_to=tmp_path / "x")
    assert list(ssp_system.components) == list(toml_system.components)
    assert ssp_system.components["sg1"].start == toml_system.components["sg1"].start
    assert ssp_system.measured == toml_system.measured and ssp_system.commands == toml_system.commands
    assert ssp_system.settings.algorithm == "jacobi" and ssp_system.settings.step_size == 0.002
    results = []
    for s in (toml_system, ssp_system):
        with Master(s) as m:
            results.append(m.run(OpenLoopPort(["q1", "q2"], _q, list(s.measured)), duration=1.0))
    assert results[0].columns == results[1].columns
    assert np.array_equal(results[0].data, results[1].data)
    # other tools can read it: fmpy validates it against the SSP 1.0 schema
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp), validate=True)
    assert [e.name for e in ssd.system.elements] == list(toml_system.components)


def test_bare_ssd_with_third_party_fmus(tmp_path, gemseo_dir):
    s = (System("ms", 0.01, 1.0).add_fmu("s1", gemseo_dir / "MassSpringSubSystem1.fmu", start={"k1": 2.0})
         .add_fmu("s2", gemseo_dir / "MassSpringSubSystem2.fmu")
         .connect("s1.x1", "s2.x1").connect("s2.x2", "s1.x2").record("s1.x1", "s2.x2"))
    ssp = export_ssp(s, tmp_path / "ms.ssp")
    folder = tmp_path / "unpacked"
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(folder)
    from_ssd = load_ssp(folder / "SystemStructure.ssd")
    with Master(s) as a, Master(from_ssd) as b:
        ra, rb = a.run(), b.run()
    assert np.array_equal(ra.data, rb.data) and np.ptp(ra["s1.x1"]) > 0.01


def test_unsafe_or_broken_ssp(tmp_path):
    bad = tmp_path / "slip.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("SystemStructure.ssd", "<x/>")
        zf.writestr("../evil.fmu", "x")
    with pytest.raises(FmuFileError, match="zip-slip"):
        load_ssp(bad)
    notxml = tmp_path / "a.ssd"
    notxml.write_text("<ssd:Sys")
    with pytest.raises(SystemDefinitionError, match="not valid XML"):
        load_ssp(notxml)
    other = tmp_path / "b.ssd"
    other.write_text("<root/>")
    with pytest.raises(SystemDefinitionError, match="not an SSP 1.0"):
        load_ssp(other)


def test_model_exchange_options_and_loops_travel_through_ssp(tmp_path, gemseo_dir):
    s = (System("me", 0.01, 0.5, loops="solve", loop_tolerance=1e-9)
         .add_fmu("s1", gemseo_dir / "MassSpringSubSystem1.fmu", interface="model-exchange", solver="cvode",
                  method="adams", rtol=1e-7)
         .add_fmu("s2", gemseo_dir / "MassSpringSubSystem2.fmu", interface="co-simulation", step_size=0.005)
         .connect("s1.x1", "s2.x1").connect("s2.x2", "s1.x2").record("s1.x1", "s2.x2"))
    ssp = export_ssp(s, tmp_path / "me.ssp")
    back = load_ssp(ssp, extract_to=tmp_path / "x")
    assert back.components["s1"].options == {"interface": "model-exchange", "solver": "cvode", "method": "adams",
                                             "rtol": 1e-7}
    assert back.components["s2"].options == {"interface": "co-simulation", "step_size": 0.005}
    assert back.settings.loops == "solve" and back.settings.loop_tolerance == 1e-9
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(ssp), validate=True)  # still valid SSP 1.0
    with Master(s, fmu_logging=False) as a, Master(back, fmu_logging=False) as b:
        assert np.array_equal(a.run().data, b.run().data)
