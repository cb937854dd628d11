"""The CLI's app and what its commands share: one-line errors, plain-text output and tables, the extras' check,
the options every mission command takes."""

from __future__ import annotations

import functools
from pathlib import Path

import typer
from rich.console import Console

from ..errors import InputError

# plain click help (rich_markup_mode=None): an option's value type is shown, a flag's is not (Typer's rich panels
# print "<bool>" beside every flag)
app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"max_content_width": 120},
    help="Find and follow algal-bloom fronts with an AUV, using CMEMS chlorophyll as prior.",
)
data_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Inspect and plot chlorophyll NetCDF files.")
app.add_typer(data_app, name="data")
console = Console(highlight=False)


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        console.print(f"bloomtrack {__version__}", markup=False, highlight=False)
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print bloomtrack's version and exit."
    ),
) -> None:
    """Find and follow algal-bloom fronts with an AUV, using CMEMS chlorophyll as prior."""


# bad input, named: one line, exit code 2.  bloomtrack's own (data.DataError, mission.config.MissionConfigError,
# mission.plan.PlanError ...) derive from errors.InputError, which imports nothing, so this module needs none of
# the heavy packages until a command runs (`bloomtrack --help` starts in a fraction of the time).  Any other
# ValueError is a bug and shows its traceback.
INPUT_ERRORS = (  # bloomtrack's own input errors, and a file the user named that cannot be opened as asked
    InputError,
    FileNotFoundError,
    NotADirectoryError,
    PermissionError,
    IsADirectoryError,
)


def say(text: str) -> None:
    """Print plain text: user data (paths, keys, values) is never read as markup."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def fail(exc: BaseException) -> None:
    console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True, style="bold red")
    raise typer.Exit(code=2)


def numbers(option: str, text: str, wants: str, count: int | None = None) -> tuple[float, ...]:
    """An option's comma-separated finite numbers ("61.5,21.0"), `count` of them if given; else an InputError
    naming the option, its text and what it wants."""
    import math

    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        values = ()
    if not values or (count is not None and len(values) != count) or not all(map(math.isfinite, values)):
        raise InputError(f"{option} {text!r}: expected {wants}")
    return values


def table(title: str, header, rows) -> None:
    """An aligned plain-text table."""
    rows = [tuple(str(c) for c in r) for r in rows]
    cols = list(zip(*([tuple(header)] + rows))) if header else list(zip(*rows))
    widths = [max(len(c) for c in col) for col in cols]
    say(title)
    for k, r in enumerate(([tuple(header)] if header else []) + rows):
        say("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if header and k == 0:
            say("  " + "  ".join("-" * w for w in widths))


def metrics_table(title: str, metrics: dict) -> None:
    """The mission metrics table (mission.report.METRIC_LABELS): what `mission` and `replay` print.  A replay
    has no wall time of its own: its steps-per-second row is left out."""
    from ..mission.report import METRIC_LABELS, format_value

    rate = metrics.get("steps_per_second")
    unmeasured = {"steps_per_second"} if rate is None or rate != rate else set()  # None or NaN
    rows = [(label, format_value(metrics.get(k)), units) for k, label, units in METRIC_LABELS if k not in unmeasured]
    table(title, ("metric", "value", "units"), rows)


# the packages of each extra (pyproject.toml) that a command may need
EXTRA_MODULES = {
    "console": ("starlette", "uvicorn", "websockets", "foxglove"),
    "ros": ("zenoh", "roslibpy", "websockets"),
    "distributed": ("distributed",),
}


def _install_line(command_name: str, module: str, extra: str) -> str:
    return f"`bloomtrack {command_name}` needs {module}, of the [{extra}] extra: pip install 'bloomtrack[{extra}]'"


def require_extra(extra: str, command_name: str) -> None:
    """Before any work: the packages of `extra` are installed, else one line saying what to install."""
    import importlib

    for module in EXTRA_MODULES[extra]:
        try:
            importlib.import_module(module)
        except ImportError:
            raise MissingExtraError(_install_line(command_name, module, extra)) from None


class MissingExtraError(InputError):
    """A command needs a package of an extra that is not installed."""


def missing_extra(exc: ModuleNotFoundError, command_name: str) -> str | None:
    """What to install when a package of an extra is found missing under way (None: not an extra's package)."""
    module = (exc.name or "").split(".")[0]
    extras = [e for e, modules in EXTRA_MODULES.items() if module in modules]
    return _install_line(command_name, module, extras[0]) if extras else None


def command(typer_app: typer.Typer, name: str, example: str):
    """A CLI command whose bad input (INPUT_ERRORS) ends as one line of error, as does a missing extra; its
    `--help` ends with the example (a command line that runs from a clone of the repository)."""

    def wrap(fn):
        @functools.wraps(fn)
        def run(*args, **kwargs):
            import shutil

            from .. import outputs

            outputs.CREATED.clear()
            try:
                return fn(*args, **kwargs)
            except (*INPUT_ERRORS, ModuleNotFoundError) as exc:
                why = missing_extra(exc, name) if isinstance(exc, ModuleNotFoundError) else str(exc)
                if why is None:
                    raise
                for made in reversed(outputs.CREATED):  # what this failed run made: no empty folder left
                    shutil.rmtree(made, ignore_errors=True)
                fail(why)
            except KeyboardInterrupt:  # Ctrl-C outside a mission loop (training, loading): no empty folder left
                empty = [d for d in outputs.CREATED if d.is_dir() and not any(p.is_file() for p in d.rglob("*"))]
                for made in reversed(empty):
                    shutil.rmtree(made, ignore_errors=True)
                gone = f" (nothing was written: {', '.join(map(str, empty))} removed)" if empty else ""
                say(f"interrupted: `bloomtrack {name}` stopped{gone}")
                raise typer.Exit(code=130) from None

        return typer_app.command(name, epilog=f"\b\nExample:\n  {example}")(run)

    return wrap


def mission_config(config: Path | None, out: Path, overrides: list[str], plan: Path | None):
    from ..mission.config import load_config
    from ..mission.scenario import synthetic_config

    if config is None:
        say(f"no config given: the built-in synthetic scenario, written to {out / 'scenario'}")
        return synthetic_config(out, overrides=overrides, plan=plan)
    return load_config(config, overrides, plan=plan)


CONFIG = typer.Argument(None, help="mission TOML; none: the built-in synthetic scenario")
SET = typer.Option([], "--set", metavar="SECTION.KEY=VALUE", help="a config setting, repeatable (TOML values)")
BASE_MAP = typer.Option(
    None, "--base-map", help="an offline chart under the console's map: a PNG or JPEG in lon/lat with its world file"
)
DATA_DIR = typer.Option(None, "--data-dir", help="where the config's data file names are")
PLAN = typer.Option(None, "--plan", help="a mission plan (TOML/JSON) merged over the config")


class mission_progress:
    """A progress bar towards the mission's nearest planned end in a terminal; a plain line every 10 % otherwise."""

    def __init__(self) -> None:
        self.bar = None
        self.last_decile = -1

    def __enter__(self):
        if console.is_terminal:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(
                TextColumn("mission"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f} %"),
                TimeRemainingColumn(),
                console=console,
                transient=True,
            )
            self.bar.__enter__()
            self.task = self.bar.add_task("mission", total=1.0)
        return self.tick

    def tick(self, t: float, fraction: float) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=fraction)
        elif int(fraction * 10) > self.last_decile:
            self.last_decile = int(fraction * 10)
            say(f"mission {100 * fraction:.0f} % ({t:.0f} s simulated)")

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)
