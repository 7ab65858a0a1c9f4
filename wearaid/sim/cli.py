"""``wearaid sim ...``: list the built-in scenarios, render a frame, render a whole walk.

Each rendered frame is written as the labelled frame ``.npz`` of DESIGN.md (left, right, points
from our depth stage, ground-truth depth, labels, planes, up, up_true, K, world_from_camera)
with PNG previews, so frames can be scored by ``wearaid eval`` like any recorded ones.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_OTHER, LABEL_VERTICAL
from wearaid.depth.alignment import AlignmentState
from wearaid.errors import ConfigError, DataError

if TYPE_CHECKING:
    from wearaid.depth.stereo import DepthResult, DepthStage

#: Preview colours (BGR) of the labels: horizontal red, vertical blue, other green.
_LABEL_BGR = {
    LABEL_HORIZONTAL: (0, 0, 255),
    LABEL_VERTICAL: (255, 0, 0),
    LABEL_OTHER: (0, 255, 0),
}
#: The depth preview's colour map spans 0 m to this.
_PREVIEW_MAX_DEPTH_M = 10.0


def _load_config(path: str | None) -> Any:
    from wearaid.config import CONFIG_DIR, load_config

    return load_config(Path(path) if path else CONFIG_DIR / "sim.yaml")


def _list(args: argparse.Namespace) -> int:
    from wearaid.sim.scenario import builtin_scenario_names, load_scenario

    names = builtin_scenario_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {load_scenario(name).description}")
    return 0


def labels_preview(labels: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 BGR picture of a label image (sky and unlabelled black)."""
    out = np.zeros((*labels.shape, 3), np.uint8)
    for label, bgr in _LABEL_BGR.items():
        out[labels == label] = bgr
    return out


