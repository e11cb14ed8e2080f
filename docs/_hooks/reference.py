"""Docs generated from the code at build time, so they cannot drift from it (an mkdocs hook).

A page holds a marker line such as ``<!-- generated: cli -->``; :func:`on_page_markdown` replaces it
with the Markdown that one of the functions below makes:

- ``cli``: every command of the Typer app (``typer.main.get_command``), its usage, arguments and
  options with their help and defaults;
- ``config``: every config group and key of the dataclass schemas in ``imitcli/config.py``, with
  its type, the default that ``conf/`` composes, the schema's range or choices and its description,
  and each group's options in ``conf/``;
- ``benchmarks``: for every benchmark, the rows of the newest full run in ``benchmarks/results/``.

``tests/test_docs.py`` compares the generated text with the app and the schemas.
"""

from __future__ import annotations

import dataclasses
import html
import json
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
MARKER = re.compile(r"^<!-- generated: (\w+) -->$", re.MULTILINE)

# Which imitcli command composes which schema (imitcli.config.SCHEMAS' keys), for the reference.
COMMANDS = {
    "train": "train, sweep (each job)",
    "deploy_train": "deploy --train",
    "drive": "drive",
    "pretrain": "pretrain",
    "describe": "describe",
    "adapt": "adapt",
    "evaluate": "evaluate",
}


def _cell(text: Any) -> str:
    """Text for one cell of a Markdown table (pipes escaped, no line breaks)."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _text(text: Any) -> str:
    """Prose for a table cell: as :func:`_cell`, with ``<`` and ``>`` kept as text, not read as HTML tags."""
    return html.escape(_cell(text), quote=False)


def _type(f: dataclasses.Field[Any]) -> str:
    """A field's annotation as a reader writes it (``str or None``)."""
    typ = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    return f"`{typ.replace(' | ', ' or ')}`"


def _code(value: Any) -> str:
    """A value as inline code in a table cell."""
    text = json.dumps(value) if not isinstance(value, str) else value
    return f"`{_cell(text)}`"


# ----------------------------------------------------------------------------------------------- CLI
def commands() -> list[tuple[str, Any]]:
    """Every command of the app, as (``imitcli name ...``, click command), groups' commands included."""
    import typer.main

    from imitcli.cli import app

    root = typer.main.get_command(app)
    found: list[tuple[str, Any]] = []

    def walk(prefix: str, group: Any) -> None:
        for name, cmd in group.commands.items():
            path = f"{prefix} {name}"
            if hasattr(cmd, "commands"):
                walk(path, cmd)
            else:
                found.append((path, cmd))

    walk("imitcli", root)
    return found


def _param_row(param: Any) -> str:
    # typer carries its own copy of click, so parameters are told apart by their kind, not their class
    if param.param_type_name == "option":
        name = ", ".join(f"`{opt}`" for opt in (*param.opts, *param.secondary_opts))
        kind = "flag" if param.is_flag else "option"
        default = "" if param.default in (None, [], ()) or param.is_flag else _code(param.default)
    else:
        name = f"`{param.name.upper()}`" + (" ..." if param.nargs == -1 else "")
        kind = "argument, required" if param.required else "argument"
        default = ""
    return f"| {name} | {kind} | {default} | {_text(getattr(param, 'help', '') or '')} |"


def _usage(path: str, params: list[Any]) -> str:
    pieces = [path]
    if any(p.param_type_name == "option" for p in params):
        pieces.append("[OPTIONS]")
    for p in params:
        if p.param_type_name == "argument":
            name = p.name.upper()
            if p.nargs == -1:
                pieces.append(f"{name}..." if p.required else f"[{name}]...")
            else:
                pieces.append(name if p.required else f"[{name}]")
    return " ".join(pieces)


def cli_markdown() -> str:
    """The CLI reference: a section per command with its usage and parameters."""
    lines = []
    for path, cmd in commands():
        params = [p for p in cmd.params if p.name != "help"]
        lines += [f"## `{path}`", "", html.escape((cmd.help or "").strip(), quote=False), ""]
        lines += ["```", _usage(path, params), "```", ""]
        if params:
            lines += ["| name | kind | default | help |", "|---|---|---|---|"]
            lines += [_param_row(p) for p in params]
            lines.append("")
    return "\n".join(lines)


