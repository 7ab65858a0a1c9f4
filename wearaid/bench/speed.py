"""How fast each stage runs: rendered walks through the pipeline and the cue policy.

Frames are rendered first (render time is no part of the figures) into a temporary ``.npz``;
each resolution is then timed in a fresh Python process (:mod:`wearaid.bench.worker`), so that
its peak resident memory is the pipeline's own, not the renderer's nor another resolution's.

The timed frame is what the daemon does for each camera frame: ``Pipeline.process`` (rectify
to hazards, timed by the pipeline itself) and the cue policy (``CuePlayer.update`` on the null
sink and ``plan_belt``), timed here.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wearaid.bench.config import SpeedBenchConfig
from wearaid.config import Config
from wearaid.depth.stereo import DepthStage, reduction_factor
from wearaid.errors import ConfigError, WearaidError
from wearaid.pipeline import STAGES
from wearaid.schema import build, to_plain

#: Every stage reported, in the order of the data: the pipeline's, then the cue policy.
BENCH_STAGES = (*STAGES, "cue_policy")

#: The default resolutions: the seed's (a Bumblebee's) and VGA.
DEFAULT_RESOLUTIONS = ((320, 240), (640, 480))

#: Environment variables that size the thread pools of OpenBLAS, OpenMP, numba and OpenCV.
THREAD_ENV = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
    "OPENCV_FOR_THREADS_NUM",
)

Progress = Callable[[str], None]

_RESOLUTION = re.compile(r"^(\d+)[xX](\d+)$")


def parse_resolution(text: str) -> tuple[int, int]:
    """``"640x480"`` to ``(640, 480)``.

    Raises
    ------
    ConfigError
        Not of the form WIDTHxHEIGHT.
    """
    match = _RESOLUTION.match(text.strip())
    if match is None:
        raise ConfigError(f"--resolution: expected WIDTHxHEIGHT such as '640x480', got {text!r}")
    return int(match.group(1)), int(match.group(2))


def config_at(config: Config, width_px: int, height_px: int) -> Config:
    """``config`` with the simulated rig at another resolution, seeing the same near range.

    The disparity of a point scales with the width of the image matched (same field of view
    and baseline), so an explicit ``depth.num_disparities`` is scaled by the ratio of the
    clouds' widths (the camera's, or 1/k of it with ``depth.process_width_px``) and rounded up
    to a multiple of 16 (64 at 320 px becomes 48 at 200 px; a 640 px camera's cloud is 320 px
    wide, so it stays 64): the nearest point matched stays as near.
    """
    rig = config.sim.rig
    # The cloud's width, not the camera's, sets the reduced match's disparities: a pair wider
    # than depth.process_width_px is matched at 1/k of its size.
    pw = config.depth.process_width_px
    scale = ((width_px / reduction_factor(width_px, pw))
             / (rig.width_px / reduction_factor(rig.width_px, pw)))
    # An automatic range (0) follows the rig's focal length by itself.
    num_disparities = (16 * max(1, math.ceil(config.depth.num_disparities * scale / 16))
                       if config.depth.num_disparities else 0)
    try:
        return dataclasses.replace(
            config,
            sim=dataclasses.replace(
                config.sim, rig=dataclasses.replace(rig, width_px=width_px, height_px=height_px)
            ),
            depth=dataclasses.replace(config.depth, num_disparities=num_disparities),
        )
    except ValueError as exc:
        raise ConfigError(f"--resolution {width_px}x{height_px}: {exc}") from exc


def frame_plan(scenarios: Sequence[str], frames: int) -> list[tuple[str, int]]:
    """How many frames each scenario gets: ``frames`` shared as evenly as possible."""
    if not scenarios:
        raise ConfigError("--scenarios: expected at least one scenario name, got none")
    base, extra = divmod(frames, len(scenarios))
    plan = [(name, base + (1 if k < extra else 0)) for k, name in enumerate(scenarios)]
    return [(name, n) for name, n in plan if n > 0]


def render_frames(
    config: Config,
    scenarios: Sequence[str],
    frames: int,
    warmup_frames: int,
    seed: int,
    path: Path,
    progress: Progress,
) -> int:
    """Render the walks into ``path`` (an ``.npz``); return the number of frames written.

    Each scenario contributes consecutive frames at the rig's rate from the walk's start (the
    tracker sees a stream, as in the daemon). The first ``warmup_frames`` are extra frames of
    the first scenario's walk, ahead of the timed ones.

    Arrays: ``left_i``, ``right_i`` (H, W) uint8; ``up_i`` (3,) float64 (the IMU's);
    ``t_i`` walk time in s; ``stream_i`` index of the scenario; ``warmup`` their count.
    """
    from wearaid.sim.render import renderer_for
    from wearaid.sim.scenario import load_scenario

    fps = config.sim.rig.fps
    arrays: dict[str, Any] = {"warmup": np.int64(warmup_frames)}
    i = 0
    plan = frame_plan(scenarios, frames)
    jobs = [(plan[0][0], -1, warmup_frames), *[(n, k, c) for k, (n, c) in enumerate(plan)]]
    t0 = time.perf_counter()
    for name, stream, count in jobs:
        renderer = renderer_for(load_scenario(name), config.sim)
        for j in range(count):
            rendered = renderer.render(j / fps, seed)
            arrays[f"left_{i}"] = rendered.left
            arrays[f"right_{i}"] = rendered.right
            arrays[f"up_{i}"] = rendered.up_imu
            arrays[f"t_{i}"] = np.float64(j / fps)
            arrays[f"stream_{i}"] = np.int64(stream)
            i += 1
        progress(
            f"rendered {name}: {count} frame(s)"
            f"{' (warm-up)' if stream < 0 else ''}, {time.perf_counter() - t0:.1f} s"
        )
    np.savez(path, **arrays)
    return i


def time_frames(
    path: Path, config: Config, bench: SpeedBenchConfig, progress: Progress
) -> dict[str, Any]:
    """Time every frame of a rendered ``.npz`` (runs inside the worker process).

    Returns
    -------
    ``{"frames": [{stage: ms, ..., "total": ms, "pipeline_total": ms, "stream": k}],
    "warmup_ms": [ms, ...], "peak_rss_mb": m}``
    """
    from wearaid.audio.null_sink import NullSink
    from wearaid.belt.policy import BeltPolicyState, plan_belt
    from wearaid.capture.base import StereoFrame
    from wearaid.cues.player import CuePlayer
    from wearaid.pipeline import Pipeline
    from wearaid.sim.render import rig_calibration

    pipeline = Pipeline(rig_calibration(config.sim), config)
    sink = NullSink(config.audio.sample_rate_hz)
    player = CuePlayer(config.cues, sink)
    belt_state = BeltPolicyState()
    records: list[dict[str, float]] = []
    warmup_ms: list[float] = []
    with np.load(path) as data:
        warmup = int(data["warmup"])
        count = sum(1 for key in data.files if key.startswith("left_"))
        stream_before = -2
        for i in range(count):
            stream = int(data[f"stream_{i}"])
            if stream != stream_before:
                pipeline.reset()  # a new walk: forget the ground and the tracks
                stream_before = stream
            t_walk = float(data[f"t_{i}"])
            frame = StereoFrame(
                left=data[f"left_{i}"],
                right=data[f"right_{i}"],
                t_s=time.monotonic(),
                source_t_s=t_walk,
                index=i,
                up=data[f"up_{i}"],
            )
            now_s = (stream + 1) * bench.scenario_gap_s + t_walk  # warm-up is stream -1
            cpu0 = time.process_time()
            result = pipeline.process(frame)
            t0 = time.perf_counter()
            player.update(result.hazards, now_s)
            belt_state = plan_belt(result.hazards, now_s, belt_state, config.belt).state
            cue_ms = (time.perf_counter() - t0) * 1e3
            cpu_ms = (time.process_time() - cpu0) * 1e3
            if i < warmup:
                warmup_ms.append(result.timings_ms["total"] + cue_ms)
                continue
            record = {name: result.timings_ms[name] for name in STAGES}
            record["cue_policy"] = cue_ms
            record["pipeline_total"] = result.timings_ms["total"]
            record["total"] = result.timings_ms["total"] + cue_ms
            record["cpu"] = cpu_ms
            record["hazards_reported"] = float(len(result.hazards))
            record["stream"] = float(stream)
            records.append(record)
            done = i - warmup + 1
            if done % 10 == 0 or done == count - warmup:
                progress(f"timed {done}/{count - warmup} frames")
    player.close()
    sink.close()
    return {"frames": records, "warmup_ms": warmup_ms, "peak_rss_mb": peak_rss_mb()}


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, MB (``ru_maxrss`` is in KiB on Linux)."""
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / 1024.0


def median_p95(values: Iterable[float]) -> dict[str, float]:
    """``{"median": ms, "p95": ms}`` of some timings (linear interpolation)."""
    array = np.asarray(list(values), dtype=np.float64)
    if array.size == 0:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(array)), "p95": float(np.percentile(array, 95))}


