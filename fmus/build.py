"""Build the FMUs: generate, stage sources, compile with CMake, package ``.fmu`` archives.

One model folder ``fmus/models/<Name>/`` (``variables.toml``, ``model_state.h``, ``model.c``,
``METHOD.md``, optional ``resources/``) plus the shared runtime ``fmus/runtime/`` and the shared
numerics ``fmus/numerics/`` yield an FMI 2.0 and an FMI 3.0 FMU (co-simulation and/or model
exchange, as ``[model] interfaces`` says; a table with FMI-3-only features builds for FMI 3 only).

The staged ``sources/`` folder is what gets compiled *and* what ships in the FMU, so a source FMU
(``source=True``: no binaries) rebuilds with ``fmpy compile`` exactly as we built it. Layout of the
staged folder (flat, plus ``numerics/``)::

    sources/instance.c, instance.h, variable_table.h, model.h, fmi{2,3}Functions.c, ...  (runtime)
    sources/model.c, model_state.h, *.c, *.h                                        (model folder)
    sources/variables.h, variables_table.c                                          (generated)
    sources/numerics/...                                                            (fmus/numerics)
    sources/buildDescription.xml

Include shared numerics from model code as ``#include "numerics/<file>.h"``.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import tempfile
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from fmus import codegen
from fmus.errors import FmuBuildError, FmuNotFoundError
from fmus.variable_table import PACKAGE_DIR, ModelTable, load_table

logger = logging.getLogger(__name__)

MODELS_DIR = PACKAGE_DIR / "models"
RUNTIME_DIR = PACKAGE_DIR / "runtime"
NUMERICS_DIR = PACKAGE_DIR / "numerics"
CMAKE_DIR = PACKAGE_DIR  # fmus/CMakeLists.txt

#: Runtime C sources compiled into every FMU (plus the interface sources of its FMI version).
RUNTIME_SOURCES = ("instance.c", "values.c", "fmu_state.c")
#: Runtime files staged into every FMU (plus the interface sources).
RUNTIME_FILES = ("model.h", "instance.h", "variable_table.h", "fmi3_prelude.h") + RUNTIME_SOURCES
#: The FMI interface sources of each version.
INTERFACE_SOURCES = {2: ("fmi2Functions.c",), 3: ("values_fmi3.c", "fmi3Functions.c", "fmi3Unsupported.c")}
#: Added to the sources of models with model exchange.
MODEL_EXCHANGE_SOURCES = {2: ("model_exchange.c", "fmi2ModelExchange.c"),
                          3: ("model_exchange.c", "fmi3ModelExchange.c")}
#: Every runtime source and header (model files must not reuse these names).
ALL_RUNTIME_FILES = frozenset(RUNTIME_FILES) | {f for v in INTERFACE_SOURCES.values() for f in v} | {
    f for v in MODEL_EXCHANGE_SOURCES.values() for f in v}
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)  # fixed timestamps: identical inputs give identical archives
FMI_VERSIONS = (2, 3)


def fmi_headers_dir() -> Path:
    """fmpy's folder of FMI 2.0 / 3.0 headers (``fmpy/c-code``); never copied into the repo.

    Raises
    ------
    FmuBuildError
        If fmpy is not installed or has no headers.
    """
    try:
        import fmpy
    except ImportError as exc:  # pragma: no cover - fmpy is a dependency
        raise FmuBuildError("fmpy is not installed: it provides the FMI headers; run `pip install fmpy`") from exc
    path = Path(fmpy.__file__).resolve().parent / "c-code"
    for header in ("fmi2Functions.h", "fmi3Functions.h"):
        if not (path / header).is_file():
            raise FmuBuildError(f"{path / header} is missing: reinstall fmpy (`pip install --force-reinstall fmpy`)")
    return path


def _platform_dir(fmi_version: int) -> str:
    import fmpy

    return fmpy.platform if fmi_version == 2 else fmpy.platform_tuple


def _library_suffix() -> str:
    import fmpy

    return fmpy.sharedLibraryExtension


def _check_version(fmi_version: int) -> int:
    if fmi_version not in FMI_VERSIONS:
        raise FmuBuildError(f"fmi_version = {fmi_version!r}: expected 2 or 3")
    return fmi_version


# ---- discovery ---------------------------------------------------------------------------------


def model_folders(models_dir: Path | None = None) -> dict[str, Path]:
    """Every folder of ``models_dir`` with a ``variables.toml`` (built or not), by name."""
    root = Path(models_dir) if models_dir else MODELS_DIR
    if not root.is_dir():
        return {}
    return {p.parent.name: p.parent for p in sorted(root.glob("*/variables.toml"))}


def discover_models(models_dir: Path | None = None) -> list[str]:
    """Names of the buildable models: a ``variables.toml`` and a ``model.c``.

    A folder without ``model.c`` (still being written) is skipped with a warning.
    """
    names = []
    for name, folder in model_folders(models_dir).items():
        if (folder / "model.c").is_file():
            names.append(name)
        else:
            logger.warning("skipping model %s: %s has no model.c yet", name, folder)
    return names


def model_dir(model: str, models_dir: Path | None = None) -> Path:
    """Folder of ``model``; :class:`FmuNotFoundError` listing the available models if unknown."""
    folders = model_folders(models_dir)
    if model not in folders:
        raise FmuNotFoundError(
            f"unknown model {model!r}: available models are {', '.join(sorted(folders)) or '(none)'}"
        )
    folder = folders[model]
    if not (folder / "model.c").is_file():
        raise FmuNotFoundError(f"model {model!r} has no model.c yet ({folder}): it cannot be built")
    return folder


# ---- source staging ----------------------------------------------------------------------------


@dataclass(frozen=True)
class StagedSources:
    """The ``sources/`` folder of an FMU: where it is and which C files to compile."""

    root: Path
    c_files: tuple[str, ...]  # relative to root, in compile order


def _model_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in (".c", ".h"))


_INCLUDE_RE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.MULTILINE)


def _numerics_files(folder: Path) -> list[Path]:
    """The files of ``fmus/numerics`` the model in ``folder`` uses.

    Found by following ``#include "numerics/<file>.h"`` from the model's files (and includes
    inside numerics, relative to the including file); for every header used, the ``.c`` file
    of the same stem is compiled too. Unused numerics code is neither compiled nor shipped.
    """
    if not NUMERICS_DIR.is_dir():
        return []
    pending = [p for p in _model_files(folder)]
    seen: set[Path] = set()
    used: set[Path] = set()
    while pending:
        current = pending.pop()
        if current in seen:
            continue
        seen.add(current)
        for name in _INCLUDE_RE.findall(current.read_text(encoding="utf-8", errors="replace")):
            candidates = [NUMERICS_DIR.parent / name]
            if current.is_relative_to(NUMERICS_DIR):
                candidates.append(current.parent / name)
            for candidate in candidates:
                candidate = candidate.resolve()
                if candidate.is_file() and candidate.is_relative_to(NUMERICS_DIR.resolve()):
                    used.add(candidate)
                    pending.append(candidate)
                    implementation = candidate.with_suffix(".c")
                    if candidate.suffix == ".h" and implementation.is_file():
                        used.add(implementation)
                        pending.append(implementation)
    return sorted(used)


def runtime_sources(table: ModelTable, fmi_version: int) -> list[str]:
    """The runtime C files of ``table``'s FMU for ``fmi_version`` (model exchange adds its own)."""
    files = [*RUNTIME_SOURCES, *INTERFACE_SOURCES[fmi_version]]
    if table.model_exchange:
        files += MODEL_EXCHANGE_SOURCES[fmi_version]
    return files


