"""The seed's Table 1: horizontal-vs-vertical misclassification of the planar step detector.

Misclassification (DESIGN.md): over the points with a ground-truth label of horizontal or
vertical and a valid 3D point in the input cloud, the fraction whose predicted class differs;
a point the method leaves unassigned counts as misclassified.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_OTHER, LABEL_VERTICAL
from wearaid.config import Config
from wearaid.depth.alignment import AlignmentState
from wearaid.depth.calibration import StereoCalibration
from wearaid.depth.stereo import DepthStage
from wearaid.errors import DataError
from wearaid.evaluate.frames import LabelledFrame, load_labelled_frame
from wearaid.planes.detector import PlanarModel, detect_planes

METHODS = ("ransac", "tensor_voting")

#: Colours (BGR) of the overlays, as in the paper's figures: horizontal red, vertical blue.
_COLOURS = {
    0: (40, 40, 40),
    LABEL_HORIZONTAL: (40, 40, 230),
    LABEL_VERTICAL: (230, 90, 30),
    LABEL_OTHER: (60, 200, 60),
}


def scored_points(truth: NDArray[np.uint8], points: NDArray[np.float32]) -> NDArray[np.bool_]:
    """(H, W) the points the measure counts: labelled level or upright, with a valid point."""
    scored: NDArray[np.bool_] = ((truth == LABEL_HORIZONTAL) | (truth == LABEL_VERTICAL)) & (
        np.isfinite(points).all(axis=2))
    return scored


def misclassification(
    predicted: NDArray[np.uint8], truth: NDArray[np.uint8], points: NDArray[np.float32]
) -> tuple[float, int]:
    """The seed's measure and the number of points it was taken over."""
    scored = scored_points(truth, points)
    n = int(scored.sum())
    if n == 0:
        return float("nan"), 0
    return float(np.mean(predicted[scored] != truth[scored])), n


@dataclass(frozen=True)
class EvalFrame:
    """A frame ready to score: the cloud our pipeline sees and the truth."""

    name: str
    points: NDArray[np.float32]
    labels: NDArray[np.uint8]
    up: NDArray[np.float64] | None
    K: NDArray[np.float64] | None
    image: NDArray[np.uint8] | None
    camera_height_m: float
    truth_planes: NDArray[np.int32] | None = None
    truth_depth: NDArray[np.float32] | None = None
    up_true: NDArray[np.float64] | None = None  # gravity, where known (rendered frames)
    alignment: AlignmentState | None = None  # the stereo pair's measured row alignment


#: Bands of the cloud's own depth that ``eval planes`` breaks the wrong points down by.
DEPTH_BANDS_M: tuple[tuple[str, float, float], ...] = (
    ("0-3 m", 0.0, 3.0), ("3-5 m", 3.0, 5.0), ("5 m+", 5.0, float("inf")))


def wrong_by_depth(
    predicted: NDArray[np.uint8], truth: NDArray[np.uint8], points: NDArray[np.float32]
) -> dict[str, dict[str, int]]:
    """The scored points and the wrong ones (as :func:`misclassification` counts them) in each
    band of the point's depth (its z in the cloud)."""
    scored = scored_points(truth, points)
    wrong = scored & (predicted != truth)
    with np.errstate(invalid="ignore"):
        z = points[..., 2]
        return {name: {"scored": int((scored & (z >= lo) & (z < hi)).sum()),
                       "wrong": int((wrong & (z >= lo) & (z < hi)).sum())}
                for name, lo, hi in DEPTH_BANDS_M}


def _pooled_by_depth(frames: Sequence[dict[str, Any]], method: str) -> dict[str, Any]:
    """Over all frames' scored points pooled: each band's share of them, its own error rate,
    and its wrong points as a fraction of all scored (the bands' contributions add up to the
    pooled misclassification)."""
    bands = [f[method]["by_depth"] for f in frames]
    total = sum(b[name]["scored"] for b in bands for name, _, _ in DEPTH_BANDS_M)
    out: dict[str, Any] = {}
    for name, _, _ in DEPTH_BANDS_M:
        scored = sum(b[name]["scored"] for b in bands)
        wrong = sum(b[name]["wrong"] for b in bands)
        out[name] = {
            "share_of_points": scored / total if total else float("nan"),
            "error_rate": wrong / scored if scored else float("nan"),
            "contribution": wrong / total if total else float("nan"),
        }
    return out


