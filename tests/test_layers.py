"""The layering rules of docs/architecture.md, checked on the source (not by convention).

``controller`` never imports ``cosim`` or ``hil`` (a control law sees measured signals and time only, so
it runs unchanged on hardware); ``cosim`` never imports ``hil``; ``fmus`` imports none of the Python
layers above it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "controller": {"cosim", "hil", "campaigns", "flexlink"},
    "cosim": {"hil", "campaigns", "flexlink"},
    "fmus": {"cosim", "controller", "hil", "campaigns", "flexlink"},
    "hil": {"campaigns", "flexlink"},
}


def imported_top_levels(path: Path) -> set[str]:
    """Top-level package names imported by one Python file (absolute imports only)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def layer_files(layer: str) -> list[Path]:
    return sorted((ROOT / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_does_not_import_upper_layers(layer: str) -> None:
    offenders = []
    for path in layer_files(layer):
        bad = imported_top_levels(path) & FORBIDDEN[layer]
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not offenders, "layering violated:\n" + "\n".join(offenders)


def test_checker_sees_a_violation(tmp_path: Path) -> None:
    """The checker itself must catch an import, or the test above could never fail."""
    sample = tmp_path / "sample.py"
    sample.write_text("import os\nfrom cosim.master import Master\nimport hil.link as l\n")
    assert {"cosim", "hil", "os"} <= imported_top_levels(sample)
