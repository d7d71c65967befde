"""The built-in systems shipped in ``cosim/systems/*.toml``."""

from __future__ import annotations

from pathlib import Path

from cosim.errors import SystemDefinitionError
from cosim.system import System
from cosim.system_toml import load_system

SYSTEMS_DIR = Path(__file__).parent / "systems"


def available_systems() -> list[str]:
    """Names of the built-in systems (``flexlink1dof``, ``flexlink2dof``)."""
    return sorted(p.stem for p in SYSTEMS_DIR.glob("*.toml"))


def system_path(name: str) -> Path:
    """Path of built-in system ``name``."""
    path = SYSTEMS_DIR / f"{name}.toml"
    if not path.is_file():
        raise SystemDefinitionError(
            f"no built-in system '{name}'; built-in systems: {', '.join(available_systems())}"
        )
    return path


def builtin_system(name: str, fmi: int | None = None, check: bool = False) -> System:
    """Load built-in system ``name``; ``fmi`` = 2 or 3 selects the FMI version of every FMU."""
    system = load_system(system_path(name), check=False)
    if fmi is not None:
        for comp in system.components.values():
            comp.fmi = fmi
    if check:
        system.check()
    return system
