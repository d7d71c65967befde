"""The staleness check shared by the product models and the test models: a built FMU's generated
files (model description, C header and variable table, build description) and its model sources
must equal a fresh generation from the model folder's ``variables.toml``."""

from __future__ import annotations

import zipfile
from pathlib import Path

from fmus import codegen
from fmus.build import source_files
from fmus.variable_table import load_table


def assert_matches_a_fresh_generation(fmu: Path, folder: Path, fmi: int, tmp_path: Path) -> None:
    """Fail, naming the file, when ``fmu`` (built from ``folder`` for ``fmi``) holds a stale file."""
    table = load_table(folder / "variables.toml")
    fresh = {name: path.read_text() for name, path in codegen.generate(
        table, fmi, source_files(folder, fmi), tmp_path).items()}
    with zipfile.ZipFile(fmu) as archive:
        assert archive.read("modelDescription.xml").decode() == fresh["modelDescription.xml"]
        for name in ("variables.h", "variables_table.c", "buildDescription.xml"):
            assert archive.read(f"sources/{name}").decode() == fresh[name], name
        for path in folder.iterdir():
            if path.suffix in (".c", ".h"):
                assert archive.read(f"sources/{path.name}") == path.read_bytes(), path.name
