"""The layering rules of docs/architecture.md, checked on the source (not by convention).

``controller`` never imports ``cosim`` or ``hil`` (a control law sees measured signals and time only, so
it runs unchanged on hardware); ``cosim`` never imports ``hil``; ``fmus`` imports none of the Python
layers above it; ``campaigns`` sits on cosim, controller and hil. Any layer may read
``flexlink.__version__``; none imports the command line (``flexlink.cli``), which sits on top of
everything and is the only module of ``flexlink`` that imports the layers. Dynamic imports count:
``importlib.import_module("cosim.master")`` and ``__import__("cosim")`` with a literal name are
checked like ``import`` statements.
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
    "campaigns": {"flexlink.cli"},
    "flexlink": {"cosim", "controller", "hil", "campaigns", "fmus"},
}
#: Files a layer rule does not apply to (the command line assembles every layer's sub-commands).
EXEMPT = {Path("flexlink") / "cli.py"}

_DYNAMIC = {"import_module", "__import__"}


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
        elif isinstance(node, ast.Call) and _called_name(node.func) in _DYNAMIC and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            modules = [node.args[0].value]
        else:
            continue
        for module in modules:
            parts = module.split(".")
            names.update(".".join(parts[: i + 1]) for i in range(len(parts)))
    return names


def _called_name(func: ast.expr) -> str:
    """``import_module`` for ``importlib.import_module(...)`` or ``import_module(...)``."""
    if isinstance(func, ast.Attribute):
        return func.attr
    if isinstance(func, ast.Name):
        return func.id
    return ""


def layer_files(layer: str) -> list[Path]:
    return sorted(p for p in (ROOT / layer).rglob("*.py") if p.relative_to(ROOT) not in EXEMPT)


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


def test_checker_sees_dynamic_imports(tmp_path: Path) -> None:
    sample = tmp_path / "dynamic.py"
    sample.write_text("import importlib\nfrom importlib import import_module\n"
                      "m = importlib.import_module('cosim.master')\nh = import_module('hil')\n"
                      "c = __import__('campaigns.runner')\nname = 'x'\nother = importlib.import_module(name)\n")
    found = imported_modules(sample)
    assert {"cosim", "cosim.master", "hil", "campaigns", "campaigns.runner"} <= found
    assert found & FORBIDDEN["controller"] == {"cosim", "hil", "campaigns"}


def test_every_layer_has_a_rule() -> None:
    """A new top-level package must get a rule here (or the checks would silently skip it)."""
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests", "tools", "bench"}
    assert packages <= set(FORBIDDEN), f"packages without a layer rule: {sorted(packages - set(FORBIDDEN))}"
