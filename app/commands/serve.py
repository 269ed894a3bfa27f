"""``pickpoint serve``: the service (REST, WebSocket, dashboard) on the configured cell."""

from __future__ import annotations

import argparse
import logging
import sys

log = logging.getLogger(__name__)

# The interpreter hands its lock between threads every 5 ms by default. The service's loops
# (perception, telemetry, scene, recording, /localise batches) hold it in turns, and a stop
# waits for it at each of its four hand-overs (event loop, halt thread, franky, event loop):
# 0.5 ms keeps POST /stop from waiting 5 ms at each (pickpoint bench stop).
SWITCH_INTERVAL_S = 0.0005


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="run the service: REST + WebSocket API and dashboard on the cell",
        description="Run the service. Settings come from PICKPOINT_* variables and .env "
        "(see app/service/settings.py); the options here override them. With the simulated rig "
        "(the default) the rig process is started here unless one is running.",
    )
    p.add_argument("--host", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8000)")
    p.add_argument("--rig", choices=["sim", "real", "none"], help="which cell (default sim)")
    p.add_argument("--scenario", metavar="FILE", help="sim: scenario name or TOML file")
    p.add_argument("--seed", type=int, help="sim: override the scenario's seed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from app.service import logredact
    from app.service.main import create_app
    from app.service.settings import Settings, SettingsError

    overrides = {
        k: v
        for k in ("host", "port", "rig", "scenario", "seed")
        if (v := getattr(args, k)) is not None
    }
    try:
        settings = Settings(**overrides)
        settings.check_exposure()
    except (ValidationError, SettingsError) as e:
        print(f"pickpoint serve: {e}")
        return 2
    if args.verbose == 0:  # a service logs what it does
        logging.getLogger().setLevel(logging.INFO)
    logredact.install()  # uvicorn's request lines: no token reaches a log
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    app = create_app(settings)
    app.state.localise.warm()  # its worker process imports while the cell starts
    uvicorn.run(app, host=settings.host, port=settings.port, log_config=None)
    return 0
