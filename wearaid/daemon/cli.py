"""``wearaid run``: the daemon, as systemd starts it and as the simulated walk runs it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TypeAlias

Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def _run(args: argparse.Namespace) -> int:
    from wearaid.config import CONFIG_DIR
    from wearaid.daemon.runner import RunOptions, run_daemon

    options = RunOptions(
        config_path=Path(args.config) if args.config else CONFIG_DIR / "default.yaml",
        scenario=args.scenario,
        duration_s=args.duration,
        out_dir=Path(args.out) if args.out else None,
    )
    return run_daemon(
        options,
        log_path=Path(args.log) if args.log and args.log != "-" else None,
        summary_out=sys.stderr,
        exit_on_signal=True,
    )


def register(sub: Subparsers) -> None:
    """Add ``wearaid run``."""
    run = sub.add_parser(
        "run",
        help="run wearaid: eyepiece -> hazards -> cues and belt (what systemd starts)",
        description=(
            "Run the whole system until SIGTERM (or the end of a simulated walk). JSON log "
            "lines go to stdout (or --log); a short summary is printed on stderr at the end. "
            "SIGHUP reloads the config file. Under systemd it speaks sd_notify on NOTIFY_SOCKET."
        ),
    )
    run.add_argument(
        "--config",
        metavar="PATH",
        help="the config file (default: config/default.yaml, the wearable's)",
    )
    run.add_argument(
        "--scenario",
        metavar="NAME",
        help="simulated eyepiece: a built-in scenario or a .yaml (default sim.scenario)",
    )
    run.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated eyepiece: seconds of walk (default: the scenario's)",
    )
    run.add_argument(
        "--out",
        metavar="DIR",
        help="write events.jsonl, cues.wav/.jsonl, belt.jsonl, frames/ and summary.json here",
    )
    run.add_argument(
        "--log",
        metavar="PATH",
        help="write the JSON log lines to this file instead of stdout ('-')",
    )
    run.set_defaults(func=_run)
