"""The missions, vehicles and campaigns that travel with the package: found by name from any directory.

The one copy of each file is the source tree's ``missions/*.yaml``,
``configs/vehicles/*.yaml`` and ``campaigns/*.yaml``. A wheel (``pip install .``) carries them as package
data under ``gameflight/shipped/`` in the same layout (``setup.py`` copies them at
build time), so a shipped mission's ``vehicle: ../configs/vehicles/quad_690g.yaml``
resolves there too. An editable install or a checkout reads the source tree itself.

- :func:`shipped_root`: the folder holding ``missions/`` and ``configs/vehicles/``.
- :func:`shipped_missions`, :func:`shipped_vehicles`: what is there (name, description, file).
- :func:`find_mission`: a mission argument (a path, or the bare name of a shipped mission) -> its file.
- :func:`shipped_vehicle`: a bare vehicle name -> its shipped file, or None.
- :func:`shipped_campaigns`, :func:`find_campaign`: the same for campaigns (``gameflight campaign viviani_uncertain``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import yaml

from gameflight.errors import MissionError

__all__ = [
    "ShippedFile",
    "shipped_root",
    "shipped_missions",
    "shipped_vehicles",
    "shipped_vehicle",
    "find_mission",
    "shipped_campaigns",
    "find_campaign",
    "is_bare_name",
]

_PACKAGE = Path(__file__).resolve().parents[1]  # gameflight/
MISSIONS_DIR = "missions"
VEHICLES_DIR = "configs/vehicles"
CAMPAIGNS_DIR = "campaigns"


@dataclass(frozen=True)
class ShippedFile:
    """A shipped mission or vehicle: its name (the file's stem), its description, its file."""

    name: str
    description: str
    path: Path


def shipped_root() -> Optional[Path]:
    """The folder with ``missions/`` and ``configs/vehicles/``: the wheel's package data, else the source tree.

    None when neither is there (a package installed without its data).
    """
    inside = _PACKAGE / "shipped"
    if (inside / MISSIONS_DIR).is_dir():
        return inside
    tree = _PACKAGE.parent  # an editable install or a checkout: gameflight/ beside missions/ and configs/
    if (tree / MISSIONS_DIR).is_dir() and (tree / VEHICLES_DIR).is_dir() and (tree / "pyproject.toml").is_file():
        return tree
    return None


def _listing(sub: str) -> list[ShippedFile]:
    root = shipped_root()
    if root is None:
        return []
    out = []
    for path in sorted((root / sub).glob("*.yaml")):
        out.append(ShippedFile(path.stem, _description(path), path))
    return out


def _description(path: Path) -> str:
    """The file's ``description:``, else its leading comment block (vehicle files have no description key)."""
    try:
        text = path.read_text(encoding="utf-8")
        data = yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return ""
    if isinstance(data, dict) and isinstance(data.get("description"), str) and data["description"]:
        return data["description"]
    block = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        block.append(line.lstrip("#").strip())
    return " ".join(block)


def shipped_missions() -> list[ShippedFile]:
    """The shipped missions, by name."""
    return _listing(MISSIONS_DIR)


def shipped_vehicles() -> list[ShippedFile]:
    """The shipped vehicle files, by name."""
    return _listing(VEHICLES_DIR)


def shipped_campaigns() -> list[ShippedFile]:
    """The shipped campaigns, by name."""
    return _listing(CAMPAIGNS_DIR)


def is_bare_name(text: str) -> bool:
    """Whether ``text`` is a bare name (``viviani``, ``viviani.yaml``): no folder, nothing else."""
    return bool(text) and "/" not in text and "\\" not in text and text not in (".", "..")


def shipped_vehicle(name: str) -> Optional[Path]:
    """The shipped vehicle file called ``name`` (no folder, no suffix), or None."""
    if not is_bare_name(name) or name.endswith((".yaml", ".yml")):
        return None
    root = shipped_root()
    if root is None:
        return None
    path = root / VEHICLES_DIR / f"{name}.yaml"
    return path if path.is_file() else None


def _find(arg: str | Path, sub: str) -> Optional[Path]:
    path = Path(arg)
    text = str(arg)
    if path.exists():
        return path
    if is_bare_name(text):
        stem = text[: -len(path.suffix)] if path.suffix in (".yaml", ".yml") else text
        root = shipped_root()
        if root is not None:
            cand = root / sub / f"{stem}.yaml"
            if cand.is_file():
                return cand
    return None


def find_campaign(arg: str | Path) -> Path:
    """The campaign file an argument names: an existing path, else a shipped campaign's bare name
    (``viviani_uncertain``); :class:`~gameflight.errors.MissionError` (exit 2) naming the shipped ones."""
    found = _find(arg, CAMPAIGNS_DIR)
    if found is not None:
        return found
    names = ", ".join(c.name for c in shipped_campaigns()) or "none installed"
    raise MissionError(
        f"campaign file not found: {str(arg)!r} is neither a file nor a shipped campaign "
        f"(shipped: {names}; `gameflight missions` lists them)",
        file=str(arg),
    )


def find_mission(arg: str | Path) -> tuple[Path, bool]:
    """The mission file an argument names, and whether it was found by name among the shipped ones.

    An existing path is that file (``missions/viviani.yaml``, ``./mine.yaml``). Otherwise a
    bare name (``viviani``, ``viviani.yaml``) is a shipped mission. Anything else is
    :class:`~gameflight.errors.MissionError` (exit 2) naming the shipped missions.
    """
    found = _find(arg, MISSIONS_DIR)
    if found is not None:
        return found, found != Path(arg)  # _find returns an existing path as given, a shipped one from the package
    names = ", ".join(m.name for m in shipped_missions()) or "none installed"
    raise MissionError(
        f"mission file not found: {str(arg)!r} is neither a file nor a shipped mission "
        f"(shipped: {names}; `gameflight missions` lists them)",
        file=str(arg),
    )
