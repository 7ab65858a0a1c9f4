"""The ``replay`` camera: a recorded walk, a side-by-side video file or two image sequences.

A recording folder (see :mod:`wearaid.capture.recording`) replays bit-identical images,
``source_t_s`` timestamps, up vectors and simulator truth, so a walk captured once can be
evaluated again and again. Video files and image sequences go through the ``opencv`` camera's
own ``cv2.VideoCapture`` code. Frames come at the recorded speed (``camera.replay.realtime``)
or as fast as they are read; the end is :class:`EndOfStream`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from wearaid.capture.base import ImuSample, StereoCamera, StereoFrame
from wearaid.capture.opencv import OpenCVStereoCamera
from wearaid.capture.recording import (
    RecordingInfo,
    is_recording,
    read_frames,
    read_image,
    read_info,
    read_truth,
)
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DataError, DeviceError, EndOfStream


class _Pacer:
    """Sleeps so that frames leave at their recorded spacing (no-op when not realtime)."""

    def __init__(self, realtime: bool) -> None:
        self.realtime = realtime
        self._origin_s: float | None = None

    def wait(self, source_t_s: float) -> None:
        if not self.realtime:
            return
        now = time.monotonic()
        if self._origin_s is None:
            self._origin_s = now - source_t_s
        delay = self._origin_s + source_t_s - now
        if delay > 0:
            time.sleep(delay)


class RecordingCamera(StereoCamera):
    """Plays a recording folder written by ``wearaid record``.

    Parameters
    ----------
    root : the recording folder
    realtime : deliver at the recorded spacing of ``source_t_s`` (False: as fast as read)
    calibration : used instead of the recording's own (must be for the same image size)

    Raises
    ------
    DataError
        The header or the frame list is malformed (naming the file and line).
    """

    def __init__(
        self, root: Path, *, realtime: bool, calibration: StereoCalibration | None = None
    ) -> None:
        self.root = root
        self.info: RecordingInfo = read_info(root)
        self._rows = read_frames(root)
        if self.info.frames is not None and self.info.frames != len(self._rows):
            raise DataError(
                f"{root / 'recording.yaml'}: frames: says {self.info.frames}, but "
                f"{root / 'frames.csv'} has {len(self._rows)} rows"
            )
        if calibration is not None and tuple(calibration.image_size) != self.info.image_size:
            raise DataError(
                f"camera.calibration: calibrated for {calibration.image_size[0]}x"
                f"{calibration.image_size[1]}, the recording {str(root)!r} is "
                f"{self.info.image_size[0]}x{self.info.image_size[1]}"
            )
        self._calibration = calibration if calibration is not None else self.info.calibration
        self._pacer = _Pacer(realtime)
        self._next = 0
        self._closed = False
        self.last_up: ImuSample | None = None

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def calibration(self) -> StereoCalibration:
        """The recording's calibration (or the override); ConfigError when it has none."""
        if self._calibration is None:
            raise ConfigError(
                f"camera.calibration: the recording {str(self.root)!r} was made uncalibrated; "
                f"set camera.calibration to its calibration file"
            )
        return self._calibration

    def read(self) -> StereoFrame:
        """The next recorded frame, as it was recorded (``t_s`` is the delivery time).

        Raises
        ------
        EndOfStream
            After the last frame.
        DataError
            An image or truth file is missing, unreadable or of the wrong size.
        """
        if self._closed:
            raise DeviceError(f"camera.replay: {str(self.root)!r} is closed")
        if self._next >= len(self._rows):
            raise EndOfStream(
                f"camera.replay: {str(self.root)!r} ended after {len(self._rows)} frames"
            )
        row = self._rows[self._next]
        where = f"frames.csv:{row.line}"
        size = self.info.image_size
        left = read_image(self.root, row.left, size, where)
        right = read_image(self.root, row.right, size, where)
        truth = None if row.truth is None else read_truth(self.root, row.truth, size, where)
        self._pacer.wait(row.source_t_s)
        t_s = time.monotonic()
        self._next += 1
        up = None if row.up is None else row.up.copy()
        self.last_up = None if up is None else ImuSample(t_s=t_s, up=up.copy())
        return StereoFrame(
            left=left,
            right=right,
            t_s=t_s,
            source_t_s=row.source_t_s,
            index=row.index,
            up=up,
            truth=truth,
        )

    def close(self) -> None:
        """Stop replaying; safe to call twice."""
        self._closed = True


