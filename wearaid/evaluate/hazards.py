"""``wearaid eval hazards``: whole walks through the pipeline against the scenarios' truth.

Each scenario's walk is rendered frame by frame (the sim camera and IMU, unpaced), run through
depth, planes, hazards and tracking exactly as in the daemon, and every reported hazard is
matched, frame by frame, with the hazards the scenario expects (same family: a step may be
reported as stairs and a step down as a drop-off; within a gate that grows with distance).

Measures: ``recall`` (expected hazards reported while still at least 1.5 m away, or at all if
the walk never comes that close), ``precision`` and ``false_alarms_per_min`` (over tracks:
a track that never matched anything is a false alarm), ``first_detection_m`` (median distance
at the first match), ``distance_error_m``, ``bearing_error_deg`` and ``height_error_m``
(medians over matched frames), ``stair_count_exact`` (flights whose reported step count, at
the last match, is right).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from wearaid.config import Config
from wearaid.errors import DataError, EndOfStream
from wearaid.evaluate.frames import LabelledFrame
from wearaid.evaluate.planes import angle_deg
from wearaid.hazards.rules import GroundState, Observation, detect_hazards
from wearaid.hazards.tracking import FAMILY
from wearaid.hazards.types import Hazard, HazardType
from wearaid.pipeline import FrameResult, Pipeline
from wearaid.planes.detector import detect_planes
from wearaid.planes.geometry import bearing_deg

#: Walks with no hazard at all: their reports are the false alarms that matter most.
HAZARD_FREE = ("flat_sidewalk", "ramp", "textured_plaza")

_NEAR_M = 1.5


@dataclass(frozen=True)
class _Match:
    expected: int
    track_id: int
    t_s: float
    expected_distance_m: float
    distance_error_m: float
    bearing_error_deg: float
    height_error_m: float | None
    steps_ok: bool | None
    reported_steps: int | None = None


def _xz(distance_m: float, bearing: float) -> tuple[float, float]:
    b = math.radians(bearing)
    return distance_m * math.sin(b), distance_m * math.cos(b)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def match_frame(hazards: Sequence[Hazard], expected: Sequence[Any], t_s: float,
                gate_m: float = 1.0) -> list[_Match]:
    """Pair reported hazards with expected ones (same family, nearest first, within the gate)."""
    pairs = []
    for hi, h in enumerate(hazards):
        hx, hz = _xz(h.distance_m, h.bearing_deg)
        for ei, e in enumerate(expected):
            if FAMILY.get(HazardType(e.type)) != FAMILY[h.type]:
                continue
            d = math.hypot(hx - e.x_m, hz - e.z_m)
            if d <= gate_m + 0.15 * e.distance_m:
                pairs.append((d, hi, ei))
    pairs.sort()
    used_h: set[int] = set()
    used_e: set[int] = set()
    out = []
    for _, hi, ei in pairs:
        if hi in used_h or ei in used_e:
            continue
        used_h.add(hi)
        used_e.add(ei)
        h, e = hazards[hi], expected[ei]
        out.append(_Match(
            expected=ei, track_id=h.track_id, t_s=t_s, expected_distance_m=e.distance_m,
            distance_error_m=abs(h.distance_m - e.distance_m),
            bearing_error_deg=_angle_diff(h.bearing_deg, e.bearing_deg),
            height_error_m=None if e.height_m is None else abs(h.height_m - e.height_m),
            steps_ok=None if e.steps is None else (h.steps == e.steps),
            reported_steps=h.steps,
        ))
    return out


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def scenario_measures(
    n_expected: int, expected_types: Sequence[str], min_distance: Sequence[float],
    matches: Sequence[_Match], tracks: dict[int, Hazard], minutes: float,
) -> dict[str, Any]:
    """The measures of one walk (or, pooled, of several)."""
    detected = 0
    first: list[float] = []
    stairs_total = stairs_exact = 0
    for ei in range(n_expected):
        mine = [m for m in matches if m.expected == ei]
        early = [m for m in mine if m.expected_distance_m >= _NEAR_M or min_distance[ei] >= _NEAR_M]
        if early:
            detected += 1
        if mine:
            first.append(min(mine, key=lambda m: m.t_s).expected_distance_m)
        if expected_types[ei] in ("stairs_up", "stairs_down"):
            stairs_total += 1
            counted = [m for m in mine if m.steps_ok is not None and m.reported_steps]
            if counted and max(counted, key=lambda m: m.t_s).steps_ok:
                stairs_exact += 1
    matched_tracks = {m.track_id for m in matches}
    false_tracks = [t for t in tracks if t not in matched_tracks]
    heights = [m.height_error_m for m in matches if m.height_error_m is not None]
    return {
        "expected": n_expected,
        "detected": detected,
        "recall": detected / n_expected if n_expected else float("nan"),
        "tracks": len(tracks),
        "precision": len(matched_tracks & set(tracks)) / len(tracks) if tracks else float("nan"),
        "false_alarms": len(false_tracks),
        "false_alarms_per_min": len(false_tracks) / minutes if minutes > 0 else float("nan"),
        "first_detection_m": _median(first),
        "distance_error_m": _median([m.distance_error_m for m in matches]),
        "bearing_error_deg": _median([m.bearing_error_deg for m in matches]),
        "height_error_m": _median(heights),
        "stair_count_exact": stairs_exact / stairs_total if stairs_total else float("nan"),
        "false_alarm_types": sorted({tracks[t].type.value for t in false_tracks}),
        "missed": [expected_types[i] for i in range(n_expected)
                   if not any(m.expected == i for m in matches)],
    }


def evaluate_walk(
    name: str, config: Config, *, seed: int | None = None,
    on_frame: Callable[[FrameResult, list[Any]], None] | None = None,
    recording: Path | None = None, no_imu: bool = False,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Walk one scenario through the pipeline; its measures and the raw material to pool.

    ``seed`` renders the walk with that seed of the simulator (textures, sensor and IMU noise;
    ``config.sim.seed`` when None). With ``recording``, the frames (and their up vectors) come
    from that recorded walk of the scenario (``wearaid record --scenario NAME``), played as
    fast as possible, instead of the simulator: a replay scores exactly as the live run it
    recorded. With ``no_imu`` no up vector is given to the pipeline (as when every IMU read
    fails): the planes stage estimates it from the cloud.
    """
    from wearaid.capture.imu import open_replay_imu
    from wearaid.capture.replay import open_replay_camera
    from wearaid.sim.camera import open_sim_camera, open_sim_imu
    from wearaid.sim.scenario import load_scenario
    from wearaid.sim.walker import expected_hazards_at

    if seed is not None:
        config = replace(config, sim=replace(config.sim, seed=seed))
    scenario = load_scenario(name)
    matches: list[_Match] = []
    tracks: dict[int, Hazard] = {}
    first_report: dict[int, tuple[float, Hazard]] = {}  # when and where each was first reported
    min_distance = [math.inf] * len(scenario.expect)
    ms: list[float] = []
    up_errors: list[float] = []  # the stream's up against the truth's, each frame that has it
    sights: list[float] = []  # each frame's share of the lower half with depth
    t_last = 0.0
    offset_px: float | None = None  # the stream's disparity offset at the walk's end
    camera: Any
    if recording is not None:
        camera = open_replay_camera(config, path=recording, realtime=False)
    else:
        camera = open_sim_camera(config, scenario=name, realtime=False)
    with camera:
        imu = (open_replay_imu(config, camera=camera) if recording is not None
               else open_sim_imu(config, camera=camera))
        pipeline = Pipeline(camera.calibration, config)
        while True:
            try:
                frame = camera.read()
            except EndOfStream:
                break
            if no_imu:
                sample, frame = None, replace(frame, up=None)
            else:
                sample = imu.read()
            result = pipeline.process(frame, sample.up if sample is not None else None)
            ms.append(result.timings_ms["total"])
            sights.append(result.sight)
            if frame.truth is not None:
                up_errors.append(angle_deg(result.model.up, frame.truth.up))
            offset_px = result.offset.estimate
            expected = expected_hazards_at(scenario, frame.source_t_s, config.sim)
            for i, e in enumerate(expected):
                min_distance[i] = min(min_distance[i], e.distance_m)
            for h in result.hazards:
                tracks[h.track_id] = h
                first_report.setdefault(h.track_id, (frame.source_t_s, h))
            matches += match_frame(result.hazards, expected, frame.source_t_s)
            t_last = frame.source_t_s
            if on_frame is not None:
                on_frame(result, expected)
        imu.close()
    minutes = max(t_last, 1e-6) / 60.0
    types = [str(e.type) for e in scenario.expect]
    measures = scenario_measures(len(types), types, min_distance, matches, tracks, minutes)
    measures["name"] = scenario.name
    measures["seed"] = config.sim.seed
    matched = {m.track_id for m in matches}
    # Each false alarm as the walker first heard it: what, when, where.
    measures["false_alarm_tracks"] = [
        {"track_id": t, "type": h.type.value, "first_reported_s": at,
         "distance_m": h.distance_m, "bearing_deg": h.bearing_deg, "height_m": h.height_m}
        for t, (at, h) in sorted(first_report.items()) if t not in matched
    ]
    measures["frames"] = len(ms)
    measures["median_ms"] = _median(ms)
    measures["disparity_offset_px"] = offset_px
    measures["up_error_deg"] = up_error_summary(up_errors)
    measures["sight"] = sight_summary(sights, config.hazards.rules.min_sight_fraction)
    raw = {"types": types, "min_distance": min_distance, "matches": matches, "tracks": tracks,
           "minutes": minutes, "name": scenario.name, "up_errors": up_errors, "sights": sights,
           "min_sight": config.hazards.rules.min_sight_fraction}
    return measures, raw


