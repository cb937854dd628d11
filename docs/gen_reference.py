"""Write the reference pages from the code, so that they cannot drift from it: every config key (its section,
default and what it accepts, from bloomtrack.mission.config), every CLI command with its options and example
(Typer's own help text), and the mission log's columns and codes (bloomtrack.logschema).
Run:  python docs/gen_reference.py   (a test checks the pages are up to date)."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def config_page() -> str:
    from bloomtrack.mission.config import SECTIONS, MissionConfig

    lines = [
        "# Config reference",
        "",
        "Every key of a mission config (TOML: `[section]` then `key = value`; on the command line "
        "`--set section.key=value`), its default, and what it accepts. Generated from "
        "`bloomtrack.mission.config` by `docs/gen_reference.py`.",
        "",
    ]
    defaults = MissionConfig()
    for sec, cls in SECTIONS.items():
        doc = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        if doc.startswith(cls.__name__ + "("):
            doc = ""
        lines += [f"## [{sec}]", ""] + ([doc, ""] if doc else [])
        lines += ["| key | default | accepts |", "|---|---|---|"]
        current = getattr(defaults, sec)
        for f in dataclasses.fields(cls):
            value = getattr(current, f.name)
            shown = json.dumps(value if not isinstance(value, tuple) else list(value))
            wants = f.metadata.get("wants", "") or _type_name(f.type)
            lines.append(f"| `{f.name}` | `{shown}` | {wants.replace('|', '/')} |")
        lines.append("")
    return "\n".join(lines)


def _type_name(t) -> str:
    return str(t).replace("typing.", "").replace("|", "or")


def cli_page() -> str:
    from typer.main import get_command

    from bloomtrack.cli import app

    root = get_command(app)
    lines = [
        "# Command reference",
        "",
        "Every `bloomtrack` command and its options, as `bloomtrack COMMAND --help` gives them. Generated from "
        "`bloomtrack.cli` by `docs/gen_reference.py`.",
        "",
    ]
    for name, cmd in sorted(_commands(root).items()):
        lines += [f"## bloomtrack {name}", "", (cmd.help or "").strip().split("\n\n")[0], ""]
        example = (cmd.epilog or "").split("Example:", 1)[-1].strip()
        if example:
            lines += ["```", example, "```", ""]
        lines += ["| option | default | what |", "|---|---|---|"]
        for p in cmd.params:
            opts = ", ".join(getattr(p, "opts", [])) or p.name
            if p.param_type_name == "argument":
                opts = p.name.upper()
            default = "" if p.default in (None, False, (), []) or callable(p.default) else f"`{p.default}`"
            help_text = re.sub(r"\s+", " ", getattr(p, "help", "") or "").replace("|", "/")
            lines.append(f"| `{opts}` | {default} | {help_text} |")
        lines.append("")
    return "\n".join(lines)


def _commands(group, prefix: str = "") -> dict:
    out = {}
    for name, cmd in getattr(group, "commands", {}).items():
        if getattr(cmd, "commands", None):
            out.update(_commands(cmd, f"{prefix}{name} "))
        else:
            out[f"{prefix}{name}"] = cmd
    return out


def log_page() -> str:
    from bloomtrack.logschema import COLUMNS, FLAGS

    lines = [
        "# Mission log reference",
        "",
        "The one log schema every driver writes (a simulation, a replay, a live vehicle): one row a step, in "
        "`log/trajectory.nc` (CF-1.8 trajectory; the journal `log.f64` as it flies) and in `bloomtrack export`'s "
        "CSV, Parquet and Arrow files. What a driver cannot know is NaN (a live vehicle has no true field). "
        "Generated from `bloomtrack.logschema` by `docs/gen_reference.py`.",
        "",
        "| column | units | what |",
        "|---|---|---|",
    ]
    lines += [f"| `{name}` | {units} | {what.replace('|', '/')} |" for name, (units, what) in COLUMNS.items()]
    for column, names in FLAGS.items():
        lines += ["", f"## `{column}` codes", "", "| code | meaning |", "|---|---|"]
        lines += [f"| {code} | `{name}` |" for code, name in enumerate(names)]
    lines += ["", "The text of each event (the step's reason, and what came with it) is in `log/events.jsonl`."]
    return "\n".join(lines)


PAGES = {"reference/config.md": config_page, "reference/cli.md": cli_page, "reference/log.md": log_page}


def main() -> None:
    check = "--check" in sys.argv
    stale = []
    for rel, make in PAGES.items():
        path = HERE / rel
        text = make() + "\n"
        if check:
            if not path.exists() or path.read_text() != text:
                stale.append(rel)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(f"wrote {path}")
    if stale:
        sys.exit(f"out of date: {', '.join(stale)}; run python docs/gen_reference.py")


if __name__ == "__main__":
    main()
