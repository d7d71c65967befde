"""Fixtures of the cosim tests: third-party FMUs (gemseo-fmu wheel) and FMU-archive surgery."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

#: Where the gemseo-fmu wheel is cached; CI pre-downloads it with
#: ``pip download --no-deps "gemseo-fmu==3.1.*" -d ~/.cache/flexlink-cosim/fixtures``.
FIXTURE_CACHE = Path(os.environ.get("FLEXLINK_FIXTURE_CACHE", Path.home() / ".cache" / "flexlink-cosim" / "fixtures"))


@pytest.fixture(scope="session")
def gemseo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder with the linux FMI 2.0 CS FMUs (OpenModelica) and the pythonfmu3 FMU of gemseo-fmu."""
    wheels = sorted(FIXTURE_CACHE.glob("gemseo_fmu-3.1.*-py3-none-any.whl"))
    if not wheels:
        FIXTURE_CACHE.mkdir(parents=True, exist_ok=True)
        proc = subprocess.run(
            [sys.executable, "-m", "pip", "download", "--no-deps", "gemseo-fmu==3.1.*", "-d", str(FIXTURE_CACHE)],
            capture_output=True, text=True, timeout=300,
        )
        wheels = sorted(FIXTURE_CACHE.glob("gemseo_fmu-3.1.*-py3-none-any.whl"))
        if proc.returncode != 0 or not wheels:
            pytest.skip(f"cannot download the gemseo-fmu wheel (third-party FMU fixtures): {proc.stderr[-300:]}")
    out = tmp_path_factory.mktemp("gemseo")
    with zipfile.ZipFile(wheels[-1]) as whl:
        for name in whl.namelist():
            if name.startswith("gemseo_fmu/problems/fmu_files/linux/") and name.endswith(".fmu"):
                (out / Path(name).name).write_bytes(whl.read(name))
    return out


def rewrite_fmu(src: Path, dst: Path, xml=None, members: dict[str, bytes] | None = None,
                extra: dict[str, bytes] | None = None) -> Path:
    """Copy an FMU archive, editing modelDescription.xml (``xml(text) -> text``), replacing
    members and adding raw extra members (any name, even unsafe ones)."""
    members = members or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml" and xml is not None:
                data = xml(data.decode()).encode()
            if info.filename in members:
                data = members[info.filename]
            zout.writestr(info.filename, data)
        for name, data in (extra or {}).items():
            zout.writestr(zipfile.ZipInfo(name), data)
    return dst


def set_unit(text: str, variable: str, unit: str, base: str = "") -> str:
    """Give ``variable`` the unit ``unit`` (declared in UnitDefinitions with ``base`` attributes)."""
    text = re.sub(rf'(name="{re.escape(variable)}"[^>]*>\s*<Real)', rf'\1 unit="{unit}"', text, count=1)
    unitdef = f'<Unit name="{unit}">' + (f"<BaseUnit {base}/>" if base else "") + "</Unit>"
    if "<UnitDefinitions>" in text:
        return text.replace("<UnitDefinitions>", "<UnitDefinitions>" + unitdef, 1)
    return re.sub(r"(<ModelVariables)", f"<UnitDefinitions>{unitdef}</UnitDefinitions>\n\\1", text, count=1)


@pytest.fixture
def fmu_surgery():
    """The `rewrite_fmu` and `set_unit` helpers."""
    return rewrite_fmu, set_unit


@pytest.fixture(scope="session")
def lowpass_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A third-party first-order low-pass FMU built with pythonfmu (FMI 2.0 CS, needs libpython)."""
    pytest.importorskip("pythonfmu", reason="pythonfmu is not installed (test extra)")
    out = tmp_path_factory.mktemp("pythonfmu")
    script = Path(__file__).parent / "fixtures" / "LowPass.py"
    proc = subprocess.run(
        [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    fmu = out / "LowPass.fmu"
    if proc.returncode != 0 or not fmu.is_file():
        pytest.fail(f"pythonfmu build failed: {proc.stdout[-500:]} {proc.stderr[-500:]}")
    return fmu


@pytest.fixture(params=["kernel", "python"])
def both_engines(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run the test on the C step kernel and again on the Python path (``FLEXLINK_KERNEL``).

    The two engines implement every master behaviour twice (the Python path is the kernel's
    reference); a module marked ``pytestmark = pytest.mark.usefixtures("both_engines")`` checks
    each behaviour on both, so a regression in either is seen. ``Master(kernel=...)`` given
    explicitly in a test still wins.
    """
    monkeypatch.setenv("FLEXLINK_KERNEL", "on" if request.param == "kernel" else "off")
    return request.param