def angle_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """The angle between two vectors, in degrees."""
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def frame_from_file(path: Path, config: Config) -> EvalFrame:
    """A labelled frame file as an EvalFrame (stereo pairs go through our depth stage)."""
    frame: LabelledFrame = load_labelled_frame(path)
    if frame.labels is None:
        raise DataError(f"{path}: labels: required to score planes")
    points = frame.points
    if points is None:
        if frame.left is None or frame.right is None or frame.K is None or not frame.baseline_m:
            raise DataError(f"{path}: needs points, or left, right, K and baseline_m")
        height, width = frame.left.shape
        calib = StereoCalibration(
            image_size=(width, height), K1=frame.K, D1=np.zeros(5), K2=frame.K.copy(),
            D2=np.zeros(5), R=np.eye(3), T=np.array([-frame.baseline_m, 0.0, 0.0]),
            rectified=True,
        )
        stage = DepthStage(calib, config.depth)
        depth = stage.process(frame.left, frame.right, alignment=AlignmentState(), measure=True)
        # The cloud may be smaller than the pair (depth.process_width_px): truth follows it.
        return EvalFrame(
            name=frame.name, points=depth.points, labels=stage.sample(frame.labels),
            up=frame.up, K=depth.K, image=depth.left,
            camera_height_m=config.sim.camera_height_m,
            truth_planes=None if frame.planes is None else stage.sample(frame.planes),
            alignment=depth.alignment,
        )
    return EvalFrame(
        name=frame.name, points=points, labels=frame.labels, up=frame.up, K=frame.K,
        image=frame.left, camera_height_m=config.sim.camera_height_m,
        truth_planes=frame.planes,
    )


def walk_times(duration_s: float, every_s: float | None) -> list[float]:
    """The walk times scored when none are given: 5%, 35% and 65% of the walk, or with
    ``every_s`` one frame every that many seconds, the first half of it into the walk."""
    if every_s is None:
        return [duration_s * f for f in (0.05, 0.35, 0.65)]
    return [float(t) for t in np.arange(every_s / 2.0, duration_s, every_s)]


def scenario_frames(
    names: Sequence[str], config: Config, times: Sequence[float] | None, seed: int,
    every_s: float | None = None,
) -> Iterator[EvalFrame]:
    """Rendered frames of built-in (or file) scenarios, through our own depth stage: at
    ``times``, else at :func:`walk_times` of each walk."""
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    stage = DepthStage(rig_calibration(config.sim), config.depth)
    for name in names:
        scenario = load_scenario(name)
        renderer = renderer_for(scenario, config.sim)
        duration = scenario.walk.duration_s
        at = list(times) if times else walk_times(duration, every_s)
        for t in at:
            rendered = renderer.render(t, seed)
            depth = stage.process(rendered.left, rendered.right, alignment=AlignmentState(),
                                  measure=True)
            height = float(rendered.world_from_camera[1, 3]) - scenario.ground.height_m
            yield EvalFrame(
                name=f"{scenario.name}@{t:.1f}s", points=depth.points,
                labels=stage.sample(rendered.labels), up=rendered.up_imu, K=depth.K,
                image=depth.left, camera_height_m=height,
                truth_planes=stage.sample(rendered.planes),
                truth_depth=stage.sample(rendered.depth), up_true=rendered.up_true,
                alignment=depth.alignment,
            )


def run_method(frame: EvalFrame, config: Config, method: str) -> tuple[PlanarModel, float]:
    """Detect planes with ``method``; return the model and its wall time in ms."""
    planes_cfg = dataclasses.replace(config.planes, method=method)
    t0 = time.perf_counter()
    model = detect_planes(frame.points, planes_cfg, frame.up, K=frame.K, image=frame.image,
                          expected_camera_height_m=frame.camera_height_m)
    return model, (time.perf_counter() - t0) * 1e3


