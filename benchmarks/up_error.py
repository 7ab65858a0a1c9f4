"""How far the planar model's up vector is from the truth, against the simulated IMU's.

    python benchmarks/up_error.py [--config FILE] [--every 0.7] [--json OUT.json] [SCENARIO ...]

Renders every built-in walk (or the ones named) every ``--every`` seconds, runs our depth stage
and tensor voting's planar model on it with the noisy IMU up, and compares the model's up and
the IMU's with the renderer's true up. Prints the mean, 95th percentile and max of both and the
frames where the model is a degree or more worse than its IMU (the ground refinement tilted by
something that is not the ground), worst first. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from wearaid.config import CONFIG_DIR, load_config
from wearaid.evaluate.planes import angle_deg, run_method, scenario_frames
from wearaid.sim.scenario import builtin_scenario_names, load_scenario


def main() -> int:
    """Measure and print; the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help="built-in scenario names (default: all)")
    ap.add_argument("--config", type=Path, default=CONFIG_DIR / "default.yaml")
    ap.add_argument("--every", type=float, default=0.7, help="seconds between frames")
    ap.add_argument("--json", type=Path, help="also write the per-frame rows here")
    args = ap.parse_args()
    config = load_config(args.config)
    rows: list[tuple[str, float, float]] = []  # frame, IMU's error, model's error (deg)
    for name in args.scenarios or builtin_scenario_names():
        times = np.arange(0.5, load_scenario(name).walk.duration_s, args.every).tolist()
        for frame in scenario_frames([name], config, times, seed=0):
            assert frame.up is not None and frame.up_true is not None  # rendered frames
            model, _ = run_method(frame, config, "tensor_voting")
            rows.append((frame.name, angle_deg(frame.up, frame.up_true),
                         angle_deg(model.up, frame.up_true)))
        print(f"up_error: {name} done ({len(rows)} frames)", file=sys.stderr, flush=True)
    imu = np.array([r[1] for r in rows])
    mod = np.array([r[2] for r in rows])
    print(f"{len(rows)} frames, config {args.config}")
    print("up error deg   mean    p95    max")
    for label, v in (("IMU (sim)", imu), ("planar model", mod)):
        print(f"{label:<13} {v.mean():6.2f} {np.percentile(v, 95):6.2f} {v.max():6.2f}")
    worse = sorted((r for r in rows if r[2] - r[1] >= 1.0), key=lambda r: r[1] - r[2])
    print(f"model 1 deg or more worse than the IMU: {len(worse)}")
    for frame_name, imu_deg, model_deg in worse:
        print(f"  {frame_name:<24} IMU {imu_deg:.2f}  model {model_deg:.2f}")
    if args.json:
        args.json.write_text(json.dumps(
            [{"frame": f, "imu_deg": i, "model_deg": m} for f, i, m in rows], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
