"""``wearaid eval ...``: the measures of DESIGN.md, as tables and as JSON."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``wearaid eval`` and its sub-commands."""
    ev = sub.add_parser("eval", help="evaluate depth, planes and hazards against ground truth")
    ev.add_subparsers(dest="eval_command", required=True)