def colour_labels(labels: NDArray[np.uint8], valid: NDArray[np.bool_] | None = None) -> (
    NDArray[np.uint8]
):
    """(H, W) labels to a BGR image: horizontal red, vertical blue, other green, none grey."""
    out = np.zeros((*labels.shape, 3), dtype=np.uint8)
    for label, colour in _COLOURS.items():
        out[labels == label] = colour
    if valid is not None:
        out[~valid] = (0, 0, 0)
    return out


#: Colours (BGR) of the overlays' error row: none of the classes' colours.
_ERROR_COLOURS = {
    "level read upright": (230, 60, 230),  # magenta
    "upright read level": (230, 230, 40),  # cyan
    "unassigned": (40, 230, 230),  # yellow
}


def error_image(base: NDArray[np.uint8], frame: EvalFrame, labels: NDArray[np.uint8]) -> (
    NDArray[np.uint8]
):
    """Where a method's labels are wrong, over the dimmed input: a level point read upright
    magenta, an upright point read level cyan, a scored point left unassigned yellow (the
    points the measure counts; the rest stays dim)."""
    scored = scored_points(frame.labels, frame.points)
    out = base // 3
    wrong = {
        "level read upright": scored & (frame.labels == LABEL_HORIZONTAL)
        & (labels == LABEL_VERTICAL),
        "upright read level": scored & (frame.labels == LABEL_VERTICAL)
        & (labels == LABEL_HORIZONTAL),
        "unassigned": scored & (labels != LABEL_HORIZONTAL) & (labels != LABEL_VERTICAL),
    }
    for kind, mask in wrong.items():
        out[mask] = _ERROR_COLOURS[kind]
    return out


#: Colour (BGR) of the outline of a far flight that the image's bands gave (planes stage 9).
_FLIGHT_OUTLINE = (255, 255, 255)


