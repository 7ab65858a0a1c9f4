"""A constant disparity offset, read off the ground against gravity, and what undoing it buys.

    python benchmarks/disparity_offset.py [--config FILE] [--seed N] [--json OUT.json]

A right camera turned about its y axis since calibration (a yaw; `sim.noise.right_misalignment_deg`
[0, yaw, 0]) adds the same offset to every disparity: rows cannot show it (the depth stage's row
alignment does not see it), and the cloud's depth is biased more the farther it is. A ground
plane stays a plane under it, but tilts: in inverse depth, ``1/Z = a X + b Y + c`` over the
normalised image coordinates, gravity ``n`` (unit, up, camera frame) and the camera's height
``h`` give ``(a, b, c) = -n / h``, and an offset ``delta`` (pixels) adds ``delta / (f B)`` to
``c`` alone. So, per frame, ``1/h`` from ``a`` and ``b`` and the offset from ``c``. Gravity is
the simulated IMU's (noisy, as a walker's) and, to tell that noise from the stereo's own bias,
the renderer's true up.

Renders the default 33 frames (`eval planes`' scenarios and times), fits tensor voting's model
to each, prints the per-frame offsets' median and spread, then scores the frames as they are
and with the median offset undone (each point's depth recomputed from its disparity less the
offset). Not part of the test suite. The reading is `wearaid.depth.offset`'s, which a stream
reports (`depth.offset_*`) but does not undo (docs/notes/session16.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from wearaid.config import CONFIG_DIR, load_config
from wearaid.depth.offset import ground_offset_px
from wearaid.evaluate.cli import step_scenarios
from wearaid.evaluate.planes import EvalFrame, evaluate_frames, run_method, scenario_frames


def undo_offset(frame: EvalFrame, offset_px: float, fb_px_m: float,
                max_range_m: float) -> EvalFrame:
    """The frame's cloud as its disparities less ``offset_px`` would give it."""
    z = frame.points[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        fixed = fb_px_m / (fb_px_m / z - offset_px)
        fixed[~(fixed > 0) | (fixed > max_range_m)] = np.nan
        points = frame.points * (fixed / z)[..., None]
    return dataclasses.replace(frame, points=points.astype(np.float32))


def main() -> int:
    """Measure and print; the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=CONFIG_DIR / "sim.yaml")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    config = load_config(args.config)
    fb = 0.0
    frames, by_imu, by_truth = [], [], []
    for frame in scenario_frames(step_scenarios(), config, None, args.seed):
        assert frame.up is not None and frame.up_true is not None and frame.K is not None
        fb = float(frame.K[0, 0]) * config.sim.rig.baseline_m
        model, _ = run_method(frame, config, "tensor_voting")
        frames.append(frame)
        if model.ground_id >= 0:
            ground = model.planes[model.ground_id]
            at_imu = ground_offset_px(ground.normal, ground.offset, frame.up, fb)
            at_truth = ground_offset_px(ground.normal, ground.offset, frame.up_true, fb)
            if at_imu is not None and at_truth is not None:
                by_imu.append(at_imu)
                by_truth.append(at_truth)
        print(f"disparity_offset: {frame.name}", file=sys.stderr, flush=True)
    imu, truth = np.array(by_imu), np.array(by_truth)
    offset = float(np.median(imu))
    scores = {}
    for name, scored in (("as matched", frames),
                         ("median offset undone", [undo_offset(f, offset, fb,
                                                               config.depth.max_range_m)
                                                   for f in frames])):
        summary = evaluate_frames(iter(scored), config, ["tensor_voting"], None)["summary"]
        scores[name] = summary["tensor_voting"]
    print(f"{len(frames)} frames ({len(imu)} with a ground), config {args.config}, seed "
          f"{args.seed}, f*B {fb:.2f} px m")
    print("ground's disparity offset px   median   mean    std")
    for label, v in (("against the IMU's up", imu), ("against the true up", truth)):
        print(f"{label:<30} {np.median(v):+7.3f} {v.mean():+7.3f} {v.std():6.3f}")
    print("tensor voting                   mean    max  over 0.05")
    for name, s in scores.items():
        print(f"{name:<30} {s['mean']:.4f} {s['max']:.3f} {s['over_0.05']:>4}")
    if args.json:
        args.json.write_text(json.dumps({
            "config": str(args.config), "seed": args.seed, "fb_px_m": fb,
            "offset_px_imu": imu.tolist(), "offset_px_truth": truth.tolist(),
            "median_offset_px": offset, "tensor_voting": scores,
        }, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
