"""The documentation site: its reference pages are generated from the code (docs/gen_reference.py) and must be
up to date, and every page the README points to exists."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_reference_pages_are_the_codes():
    done = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "gen_reference.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    config = (ROOT / "docs" / "reference" / "config.md").read_text()
    from bloomtrack.mission.config import SECTIONS

    for sec, cls in SECTIONS.items():
        assert f"## [{sec}]" in config
        for name in cls.__dataclass_fields__:
            assert f"| `{name}` |" in config, (sec, name)
    cli = (ROOT / "docs" / "reference" / "cli.md").read_text()
    for cmd in ("mission", "bridge", "replay", "serve", "sweep", "vehicle-sim", "export-bag", "data info"):
        assert f"## bloomtrack {cmd}\n" in cli, cmd
    silent = [ln for ln in cli.splitlines() if ln.startswith("| `") and ln.rstrip().endswith("|  |")]
    assert not silent, f"options without help text: {silent}"


def test_the_readme_is_short_and_its_links_lead_somewhere():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_every_commands_help_shows_a_flag_as_a_flag_and_an_example():
    """`--help` of every command: flags without a value type (no "<bool>"), repeatable options with what one
    value looks like (no "<list[str]>"), every option with its text, and an example of the command itself whose
    options exist and whose configs and examples are in the repository."""
    import shlex

    import typer.main
    from typer.testing import CliRunner

    from bloomtrack.cli import app

    root = typer.main.get_command(app)
    paths = [[name] for name in root.commands if name != "data"] + [["data", n] for n in root.commands["data"].commands]
    assert len(paths) >= 18
    for path in paths:
        r = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "160"})
        assert r.exit_code == 0, (path, r.output)
        options = r.output.split("Options:", 1)[1]
        assert "<bool>" not in options and "<list[" not in options, (path, r.output)
        example = r.output.split("Example:\n", 1)[1].strip().split("   (", 1)[0]  # "   (...)": what it says
        args = shlex.split(example)
        assert args[: 1 + len(path)] == ["bloomtrack", *path], (path, example)
        parsed = CliRunner().invoke(app, [*args[1:], "--help"])
        assert parsed.exit_code == 0, (path, example, parsed.output[-300:])
        assert all((ROOT / a).exists() for a in args if a.startswith(("configs/", "examples/"))), example
    mission = CliRunner().invoke(app, ["mission", "--help"], env={"COLUMNS": "160"}).output
    assert (
        "  --show-tree  " in mission and "--set SECTION.KEY=VALUE" in mission and "--figures / --no-figures" in mission
    )


def test_the_api_pages_example_runs_as_written(tmp_path, monkeypatch):
    """The Python block of docs/reference/api.md, run in a folder holding the clone's configs."""
    block = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "reference" / "api.md").read_text(), re.S).group(1)
    (tmp_path / "configs").symlink_to(ROOT / "configs")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(block, "docs/reference/api.md", "exec"), scope)  # noqa: S102 - our own documentation's code
    assert scope["result"].mission.end_reason.startswith("time limit reached (limits.max_time_s = 3600)")
    assert (tmp_path / "out" / "api" / "report.md").exists()


def test_every_command_the_docs_show_is_a_command_with_those_options():
    """Each `bloomtrack ...` line of a bash block in the README, the examples and the docs pages: its command
    and options exist (parsed up to an eager --help, which click refuses on an unknown option or command), and
    the configs and examples it names are in the repository.  The tutorials' long runs are not run here; the
    README's commands and the examples are run by .ci/plain_install_smoke.sh and tests/test_examples.py."""
    import shlex

    from typer.testing import CliRunner

    from bloomtrack.cli import app

    pages = [ROOT / "README.md", ROOT / "examples" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    commands = []
    for page in pages:
        for block in re.findall(r"```bash\n(.*?)```", page.read_text(), flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.split(" #", 1)[0].strip()
                if line.startswith("bloomtrack "):
                    commands.append((page.relative_to(ROOT), shlex.split(line)[1:]))
    assert len(commands) >= 30
    for page, args in commands:
        r = CliRunner().invoke(app, [*args, "--help"])
        assert r.exit_code == 0, (str(page), args, r.output[-300:])
        named = [a for a in args if a.startswith(("configs/", "examples/"))]
        assert all((ROOT / a).exists() for a in named), (str(page), named)
