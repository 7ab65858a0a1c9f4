"""One frame through every vision stage: depth, planes, hazards and tracking.

The same code serves the daemon (a stream from a camera) and the evaluations (rendered walks,
recordings, labelled frames). :func:`process_frame` is a pure function of the frame, the
stages' settings and the explicit :class:`StreamState`; :class:`Pipeline` holds that state for
a stream.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import StereoFrame
from wearaid.config import Config
from wearaid.depth.alignment import AlignmentState
from wearaid.depth.calibration import StereoCalibration
from wearaid.depth.offset import OffsetState, ground_offset_px, update_offset
from wearaid.depth.stereo import DepthResult, DepthStage
from wearaid.hazards.rules import GroundState, Observation, detect_hazards
from wearaid.hazards.tracking import TrackerState, update_tracks
from wearaid.hazards.types import Hazard
from wearaid.planes.detector import PlanarModel, detect_planes
from wearaid.planes.geometry import unit

#: The stages, in order, whose times every result reports.
STAGES = ("rectify", "align", "disparity", "cloud", "normals", "tensor_voting", "clustering",
          "hazards")


@dataclass(frozen=True)
class StreamState:
    """What lives across frames: the tracked ground, the hazard tracks, the pair's row
    alignment and its disparity offset."""

    ground: GroundState
    tracker: TrackerState = field(default_factory=TrackerState)
    alignment: AlignmentState = field(default_factory=AlignmentState)
    aligned_at: int = -1  # the index of the frame the alignment was last measured on
    offset: OffsetState = field(default_factory=OffsetState)


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced.

    Attributes
    ----------
    index, t_s, source_t_s : the frame's counter, capture time (monotonic) and source time
    depth : the depth stage's output
    model : the planar model
    observations : this frame's hazards before tracking
    hazards : the confirmed, tracked hazards to report now
    up_source : where the up vector came from ("imu" or "estimated")
    offset : the stream's disparity offset after this frame (read where the IMU gave the up)
    sight : :func:`sight_fraction` of its cloud; under ``hazards.rules.min_sight_fraction``
        the frame was not looked at for hazards (``observations`` empty)
    timings_ms : per stage (see STAGES) and "total"
    """

    index: int
    t_s: float
    source_t_s: float
    depth: DepthResult
    model: PlanarModel
    observations: list[Observation]
    hazards: list[Hazard]
    up_source: str
    timings_ms: dict[str, float]
    offset: OffsetState = field(default_factory=OffsetState)
    sight: float = 1.0


def sight_fraction(points: NDArray[np.float32]) -> float:
    """The share of a cloud's lower half (where an eyepiece watching the ground sees it
    within range) whose pixels have a point."""
    lower = points[points.shape[0] // 2 :, :, 2]
    return float(np.isfinite(lower).mean()) if lower.size else 0.0


def initial_state(config: Config) -> StreamState:
    """The state before the first frame."""
    return StreamState(GroundState(config.hazards.ground.expected_camera_height_m))


def process_frame(
    frame: StereoFrame, depth_stage: DepthStage, config: Config, state: StreamState,
    up: NDArray[np.float64] | None = None,
) -> tuple[FrameResult, StreamState]:
    """Run one frame through depth, planes, hazards and tracking.

    Parameters
    ----------
    frame : the stereo pair (its ``up`` is used unless ``up`` is given)
    depth_stage : the calibrated depth stage of the frame's camera
    config : all settings
    state : the stream's state before this frame

    Returns
    -------
    The frame's result and the stream's new state.
    """
    t0 = time.perf_counter()
    # the alignment is measured on every frame until one measurement succeeds, then once
    # align_every_frames have passed (by index: a daemon that falls behind skips frames)
    since = frame.index - state.aligned_at
    measure = not state.alignment.measured or not 0 <= since < config.depth.align_every_frames
    depth = depth_stage.process(frame.left, frame.right, alignment=state.alignment,
                                measure=measure)
    gravity = up if up is not None else frame.up
    expected_h = state.ground.camera_height_m
    model = detect_planes(depth.points, config.planes, gravity, K=depth.K,
                          expected_camera_height_m=expected_h, image=depth.left)
    offset = _read_offset(state.offset, model, gravity, depth, config)
    t1 = time.perf_counter()
    sight = sight_fraction(depth.points)
    if sight >= config.hazards.rules.min_sight_fraction:
        observations, ground = detect_hazards(model, depth.points, state.ground,
                                              config.hazards, depth.K)
    else:  # covered or blinded: noise matches, not the way ahead (its tracks coast)
        observations, ground = [], state.ground
    tracker, hazards = update_tracks(state.tracker, observations, frame.source_t_s,
                                     config.hazards.tracking)
    t2 = time.perf_counter()
    timings = {**depth.timings_ms, **model.timings_ms, "hazards": (t2 - t1) * 1e3,
               "total": (t2 - t0) * 1e3}
    result = FrameResult(
        index=frame.index, t_s=frame.t_s, source_t_s=frame.source_t_s, depth=depth, model=model,
        observations=observations, hazards=hazards, up_source=model.up_source,
        timings_ms=timings, offset=offset, sight=sight,
    )
    return result, StreamState(ground, tracker, depth.alignment or state.alignment,
                               frame.index if measure else state.aligned_at, offset)


def _read_offset(
    state: OffsetState, model: PlanarModel, gravity: NDArray[np.float64] | None,
    depth: DepthResult, config: Config,
) -> OffsetState:
    """The stream's disparity offset after one more frame: read off its ground where an IMU
    gave the up (the model's own up follows the ground, so against it there is nothing to
    read) and the ground is large enough."""
    if not config.depth.offset_check or gravity is None or model.up_source != "imu" \
            or model.ground_id < 0:
        return state
    ground = model.planes[model.ground_id]
    if ground.n_points < config.depth.offset_min_ground_points:
        return state
    reading = ground_offset_px(ground.normal, ground.offset, unit(gravity, "up"),
                               float(depth.K[0, 0]) * depth.baseline_m)
    return update_offset(state, reading, config.depth)


class Pipeline:
    """The vision stages of one camera, with the state of its stream."""

    def __init__(self, calibration: StereoCalibration, config: Config) -> None:
        self.config = config
        self.depth_stage = DepthStage(calibration, config.depth)
        self.state = initial_state(config)

    def process(self, frame: StereoFrame, up: NDArray[np.float64] | None = None) -> FrameResult:
        """Process the stream's next frame."""
        result, self.state = process_frame(frame, self.depth_stage, self.config, self.state, up)
        return result

    def reconfigure(self, config: Config) -> None:
        """Take new settings; the stream's state (ground, tracks) carries over."""
        if config.depth != self.config.depth:
            self.depth_stage = DepthStage(self.depth_stage.calibration, config.depth)
        self.config = config

    def reset(self) -> None:
        """Forget the stream (a new walk)."""
        self.state = initial_state(self.config)