def source_files(folder: Path, fmi_version: int, table: ModelTable | None = None) -> list[str]:
    """The C files of the FMU of the model in ``folder``, relative to ``sources/``."""
    table = load_table(Path(folder) / "variables.toml") if table is None else table
    files = runtime_sources(table, fmi_version)
    files += [p.name for p in _model_files(folder) if p.suffix == ".c"]
    files += [p.relative_to(NUMERICS_DIR.resolve().parent).as_posix()
              for p in _numerics_files(folder) if p.suffix == ".c"]
    files.append("variables_table.c")
    return files


def stage_sources(table: ModelTable, folder: Path, fmi_version: int, work_dir: Path) -> tuple[StagedSources, Path]:
    """Generate and copy everything the FMU is compiled from into ``work_dir/sources``.

    Returns the staged sources and the generated ``modelDescription.xml``.
    """
    root = Path(work_dir) / "sources"
    root.mkdir(parents=True, exist_ok=True)
    clashes = {p.name for p in _model_files(folder)} & (ALL_RUNTIME_FILES | {"variables.h", "variables_table.c"})
    if clashes:
        raise FmuBuildError(
            f"{table.name}: model files {sorted(clashes)} clash with runtime/generated files: rename them")
    table.check_fmi_version(fmi_version)
    for name in dict.fromkeys(RUNTIME_FILES + tuple(runtime_sources(table, fmi_version))):
        shutil.copy2(RUNTIME_DIR / name, root / name)
    for path in _model_files(folder):
        shutil.copy2(path, root / path.name)
    for path in _numerics_files(folder):
        target = root / path.relative_to(NUMERICS_DIR.resolve().parent)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
    c_files = source_files(folder, fmi_version, table)
    generated = codegen.generate(table, fmi_version, c_files, Path(work_dir) / "generated")
    for name in ("variables.h", "variables_table.c", "buildDescription.xml"):
        shutil.copy2(generated[name], root / name)
    return StagedSources(root=root, c_files=tuple(c_files)), generated["modelDescription.xml"]


