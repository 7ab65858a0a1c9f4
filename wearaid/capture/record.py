"""Recording a walk from any camera backend into the folder layout of :mod:`.recording`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from wearaid.capture.base import Imu, StereoCamera
from wearaid.capture.recording import RecordingWriter
from wearaid.errors import EndOfStream


@dataclass(frozen=True)
class RecordSummary:
    """What ``record_walk`` wrote.

    Attributes
    ----------
    frames : frames written
    span_s : source time from the first frame to the last
    wall_s : host time the recording took
    with_up : frames that carry an up vector
    with_truth : frames that carry simulator truth
    ended_by : "end of stream", "duration", "frame limit" or "interrupted" (Ctrl-C)
    """

    root: Path
    frames: int
    span_s: float
    wall_s: float
    with_up: int
    with_truth: int
    ended_by: str


def record_walk(
    camera: StereoCamera,
    writer: RecordingWriter,
    *,
    imu: Imu | None = None,
    duration_s: float | None = None,
    max_frames: int | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> RecordSummary:
    """Read frames from ``camera`` and write them until the source ends or a limit is reached.

    Parameters
    ----------
    camera : any stereo camera; its frames' ``up`` is recorded, else the IMU's newest sample
    writer : the open recording (closed by its owner)
    imu : the gravity reference, or None
    duration_s : stop before the first frame this much source time after the first frame
    max_frames : stop after this many frames
    progress : called with (frames written, source time span) after each frame
    """
    start_wall = time.monotonic()
    first_t: float | None = None
    last_t = 0.0
    with_up = with_truth = 0
    ended_by = "end of stream"
    while True:
        if max_frames is not None and writer.frames >= max_frames:
            ended_by = "frame limit"
            break
        try:
            frame = camera.read()
        except EndOfStream:
            break
        except KeyboardInterrupt:
            ended_by = "interrupted"
            break
        if first_t is None:
            first_t = frame.source_t_s
        if duration_s is not None and frame.source_t_s - first_t >= duration_s:
            ended_by = "duration"
            break
        up = frame.up
        if up is None and imu is not None:
            sample = imu.read()
            up = None if sample is None else sample.up
        writer.write(frame, up=up)
        last_t = frame.source_t_s
        with_up += up is not None
        with_truth += frame.truth is not None
        if progress is not None:
            progress(writer.frames, last_t - first_t)
    return RecordSummary(
        root=writer.root,
        frames=writer.frames,
        span_s=0.0 if first_t is None else last_t - first_t,
        wall_s=time.monotonic() - start_wall,
        with_up=with_up,
        with_truth=with_truth,
        ended_by=ended_by,
    )