def class_panel(model: PlanarModel, valid: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """A method's classes (:func:`colour_labels`), with the far flight it read from the
    image's bands (``model.far_flight``) outlined in white."""
    img = colour_labels(model.labels, valid)
    if model.far_flight is not None and model.far_flight.any():
        contours, _ = cv2.findContours(model.far_flight.astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, contours, -1, _FLIGHT_OUTLINE, 1)
    return img


def overlay_png(path: Path, frame: EvalFrame, models: dict[str, PlanarModel],
                scores: dict[str, float]) -> None:
    """Write the paper's figure: input, ground truth, ransac, tensor voting, side by side; and
    under each method, where it is wrong (:func:`error_image`) and its misclassification
    (``scores``, by method)."""
    valid = np.asarray(np.isfinite(frame.points).all(axis=2), dtype=bool)
    if frame.image is not None:
        base = np.asarray(cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    else:
        z = np.nan_to_num(frame.points[..., 2], nan=0.0)
        scale = 255.0 / max(float(z.max()), 1e-6)
        base = np.asarray(cv2.applyColorMap((z * scale).astype(np.uint8), cv2.COLORMAP_VIRIDIS),
                          dtype=np.uint8)
    panels: list[tuple[str, NDArray[np.uint8] | None]] = [
        ("input", base), ("ground truth", colour_labels(frame.labels))]
    legend = np.zeros_like(base)
    keys = [*_ERROR_COLOURS.items(), ("outlined: a far flight from the image", _FLIGHT_OUTLINE)]
    for i, (kind, colour) in enumerate(keys):
        cv2.putText(legend, kind, (4, 20 + 20 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1,
                    cv2.LINE_AA)
    errors: list[tuple[str, NDArray[np.uint8] | None]] = [("errors", legend), ("", None)]
    for method, model in models.items():
        panels.append((method, class_panel(model, valid)))
        errors.append((f"{method}: {scores[method]:.3f} wrong",
                       error_image(base, frame, model.labels)))
    height, width = base.shape[:2]
    rows = []
    for row in (panels, errors):
        tiles = []
        for title, img in row:
            tile = np.zeros((height + 22, width, 3), dtype=np.uint8)
            if img is not None:
                tile[22:] = img
            cv2.putText(tile, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                        cv2.LINE_AA)
            tiles.append(tile)
        rows.append(np.concatenate(tiles, axis=1))
    cv2.imwrite(str(path), np.concatenate(rows, axis=0))


def _spread(values: Sequence[float]) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "p95": float(np.percentile(values, 95)),
            "max": float(np.max(values))}


def _scores(frames: Sequence[dict[str, Any]], method: str) -> dict[str, Any]:
    """A method's mean and max misclassification over ``frames`` and how many of them are
    above 0.05 (frames with nothing scored left out)."""
    vals = np.array([f[method]["misclassification"] for f in frames], dtype=np.float64)
    vals = vals[np.isfinite(vals)]
    return {"mean": float(vals.mean()) if len(vals) else float("nan"),
            "max": float(vals.max()) if len(vals) else float("nan"),
            "over_0.05": int(np.sum(vals > 0.05))}


def _by_walk(results: list[dict[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """:func:`_scores` per rendered walk (frames named ``walk@t``), with its frame count."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        if "@" in r["name"]:
            groups.setdefault(r["name"].rsplit("@", 1)[0], []).append(r)
    return {walk: {"frames": len(frames), **{m: _scores(frames, m) for m in methods}}
            for walk, frames in groups.items()}


def evaluate_frames(
    frames: Iterator[EvalFrame], config: Config, methods: Sequence[str],
    overlay_dir: Path | None, progress: Any = None,
) -> dict[str, Any]:
    """Score every frame with every method; the JSON of ``wearaid eval planes``."""
    results: list[dict[str, Any]] = []
    if overlay_dir is not None:
        overlay_dir.mkdir(parents=True, exist_ok=True)
    for frame in frames:
        entry: dict[str, Any] = {"name": frame.name}
        if frame.up_true is not None and frame.up is not None:
            entry["imu_up_error_deg"] = angle_deg(frame.up, frame.up_true)
        if frame.alignment is not None and frame.alignment.estimate is not None:
            turn = frame.alignment.estimate
            entry["row_alignment"] = {
                "pitch_deg": turn.pitch_deg, "roll_deg": turn.roll_deg, "matches": turn.matches,
                "corrected": frame.alignment.correction is not None,
                "misaligned": frame.alignment.misaligned,
            }
        models: dict[str, PlanarModel] = {}
        for method in methods:
            model, ms = run_method(frame, config, method)
            mis, n = misclassification(model.labels, frame.labels, frame.points)
            entry[method] = {
                "misclassification": mis,
                "planes": len(model.planes),
                "ms": ms,
                "scored_points": n,
                "by_depth": wrong_by_depth(model.labels, frame.labels, frame.points),
                "up_source": model.up_source,
                "stage_ms": model.timings_ms,
            }
            if frame.up_true is not None:
                entry[method]["up_error_deg"] = angle_deg(model.up, frame.up_true)
            models[method] = model
        if overlay_dir is not None:
            safe = frame.name.replace("@", "_at_").replace("/", "_")
            overlay_png(overlay_dir / f"{safe}.png", frame, models,
                        {m: entry[m]["misclassification"] for m in models})
        results.append(entry)
        if progress is not None:
            progress(entry)
    summary: dict[str, Any] = {}
    for method in methods:
        times = [r[method]["ms"] for r in results]
        summary[method] = {
            **_scores(results, method),
            "median_ms": float(np.median(times)) if times else float("nan"),
            "by_depth": _pooled_by_depth(results, method),
        }
        ups = [r[method]["up_error_deg"] for r in results if "up_error_deg" in r[method]]
        if ups:  # how far the model's up is from gravity, where the truth is known
            summary[method]["up_error_deg"] = _spread(ups)
    walks = _by_walk(results, methods)
    if walks:
        summary["walks"] = walks
    imu = [r["imu_up_error_deg"] for r in results if "imu_up_error_deg" in r]
    if imu:
        summary["imu_up_error_deg"] = _spread(imu)
    aligned = [r["row_alignment"] for r in results if "row_alignment" in r]
    if aligned:  # the pairs' row misalignment, as measured, and how many were undone
        summary["row_alignment"] = {
            "frames_measured": len(aligned),
            "frames_corrected": sum(a["corrected"] for a in aligned),
            "frames_misaligned": sum(a["misaligned"] for a in aligned),
            "pitch_deg": _spread([a["pitch_deg"] for a in aligned]),
            "roll_deg": _spread([a["roll_deg"] for a in aligned]),
        }
    summary["range_m"] = [config.depth.min_range_m, config.depth.max_range_m]
    return {"frames": results, "summary": summary}
