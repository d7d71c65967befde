"""The FMU build: archive layout, exported symbols, staleness of generated files, source FMUs
compiled by fmpy, the FMU lookup/cache (fmus.path) and the CLI."""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, simulate_fmu

import fmus
from fmus import fmu_cache
from fmus.build import build_fmu, discover_models, model_dir
from fmus.errors import FmuBuildError, FmuNotFoundError

from generation_check import assert_matches_a_fresh_generation
from probe_model import write_probe_model
from fmu_harness import MODEL_FMI

ROOT = Path(__file__).resolve().parents[2]
fmus_dir = Path(fmus.__file__).resolve().parent
PLATFORM = {2: "linux64", 3: "x86_64-linux"}


@pytest.fixture(scope="module")
def passthrough(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("passthrough")
    return {
        "fmi2": build_fmu("Passthrough", 2, out),
        "fmi3": build_fmu("Passthrough", 3, out),
        "source2": build_fmu("Passthrough", 2, out, source=True),
        "source3": build_fmu("Passthrough", 3, out, source=True),
    }


def test_output_layout_and_archive_contents(passthrough: dict[str, Path]) -> None:
    assert passthrough["fmi2"].parts[-2:] == ("fmi2", "Passthrough.fmu")
    assert passthrough["source3"].parts[-3:] == ("source", "fmi3", "Passthrough.fmu")
    for fmi in (2, 3):
        names = set(zipfile.ZipFile(passthrough[f"fmi{fmi}"]).namelist())
        assert f"binaries/{PLATFORM[fmi]}/Passthrough.so" in names
        assert {"modelDescription.xml", "sources/buildDescription.xml", "sources/model.c",
                "sources/instance.c", f"sources/fmi{fmi}Functions.c", "sources/variables.h",
                "sources/variables_table.c", "documentation/METHOD.md"} <= names
        assert not any(n.startswith("sources/fmi2Functions.h") or n.startswith("sources/fmi3Functions.h")
                       for n in names), "FMI headers must come from fmpy, not be copied"
        source_names = set(zipfile.ZipFile(passthrough[f"source{fmi}"]).namelist())
        assert not any(n.startswith("binaries/") for n in source_names)
        assert "sources/buildDescription.xml" in source_names


def _exported(library: Path) -> list[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(library)], capture_output=True, text=True,
                         check=True).stdout
    return [line.split()[-1] for line in out.splitlines() if line.split()[1:2] == ["T"]]


@pytest.mark.skipif(shutil.which("nm") is None, reason="nm (binutils) not installed")
def test_only_unprefixed_fmi_symbols_are_exported(passthrough: dict[str, Path], tmp_path: Path) -> None:
    for fmi in (2, 3):
        unzip = Path(extract(str(passthrough[f"fmi{fmi}"]), unzipdir=tmp_path / f"x{fmi}"))
        symbols = _exported(unzip / "binaries" / PLATFORM[fmi] / "Passthrough.so")
        assert f"fmi{fmi}DoStep" in symbols
        assert all(s.startswith(f"fmi{fmi}") for s in symbols), [s for s in symbols if not s.startswith("fmi")]


@pytest.mark.parametrize("model, fmi", MODEL_FMI)
def test_built_fmu_matches_a_fresh_generation(model: str, fmi: int, built_fmu, tmp_path: Path) -> None:
    """Fails when any generated file in a built FMU is stale with respect to its table/sources."""
    assert_matches_a_fresh_generation(built_fmu(model, fmi), model_dir(model), fmi, tmp_path)
    with zipfile.ZipFile(built_fmu(model, fmi)) as archive:
        for name in archive.namelist():
            if name.startswith("sources/numerics/"):
                current = fmus_dir / name.removeprefix("sources/")
                assert archive.read(name) == current.read_bytes(), name


def test_no_generated_files_in_the_source_tree() -> None:
    for model in discover_models():
        for name in ("variables.h", "variables_table.c", "modelDescription.xml"):
            assert not (model_dir(model) / name).exists(), f"{model}/{name} must be generated into the build dir"