class FileReplayCamera(StereoCamera):
    """Plays a side-by-side video file or a pair of image sequences, through VideoCapture.

    Parameters
    ----------
    camera : the opencv camera opened on the files (as files, never as live devices)
    realtime : deliver at the files' frame rate
    fps : frame rate that sets ``source_t_s = index / fps``; 0 uses the files' own timestamps
    """

    def __init__(self, camera: OpenCVStereoCamera, *, realtime: bool, fps: float) -> None:
        self._camera = camera
        self._fps = fps
        self._pacer = _Pacer(realtime)
        self.last_up: ImuSample | None = None  # video files carry no gravity reference

    @property
    def calibration(self) -> StereoCalibration:
        """The calibration from ``camera.calibration``."""
        return self._camera.calibration

    def read(self) -> StereoFrame:
        """The next frame of the files; EndOfStream after the last."""
        frame = self._camera.read()
        source_t_s = frame.index / self._fps if self._fps > 0 else frame.source_t_s
        self._pacer.wait(source_t_s)
        return dataclasses.replace(frame, t_s=time.monotonic(), source_t_s=source_t_s)

    def close(self) -> None:
        """Release the files; safe to call twice."""
        self._camera.close()


def open_replay_camera(
    config: Any,
    *,
    path: str | Path | None = None,
    right_path: str | Path | None = None,
    realtime: bool | None = None,
    calibrated: bool = True,
) -> RecordingCamera | FileReplayCamera:
    """Open the ``replay`` camera on ``camera.replay.path`` (or the ``path`` given).

    Parameters
    ----------
    config : wearaid.config.Config
    path, right_path, realtime : override ``camera.replay.path``, ``right_path``, ``realtime``
    calibrated : a video or image-sequence replay needs ``camera.calibration`` (False: plays
        uncalibrated); a recording replays with its own unless
        ``camera.replay.prefer_recorded_calibration`` is false

    Raises
    ------
    ConfigError
        No path, or a video replay without a calibration.
    DataError
        A malformed recording, naming the file and line.
    DeviceError
        A video file or sequence cannot be opened.
    """
    settings = config.camera.replay
    source = str(path) if path is not None else settings.path
    right = str(right_path) if right_path is not None else settings.right_path
    pace = settings.realtime if realtime is None else realtime
    if not source:
        raise ConfigError(
            "camera.replay.path: expected a recording folder, a video file or an image "
            "sequence, got ''"
        )
    calibration: StereoCalibration | None = None
    root = Path(source)
    if root.is_dir():
        if right:
            raise ConfigError(
                f"camera.replay.right_path: a recording folder holds both eyes, got {right!r}"
            )
        if not is_recording(root):
            raise DataError(f"{root}: not a recording (recording.yaml is missing)")
        recorded = read_info(root).calibration
        use_recorded = recorded is not None and settings.prefer_recorded_calibration
        if config.camera.calibration and not use_recorded:
            calibration = StereoCalibration.load(Path(config.camera.calibration))
        return RecordingCamera(root, realtime=pace, calibration=calibration)
    if config.camera.calibration:
        calibration = StereoCalibration.load(Path(config.camera.calibration))
    if calibrated and calibration is None:
        raise ConfigError(
            f"camera.calibration: replaying {source!r} (not a recording folder) needs a "
            f"calibration file, got ''"
        )
    file_settings = dataclasses.replace(
        config.camera.opencv, source=source, right_source=right, swap_eyes=False
    )
    camera = OpenCVStereoCamera(file_settings, calibration, live=False)
    return FileReplayCamera(camera, realtime=pace, fps=settings.fps)


def frames_equal(a: StereoFrame, b: StereoFrame) -> bool:
    """True when two frames carry identical images, source time, up vector and truth."""
    if not (np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)):
        return False
    if a.left.dtype != b.left.dtype or a.source_t_s != b.source_t_s or a.index != b.index:
        return False
    if (a.up is None) != (b.up is None):
        return False
    if a.up is not None and b.up is not None and not np.array_equal(a.up, b.up):
        return False
    if (a.truth is None) != (b.truth is None):
        return False
    if a.truth is not None and b.truth is not None:
        for field in dataclasses.fields(a.truth):
            x, y = getattr(a.truth, field.name), getattr(b.truth, field.name)
            if x.dtype != y.dtype or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                return False
    return True