def summarize(
    resolution: tuple[int, int], timed: Mapping[str, Any], num_disparities: int
) -> dict[str, Any]:
    """One entry of the report's ``runs`` from the worker's per-frame records."""
    frames: list[dict[str, float]] = timed["frames"]
    total = median_p95(f["total"] for f in frames)
    return {
        "resolution": [resolution[0], resolution[1]],
        "stages_ms": {name: median_p95(f[name] for f in frames) for name in BENCH_STAGES},
        "total_ms": total,
        "pipeline_total_ms": median_p95(f["pipeline_total"] for f in frames),
        # CPU time of all the process's threads over the frame: less sensitive than wall time
        # to other programs' load; above wall time when a library's threads run in parallel.
        "cpu_ms": median_p95(f["cpu"] for f in frames),
        "fps": 1000.0 / total["median"] if total["median"] > 0 else float("nan"),
        "peak_rss_mb": float(timed["peak_rss_mb"]),
        "frames": len(frames),
        "warmup_ms": list(timed["warmup_ms"]),
        "num_disparities": num_disparities,
        "hazards_reported_mean": float(np.mean([f["hazards_reported"] for f in frames]))
        if frames
        else float("nan"),
    }


def run_worker(frames_path: Path, config: Config, bench: SpeedBenchConfig) -> dict[str, Any]:
    """Time a rendered ``.npz`` in a fresh interpreter; its progress goes to our stderr."""
    config_path = frames_path.with_suffix(".config.json")
    bench_path = frames_path.with_suffix(".bench.json")
    config_path.write_text(json.dumps(to_plain(config)))
    bench_path.write_text(json.dumps(to_plain(bench)))
    command = [
        sys.executable,
        "-m",
        "wearaid.bench.worker",
        str(frames_path),
        str(config_path),
        str(bench_path),
    ]
    done = subprocess.run(command, stdout=subprocess.PIPE, text=True, check=False)
    if done.returncode != 0:
        raise WearaidError(
            f"bench worker failed with status {done.returncode}: {' '.join(command)}"
        )
    report: dict[str, Any] = json.loads(done.stdout)
    return report