def _compile_with_fmpy(fmu: Path, tmp: Path) -> Path:
    from fmpy.build import build_platform_binary

    unzip = tmp / f"{fmu.stem}-{fmu.parent.name}"
    extract(str(fmu), unzipdir=unzip)
    build_platform_binary(unzip.resolve())  # what `fmpy compile` runs; wants an absolute path
    return unzip


@pytest.mark.parametrize("model", discover_models())
def test_source_fmu_compiles_with_fmpy_and_simulates(model: str, tmp_path: Path) -> None:
    versions = (2, 3) if model == "Passthrough" else (3,)
    for fmi in versions:
        source_fmu = build_fmu(model, fmi, tmp_path / "out", source=True)
        unzip = _compile_with_fmpy(source_fmu, tmp_path)
        library = unzip / "binaries" / PLATFORM[fmi] / f"{model}.so"
        assert library.is_file()
        if shutil.which("nm"):
            assert f"fmi{fmi}DoStep" in _exported(library)  # unprefixed (DISABLE_PREFIX)
        compiled = simulate_fmu(str(unzip), stop_time=0.1, output_interval=0.01)
        reference = simulate_fmu(str(fmus.path(model, fmi)), stop_time=0.1, output_interval=0.01)
        for name in reference.dtype.names:
            if reference[name].dtype.kind == "f":
                assert np.all(np.isfinite(compiled[name]))
                np.testing.assert_allclose(compiled[name], reference[name], rtol=1e-9, atol=1e-12,
                                           err_msg=f"{model} FMI {fmi}: {name}")


def test_unknown_model_lists_the_available_ones() -> None:
    with pytest.raises(FmuNotFoundError) as info:
        fmus.path("NoSuchModel", fmi=2)
    assert isinstance(info.value, LookupError)
    assert "Passthrough" in str(info.value) and "NoSuchModel" in str(info.value)
    with pytest.raises(FmuNotFoundError, match="expected 2 or 3"):
        fmus.path("Passthrough", fmi=4)


def test_available_lists_buildable_models() -> None:
    names = fmus.available()
    assert "Passthrough" in names and names == sorted(names)


def test_env_dir_takes_precedence(passthrough: dict[str, Path], monkeypatch: pytest.MonkeyPatch,
                                  tmp_path: Path) -> None:
    monkeypatch.setenv(fmu_cache.ENV_FMU_DIR, str(passthrough["fmi2"].parents[1]))
    assert fmus.path("Passthrough", 2) == passthrough["fmi2"]
    monkeypatch.setenv(fmu_cache.ENV_FMU_DIR, str(tmp_path))
    with pytest.raises(FmuNotFoundError, match="has no fmi3/Passthrough.fmu"):
        fmus.path("Passthrough", 3)


def test_cache_build_once_and_reuse(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(fmu_cache.ENV_FMU_DIR, raising=False)
    monkeypatch.setenv(fmu_cache.ENV_CACHE_DIR, str(tmp_path / "cache"))
    monkeypatch.setattr(fmu_cache, "BUILT_DIR", tmp_path / "no-package-data")
    first = fmus.path("Passthrough", 3)
    assert first.is_relative_to(tmp_path / "cache") and fmu_cache.source_fingerprint()[:20] in str(first)
    stamp = first.stat().st_mtime_ns
    assert fmus.path("Passthrough", 3) == first and first.stat().st_mtime_ns == stamp


def test_parallel_processes_share_one_build(tmp_path: Path) -> None:
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import fmus; "
            "print(fmus.path('Passthrough', 2))")
    env = {"FLEXLINK_CACHE_DIR": str(tmp_path / "cache"), "PATH": __import__("os").environ["PATH"],
           "HOME": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", code, str(ROOT)], stdout=subprocess.PIPE, text=True, env=env)
             for _ in range(3)]
    outputs = {p.communicate(timeout=300)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs)
    assert len(outputs) == 1
    path = Path(outputs.pop())
    assert zipfile.ZipFile(path).testzip() is None
    assert not list(path.parent.glob("*.partial"))