# -------------------------------------------------------------------------------------------- config
def _composed(command: str) -> dict[str, Any]:
    """``conf/<command>.yaml`` as Hydra composes it with no overrides (interpolations left as text)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from imitcli.paths import conf_dir

    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3", job_name=f"docs_{command}"):
        cfg = compose(config_name=command)
    data = OmegaConf.to_container(cfg, resolve=False)
    assert isinstance(data, dict)
    data.pop("hydra", None)
    return data


def _allowed(meta: Any) -> str:
    if meta.get("choices") is not None:
        return ", ".join(f"`{c}`" for c in meta["choices"])
    low, high = meta.get("low"), meta.get("high")
    if low is None and high is None:
        return ""
    left = "(" if meta.get("open_low") else "["
    right = ")" if meta.get("open_high") else "]"
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{left}{lo}, {hi}{right}"


def _schema_default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def groups() -> dict[str, tuple[type, list[str]]]:
    """Every config group (a nested schema): its name -> (schema, the commands that compose it)."""
    from imitcli.config import SCHEMAS

    found: dict[str, tuple[type, list[str]]] = {}
    for command, schema in SCHEMAS.items():
        for f in dataclasses.fields(schema):
            value = _schema_default(f)
            if dataclasses.is_dataclass(value):
                cls, used = found.setdefault(f.name, (type(value), []))
                used.append(command)
    return found


def top_level_keys() -> dict[str, list[str]]:
    """Top-level (non-group) keys: key -> the schemas (commands) that have it."""
    from imitcli.config import SCHEMAS

    found: dict[str, list[str]] = {}
    for command, schema in SCHEMAS.items():
        for f in dataclasses.fields(schema):
            if not dataclasses.is_dataclass(_schema_default(f)):
                found.setdefault(f.name, []).append(command)
    return found


def _options(group: str) -> list[str]:
    from imitcli.paths import conf_dir

    folder = conf_dir() / group
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def _key_table(schema: type, composed: dict[str, Any], prefix: str) -> list[str]:
    lines = ["| key | type | default | allowed | description |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(schema):
        schema_value = _schema_default(f)
        value = composed.get(f.name, schema_value)
        default = _code(value)
        if value != schema_value:
            default += f" (schema: {_code(schema_value)})"
        lines.append(
            f"| `{prefix}{f.name}` | {_type(f)} | {default} | {_allowed(f.metadata)} | "
            f"{_text(f.metadata.get('doc', ''))} |"
        )
    return lines


def config_markdown() -> str:
    """The config reference: the top-level keys, then a section per group with every key."""
    from imitcli.config import SCHEMAS

    composed = {command: _composed(command) for command in SCHEMAS}
    lines = ["## Top-level keys", "", "| key | commands | type | default | allowed | description |"]
    lines.append("|---|---|---|---|---|---|")
    for key, used in top_level_keys().items():
        f = next(f for f in dataclasses.fields(SCHEMAS[used[0]]) if f.name == key)
        defaults = {json.dumps(composed[c].get(key, _schema_default(f))) for c in used}
        lines.append(
            f"| `{key}` | {', '.join(COMMANDS[c] for c in used)} | {_type(f)} | "
            f"{' / '.join(f'`{_cell(d)}`' for d in sorted(defaults))} | {_allowed(f.metadata)} | "
            f"{_text(f.metadata.get('doc', ''))} |"
        )
    lines.append("")
    for name, (schema, used) in groups().items():
        doc = html.escape((schema.__doc__ or "").strip().splitlines()[0], quote=False)
        options = _options(name)
        lines += [f"## `{name}`", "", doc, ""]
        lines.append(f"Composed by: {', '.join(f'`imitcli {COMMANDS[c]}`' for c in used)}.")
        if options:
            lines.append(f"Options in `conf/{name}/`: {', '.join(f'`{name}={o}`' for o in options)}.")
        lines.append("")
        lines += _key_table(schema, composed[used[0]].get(name, {}), f"{name}.")
        lines.append("")
    presets = _options("experiment")
    launchers = _options("hydra/launcher")
    lines += ["## Presets and launchers", ""]
    names = ", ".join(f"`{p}`" for p in presets)
    lines.append(f"Presets (`conf/experiment/`, added with `+experiment=NAME`): {names}.")
    lines.append("")
    lines.append(f"Launchers of `imitcli sweep` (`conf/hydra/launcher/`): {', '.join(f'`{p}`' for p in launchers)}.")
    lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------- benchmarks
def _value(v: float) -> str:
    return f"{v:,.3f}" if abs(v) < 10 else f"{v:,.1f}"


def latest_benchmarks(results: Path | None = None) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """For every benchmark section, the newest full (not --quick) run that has it: (name, run, section)."""
    folder = results or ROOT / "benchmarks" / "results"
    runs = []
    for path in sorted(folder.glob("*.json")):
        data = json.loads(path.read_text())
        if not data.get("quick"):
            data["_file"] = path.name
            runs.append(data)
    latest: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {}
    for run in sorted(runs, key=lambda r: r["date"]):
        for section in run["sections"]:
            latest[section["name"]] = (run, section)
    return [(name, run, section) for name, (run, section) in latest.items()]


def benchmarks_markdown(results: Path | None = None) -> str:
    """A table per benchmark from its newest run, with the machine and commit it ran on."""
    lines = []
    for name, run, section in latest_benchmarks(results):
        m = run["machine"]
        lines += [
            f"### {name}",
            "",
            f"`benchmarks/results/{run['_file']}`: {run['date']}, commit `{m.get('git_commit', '?')}`, "
            f"{m['cpu']}, {m['cores']} cores, torch {m['torch']} with {m['torch_threads']} threads, "
            f"load average {' / '.join(f'{x:.1f}' for x in m['load_average'])} at the start.",
            "",
            "| measure | value | unit | target |",
            "|---|---:|---|---|",
        ]
        for row in section["rows"]:
            met = "" if row.get("met") is None else (" met" if row["met"] else " missed")
            lines.append(
                f"| {_cell(row['name'])} | {_value(row['value'])} | {_cell(row['unit'])} | "
                f"{_cell(row.get('target', ''))}{met} |"
            )
        lines.append("")
    return "\n".join(lines)


GENERATORS = {"cli": cli_markdown, "config": config_markdown, "benchmarks": benchmarks_markdown}


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """mkdocs hook: replace each ``<!-- generated: NAME -->`` line with its generated Markdown."""
    return MARKER.sub(lambda m: GENERATORS[m.group(1)](), markdown)
