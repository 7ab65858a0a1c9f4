"""``wearaid eval ...`` and ``wearaid frames ...``: DESIGN.md's measures, as tables and JSON."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TypeAlias

from wearaid.config import CONFIG_DIR, Config, load_config
from wearaid.errors import ConfigError

Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"

#: Hazard types whose scenarios make the planes benchmark (steps, curbs, stairs, drops).
_STEP_TYPES = {"step_up", "step_down", "stairs_up", "stairs_down", "drop_off"}


def _config(args: argparse.Namespace) -> Config:
    return load_config(Path(args.config) if args.config else CONFIG_DIR / "sim.yaml")


def _fmt(value: float, digits: int = 3) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else (
        f"{value:.{digits}f}"
    )


def print_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    """A plain-text table on stdout, columns padded to their widest cell."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
              for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
    print(line)
    print("  ".join("-" * w for w in widths))
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))


def step_scenarios() -> list[str]:
    """Built-in scenarios that expect a step, curb, stairs or drop-off."""
    from wearaid.sim.scenario import builtin_scenario_names, load_scenario

    names = []
    for name in builtin_scenario_names():
        scenario = load_scenario(name)
        if any(str(e.type) in _STEP_TYPES for e in scenario.expect):
            names.append(name)
    return names


def _planes_frames(args: argparse.Namespace, config: Config) -> Iterator[Any]:
    from wearaid.evaluate.planes import frame_from_file, scenario_frames

    inputs: list[str] = list(args.inputs) or step_scenarios()
    scenario_names = [i for i in inputs if not i.endswith(".npz")]
    files = (frame_from_file(Path(i), config) for i in inputs if i.endswith(".npz"))
    rendered = (scenario_frames(scenario_names, config, args.times, args.seed, args.every)
                if scenario_names else iter(()))
    for frame in itertools.chain(files, rendered):
        yield dataclasses.replace(frame, up=None) if args.no_imu else frame


def _eval_planes(args: argparse.Namespace) -> int:
    from wearaid.evaluate.planes import METHODS, evaluate_frames

    if args.every is not None and not args.every > 0:
        raise ConfigError(f"--every: expected seconds above 0, got {args.every}")
    if args.every is not None and args.times:
        raise ConfigError("--every: give --times or --every, not both")
    config = _config(args)
    methods = list(METHODS) if args.method == "all" else [args.method]

    def progress(entry: dict[str, Any]) -> None:
        parts = [f"{m}={_fmt(entry[m]['misclassification'])}" for m in methods]
        print(f"eval planes: {entry['name']}: {' '.join(parts)}", file=sys.stderr)

    # The kernels load from numba's cache on their first call (about 0.25 s, measured): that
    # is not the stage's time, and would be the first frame's (a single real frame's all).
    from wearaid.planes.warmup import warm_up_kernels

    print(f"eval planes: kernels loaded in {warm_up_kernels():.1f} s", file=sys.stderr)
    report = evaluate_frames(_planes_frames(args, config), config, methods,
                             Path(args.overlay) if args.overlay else None, progress)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    headers = ["frame"] + [f"{m} mis" for m in methods] + [f"{m} planes" for m in methods] + [
        f"{m} ms" for m in methods
    ]
    rows = [
        [f["name"]]
        + [_fmt(f[m]["misclassification"]) for m in methods]
        + [str(f[m]["planes"]) for m in methods]
        + [_fmt(f[m]["ms"], 1) for m in methods]
        for f in report["frames"]
    ]
    print_table(headers, rows)
    summary = report["summary"]
    walks = summary.get("walks", {})
    if walks:
        print()
        print_table(["walk", "frames"] + [f"{m} mean / max / over 0.05" for m in methods],
                    [[w, str(v["frames"])]
                     + [f"{_fmt(v[m]['mean'])} / {_fmt(v[m]['max'])} / {v[m]['over_0.05']}"
                        for m in methods]
                     for w, v in walks.items()])  # fmt: skip
        print()
    for m in methods:
        s = summary[m]
        print(f"{m}: mean {_fmt(s['mean'])}, max {_fmt(s['max'])}, {s['over_0.05']} frames over "
              f"0.05, median {_fmt(s['median_ms'], 1)} ms per frame")
    for m in methods:
        bands = summary[m]["by_depth"]
        parts = [f"{name} {_fmt(b['contribution'])} ({_fmt(b['error_rate'])} of its "
                 f"{b['share_of_points']:.0%} of the points)" for name, b in bands.items()]
        print(f"{m} wrong by depth, pooled: {', '.join(parts)}")
    ups = [(m, summary[m].get("up_error_deg")) for m in methods]
    for m, up in [*ups, ("imu", summary.get("imu_up_error_deg"))]:
        if up:
            print(f"{m} up vector vs gravity: mean {up['mean']:.2f}, p95 {up['p95']:.2f}, "
                  f"max {up['max']:.2f} deg")
    rows_aligned = summary.get("row_alignment")
    if rows_aligned:
        pitch, roll = rows_aligned["pitch_deg"], rows_aligned["roll_deg"]
        print(f"stereo rows (right camera's turn, measured): pitch mean {pitch['mean']:+.3f}, "
              f"roll mean {roll['mean']:+.3f} deg; {rows_aligned['frames_corrected']} of "
              f"{rows_aligned['frames_measured']} pairs corrected, "
              f"{rows_aligned['frames_misaligned']} beyond depth.align_max_deg")
    lo, hi = summary["range_m"]
    print(f"depth range used: {lo:g}-{hi:g} m")
    return 0


