"""Frame-to-cue latency of the running daemon, from ``wearaid run``'s own summary.

The daemon measures each cue from its frame's capture time (``StereoFrame.t_s``) to the cue's
start on the sink and writes the distribution to ``DIR/summary.json``; this benchmark runs it
on a short simulated walk and reports what it wrote. When the daemon (``wearaid run``) is not
available, or its summary has no latency, the report says so: nothing is estimated in its
place.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

#: Names under which a summary may give each figure (ms), tried in order.
_FIGURES = {
    "p50": ("p50_ms", "p50", "median_ms", "median"),
    "p99": ("p99_ms", "p99"),
    "max": ("max_ms", "max"),
}


def run_parser() -> argparse.ArgumentParser | None:
    """The parser of ``wearaid run`` when that command is registered, else None."""
    from wearaid.cli import build_parser

    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found = action.choices.get("run")
            return found if isinstance(found, argparse.ArgumentParser) else None
    return None


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {opt for action in parser._actions for opt in action.option_strings}


def find_latency(summary: Any, _under_latency: bool = False) -> dict[str, float] | None:
    """The first mapping with p50, p99 and max under a key that names latency or frame-to-cue.

    The mapping may sit directly under such a key (``"frame_to_cue_ms": {...}``, as
    ``wearaid run`` writes it) or
    deeper inside one (``"latency": {"frame_to_cue_ms": {...}}``); keys that name cues are
    searched first. Figures elsewhere (stage timings) are not latency and are ignored.
    """
    if not isinstance(summary, Mapping):
        return None
    keys = sorted(summary, key=lambda k: (("cue" not in str(k)), str(k)))
    for key in keys:
        value = summary[key]
        if not isinstance(value, Mapping):
            continue
        name = str(key).lower()
        under = _under_latency or "latency" in name or "frame_to_cue" in name
        if under:
            figures = _figures(value)
            if figures is not None:
                return figures
        found = find_latency(value, under)
        if found is not None:
            return found
    return None


def _figures(block: Mapping[str, Any]) -> dict[str, float] | None:
    out: dict[str, float] = {}
    for name, candidates in _FIGURES.items():
        for key in candidates:
            value = block.get(key)
            if isinstance(value, int | float) and not isinstance(value, bool):
                out[name] = float(value)
                break
        else:
            return None
    for key in ("count", "n", "cues"):
        value = block.get(key)
        if isinstance(value, int) and not isinstance(value, bool):
            out["count"] = float(value)
            break
    return out


def daemon_latency(
    config_path: Path,
    scenario: str,
    duration_s: float,
    progress: Callable[[str], None],
    out_dir: Path | None = None,
    timeout_s: float = 600.0,
) -> dict[str, Any]:
    """Run ``wearaid run`` on a simulated walk; its frame-to-cue latency, or why there is none.

    Returns
    -------
    ``{"available": True, "p50_ms", "p99_ms", "max_ms", "command", "summary_path"}`` or
    ``{"available": False, "reason": ...}``
    """
    parser = run_parser()
    if parser is None:
        return {
            "available": False,
            "reason": "`wearaid run` (the daemon, wearaid/daemon/) is not registered in "
            "wearaid.cli yet: no frame-to-cue latency measured",
        }
    options = _options(parser)
    if "--out" not in options:
        return {
            "available": False,
            "reason": "`wearaid run` has no --out DIR option to write summary.json",
        }
    with tempfile.TemporaryDirectory(prefix="wearaid-bench-daemon-") as tmp:
        out = out_dir if out_dir is not None else Path(tmp)
        command = [sys.executable, "-m", "wearaid", "run", "--out", str(out)]
        if "--config" in options:
            command += ["--config", str(config_path)]
        if "--scenario" in options:
            command += ["--scenario", scenario]
        for flag in ("--duration", "--duration-s", "--seconds"):
            if flag in options:
                command += [flag, f"{duration_s:g}"]
                break
        progress(f"daemon: {' '.join(command[2:])}")
        t0 = time.monotonic()
        try:
            done = subprocess.run(
                command, stdout=subprocess.DEVNULL, check=False, timeout=timeout_s
            )
        except subprocess.TimeoutExpired:
            return {
                "available": False,
                "command": command,
                "reason": f"`wearaid run` did not finish within {timeout_s:g} s",
            }
        wall_s = time.monotonic() - t0
        summary_path = out / "summary.json"
        if done.returncode != 0:
            return {
                "available": False,
                "command": command,
                "reason": f"`wearaid run` exited with status {done.returncode}",
            }
        if not summary_path.is_file():
            return {
                "available": False,
                "command": command,
                "reason": f"`wearaid run` wrote no {summary_path.name}",
            }
        summary = json.loads(summary_path.read_text())
    figures = find_latency(summary)
    cue_block = summary.get("frame_to_cue_ms") if isinstance(summary, Mapping) else None
    if figures is None and isinstance(cue_block, Mapping) and cue_block.get("n") == 0:
        return {
            "available": False,
            "command": command,
            "summary": summary,
            "reason": f"`wearaid run` gave no cue on {scenario!r} in {duration_s:g} s: "
            "no frame-to-cue latency to report (choose a walk with hazards)",
        }
    if figures is None:
        return {
            "available": False,
            "command": command,
            "summary": summary,
            "reason": "summary.json has no frame-to-cue latency with p50, p99 and max",
        }
    return {
        "available": True,
        "p50_ms": figures["p50"],
        "p99_ms": figures["p99"],
        "max_ms": figures["max"],
        "cues": figures.get("count"),
        "wall_s": wall_s,
        "command": command,
        "scenario": scenario,
        "duration_s": duration_s,
        "summary": summary,
    }