#: A frame whose up is further than this from gravity counts in ``up_error_deg.over_3deg``:
#: 3 degrees tilts a level 3 m ahead by 16 cm, a step's height.
UP_ERROR_LIMIT_DEG = 3.0


def up_error_summary(errors: Sequence[float]) -> dict[str, Any] | None:
    """The stream's up error over a walk's frames (degrees; None without truth)."""
    if not errors:
        return None
    e = np.asarray(errors, dtype=np.float64)
    return {"frames": len(e), "mean": float(e.mean()), "p95": float(np.percentile(e, 95)),
            "max": float(e.max()), "over_3deg": int((e > UP_ERROR_LIMIT_DEG).sum())}


def sight_summary(sights: Sequence[float], min_sight: float) -> dict[str, Any] | None:
    """How much of the lower half had depth over a walk's frames, and how many frames saw
    too little to be looked at for hazards (``hazards.rules.min_sight_fraction``): a depth
    change that eats into the margin shows here before a walk goes blind."""
    if not sights:
        return None
    s = np.asarray(sights, dtype=np.float64)
    return {"min": float(s.min()), "p5": float(np.percentile(s, 5)), "median": float(np.median(s)),
            "not_looked_at": int((s < min_sight).sum())}


def pool(raws: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The overall measures of several walks."""
    types: list[str] = []
    min_distance: list[float] = []
    matches: list[_Match] = []
    tracks: dict[int, Hazard] = {}
    minutes = 0.0
    for k, raw in enumerate(raws):
        offset = len(types)
        types += raw["types"]
        min_distance += raw["min_distance"]
        matches += [_Match(m.expected + offset, m.track_id + 1_000_000 * k, m.t_s,
                           m.expected_distance_m, m.distance_error_m, m.bearing_error_deg,
                           m.height_error_m, m.steps_ok, m.reported_steps)
                    for m in raw["matches"]]
        tracks.update({t + 1_000_000 * k: h for t, h in raw["tracks"].items()})
        minutes += raw["minutes"]
    out = scenario_measures(len(types), types, min_distance, matches, tracks, minutes)
    out["up_error_deg"] = up_error_summary([e for r in raws for e in r.get("up_errors", [])])
    if raws:
        out["sight"] = sight_summary([s for r in raws for s in r.get("sights", [])],
                                     float(raws[0].get("min_sight", 0.0)))
    falls = [i for i, t in enumerate(types) if t in ("step_down", "stairs_down", "drop_off")]
    out["missed_falls"] = sum(1 for i in falls if not any(m.expected == i for m in matches))
    steps = [i for i, t in enumerate(types) if t in ("step_up", "step_down", "stairs_up",
                                                     "stairs_down", "drop_off")]
    firsts = [min((m for m in matches if m.expected == i), key=lambda m: m.t_s)
              .expected_distance_m for i in steps if any(m.expected == i for m in matches)]
    out["steps_first_detection_min_m"] = float(min(firsts)) if firsts else float("nan")
    free = [r for r in raws if r["name"] in HAZARD_FREE]
    if free:
        n_tracks = sum(len(r["tracks"]) for r in free)
        out["hazard_free_false_alarms_per_min"] = n_tracks / sum(r["minutes"] for r in free)
    return out


def evaluate_hazards(
    names: Sequence[str], config: Config, *, seeds: Sequence[int | None] = (None,),
    progress: Callable[[dict[str, Any]], None] | None = None,
    overlay_dir: Path | None = None, recording: Path | None = None, no_imu: bool = False,
) -> dict[str, Any]:
    """The JSON of ``wearaid eval hazards`` over scenario walks, each rendered with every
    seed of ``seeds`` (None: the config's). With more than one seed, ``per_seed`` holds each
    seed's overall measures and ``overall`` pools all the walks."""
    scenarios = []
    raws = []
    by_seed: dict[int, list[dict[str, Any]]] = {}
    for seed in seeds:
        for name in names:
            on_frame = None
            if overlay_dir is not None:
                from wearaid.annotate import WalkOverlay

                folder = name if len(seeds) == 1 else f"{name}_seed{seed}"
                overlay = WalkOverlay(overlay_dir / folder)
                on_frame = overlay.add
            measures, raw = evaluate_walk(name, config, seed=seed, on_frame=on_frame,
                                          recording=recording, no_imu=no_imu)
            scenarios.append(measures)
            raws.append(raw)
            by_seed.setdefault(measures["seed"], []).append(raw)
            if progress is not None:
                progress(measures)
    report: dict[str, Any] = {"scenarios": scenarios, "overall": pool(raws)}
    if len(by_seed) > 1:
        report["per_seed"] = [{"seed": k, "overall": pool(v)} for k, v in by_seed.items()]
    return report


def hazards_in_frame(frame: LabelledFrame, config: Config) -> list[Observation]:
    """The single-frame hazards of a labelled frame (no tracking): anyone's data, checked."""
    if frame.points is None:
        raise DataError(f"{frame.name}: needs points (or depth with K) for the hazard layer")
    K = frame.K if frame.K is not None else np.eye(3)
    model = detect_planes(frame.points, config.planes, frame.up, K=frame.K,
                          expected_camera_height_m=config.hazards.ground.expected_camera_height_m,
                          image=frame.left)
    observations, _ = detect_hazards(
        model, frame.points, GroundState(config.hazards.ground.expected_camera_height_m),
        config.hazards, K,
    )
    return observations


def observation_row(ob: Observation) -> dict[str, Any]:
    """An observation as plain JSON."""
    return {
        "type": ob.type.value, "distance_m": ob.distance_m,
        "bearing_deg": float(bearing_deg(ob.x_m, ob.z_m)), "height_m": ob.height_m,
        "extent_m": ob.extent_m, "confidence": ob.confidence, "steps": ob.steps,
        "riser_m": ob.riser_m, "tread_m": ob.tread_m,
    }