def _eval_depth(args: argparse.Namespace) -> int:
    from wearaid.evaluate.depth import evaluate_depth

    config = _config(args)
    names = list(args.scenarios) or None

    def progress(msg: str) -> None:
        print(f"eval depth: {msg}", file=sys.stderr)

    report = evaluate_depth(config, names, seed=args.seed, real_data=not args.no_real,
                            progress=progress)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    bands = ["0-1", "1-2", "2-3", "3-5"]
    rows = []
    for entry in [*report["scenarios"], {"name": "overall (simulated)", **report["overall"]},
                  *report.get("real", [])]:
        rows.append([entry["name"], _fmt(entry["valid_fraction"]),
                     _fmt(entry["bad_pixel_rate"])]
                    + [_fmt(entry["median_abs_error_m"].get(b, float("nan"))) for b in bands])
    print_table(["source", "valid", "bad>1px"] + [f"err {b} m" for b in bands], rows)
    return 0


def _eval_hazards(args: argparse.Namespace) -> int:
    from wearaid.evaluate.frames import load_labelled_frame
    from wearaid.evaluate.hazards import evaluate_hazards, hazards_in_frame, observation_row
    from wearaid.sim.scenario import builtin_scenario_names

    config = _config(args)
    files = [i for i in args.inputs if i.endswith(".npz")]
    names = [i for i in args.inputs if not i.endswith(".npz")]
    if not args.inputs:
        names = builtin_scenario_names()
    frame_reports: list[dict[str, Any]] = []
    for path in files:
        frame = load_labelled_frame(Path(path))
        if args.no_imu:
            frame = dataclasses.replace(frame, up=None)
        rows = [observation_row(o) for o in hazards_in_frame(frame, config)]
        frame_reports.append({"name": frame.name, "hazards": rows})

    def progress(m: dict[str, Any]) -> None:
        fas = "".join(f"; false alarm: {fa['type']} {fa['distance_m']:.1f} m, "
                      f"{fa['bearing_deg']:+.0f} deg at {fa['first_reported_s']:.1f} s"
                      for fa in m.get("false_alarm_tracks", []))
        print(f"eval hazards: {m['name']} (seed {m['seed']}): recall {_fmt(m['recall'], 2)}, "
              f"false alarms {m['false_alarms']}, first at {_fmt(m['first_detection_m'], 1)} m"
              f"{fas}", file=sys.stderr)

    report: dict[str, Any] = {}
    if args.recording and len(names) != 1:
        raise ConfigError(f"--recording: name the one scenario it recorded, got {names!r}")
    if args.seeds < 1:
        raise ConfigError(f"--seeds: expected at least 1, got {args.seeds}")
    first = args.seed if args.seed is not None else config.sim.seed
    seeds = [first + k for k in range(args.seeds)]
    if args.recording and args.seeds > 1:
        raise ConfigError("--seeds: a recording is one walk, rendered once; drop --seeds")
    if names:
        report = evaluate_hazards(names, config, seeds=seeds, progress=progress,
                                  overlay_dir=Path(args.overlay) if args.overlay else None,
                                  recording=Path(args.recording) if args.recording else None,
                                  no_imu=args.no_imu)
    if frame_reports:
        report["frames"] = frame_reports
    if args.json:
        print(json.dumps(report, indent=2, default=str))
        return 0
    if names:
        keys = ["recall", "precision", "false_alarms_per_min", "first_detection_m",
                "distance_error_m", "bearing_error_deg", "height_error_m", "stair_count_exact"]
        several = len(seeds) > 1
        rows = [{**s, "name": f"{s['name']}@seed{s['seed']}" if several else s["name"]}
                for s in report["scenarios"]]
        rows += [{"name": f"overall@seed{p['seed']}", "missed": [], **p["overall"]}
                 for p in report.get("per_seed", [])]
        rows.append({"name": "overall", **report["overall"]})
        table = [[s["name"]] + [_fmt(s[k], 2) for k in keys]
                 + [_up_text(s.get("up_error_deg")), _offset_text(s.get("disparity_offset_px")),
                    " ".join(s.get("missed", [])) or "-"] for s in rows]
        print_table(["scenario", "recall", "precision", "FA/min", "first m", "dist err m",
                     "bear err deg", "height err m", "stairs ok", "up deg p95/max",
                     "offset px", "missed"], table)
        o = report["overall"]
        print(f"missed falls: {o['missed_falls']}; steps first reported at >= "
              f"{_fmt(o['steps_first_detection_min_m'], 2)} m; false alarms on hazard-free "
              f"walks: {_fmt(o.get('hazard_free_false_alarms_per_min', float('nan')), 2)}/min")
        drifted = [r["name"] for r in rows if r.get("disparity_offset_px") is not None
                   and abs(r["disparity_offset_px"]) > config.depth.offset_max_px]
        print("offset px: the disparity offset each walk's stream read off its ground at the "
              f"end (depth.offset_*); beyond {config.depth.offset_max_px:g} px: "
              f"{', '.join(drifted) or 'none'}")
        up = o.get("up_error_deg")
        if up is not None:
            print(f"up deg: the stream's up against gravity over {up['frames']} frames: mean "
                  f"{up['mean']:.2f}, p95 {up['p95']:.2f}, max {up['max']:.2f}; "
                  f"{up['over_3deg']} frames beyond 3 deg")
        sight = o.get("sight")
        if sight is not None:
            lowest = min((s for s in report["scenarios"] if s.get("sight")),
                         key=lambda s: s["sight"]["min"])
            print(f"sight: the share of the lower half with depth, lowest {sight['min']:.2f} "
                  f"({lowest['name']}), p5 {sight['p5']:.2f}, median {sight['median']:.2f}; "
                  f"{sight['not_looked_at']} frames under hazards.rules.min_sight_fraction "
                  f"{config.hazards.rules.min_sight_fraction:g}, not looked at for hazards")
    for fr in frame_reports:
        print(f"{fr['name']}:")
        print_table(["type", "distance m", "bearing deg", "height m", "steps", "riser m",
                     "tread m"],
                    [[h["type"], _fmt(h["distance_m"], 2), _fmt(h["bearing_deg"], 1),
                      _fmt(h["height_m"], 3), str(h["steps"] or "-"),
                      _fmt(h["riser_m"] if h["riser_m"] is not None else float("nan")),
                      _fmt(h["tread_m"] if h["tread_m"] is not None else float("nan"))]
                     for h in fr["hazards"]])
    return 0


