"""Where a frame's time goes: cProfile of Pipeline.process over rendered walks.

    python benchmarks/profile_pipeline.py [--resolution 640x480] [--frames 6] [--top 25]
                                          [--callers percentile]

Renders ``--frames`` consecutive frames of each scenario (not profiled), warms up, then
profiles the pipeline over all of them and prints the functions by cumulative and by own time,
per frame. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time

from wearaid.bench.speed import config_at, parse_resolution
from wearaid.capture.base import StereoFrame
from wearaid.config import CONFIG_DIR, load_config
from wearaid.pipeline import Pipeline
from wearaid.sim.render import RenderedFrame, renderer_for, rig_calibration
from wearaid.sim.scenario import load_scenario

SCENARIOS = ("curb_down", "stairs_up", "cluttered_street", "box_obstacle")


def main() -> int:
    """Profile and print; the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="320x240")
    parser.add_argument("--frames", type=int, default=6, help="frames per scenario")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--callers", metavar="NAME",
                        help="also print who calls the functions matching NAME, and how long")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    args = parser.parse_args()
    width, height = parse_resolution(args.resolution)
    config = config_at(load_config(CONFIG_DIR / "sim.yaml"), width, height)
    fps = config.sim.rig.fps
    walks: list[list[RenderedFrame]] = []
    for name in args.scenarios:
        renderer = renderer_for(load_scenario(name), config.sim)
        walks.append([renderer.render(j / fps, 0) for j in range(args.frames)])
        print(f"rendered {name}", file=sys.stderr)
    pipeline = Pipeline(rig_calibration(config.sim), config)
    for rendered in walks[0][:2]:  # warm-up: numba loads its kernels
        pipeline.process(StereoFrame(rendered.left, rendered.right, 0.0, 0.0, 0, rendered.up_imu))
    profile = cProfile.Profile()
    count = 0
    profile.enable()
    for walk in walks:
        pipeline.reset()
        for j, rendered in enumerate(walk):
            frame = StereoFrame(
                rendered.left, rendered.right, time.monotonic(), j / fps, j, rendered.up_imu
            )
            pipeline.process(frame)
            count += 1
    profile.disable()
    for order in ("cumulative", "tottime"):
        text = io.StringIO()
        stats = pstats.Stats(profile, stream=text)
        stats.sort_stats(order).print_stats(args.top)
        print(f"== {count} frames at {width}x{height}, by {order} (divide by {count} per frame)")
        print(text.getvalue())
    if args.callers:
        text = io.StringIO()
        pstats.Stats(profile, stream=text).sort_stats("cumulative").print_callers(args.callers)
        print(f"== callers of {args.callers}")
        print(text.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
