"""The layering rules of docs/architecture.md, checked on the source (not by convention).

``controller`` never imports ``cosim`` or ``hil`` (a control law sees measured signals and time only, so
it runs unchanged on hardware); ``cosim`` never imports ``hil``; ``fmus`` imports none of the Python
layers above it. Any layer may read ``flexlink.__version__``; none imports the command line
(``flexlink.cli``), which sits on top of everything.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "controller": {"cosim", "hil", "campaigns", "flexlink.cli"},
    "cosim": {"hil", "campaigns", "flexlink.cli"},
    "fmus": {"cosim", "controller", "hil", "campaigns", "flexlink.cli"},
    "hil": {"campaigns", "flexlink.cli"},
}


def imported_modules(path: Path) -> set[str]:
    """Absolute module names imported by one Python file, with every parent package.

    ``from cosim.master import Master`` yields ``{"cosim", "cosim.master"}``, so a rule can name a
    whole package (``cosim``) or one module (``flexlink.cli``).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for module in modules:
            parts = module.split(".")
            names.update(".".join(parts[: i + 1]) for i in range(len(parts)))
    return names


def layer_files(layer: str) -> list[Path]:
    return sorted((ROOT / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_does_not_import_upper_layers(layer: str) -> None:
    offenders = []
    for path in layer_files(layer):
        bad = imported_modules(path) & FORBIDDEN[layer]
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not offenders, "layering violated:\n" + "\n".join(offenders)


def test_checker_sees_a_violation(tmp_path: Path) -> None:
    """The checker itself must catch an import, or the test above could never fail."""
    sample = tmp_path / "sample.py"
    sample.write_text("import os\nfrom cosim.master import Master\nimport hil.link as l\nfrom flexlink import cli\n")
    found = imported_modules(sample)
    assert {"cosim", "cosim.master", "hil", "hil.link", "os", "flexlink.cli"} <= found
    assert found & FORBIDDEN["controller"] == {"cosim", "hil", "flexlink.cli"}
