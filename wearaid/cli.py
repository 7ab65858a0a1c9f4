"""The ``wearaid`` command: one entry point, sub-commands registered by each stage's module.

Each module in :data:`COMMAND_MODULES` has ``register(subparsers)``, which adds its commands
and sets ``func`` (taking the parsed namespace, returning the exit status) on each parser.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TypeAlias

import yaml

from wearaid import __version__
from wearaid.errors import ConfigError, WearaidError

#: Modules that add sub-commands, in the order they appear in ``wearaid --help``.
COMMAND_MODULES: tuple[str, ...] = (
    "wearaid.sim.cli",
    "wearaid.evaluate.cli",
    "wearaid.capture.cli",
    "wearaid.cues.cli",
    "wearaid.belt.cli",
    "wearaid.bench.cli",
    "wearaid.daemon.cli",
)

# A string: argparse._SubParsersAction is generic only in the stubs, not at runtime (3.11).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def _config_check(args: argparse.Namespace) -> int:
    from wearaid.config import load_config
    from wearaid.schema import to_plain

    try:
        config = load_config(Path(args.path))
    except ConfigError as exc:
        for problem in exc.problems:
            print(problem, file=sys.stderr)
        print(f"{args.path}: {len(exc.problems)} error(s)", file=sys.stderr)
        return 2
    plain = to_plain(config)
    if args.json:
        print(json.dumps(plain, indent=2))
    else:
        print(yaml.safe_dump(plain, sort_keys=False), end="")
        print(f"# {args.path}: valid", file=sys.stderr)
    return 0


def _register_config(sub: Subparsers) -> None:
    config = sub.add_parser("config", help="check configuration files")
    config_sub = config.add_subparsers(dest="config_command", required=True)
    check = config_sub.add_parser(
        "check", help="validate a config file; print the effective config or every error"
    )
    check.add_argument("path", help="the YAML file to check")
    check.add_argument("--json", action="store_true", help="print the effective config as JSON")
    check.set_defaults(func=_config_check)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every module's sub-commands."""
    parser = argparse.ArgumentParser(
        prog="wearaid",
        description="wearaid: stereo step and obstacle detection for a wearable mobility aid",
    )
    parser.add_argument("--version", action="version", version=f"wearaid {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _register_config(sub)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``wearaid`` command; return its exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status: int = args.func(args)
    except ConfigError as exc:
        for problem in exc.problems:
            print(f"wearaid: error: {problem}", file=sys.stderr)
        return 2
    except WearaidError as exc:
        print(f"wearaid: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return status