def rig_disparities(config: Config) -> int:
    """The disparity range the depth stage searches for the simulated rig of ``config``."""
    from wearaid.sim.render import rig_calibration

    return DepthStage(rig_calibration(config.sim), config.depth).num_disparities


def run_speed(
    config: Config,
    resolutions: Sequence[tuple[int, int]],
    scenarios: Sequence[str],
    bench: SpeedBenchConfig,
    progress: Progress,
) -> dict[str, Any]:
    """The speed report: ``{"runs": [...], "scenarios": [...], "machine": {...}}``."""
    runs = []
    with tempfile.TemporaryDirectory(prefix="wearaid-bench-") as tmp:
        for width, height in resolutions:
            at = config_at(config, width, height)
            tag = f"{width}x{height}"
            frames_path = Path(tmp) / f"frames_{tag}.npz"
            say = _prefixed(progress, tag)
            render_frames(
                at, scenarios, bench.frames, bench.warmup_frames, bench.seed, frames_path, say
            )
            timed = run_worker(frames_path, at, bench)
            run = summarize((width, height), timed, rig_disparities(at))
            say(
                f"median {run['total_ms']['median']:.1f} ms, p95 {run['total_ms']['p95']:.1f} "
                f"ms, {run['fps']:.1f} fps, peak RSS {run['peak_rss_mb']:.0f} MB"
            )
            runs.append(run)
            frames_path.unlink()
    return {"runs": runs, "scenarios": list(scenarios), "machine": machine()}


def machine() -> dict[str, Any]:
    """What the figures were measured on: cores, load, CPU model, Python."""
    import os
    import platform

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpus": os.cpu_count(),
        "cpu": cpu,
        "load_avg_1_5_15": list(load),
        "python": platform.python_version(),
        # Thread pools change the figures a lot on a shared 2-core machine: say what was set.
        "thread_env": {k: os.environ[k] for k in THREAD_ENV if k in os.environ},
        "source": source_state(),
    }


def source_state() -> dict[str, Any]:
    """The commit measured and the files changed since (others may be tuning the stages)."""
    repo = Path(__file__).resolve().parent.parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=repo,
            text=True,
            capture_output=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--", "wearaid"],
            cwd=repo,
            text=True,
            capture_output=True,
            check=True,
            timeout=10,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "changed": []}
    changed = [line[3:] for line in status.splitlines() if line[:2].strip()]
    return {"commit": head, "changed": changed}


def load_bench_json(text: str) -> SpeedBenchConfig:
    """The worker's bench settings from their JSON."""
    return build(SpeedBenchConfig, json.loads(text), "bench")


def _prefixed(progress: Progress, tag: str) -> Progress:
    def say(message: str) -> None:
        progress(f"{tag}: {message}")

    return say
