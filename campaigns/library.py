"""The built-in campaigns shipped in ``campaigns/builtin/*.toml`` (``flexlink campaign list``)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from campaigns.errors import CampaignSpecError
from campaigns.parameters import suggest
from campaigns.spec import CampaignSpec

BUILTIN_DIR = Path(__file__).parent / "builtin"


def builtin_names() -> list[str]:
    """Names of the built-in campaigns."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def builtin_path(name: str) -> Path:
    """File of built-in campaign ``name``."""
    path = BUILTIN_DIR / f"{name}.toml"
    if not path.is_file():
        names = builtin_names()
        raise CampaignSpecError(f"no built-in campaign '{name}'{suggest(name, names)}; built-in campaigns: "
                                f"{', '.join(names)}")
    return path


def builtin_description(name: str) -> str:
    """The ``description`` of a built-in campaign."""
    data = tomllib.loads(builtin_path(name).read_text())
    return str(data.get("campaign", {}).get("description", ""))


def load_campaign(file_or_name: str | Path, reduced: bool = False) -> CampaignSpec:
    """A campaign from a TOML file path or a built-in name."""
    text = str(file_or_name)
    path = Path(text).expanduser()
    if path.is_file():
        return CampaignSpec.load(path, reduced=reduced)
    if text.endswith(".toml") or "/" in text:
        raise CampaignSpecError(f"campaign file {text} does not exist; built-in campaigns: "
                                f"{', '.join(builtin_names())}")
    return CampaignSpec.load(builtin_path(text), reduced=reduced)
