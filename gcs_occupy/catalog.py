"""The missions shipped inside the package, reachable by name.

Every command that takes a mission (``occupy run``, ``occupy assess``, ``occupy sim``,
``occupy plot --mission``) reads an existing file as given, and otherwise a bare name
(``paper_6_3``, or ``paper_6_3.toml``) as the shipped mission of that name; ``occupy missions``
lists them. They are package data (``gcs_occupy/missions/*.toml``, found through
:mod:`importlib.resources`), so an installed wheel flies them as the checkout does, where
``missions/`` is a link to the same folder: one copy of each file.
"""

from __future__ import annotations

import atexit
import contextlib
import tomllib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from .mission import MissionError

SHIPPED_FOLDER = "missions"  # inside the gcs_occupy package
SUFFIX = ".toml"

# A package imported from a zip has no files to hand the fleet's process: extracted copies
# live until this process exits. On a file system (every pip install) nothing is copied.
_extracted = contextlib.ExitStack()
atexit.register(_extracted.close)


@dataclass(frozen=True)
class ShippedMission:
    name: str  # what to type: the file's name without .toml
    path: Path
    description: str  # the file's [mission] description, else its first comment, else ""


def _folder() -> Traversable:
    return resources.files(__package__ or "gcs_occupy") / SHIPPED_FOLDER


def _as_path(item: Traversable) -> Path:
    return item if isinstance(item, Path) else _extracted.enter_context(resources.as_file(item))


def _describe(text: str) -> str:
    try:
        table = tomllib.loads(text).get("mission", {})
    except tomllib.TOMLDecodeError:
        table = {}
    description = table.get("description") if isinstance(table, dict) else None
    if isinstance(description, str) and description.strip():
        return description.strip()
    for line in text.splitlines():
        if line.startswith("#") and line.lstrip("#").strip():
            return line.lstrip("#").strip()
    return ""


def shipped_missions() -> list[ShippedMission]:
    """The shipped missions, by name."""
    folder = _folder()
    if not folder.is_dir():
        return []
    items = sorted((item for item in folder.iterdir()
                    if item.is_file() and item.name.endswith(SUFFIX)), key=lambda i: i.name)
    return [ShippedMission(name=item.name.removesuffix(SUFFIX), path=_as_path(item),
                           description=_describe(item.read_text(encoding="utf-8")))
            for item in items]


def resolve_mission(given: str | Path) -> Path:
    """The file a mission argument names: the path itself when it exists (or has a folder in
    it: reading it then says why it cannot be read), else the shipped mission of that name.

    Raises :class:`MissionError` (one line, the known names) for a name nobody ships.
    """
    path = Path(given)
    if path.exists() or path.parent != Path("."):
        return path
    name = path.name.removesuffix(SUFFIX)
    shipped = shipped_missions()
    for mission in shipped:
        if mission.name == name:
            return mission.path
    known = ", ".join(m.name for m in shipped) or "none"
    raise MissionError(f"{given}: no such file, nor a shipped mission (shipped: {known}; "
                       f"see occupy missions)")


def mission_lines() -> list[str]:
    """``occupy missions``: one line per shipped mission: name, file, description."""
    shipped = shipped_missions()
    width = max((len(m.name) for m in shipped), default=0)
    return [f"{m.name:<{width}}  {m.path}  {m.description}".rstrip() for m in shipped]
