"""``+experiment=NAME`` for every command: a preset applies the keys the command knows.

The presets of ``conf/experiment/`` are written for ``train`` and ``sweep``: they pick groups
(``override /backbone: mobilenet``) and set keys of sections (``dagger``, ``perception``) that
other commands do not have, so Hydra alone refuses ``imitcli drive +experiment=smoke``. For a
command that lacks some of a preset's groups or keys, the preset is replaced by the overrides it
makes that the command knows, placed before the user's own (which win over a preset either way),
and one line on stderr names the keys it cannot use. A preset the command knows entirely is left
to Hydra as it is. A preset's ``hydra:`` settings (the grid of a sweep) count for ``imitcli
sweep`` only and are never named.
"""

from __future__ import annotations

import dataclasses
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from imitcli.config import SCHEMAS
from imitcli.paths import conf_dir

PRESET = "+experiment="
# How the note names each schema's command.
COMMAND_NAMES = {"deploy_train": "deploy --train"}


def apply_presets(command: str, args: list[str], log: Callable[[str], None] | None = None) -> list[str]:
    """``args`` with each ``+experiment=NAME`` the command cannot take whole replaced by the
    overrides of it that the command knows (first, so the user's overrides still win)."""
    front: list[str] = []
    rest: list[str] = []
    for arg in args:
        path = conf_dir() / "experiment" / f"{arg[len(PRESET) :]}.yaml"
        if not arg.startswith(PRESET) or not path.is_file():  # an unknown preset: Hydra lists the known ones
            rest.append(arg)
            continue
        known, unused = preset_overrides(command, yaml.safe_load(path.read_text()) or {})
        if not unused:
            rest.append(arg)
            continue
        front.extend(known)
        name = COMMAND_NAMES.get(command, command)
        (log or _stderr)(f"note: {arg}: imitcli {name} has no {', '.join(unused)}; the preset's other keys apply")
    return [*front, *rest]


def preset_overrides(command: str, preset: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(the overrides of ``preset`` that ``command`` knows, the groups and keys it does not)."""
    groups = command_groups(command)
    known: list[str] = []
    unused: list[str] = []
    for entry in preset.get("defaults", []):
        for key, value in entry.items() if isinstance(entry, dict) else [(str(entry), None)]:
            group = key.removeprefix("override").strip().lstrip("/")
            if key.startswith("override") and group in groups:
                known.append(f"{group}={value}")
            else:
                unused.append(f"{group} (group)")
    schema = SCHEMAS[command]
    for key, value in _leaves({k: v for k, v in preset.items() if k not in ("defaults", "hydra")}):
        if _has_key(schema, key):
            known.append(f"{key}={render(value)}")
        else:  # a whole section the command lacks is named once, as section.*
            section = key.split(".", 1)[0]
            name = f"{section}.*" if "." in key and not _has_key(schema, section) else key
            unused.extend([name] if name not in unused else [])
    return known, unused


def command_groups(command: str) -> set[str]:
    """The config groups in the defaults list of ``conf/<command>.yaml``."""
    data = yaml.safe_load(Path(conf_dir() / f"{command}.yaml").read_text()) or {}
    groups: set[str] = set()
    for entry in data.get("defaults", []):
        if isinstance(entry, dict):
            groups.update(str(k).lstrip("/") for k in entry)
    return groups


def _leaves(data: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for key, value in data.items():
        if isinstance(value, dict) and value:
            out.extend(_leaves(value, f"{prefix}{key}."))
        else:
            out.append((f"{prefix}{key}", value))
    return out


def _has_key(schema: type, dotted: str) -> bool:
    """Whether the schema dataclass has the (nested) field ``dotted``."""
    kind: Any = schema
    for part in dotted.split("."):
        if not dataclasses.is_dataclass(kind):
            return False
        fields = {f.name for f in dataclasses.fields(kind)}
        if part not in fields:
            return False
        kind = typing.get_type_hints(kind)[part]
    return True


def render(value: Any) -> str:
    """A YAML value as Hydra's override grammar writes it."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ",".join(render(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{render(v)}" for k, v in value.items()) + "}"
    text = str(value).replace("\\", "\\\\").replace("'", "\\'")
    return f"'{text}'"


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)