def _up_text(up: dict[str, Any] | None) -> str:
    return "-" if up is None else f"{up['p95']:.1f}/{up['max']:.1f}"


def _offset_text(offset_px: float | None) -> str:
    return "-" if offset_px is None else f"{offset_px:+.2f}"


def _import_kinect(args: argparse.Namespace) -> int:
    from wearaid.evaluate.frames import import_kinect_stairs

    for path in import_kinect_stairs(Path(args.source), Path(args.out)):
        print(path)
    return 0


def _import_kitti(args: argparse.Namespace) -> int:
    from wearaid.evaluate.frames import import_kitti_stereo

    for path in import_kitti_stereo(Path(args.source), Path(args.out)):
        print(path)
    return 0


def _import_middlebury(args: argparse.Namespace) -> int:
    from wearaid.evaluate.frames import import_middlebury_stereo

    for path in import_middlebury_stereo(Path(args.source), Path(args.out)):
        print(path)
    return 0


def register(sub: Subparsers) -> None:
    """Add ``wearaid eval`` and ``wearaid frames``."""
    ev = sub.add_parser("eval", help="evaluate depth, planes and hazards against ground truth")
    ev_sub = ev.add_subparsers(dest="eval_command", required=True)

    planes = ev_sub.add_parser(
        "planes", help="the seed's Table 1: misclassification of ransac vs tensor voting"
    )
    planes.add_argument("inputs", nargs="*",
                        help="scenario names or labelled frame .npz files (default: every "
                        "built-in scenario with steps, curbs, stairs or drops)")
    planes.add_argument("--method", choices=["ransac", "tensor_voting", "all"], default="all")
    planes.add_argument("--overlay", metavar="DIR", help="write PNGs like the paper's figures")
    planes.add_argument("--times", type=float, nargs="+", metavar="T",
                        help="walk times of the rendered frames (default: 5%%, 35%%, 65%%)")
    planes.add_argument("--every", type=float, metavar="S",
                        help="instead: a frame every S seconds of each walk (the whole approach "
                        "to every step, not three moments of it)")
    planes.add_argument("--no-imu", action="store_true",
                        help="score every frame as if it came without an IMU: the up vector is "
                        "estimated from the cloud (where gravity is known, its error is reported)")
    planes.add_argument("--seed", type=int, default=0)
    planes.add_argument("--config", help="config file (default config/sim.yaml)")
    planes.add_argument("--json", action="store_true", help="print JSON instead of a table")
    planes.set_defaults(func=_eval_planes)

    depth = ev_sub.add_parser("depth", help="stereo depth against rendered and real truth")
    depth.add_argument("scenarios", nargs="*", help="scenario names (default: all built-in)")
    depth.add_argument("--seed", type=int, default=0)
    depth.add_argument("--no-real", action="store_true",
                       help="skip the real pairs of ../shared/data")
    depth.add_argument("--config", help="config file (default config/sim.yaml)")
    depth.add_argument("--json", action="store_true", help="print JSON instead of a table")
    depth.set_defaults(func=_eval_depth)

    hz = ev_sub.add_parser(
        "hazards", help="whole walks (or labelled frames) through the pipeline vs the truth"
    )
    hz.add_argument("inputs", nargs="*", help="scenario names or labelled frame .npz files "
                    "(default: every built-in scenario)")
    hz.add_argument("--overlay", metavar="DIR", help="write an annotated image sequence a walk")
    hz.add_argument("--recording", metavar="DIR", help="score a recorded walk of the one "
                    "scenario named (wearaid record --scenario NAME --out DIR) instead of "
                    "rendering it")
    hz.add_argument("--seed", type=int, default=None, help="the simulator's seed for the walks "
                    "(default: the config's sim.seed)")
    hz.add_argument("--seeds", type=int, default=1, metavar="N", help="render every walk with "
                    "N seeds from --seed on and pool them (one seed's figures flatter or "
                    "slander: textures and noise differ)")
    hz.add_argument("--no-imu", action="store_true", help="walk as if every IMU read failed: "
                    "the planes stage estimates the up vector from the cloud")
    hz.add_argument("--config", help="config file (default config/sim.yaml)")
    hz.add_argument("--json", action="store_true", help="print JSON instead of a table")
    hz.set_defaults(func=_eval_hazards)

    frames = sub.add_parser("frames", help="labelled frame files")
    frames_sub = frames.add_subparsers(dest="frames_command", required=True)
    kin = frames_sub.add_parser(
        "import-kinect", help="turn ../shared/data/kinect2_stairs into labelled frames"
    )
    kin.add_argument("source", help="the kinect2_stairs folder")
    kin.add_argument("--out", required=True, help="folder for the .npz files")
    kin.set_defaults(func=_import_kinect)
    kit = frames_sub.add_parser(
        "import-kitti", help="turn a KITTI stereo folder (../shared/data/kitti2012_000070) into "
        "labelled frames holding the pair, labelled from its LiDAR (score them with "
        "--config config/kitti.yaml)"
    )
    kit.add_argument("source", help="the folder with image_0, image_1, disp_occ, disp_noc, calib")
    kit.add_argument("--out", required=True, help="folder for the .npz files")
    kit.set_defaults(func=_import_kitti)
    mid = frames_sub.add_parser(
        "import-middlebury", help="turn Middlebury's motorcycle "
        "(../shared/data/middlebury2014_motorcycle) into a labelled frame holding the pair at "
        "370x250, labelled from its dense truth (score it with --config config/middlebury.yaml)"
    )
    mid.add_argument("source", help="the folder with motorcycle_left.png, _right.png, _disp.npz")
    mid.add_argument("--out", required=True, help="folder for the .npz file")
    mid.set_defaults(func=_import_middlebury)
