"""``wearaid bench``: stage timings, the daemon's frame-to-cue latency, Open3D beside ours.

Without a part flag it times the pipeline (``--speed``); ``--peer`` compares the planar stage
with Open3D on the frames of ``wearaid eval planes``; ``--daemon`` reports ``wearaid run``'s
frame-to-cue latency; ``--all`` does the three. Progress goes to stderr, a table (or with
``--json`` the report) to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, TypeAlias

from wearaid.config import CONFIG_DIR, Config, load_config

Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"

#: Issue 9's acceptance bounds, printed beside the figures (never asserted).
TARGET_MEDIAN_MS = {(320, 240): 25.0, (640, 480): 100.0}
TARGET_DAEMON_P99_MS = 100.0


def _progress(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def _fmt(value: float | None, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def _config(args: argparse.Namespace) -> tuple[Config, Path]:
    path = Path(args.config) if args.config else CONFIG_DIR / "sim.yaml"
    return load_config(path), path


def _speed(args: argparse.Namespace, config: Config) -> dict[str, Any]:
    from wearaid.bench.config import DEFAULT_SCENARIOS, SpeedBenchConfig
    from wearaid.bench.speed import DEFAULT_RESOLUTIONS, parse_resolution, run_speed
    from wearaid.schema import build

    resolutions = (
        [parse_resolution(r) for r in args.resolution]
        if args.resolution
        else list(DEFAULT_RESOLUTIONS)
    )
    # build() checks the range and names the key in its error, as for a config file.
    bench = build(SpeedBenchConfig, {} if args.frames is None else {"frames": args.frames}, "bench")
    scenarios = list(args.scenarios) if args.scenarios else list(DEFAULT_SCENARIOS)
    return run_speed(config, resolutions, scenarios, bench, _progress)


def _peer(args: argparse.Namespace, config: Config) -> dict[str, Any]:
    from wearaid.bench.config import PeerConfig
    from wearaid.bench.peer import compare, open3d_problem
    from wearaid.evaluate.cli import step_scenarios
    from wearaid.evaluate.planes import scenario_frames

    problem = open3d_problem()
    if problem is not None:
        _progress(problem)
        return {"available": False, "reason": problem}
    names = list(args.peer_scenarios) if args.peer_scenarios else step_scenarios()
    frames = scenario_frames(names, config, args.peer_times, args.seed)
    report = compare(frames, config, PeerConfig(), progress=_progress)
    from wearaid.bench.speed import machine

    return {"available": True, **report, "machine": machine()}


def _daemon(args: argparse.Namespace, config_path: Path) -> dict[str, Any]:
    from wearaid.bench.daemon import daemon_latency

    report = daemon_latency(config_path, args.daemon_scenario, args.daemon_duration, _progress)
    if not report["available"]:
        _progress(f"daemon latency unavailable: {report['reason']}")
    return report


def _bench(args: argparse.Namespace) -> int:
    from wearaid.evaluate.cli import print_table

    config, config_path = _config(args)
    want_speed = args.all or args.speed or not (args.peer or args.daemon)
    report: dict[str, Any] = {}
    if want_speed:
        report.update(_speed(args, config))
    if args.all or args.daemon:
        report["daemon"] = _daemon(args, config_path)
    if args.all or args.peer:
        report["peer"] = _peer(args, config)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        _progress(f"wrote {out}")
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    if "runs" in report:
        _print_speed(report, print_table)
    if "daemon" in report:
        _print_daemon(report["daemon"])
    if "peer" in report:
        _print_peer(report["peer"], print_table)
    return 0


def _print_speed(report: dict[str, Any], print_table: Any) -> None:
    runs = report["runs"]
    tags = [f"{r['resolution'][0]}x{r['resolution'][1]}" for r in runs]
    headers = ["stage (ms)"] + [f"{t} {q}" for t in tags for q in ("median", "p95")]
    rows = []
    for stage in runs[0]["stages_ms"] if runs else []:
        rows.append(
            [stage] + [_fmt(r["stages_ms"][stage][q]) for r in runs for q in ("median", "p95")]
        )
    rows.append(["total"] + [_fmt(r["total_ms"][q]) for r in runs for q in ("median", "p95")])
    print_table(headers, rows)
    print()
    print_table(
        ["resolution", "frames", "fps", "peak RSS MB", "num_disparities", "target median"],
        [
            [
                t,
                str(r["frames"]),
                _fmt(r["fps"]),
                _fmt(r["peak_rss_mb"], 0),
                str(r["num_disparities"]),
                _target(
                    r["total_ms"]["median"],
                    TARGET_MEDIAN_MS.get((r["resolution"][0], r["resolution"][1])),
                ),
            ]
            for t, r in zip(tags, runs, strict=True)
        ],
    )
    m = report["machine"]
    load = ", ".join(f"{x:.2f}" for x in m["load_avg_1_5_15"])
    print(
        f"machine: {m['cpus']} CPUs ({m['cpu']}), load average {load}, Python {m['python']}; "
        f"scenarios: {', '.join(report['scenarios'])}"
    )
    threads = " ".join(f"{k}={v}" for k, v in m.get("thread_env", {}).items())
    print(f"thread pools: {threads or 'library defaults (no *_NUM_THREADS set)'}")
    source = m.get("source", {})
    changed = source.get("changed") or []
    print(
        f"source: commit {source.get('commit') or '?'}"
        + (f" with {len(changed)} changed file(s) under wearaid/" if changed else ", clean")
    )
    print(
        "cpu ms (all threads) median: "
        + ", ".join(f"{t} {_fmt(r['cpu_ms']['median'])}" for t, r in zip(tags, runs, strict=True))
    )


def _target(value: float, target: float | None) -> str:
    if target is None:
        return "-"
    verdict = "met" if value < target else "NOT met"
    return f"< {target:g} ms: {verdict}"


def _print_daemon(daemon: dict[str, Any]) -> None:
    print()
    if not daemon["available"]:
        print(f"daemon frame-to-cue latency: unavailable ({daemon['reason']})")
        return
    cues = daemon.get("cues")
    print(
        f"daemon frame-to-cue latency ({daemon['scenario']}, {daemon['duration_s']:g} s walk, "
        f"{'?' if cues is None else int(cues)} cues): "
        f"p50 {_fmt(daemon['p50_ms'])} ms, p99 {_fmt(daemon['p99_ms'])} ms, max "
        f"{_fmt(daemon['max_ms'])} ms; target p99 "
        f"{_target(daemon['p99_ms'], TARGET_DAEMON_P99_MS)}"
    )
    summary = daemon.get("summary", {})
    hazards = summary.get("frame_to_hazards_ms")
    if isinstance(hazards, dict) and hazards.get("p50") is not None:
        print(
            f"daemon frame-to-hazards: p50 {_fmt(hazards['p50'])} ms, p99 "
            f"{_fmt(hazards['p99'])} ms, max {_fmt(hazards['max'])} ms; frames processed "
            f"{summary.get('frames_processed', '?')}, dropped as stale "
            f"{summary.get('frames_dropped', '?')}"
        )


def _print_peer(peer: dict[str, Any], print_table: Any) -> None:
    print()
    if not peer["available"]:
        print(f"peer comparison: skipped ({peer['reason']})")
        return
    methods = peer["methods"]
    rows = [
        [f["name"]]
        + [_fmt(f[m]["misclassification"], 3) for m in methods]
        + [_fmt(f[m]["ms"]) for m in methods]
        for f in peer["frames"]
    ]
    print_table(["frame"] + [f"{m} mis" for m in methods] + [f"{m} ms" for m in methods], rows)
    print()
    summary = peer["summary"]
    print_table(
        ["method", "mean mis", "max mis", "median ms", "p95 ms"],
        [
            [
                m,
                _fmt(summary[m]["mean"], 3),
                _fmt(summary[m]["max"], 3),
                _fmt(summary[m]["median_ms"]),
                _fmt(summary[m]["p95_ms"]),
            ]
            for m in methods
        ],
    )


def register(sub: Subparsers) -> None:
    """Add ``wearaid bench``."""
    bench = sub.add_parser(
        "bench",
        help="how fast each stage is, the daemon's frame-to-cue latency, and "
        "Open3D's plane detection beside ours",
    )
    part = bench.add_argument_group("parts (default: --speed)")
    part.add_argument("--speed", action="store_true", help="time every stage of the pipeline")
    part.add_argument(
        "--daemon",
        action="store_true",
        help="run `wearaid run` on a simulated walk; its frame-to-cue latency",
    )
    part.add_argument(
        "--peer",
        action="store_true",
        help="Open3D's plane detection beside ransac and tensor voting "
        "(needs the optional open3d: pip install -e .[bench])",
    )
    part.add_argument("--all", action="store_true", help="speed, daemon and peer")
    bench.add_argument(
        "--resolution",
        nargs="+",
        metavar="WxH",
        help="resolutions to time (default: 320x240 640x480)",
    )
    bench.add_argument(
        "--frames",
        type=int,
        metavar="N",
        help="timed frames per resolution, shared among the scenarios (default 48)",
    )
    bench.add_argument(
        "--scenarios",
        nargs="+",
        metavar="NAME",
        help="scenarios of the speed run (default: eight built-ins)",
    )
    bench.add_argument(
        "--peer-scenarios",
        nargs="+",
        metavar="NAME",
        help="scenarios of the peer comparison (default: those of `wearaid eval planes`)",
    )
    bench.add_argument(
        "--peer-times",
        type=float,
        nargs="+",
        metavar="T",
        help="walk times of the peer's frames (default: 5%%, 35%%, 65%%)",
    )
    bench.add_argument("--seed", type=int, default=0, help="seed of the peer's frames")
    bench.add_argument(
        "--daemon-scenario",
        default="cluttered_street",
        help="scenario the daemon walks (default cluttered_street)",
    )
    bench.add_argument(
        "--daemon-duration",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds of walk the daemon runs (default 10)",
    )
    bench.add_argument("--config", help="config file (default config/sim.yaml)")
    bench.add_argument("--json", action="store_true", help="print JSON instead of tables")
    bench.add_argument(
        "--out", metavar="PATH", help="also write the JSON report to this file (tables still print)"
    )
    bench.set_defaults(func=_bench)