def test_stale_package_data_is_ignored(passthrough: dict[str, Path], monkeypatch: pytest.MonkeyPatch,
                                       tmp_path: Path) -> None:
    built = tmp_path / "_built"
    (built / "fmi2").mkdir(parents=True)
    shutil.copy2(passthrough["fmi2"], built / "fmi2" / "Passthrough.fmu")
    monkeypatch.delenv(fmu_cache.ENV_FMU_DIR, raising=False)
    monkeypatch.setattr(fmu_cache, "BUILT_DIR", built)
    (built / fmu_cache.FINGERPRINT_FILE).write_text(fmu_cache.source_fingerprint() + "\n")
    assert fmus.path("Passthrough", 2) == built / "fmi2" / "Passthrough.fmu"
    (built / fmu_cache.FINGERPRINT_FILE).write_text("0" * 64 + "\n")
    assert fmus.path("Passthrough", 2) != built / "fmi2" / "Passthrough.fmu"


def test_fingerprint_covers_model_sources(tmp_path: Path) -> None:
    copy = tmp_path / "fmus"
    for f in fmu_cache.source_files():
        target = copy / f.relative_to(fmu_cache.PACKAGE_DIR)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, target)
    before = fmu_cache.source_fingerprint(copy)
    assert before == fmu_cache.source_fingerprint()
    (copy / "models" / "Passthrough" / "model.c").write_text("/* changed */\n", encoding="utf-8")
    assert fmu_cache.source_fingerprint(copy) != before


def test_missing_cmake_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import fmus.build as build

    monkeypatch.setattr(build.shutil, "which", lambda name: None)
    with pytest.raises(FmuBuildError, match="cmake was not found on PATH.*install it"):
        build_fmu("Passthrough", 2, tmp_path)


def test_compiler_errors_are_reported(tmp_path: Path) -> None:
    write_probe_model(tmp_path / "models", model_c='#include "model.h"\nthis is not C;\n')
    with pytest.raises(FmuBuildError) as info:
        build_fmu("Probe", 2, tmp_path / "out", models_dir=tmp_path / "models")
    assert "Probe: compilation failed" in str(info.value) and "model.c" in str(info.value)
    assert not list((tmp_path / "out").rglob("*.fmu"))


def test_warnings_are_errors(tmp_path: Path) -> None:
    from probe_model import PROBE_MODEL

    write_probe_model(tmp_path / "models", model_c=PROBE_MODEL + "\nstatic int unused_function(void) { return 1; }\n")
    with pytest.raises(FmuBuildError, match="unused"):
        build_fmu("Probe", 3, tmp_path / "out", models_dir=tmp_path / "models")


def test_model_without_model_c_is_skipped(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    folder = write_probe_model(tmp_path / "models")
    (folder / "model.c").unlink()
    with caplog.at_level(logging.WARNING, logger="fmus.build"):
        assert discover_models(tmp_path / "models") == []
    assert "skipping model Probe" in caplog.text
    with pytest.raises(FmuNotFoundError, match="has no model.c yet"):
        build_fmu("Probe", 2, tmp_path / "out", models_dir=tmp_path / "models")


def test_cli_build_and_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from flexlink.cli import main

    assert main(["fmus", "build", "--out", str(tmp_path), "--fmi", "3", "--model", "Passthrough"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(tmp_path / "fmi3" / "Passthrough.fmu")]
    assert main(["fmus", "list"]) == 0
    listing = capsys.readouterr().out
    assert "Passthrough\tFMI 2" in listing and "Passthrough\tFMI 3" in listing
    assert main(["fmus", "build", "--out", str(tmp_path), "--model", "Nope"]) == 1


def test_simulated_passthrough_output_equals_input(passthrough: dict[str, Path]) -> None:
    signal = np.array([(0.0, 1.0), (0.5, 2.0), (1.0, 3.0)], dtype=[("time", float), ("u", float)])
    for fmi in (2, 3):
        result = simulate_fmu(str(passthrough[f"fmi{fmi}"]), input=signal, output=["y"], stop_time=1.0)
        expected = np.interp(result["time"], signal["time"], signal["u"])
        # fmpy applies the input at the start of each step; y = u with direct feedthrough
        assert np.max(np.abs(result["y"] - expected)) < 2.0 * 1e-3 + 1e-12
        assert all(math.isfinite(y) for y in result["y"])
