"""setuptools hook: ``pip install .`` compiles the FMUs into the wheel's ``fmus/_built/`` and the
master's C step kernel into ``cosim/_built/``.

All metadata lives in ``pyproject.toml``; this file only extends ``build_py``: after the Python
files are copied, it copies every FMU build input (runtime, models, numerics, CMake file, unit
table) into the build tree, builds all FMUs for FMI 2.0 and 3.0 with ``fmus.build.build_all``
and records the sources' fingerprint, so ``fmus.path()`` can tell whether the installed FMUs
match the installed sources; then it compiles ``cosim/kernel/step_kernel.c`` with warnings as
errors (``cosim.kernel_build.compile_kernel``). Needs cmake and a C compiler (clear error otherwise).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


class BuildPyWithFmus(build_py):
    """``build_py`` that also builds the FMUs into ``<build_lib>/fmus/_built``."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # editable installs build FMUs on demand (fmus.path) from the source tree
        sys.path.insert(0, str(ROOT))
        try:
            from fmus import fmu_cache
            from fmus.build import build_all
        finally:
            sys.path.pop(0)
        package_src = ROOT / "fmus"
        package_dst = Path(self.build_lib) / "fmus"
        for source in fmu_cache.source_files(package_src):
            target = package_dst / source.relative_to(package_src)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
        built = package_dst / "_built"
        if built.exists():
            shutil.rmtree(built)
        paths = build_all(built, fmi_versions=(2, 3))
        (built / fmu_cache.FINGERPRINT_FILE).write_text(fmu_cache.source_fingerprint(package_dst) + "\n")
        for p in paths:
            self.announce(f"built {p}", level=2)
        sys.path.insert(0, str(ROOT))
        try:
            from cosim.kernel_build import compile_kernel
        finally:
            sys.path.pop(0)
        kernel_dst = Path(self.build_lib) / "cosim"
        (kernel_dst / "kernel").mkdir(parents=True, exist_ok=True)
        for name in ("step_kernel.c", "step_kernel.h"):
            shutil.copy2(ROOT / "cosim" / "kernel" / name, kernel_dst / "kernel" / name)
        kernel_built = kernel_dst / "_built"
        if kernel_built.exists():
            shutil.rmtree(kernel_built)
        library = compile_kernel(kernel_built, source_dir=kernel_dst / "kernel")
        self.announce(f"built {library}", level=2)


setup(cmdclass={"build_py": BuildPyWithFmus})
