"""Fixtures of the FMU tests: every buildable model x FMI version, and a probe model.

The built models are discovered (folders with ``variables.toml`` and ``model.c``), so models
added by other work are covered automatically. FMUs come from :func:`fmus.path` (the per-user
cache, built once under a file lock). The probe model ``Probe`` is written into a temporary
folder: it exercises every type, bound kind and failure path of the runtime.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import fmus
from fmus.build import build_fmu
from probe_model import write_probe_model


@pytest.fixture(scope="session")
def probe_models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A models folder holding only the probe model."""
    root = tmp_path_factory.mktemp("probe-models")
    write_probe_model(root)
    return root


@pytest.fixture(scope="session")
def probe_fmus(probe_models_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """The probe model built for FMI 2 and 3: ``{2: path, 3: path}``."""
    out = tmp_path_factory.mktemp("probe-fmus")
    return {v: build_fmu("Probe", v, out, models_dir=probe_models_dir) for v in (2, 3)}


@pytest.fixture(scope="session")
def built_fmu():
    """``built_fmu(model, fmi)`` -> path of the built FMU (via :func:`fmus.path`)."""
    return fmus.path
