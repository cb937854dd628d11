"""The operator console: `serve`."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import (
    BASE_MAP,
    CONFIG,
    DATA_DIR,
    SET,
    app,
    command,
    mission_config,
    require_extra,
    say,
)


@command(
    app,
    "serve",
    example="bloomtrack serve configs/paper_mission.toml   (then open the address it prints)",
)
def serve(
    config: Path | None = CONFIG,
    plan: Path | None = typer.Option(None, "--plan", help="a mission plan (TOML/JSON) to start from"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    out: Path = typer.Option(Path("out/console"), "-o", "--out", help="missions, plans and logs go here"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to bind (default: this machine only)"),
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="port to serve on (0: any free one)"),
    token: str | None = typer.Option(None, "--token", help="access token for control (default: a random one)"),
    no_token: bool = typer.Option(False, "--no-token", help="no token: any local page may control"),
    logs: list[Path] = typer.Option(
        [], "--logs", metavar="DIR", help="a folder of recorded mission logs to offer for replay, repeatable"
    ),
    foxglove_port: int | None = typer.Option(
        None,
        "--foxglove",
        min=0,
        max=65535,
        help="also stream missions to Foxglove on a WebSocket at PORT, and to MCAP",
    ),
    base_map: Path | None = BASE_MAP,
    foxglove_host: str = typer.Option(
        "127.0.0.1",
        "--foxglove-host",
        help="address the Foxglove stream binds (default: this machine only, whatever --host is: it has no token)",
    ),
) -> None:
    """The operator console: plan, run (x1 to x1000), watch and replay missions in the browser."""
    require_extra("console", "serve")

    import uvicorn

    from ..console.app import LOOPBACK, access_token, build_console, create_app
    from ..outputs import check_output_dir

    access = access_token(token, no_token, host)
    check_output_dir(out)
    cfg = mission_config(config, out, overrides, plan)
    say("loading the world, its layers and the kernel ...")
    console_state = build_console(
        cfg,
        out,
        data_dir=data_dir,
        token=access,
        log_dirs=list(logs),
        progress=lambda k, n, r: say(f"  kernel start {k}/{n}: nll {r.nll:.2f}"),
        base_map=base_map,
    )
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    if port == 0:  # any free port: chosen here, so the URL printed is the one served
        import socket

        with socket.socket() as sock:
            sock.bind((host, 0))
            port = sock.getsockname()[1]
    if foxglove_port is not None:
        from ..console.foxglove_stream import FoxgloveStream
        from ..console.session import code_tables

        console_state.foxglove = FoxgloveStream(foxglove_host, foxglove_port, codes=code_tables())
        fox_shown = "127.0.0.1" if foxglove_host in ("0.0.0.0", "::") else foxglove_host
        say(
            f"Foxglove: open ws://{fox_shown}:{console_state.foxglove.port} "
            "(watch only; each mission is also recorded to its mission.mcap)"
        )
        if foxglove_host not in LOOPBACK:
            say(
                f"warning: the Foxglove stream on {foxglove_host} has no token: anyone who reaches that address "
                "can watch every mission"
            )
        elif host not in LOOPBACK:
            say(f"the Foxglove stream stays on {foxglove_host} (no token); --foxglove-host to serve it wider")
    say(f"bloomtrack console on http://{shown}:{port}/" + (f"?token={access}" if access else ""))
    say("open that URL in a browser (the token gives control; without it a page may only watch); Ctrl-C stops")
    try:
        uvicorn.run(create_app(console_state, host), host=host, port=port, log_level="warning")
    finally:
        console_state.stop_all()
