"""``pickpoint replay FILE``: open a recording (``.rrd``) in the rerun viewer."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="open a session recording (.rrd) in the rerun viewer",
        description="Open FILE (a recording from recordings/, written by pickpoint serve, "
        "collect, trial or calibrate) in the rerun viewer: the native viewer, "
        "or with --web the web viewer served on this machine.",
    )
    p.add_argument("file", type=Path, help="the .rrd file")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead")
    p.add_argument("--port", type=int, default=9090, help="--web: the web viewer's port")
    p.set_defaults(func=run)


def viewer_command(file: Path, *, web: bool = False, port: int = 9090) -> list[str]:
    """The rerun CLI of this environment, asked to open ``file``."""
    rerun = Path(sys.executable).with_name("rerun")
    cmd = [str(rerun) if rerun.is_file() else "rerun"]
    if web:
        cmd += ["--web-viewer", "--web-viewer-port", str(port)]
    return [*cmd, str(file)]


def run(args: argparse.Namespace) -> int:
    if not args.file.is_file():
        print(f"pickpoint replay: no such file {args.file}")
        return 2
    if args.file.suffix != ".rrd":
        print(f"pickpoint replay: {args.file} is not a rerun recording (.rrd)")
        return 2
    try:
        return subprocess.call(viewer_command(args.file, web=args.web, port=args.port))
    except FileNotFoundError:
        print("pickpoint replay: the rerun viewer is missing (pip install rerun-sdk)")
        return 2
