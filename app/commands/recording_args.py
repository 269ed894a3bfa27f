"""``--record/--no-record`` for the commands that drive the rig (collect, trial, calibrate): a
rerun recording of the arm, the rig's cameras, truth and the command's progress beside the run
(on by default, as every session of the service is)."""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


def add_record_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="record the arm, the rig's cameras, truth and progress to "
        "<recordings>/<time>-<command>.rrd (default: on; open it with pickpoint replay)",
    )
    p.add_argument(
        "--recordings",
        type=Path,
        default=Path(os.environ.get("PICKPOINT_RECORDINGS_DIR", "recordings")),
        help="folder of the recordings (default: $PICKPOINT_RECORDINGS_DIR, the service's "
        "setting, or ./recordings)",
    )


class _NoRecording:
    path = None

    def text(self, text: str, *, level: str = "INFO") -> None:
        pass


@contextlib.contextmanager
def recording(args: argparse.Namespace, command: str) -> Iterator:
    """The command's recording unless ``--no-record`` (its ``text`` takes progress messages),
    else an object whose ``text`` does nothing."""
    if not args.record:
        yield _NoRecording()
        return
    from app.views.command_recording import record_command
    from robot.sim.scenario import load_scenario

    sc = load_scenario(args.scenario, seed=args.seed)
    host, port = args.host or sc.robot.host, args.port or sc.robot.rig_port
    with record_command(command, host, port, args.recordings) as rec:
        print(f"{command}: recording to {rec.path}", flush=True)
        yield rec
