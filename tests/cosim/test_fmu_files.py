"""Missing, corrupt, unsafe, wrong-platform and model-exchange-only FMUs give clear errors."""

from __future__ import annotations

import re

import pytest

from cosim.errors import FmuFileError
from cosim.fmu_file import FmuFile
from cosim.system import System


def test_missing_file(tmp_path):
    with pytest.raises(FmuFileError, match="does not exist"):
        FmuFile.open(tmp_path / "nope.fmu")


def test_corrupt_file(tmp_path, gemseo_dir):
    bad = tmp_path / "cut.fmu"
    bad.write_bytes((gemseo_dir / "ramp.fmu").read_bytes()[:5000])
    with pytest.raises(FmuFileError, match="not a valid zip archive"):
        FmuFile.open(bad)


def test_crc_corrupt_member(tmp_path, gemseo_dir):
    data = bytearray((gemseo_dir / "ramp.fmu").read_bytes())
    # flip bytes inside a compressed member
    mid = len(data) // 2
    data[mid:mid + 10] = bytes(b ^ 0xFF for b in data[mid:mid + 10])
    bad = tmp_path / "flipped.fmu"
    bad.write_bytes(bytes(data))
    with pytest.raises(FmuFileError, match="corrupt|not a valid zip|modelDescription"):
        FmuFile.open(bad)


@pytest.mark.parametrize("member", ["../evil.txt", "resources/../../evil.txt", "/etc/evil", "C:/evil.txt", "a\\..\\..\\b"])
def test_zip_slip_refused(tmp_path, gemseo_dir, fmu_surgery, member):
    rewrite, _ = fmu_surgery
    bad = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "slip.fmu", extra={member: b"x"})
    with pytest.raises(FmuFileError, match="zip-slip"):
        FmuFile.open(bad)
    assert not (tmp_path.parent / "evil.txt").exists()


def test_model_exchange_only_accepted_and_no_interface_refused(tmp_path, gemseo_dir, fmu_surgery):
    rewrite, _ = fmu_surgery
    me = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "me.fmu",
                 xml=lambda t: re.sub(r"<CoSimulation.*?</CoSimulation>", "", t, flags=re.S))
    fmu = FmuFile.open(me)
    assert fmu.interfaces == ("model-exchange",)
    checked = System("s", 0.01, 1.0).add_fmu("m", str(me)).check()
    assert checked.drives["m"].interface == "model-exchange" and checked.drives["m"].me.solver == "cvode"
    none = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "none.fmu",
                   xml=lambda t: re.sub(r"<(CoSimulation|ModelExchange).*?</\1>", "", t, flags=re.S))
    with pytest.raises(FmuFileError, match="offers no FMI interface at all.*co-simulation and model-exchange"):
        FmuFile.open(none)
    with pytest.raises(FmuFileError, match="^instance 'm': FMU .*offers no FMI interface"):
        System("s", 0.01, 1.0).add_fmu("m", str(none)).check()


@pytest.mark.parametrize("header,kind", [(b"MZ\x90\x00" + b"\x00" * 60, "Windows DLL"),
                                         (b"\x7fELF\x01\x01\x01" + b"\x00" * 60, "32-bit"),
                                         (b"\x7fELF\x02\x01\x01" + b"\x00" * 11 + b"\xb7\x00" + b"\x00" * 40, "machine type 0xb7")])
def test_wrong_platform_binary(tmp_path, gemseo_dir, fmu_surgery, header, kind):
    rewrite, _ = fmu_surgery
    bad = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "arm.fmu", members={"binaries/linux64/ramp.so": header})
    with pytest.raises(FmuFileError, match=f"{kind}.*wrong-platform"):
        FmuFile.open(bad)


def test_no_binary_for_platform(tmp_path, gemseo_dir, fmu_surgery):
    import zipfile

    src = gemseo_dir / "ramp.fmu"
    dst = tmp_path / "winonly.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            name = info.filename.replace("binaries/linux64/ramp.so", "binaries/win64/ramp.dll")
            zout.writestr(name, zin.read(info.filename))
    with pytest.raises(FmuFileError, match=r"no binary for this platform \(linux64\); binaries for: win64"):
        FmuFile.open(dst)


def test_checksum_and_fmi_versions(gemseo_dir):
    f2 = FmuFile.open(gemseo_dir / "ramp.fmu")
    f3 = FmuFile.open(gemseo_dir / "FMU3Model.fmu")
    assert f2.fmi_version == 2 and f3.fmi_version == 3
    import hashlib

    assert f2.sha256 == hashlib.sha256((gemseo_dir / "ramp.fmu").read_bytes()).hexdigest()
    # FMI 2 types are mapped to the FMI 3 names
    assert f2.variables["out"].type == "Float64"
    assert f3.variables["int32"].type == "Int32"