# ---- compilation -------------------------------------------------------------------------------


def _cmake() -> str:
    cmake = shutil.which("cmake")
    if not cmake:
        raise FmuBuildError(
            "cmake was not found on PATH: it is needed to compile the FMUs; install it "
            "(`apt-get install cmake` or `pip install cmake`) or use prebuilt FMUs via FLEXLINK_FMU_DIR")
    return cmake


def _run(command: Sequence[str], what: str, model: str) -> None:
    logger.debug("running %s", " ".join(command))
    try:
        result = subprocess.run(command, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise FmuBuildError(f"{model}: cannot run {command[0]} ({exc}): install it or fix PATH") from exc
    if result.returncode != 0:
        output = (result.stdout + result.stderr).strip().splitlines()
        tail = "\n".join(output[-40:])
        raise FmuBuildError(f"{model}: {what} failed (exit status {result.returncode}):\n{tail}")


def compile_library(model: str, staged: StagedSources, build_dir: Path) -> Path:
    """Compile the staged sources into ``build_dir/lib/<model><ext>`` with CMake.

    Raises
    ------
    FmuBuildError
        If cmake or a C compiler is missing or the compilation fails (with the compiler output).
    """
    cmake = _cmake()
    if not (shutil.which("cc") or shutil.which("gcc") or shutil.which("clang") or os.environ.get("CC")):
        raise FmuBuildError(
            f"{model}: no C compiler found (cc, gcc or clang): install one (`apt-get install gcc`)")
    build_dir = Path(build_dir)
    lib_dir = build_dir / "lib"
    definitions = [f"{name}={value}" for name, value in codegen.PREPROCESSOR_DEFINITIONS]
    sources = [(staged.root / f).as_posix() for f in staged.c_files]
    includes = [staged.root.as_posix(), fmi_headers_dir().as_posix()]
    _run([cmake, "-S", CMAKE_DIR.as_posix(), "-B", (build_dir / "cmake").as_posix(),
          "-DCMAKE_BUILD_TYPE=Release", f"-DFLX_MODEL={model}", f"-DFLX_SOURCES={';'.join(sources)}",
          f"-DFLX_INCLUDE_DIRS={';'.join(includes)}", f"-DFLX_DEFINITIONS={';'.join(definitions)}",
          f"-DFLX_OUTPUT_DIR={lib_dir.as_posix()}"], "CMake configuration", model)
    _run([cmake, "--build", (build_dir / "cmake").as_posix(), "--config", "Release"], "compilation", model)
    library = lib_dir / f"{model}{_library_suffix()}"
    if not library.is_file():
        raise FmuBuildError(f"{model}: the build finished but {library} is missing")
    return library


# ---- packaging ---------------------------------------------------------------------------------


def _zip_add(archive: zipfile.ZipFile, path: Path, name: str) -> None:
    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    archive.writestr(info, Path(path).read_bytes())


def _tree(root: Path) -> Iterable[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def output_path(model: str, fmi_version: int, out_dir: Path, *, source: bool = False) -> Path:
    """Where :func:`build_fmu` writes: ``out_dir/[source/]fmi{2,3}/<model>.fmu``."""
    base = Path(out_dir) / "source" if source else Path(out_dir)
    return base / f"fmi{fmi_version}" / f"{model}.fmu"


def build_fmu(model: str, fmi_version: int, out_dir: Path, *, source: bool = False,
              models_dir: Path | None = None) -> Path:
    """Build one FMU.

    Parameters
    ----------
    model
        Model name (folder under ``fmus/models/``).
    fmi_version
        2 or 3.
    out_dir
        Root of the output tree; the FMU goes to ``out_dir/fmi{v}/<model>.fmu`` or, with
        ``source=True``, ``out_dir/source/fmi{v}/<model>.fmu``.
    source
        Build a source FMU (sources + buildDescription, no binaries) that ``fmpy compile``
        turns into a binary FMU on another platform.
    models_dir
        Folder of model folders (default ``fmus/models``; tests use their own).

    Returns
    -------
    Path
        The written ``.fmu``.

    Raises
    ------
    FmuNotFoundError
        Unknown model or model without ``model.c``.
    VariableTableError
        Invalid ``variables.toml``, or FMI 2 asked for a table with FMI-3-only features.
    FmuBuildError
        Missing tools, compiler errors, I/O errors.
    """
    _check_version(fmi_version)
    folder = model_dir(model, models_dir)
    table = load_table(folder / "variables.toml")
    table.check_fmi_version(fmi_version)
    target = output_path(model, fmi_version, out_dir, source=source)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"flexlink-{model}-fmi{fmi_version}-") as tmp:
        work = Path(tmp)
        staged, description = stage_sources(table, folder, fmi_version, work)
        library = None if source else compile_library(model, staged, work / "build")
        partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
        try:
            with zipfile.ZipFile(partial, "w") as archive:
                _zip_add(archive, description, "modelDescription.xml")
                if library is not None:
                    _zip_add(archive, library, f"binaries/{_platform_dir(fmi_version)}/{library.name}")
                for path in _tree(staged.root):
                    _zip_add(archive, path, f"sources/{path.relative_to(staged.root).as_posix()}")
                for doc in ("METHOD.md", "README.md"):
                    if (folder / doc).is_file():
                        _zip_add(archive, folder / doc, f"documentation/{doc}")
                if (folder / "resources").is_dir():
                    for path in _tree(folder / "resources"):
                        _zip_add(archive, path, f"resources/{path.relative_to(folder / 'resources').as_posix()}")
            os.replace(partial, target)
        except OSError as exc:
            raise FmuBuildError(f"{model}: cannot write {target}: {exc}") from exc
        finally:
            if partial.exists():
                partial.unlink()
    logger.info("built %s", target)
    return target


def build_all(out_dir: Path, *, fmi_versions: Sequence[int] = FMI_VERSIONS, source: bool = False,
              models: Sequence[str] | None = None, models_dir: Path | None = None) -> list[Path]:
    """Build every discovered model (or ``models``) for each of ``fmi_versions``.

    Models without ``model.c`` are skipped with a warning (see :func:`discover_models`).

    Returns
    -------
    list of Path
        The written ``.fmu`` files, model-major order.
    """
    names = list(models) if models else discover_models(models_dir)
    return [build_fmu(name, v, out_dir, source=source, models_dir=models_dir)
            for name in names for v in fmi_versions]