def depth_preview(depth: NDArray[np.float32]) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 BGR colour-mapped depth, near warm, black where unknown."""
    valid = np.isfinite(depth)
    scaled = np.zeros(depth.shape, np.uint8)
    scaled[valid] = np.clip(255.0 * (1.0 - depth[valid] / _PREVIEW_MAX_DEPTH_M), 0, 255).astype(
        np.uint8
    )
    out = np.asarray(cv2.applyColorMap(scaled, cv2.COLORMAP_JET), dtype=np.uint8)
    out[~valid] = 0
    return out


def write_frame(
    out_dir: Path, stem: str, frame: Any, stage: DepthStage
) -> tuple[Path, DepthResult]:
    """Write one labelled frame (.npz) and its PNG previews, at the size of the cloud that
    ``stage`` (a DepthStage) makes of it (a reduced pair's truth sampled on the cloud's grid);
    return the .npz path and the depth result."""
    result = stage.process(frame.left, frame.right, alignment=AlignmentState(), measure=True)
    left, right = result.left, stage.reduce(stage.rectify(frame.left, frame.right)[1])
    depth, labels = stage.sample(frame.depth), stage.sample(frame.labels)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{stem}.npz"
    np.savez_compressed(
        path,
        left=left,
        right=right,
        points=result.points,
        depth=depth,
        labels=labels,
        planes=stage.sample(frame.planes),
        up=frame.up_imu,
        up_true=frame.up_true,
        K=result.K,
        world_from_camera=frame.world_from_camera,
    )
    previews = {
        "left": left,
        "right": right,
        "labels": labels_preview(labels),
        "depth": depth_preview(depth),
    }
    for name, image in previews.items():
        target = out_dir / f"{stem}_{name}.png"
        if not cv2.imwrite(str(target), image):
            raise DataError(f"{target}: cannot write the {name} preview")
    return path, result


def _render(args: argparse.Namespace) -> int:
    from wearaid.depth.stereo import DepthStage
    from wearaid.sim.render import render_frame, rig_calibration
    from wearaid.sim.scenario import load_scenario

    config = _load_config(args.config)
    scenario = load_scenario(args.scenario)
    if not 0.0 <= args.time <= scenario.walk.duration_s:
        raise ConfigError(
            f"--time: expected 0..{scenario.walk.duration_s:g} s (the walk of "
            f"{scenario.name!r}), got {args.time!r}"
        )
    seed = config.sim.seed if args.seed is None else args.seed
    t0 = time.perf_counter()
    frame = render_frame(scenario, args.time, config.sim, seed)
    t1 = time.perf_counter()
    stage = DepthStage(rig_calibration(config.sim), config.depth)
    path, result = write_frame(Path(args.out), f"{scenario.name}_t{args.time:.2f}", frame, stage)
    valid = float(np.isfinite(result.points[..., 2]).mean())
    print(f"{path}  (rendered in {(t1 - t0) * 1e3:.0f} ms, depth valid {valid:.1%})")
    return 0


def _walk(args: argparse.Namespace) -> int:
    from wearaid.depth.stereo import DepthStage
    from wearaid.sim.render import render_frame, rig_calibration
    from wearaid.sim.scenario import load_scenario
    from wearaid.sim.walker import expected_hazards_at

    if args.every < 1:
        raise ConfigError(f"--every: expected an integer >= 1, got {args.every!r}")
    config = _load_config(args.config)
    sim = config.sim
    scenario = load_scenario(args.scenario)
    seed = sim.seed if args.seed is None else args.seed
    stage = DepthStage(rig_calibration(sim), config.depth)
    count = int(scenario.walk.duration_s * sim.rig.fps + 1e-9) + 1
    indices = list(range(0, count, args.every))
    rows: list[dict[str, Any]] = []
    render_ms: list[float] = []
    for k, index in enumerate(indices):
        t = index / sim.rig.fps
        t0 = time.perf_counter()
        frame = render_frame(scenario, t, sim, seed)
        render_ms.append((time.perf_counter() - t0) * 1e3)
        path, result = write_frame(Path(args.out), f"{scenario.name}_f{index:04d}", frame, stage)
        hazards = expected_hazards_at(scenario, t, sim)
        nearest = min(hazards, key=lambda h: h.distance_m, default=None)
        rows.append(
            {
                "frame": index,
                "t_s": round(t, 3),
                "file": str(path),
                "render_ms": round(render_ms[-1], 1),
                "depth_valid_fraction": round(float(np.isfinite(result.points[..., 2]).mean()), 4),
                "nearest_hazard": None if nearest is None else nearest.type,
                "nearest_distance_m": None if nearest is None else round(nearest.distance_m, 2),
                "nearest_bearing_deg": None if nearest is None else round(nearest.bearing_deg, 1),
                "nearest_in_view": None if nearest is None else nearest.in_view,
            }
        )
        print(
            f"\r{scenario.name}: frame {k + 1}/{len(indices)} (t = {t:.2f} s)",
            end="",
            file=sys.stderr,
            flush=True,
        )
    print(file=sys.stderr)
    summary = {
        "scenario": scenario.name,
        "frames": len(rows),
        "render_ms_median": round(statistics.median(render_ms), 1),
        "render_ms_max": round(max(render_ms), 1),
    }
    if args.json:
        print(json.dumps({"summary": summary, "frames": rows}, indent=2))
        return 0
    print(f"{'frame':>5} {'t_s':>6} {'render_ms':>9} {'depth_valid':>11}  nearest expected hazard")
    for row in rows:
        hazard = (
            "-"
            if row["nearest_hazard"] is None
            else f"{row['nearest_hazard']} at {row['nearest_distance_m']:.2f} m, "
            f"{row['nearest_bearing_deg']:+.1f} deg"
            + ("" if row["nearest_in_view"] else " (out of view)")
        )
        print(
            f"{row['frame']:>5} {row['t_s']:>6.2f} {row['render_ms']:>9.1f} "
            f"{row['depth_valid_fraction']:>11.1%}  {hazard}"
        )
    print(
        f"{summary['frames']} frames of {scenario.name} in {args.out}; render "
        f"{summary['render_ms_median']} ms median, {summary['render_ms_max']} ms max"
    )
    return 0


def _bench(args: argparse.Namespace) -> int:
    from wearaid.sim.render import render_frame
    from wearaid.sim.scenario import builtin_scenario_names, load_scenario

    if args.every < 1:
        raise ConfigError(f"--every: expected an integer >= 1, got {args.every!r}")
    config = _load_config(args.config)
    sim = config.sim
    names = args.scenarios or builtin_scenario_names()
    rows = []
    every_ms: list[float] = []
    for k, name in enumerate(names):
        scenario = load_scenario(name)
        render_frame(scenario, 0.0, sim, sim.seed)  # builds the cached geometry and textures
        count = int(scenario.walk.duration_s * sim.rig.fps + 1e-9) + 1
        ms = []
        for index in range(0, count, args.every):
            t0 = time.perf_counter()
            render_frame(scenario, index / sim.rig.fps, sim, sim.seed)
            ms.append((time.perf_counter() - t0) * 1e3)
        every_ms += ms
        rows.append(
            {
                "scenario": scenario.name,
                "frames": len(ms),
                "median_ms": round(statistics.median(ms), 1),
                "max_ms": round(max(ms), 1),
            }
        )
        print(
            f"\rbench: {k + 1}/{len(names)} {scenario.name:<24}",
            end="",
            file=sys.stderr,
            flush=True,
        )
    print(file=sys.stderr)
    ordered = sorted(every_ms)
    overall = {
        "frames": len(ordered),
        "median_ms": round(statistics.median(ordered), 1),
        "p90_ms": round(ordered[min(len(ordered) - 1, int(0.9 * len(ordered)))], 1),
        "size": f"{sim.rig.width_px}x{sim.rig.height_px}",
    }
    if args.json:
        print(json.dumps({"scenarios": rows, "overall": overall}, indent=2))
        return 0
    print(f"{'scenario':<24} {'frames':>6} {'median_ms':>9} {'max_ms':>7}")
    for row in rows:
        print(
            f"{row['scenario']:<24} {row['frames']:>6} {row['median_ms']:>9.1f} "
            f"{row['max_ms']:>7.1f}"
        )
    print(
        f"one stereo pair with truth at {overall['size']}: {overall['median_ms']} ms median, "
        f"{overall['p90_ms']} ms 90th percentile over {overall['frames']} frames"
    )
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``wearaid sim`` and its sub-commands."""
    sim = sub.add_parser("sim", help="the simulated eyepiece: scenarios rendered with truth")
    sim_sub = sim.add_subparsers(dest="sim_command", required=True)

    listing = sim_sub.add_parser("list", help="the built-in scenarios, one a line")
    listing.set_defaults(func=_list)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("scenario", help="a built-in scenario name or a scenario .yaml path")
        p.add_argument("--out", required=True, help="folder for the .npz frames and previews")
        p.add_argument("--config", help="config file (default: config/sim.yaml)")
        p.add_argument("--seed", type=int, help="seed of textures and noise (default: sim.seed)")

    render = sim_sub.add_parser(
        "render", help="render one labelled frame (.npz of DESIGN.md) and PNG previews"
    )
    common(render)
    render.add_argument("--time", type=float, required=True, help="walk time, seconds")
    render.set_defaults(func=_render)

    walk = sim_sub.add_parser("walk", help="render a whole walk to labelled frames")
    common(walk)
    walk.add_argument("--every", type=int, default=1, help="keep every N-th frame (default 1)")
    walk.add_argument("--json", action="store_true", help="print the table as JSON")
    walk.set_defaults(func=_walk)

    bench = sim_sub.add_parser("bench", help="time the renderer over walks (a benchmark)")
    bench.add_argument("scenarios", nargs="*", help="scenario names or paths (default: all)")
    bench.add_argument("--every", type=int, default=5, help="time every N-th frame (default 5)")
    bench.add_argument("--config", help="config file (default: config/sim.yaml)")
    bench.add_argument("--json", action="store_true", help="print the table as JSON")
    bench.set_defaults(func=_bench)
