"""Find a built FMU by model name and FMI version; build it on demand into a per-user cache.

Lookup order of :func:`path`:

1. ``$FLEXLINK_FMU_DIR/fmi{2,3}/<name>.fmu`` when ``FLEXLINK_FMU_DIR`` is set (nothing else is tried);
2. the package data ``fmus/_built/fmi{2,3}/<name>.fmu`` written by ``pip install .``, if its recorded
   source fingerprint equals the fingerprint of the sources present;
3. ``<cache>/<fingerprint>/fmi{2,3}/<name>.fmu``, built on first use under a file lock so that
   parallel test workers build each FMU once. ``<cache>`` is ``$FLEXLINK_CACHE_DIR`` or
   ``$XDG_CACHE_HOME/flexlink-cosim/fmus`` (default ``~/.cache/flexlink-cosim/fmus``).
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fmus.errors import FmuBuildError, FmuNotFoundError
from fmus.variable_table import PACKAGE_DIR

logger = logging.getLogger(__name__)

BUILT_DIR = PACKAGE_DIR / "_built"
FINGERPRINT_FILE = "SOURCE_FINGERPRINT"
ENV_FMU_DIR = "FLEXLINK_FMU_DIR"
ENV_CACHE_DIR = "FLEXLINK_CACHE_DIR"

#: Python modules whose code determines the generated files and the build.
_GENERATOR_MODULES = ("codegen.py", "model_description.py", "model_variables_xml.py", "variable_table.py",
                      "table_checks.py", "fmi_types.py", "build.py")
_SOURCE_SUFFIXES = {".c", ".h", ".toml", ".md", ".txt", ".csv", ".json", ".dat"}


def source_files(package_dir: Path = PACKAGE_DIR) -> list[Path]:
    """Every file that is an input of the FMU build, under ``package_dir`` (the ``fmus`` folder)."""
    files: list[Path] = []
    for folder in ("runtime", "models", "numerics"):
        root = package_dir / folder
        if root.is_dir():
            files += [p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                      and (p.suffix in _SOURCE_SUFFIXES or "resources" in p.parts)]
    files += [package_dir / "units.toml", package_dir / "CMakeLists.txt"]
    files += [package_dir / m for m in _GENERATOR_MODULES]
    return sorted(f for f in files if f.is_file())


def source_fingerprint(package_dir: Path = PACKAGE_DIR) -> str:
    """SHA-256 over every input of the FMU build.

    Covers the model folders, the runtime, the numerics, ``units.toml``, the CMake file, the
    generator modules (all under ``package_dir``) and fmpy's FMI headers. Any change gives a new
    fingerprint, hence a new cache folder: stale FMUs are never returned.
    """
    from fmus.build import fmi_headers_dir

    digest = hashlib.sha256()
    for f in source_files(package_dir):
        digest.update(f.relative_to(package_dir).as_posix().encode() + b"\0")
        digest.update(f.read_bytes() + b"\0")
    headers = fmi_headers_dir()
    for f in sorted(headers.glob("*.h")):
        digest.update(b"fmpy/" + f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()


def available() -> list[str]:
    """Names of the models that can be built (a ``variables.toml`` and a ``model.c``)."""
    from fmus.build import discover_models

    return discover_models()


def cache_root() -> Path:
    """Root folder of the per-user FMU cache."""
    if os.environ.get(ENV_CACHE_DIR):
        return Path(os.environ[ENV_CACHE_DIR])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "flexlink-cosim" / "fmus"


@contextmanager
def _file_lock(lock_path: Path) -> Iterator[None]:
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _check_request(name: str, fmi: int) -> None:
    from fmus.build import model_dir

    if fmi not in (2, 3):
        raise FmuNotFoundError(f"fmi = {fmi!r}: expected 2 or 3")
    model_dir(name)  # FmuNotFoundError listing the available models


def locate(name: str, fmi: int = 2, *, build: bool = True) -> Path | None:
    """The FMU :func:`path` returns; with ``build=False`` ``None`` instead of building it.

    Raises
    ------
    FmuNotFoundError
        As :func:`path`.
    """
    env_dir = os.environ.get(ENV_FMU_DIR)
    if env_dir:
        for candidate in (Path(env_dir) / f"fmi{fmi}" / f"{name}.fmu", Path(env_dir) / f"{name}.fmu"):
            if candidate.is_file():
                return candidate
        raise FmuNotFoundError(
            f"{ENV_FMU_DIR}={env_dir} has no fmi{fmi}/{name}.fmu: build it with "
            f"`flexlink fmus build --out {env_dir}` or unset {ENV_FMU_DIR}")
    _check_request(name, fmi)
    fingerprint = source_fingerprint()

    packaged = BUILT_DIR / f"fmi{fmi}" / f"{name}.fmu"
    recorded = BUILT_DIR / FINGERPRINT_FILE
    if packaged.is_file() and recorded.is_file():
        if recorded.read_text().strip() == fingerprint:
            return packaged
        logger.info("installed %s is stale (sources changed): using the cache", packaged)

    folder = cache_root() / fingerprint[:20]
    target = folder / f"fmi{fmi}" / f"{name}.fmu"
    if target.is_file() or not build:
        return target if target.is_file() else None

    from fmus.build import build_fmu

    with _file_lock(folder / f".{name}-fmi{fmi}.lock"):
        if not target.is_file():  # another process may have built it while we waited
            logger.info("building %s (FMI %d) into %s", name, fmi, folder)
            built = build_fmu(name, fmi, folder)
            if built != target:  # pragma: no cover - layout contract of build_fmu
                raise FmuBuildError(f"build_fmu wrote {built}, expected {target}")
    return target


def path(name: str, fmi: int = 2) -> Path:
    """Path of the built co-simulation FMU of model ``name`` for FMI ``fmi`` (2 or 3).

    Parameters
    ----------
    name
        Model name, e.g. ``"FlexLink2DOF"`` (see :func:`available`).
    fmi
        FMI major version, 2 or 3.

    Returns
    -------
    pathlib.Path
        An existing ``.fmu`` file built from the current sources (built now if needed).

    Raises
    ------
    FmuNotFoundError
        Unknown model (the message lists the available ones), or ``FLEXLINK_FMU_DIR`` is set
        but does not contain the FMU.
    FmuBuildError
        The on-demand build failed (compiler output in the message).
    """
    found = locate(name, fmi, build=True)
    assert found is not None
    return found
