"""The real eyepiece through ``cv2.VideoCapture``: one side-by-side device or two cameras.

The same code reads a UVC device, a video file and an image sequence, so the capture path that
runs on the street is the one the tests run on files. A live source (a device index or a
``/dev`` path) that fails to deliver is a :class:`DeviceError`; a file that ends is
:class:`EndOfStream`.

Two separate cameras are grabbed first (both sensors' frames latched as close together as
possible) and decoded after, and a pair whose grab times differ by more than
``camera.opencv.max_skew_s`` is dropped rather than delivered: depth from two images taken at
different instants of a moving head is wrong in a way no later stage can detect.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import StereoCamera, StereoFrame
from wearaid.capture.config import OpenCVCameraConfig
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DataError, DeviceError, EndOfStream


def parse_source(source: str) -> int | str:
    """A config source string as ``cv2.VideoCapture`` takes it: a device index or a path."""
    text = source.strip()
    if text.isdigit():
        return int(text)
    return text


def is_live_source(source: int | str) -> bool:
    """True for a camera device (an index or a ``/dev`` path), false for a file or sequence."""
    return isinstance(source, int) or str(source).startswith("/dev/")


def to_grey(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """An (H, W) uint8 grey image from what VideoCapture delivers ((H, W, 3) BGR or grey).

    A grey image stored as BGR (R = G = B) converts back to exactly its own values: OpenCV's
    fixed-point weights sum to one.
    """
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0])
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise DataError(f"frame: expected a grey or BGR image, got shape {image.shape}")


@dataclass
class _Grab:
    """One grabbed (not yet decoded) frame: when it was latched and its media time."""

    t_s: float
    media_t_s: float


class VideoSource:
    """One ``cv2.VideoCapture``, opened with the configured format and checked as it runs.

    Parameters
    ----------
    source : device index, ``/dev`` path, video file or image-sequence pattern
    settings : the requested format and the timeouts
    key : the config key that named the source, for error messages
    live : treat the source as a camera (failure is a DeviceError); default: by its name
    """

    def __init__(
        self,
        source: int | str,
        settings: OpenCVCameraConfig,
        key: str = "camera.opencv.source",
        live: bool | None = None,
    ) -> None:
        self.source = source
        self.key = key
        self.live = is_live_source(source) if live is None else live
        self._settings = settings
        self._last_grab_t_s: float | None = None
        self._capture: Any = None
        if isinstance(source, str) and not source:
            raise ConfigError(f"{key}: expected a device index, device path or file, got ''")
        is_file = isinstance(source, str) and not source.startswith("/dev/")
        if is_file and "%" not in str(source) and not Path(str(source)).exists():
            raise DeviceError(f"{key}: {source!r} does not exist")
        if isinstance(source, str) and source.startswith("/dev/") and not Path(source).exists():
            raise DeviceError(f"{key}: camera device {source!r} is missing (unplugged?)")
        api = cv2.CAP_V4L2 if isinstance(source, str) and source.startswith("/dev/") else 0
        capture = cv2.VideoCapture(source, api)
        if not capture.isOpened():
            capture.release()
            what = "camera device" if is_live_source(source) else "video file or sequence"
            raise DeviceError(
                f"{key}: cannot open {what} {source!r} (missing, busy, or a format this "
                f"OpenCV cannot read)"
            )
        self._capture = capture
        if self.live:
            self._apply_format()

    def _apply_format(self) -> None:
        s, cap = self._settings, self._capture
        # V4L2 negotiates the size within the pixel format, so the format goes first.
        if s.fourcc:
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*s.fourcc))
        if s.width_px:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, s.width_px)
        if s.height_px:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, s.height_px)
        if s.fps:
            cap.set(cv2.CAP_PROP_FPS, s.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, s.buffer_frames)
        # Honoured by the backends that support it; others keep their own select timeout,
        # after which grab() fails, and the stall check in grab() catches the rest.
        cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, s.read_timeout_s * 1000.0)
        width, height = self.frame_size
        if (s.width_px and width != s.width_px) or (s.height_px and height != s.height_px):
            got = f"{width}x{height}"
            self.close()
            raise DeviceError(
                f"{self.key}: {self.source!r} does not support "
                f"{s.width_px or width}x{s.height_px or height} (camera.opencv.width_px, "
                f"height_px); it delivers {got}"
            )

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) the source reports, (0, 0) when it reports none."""
        if self._capture is None:
            return (0, 0)
        return (
            int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )

    @property
    def frame_rate_hz(self) -> float:
        """The source's own frame rate, 0.0 when unknown."""
        if self._capture is None:
            return 0.0
        fps = float(self._capture.get(cv2.CAP_PROP_FPS))
        return fps if np.isfinite(fps) and fps > 0 else 0.0

    def grab(self) -> _Grab:
        """Latch the next frame without decoding it.

        Raises
        ------
        DeviceError
            A live source delivered nothing, or stalled longer than the read timeout.
        EndOfStream
            A file or sequence has no more frames.
        """
        if self._capture is None:
            raise DeviceError(f"{self.key}: {self.source!r} is closed")
        start = time.monotonic()
        ok = bool(self._capture.grab())
        t_s = time.monotonic()
        if not ok:
            if self.live:
                raise DeviceError(
                    f"{self.key}: {self.source!r} stopped delivering frames "
                    f"(no frame after {t_s - start:.2f} s)"
                )
            raise EndOfStream(f"{self.key}: {self.source!r} has no more frames")
        # The first frame of a device may take long (exposure settling); after it, a wait
        # beyond the timeout means the device is stalling, which the walker must be told.
        stalled = t_s - start > self._settings.read_timeout_s
        if self.live and stalled and self._last_grab_t_s is not None:
            raise DeviceError(
                f"{self.key}: {self.source!r} stalled: {t_s - start:.2f} s for one frame, "
                f"more than camera.opencv.read_timeout_s = {self._settings.read_timeout_s}"
            )
        self._last_grab_t_s = t_s
        media_t_s = float(self._capture.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
        return _Grab(t_s=t_s, media_t_s=media_t_s if np.isfinite(media_t_s) else 0.0)

    def retrieve(self) -> NDArray[np.uint8]:
        """Decode the latched frame as an (H, W) uint8 grey image."""
        if self._capture is None:
            raise DeviceError(f"{self.key}: {self.source!r} is closed")
        ok, image = self._capture.retrieve()
        if not ok or image is None:
            if self.live:
                raise DeviceError(f"{self.key}: {self.source!r} delivered an undecodable frame")
            raise DataError(f"{self.key}: {self.source!r}: cannot decode a frame")
        return to_grey(np.asarray(image, dtype=np.uint8))

    def close(self) -> None:
        """Release the capture; safe to call twice."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None


class OpenCVStereoCamera(StereoCamera):
    """A stereo camera on one side-by-side source or two sources.

    Parameters
    ----------
    settings : the sources, requested format, skew bound and timeouts
    calibration : the pair's calibration, checked against the capture size; None opens the
        camera uncalibrated (to record calibration views), and then ``calibration`` raises
    live : treat file sources as live devices (a file standing in for a camera on the bench)

    Attributes
    ----------
    dropped_pairs : pairs dropped so far because their skew exceeded the bound
    last_skew_s : the skew of the last delivered pair (0 for side by side)
    """

    def __init__(
        self,
        settings: OpenCVCameraConfig,
        calibration: StereoCalibration | None,
        live: bool | None = None,
    ) -> None:
        self._settings = settings
        self._calibration = calibration
        self.dropped_pairs = 0
        self.last_skew_s = 0.0
        self._index = 0
        self._sources: list[VideoSource] = []
        try:
            self._sources.append(
                VideoSource(parse_source(settings.source), settings, "camera.opencv.source", live)
            )
            if settings.right_source:
                self._sources.append(
                    VideoSource(
                        parse_source(settings.right_source),
                        settings,
                        "camera.opencv.right_source",
                        live,
                    )
                )
            self._check_sizes()
        except BaseException:
            self.close()
            raise

    @property
    def side_by_side(self) -> bool:
        """True when one source carries both eyes."""
        return len(self._sources) == 1

    @property
    def frame_rate_hz(self) -> float:
        """The (left) source's own frame rate, 0.0 when unknown."""
        return self._sources[0].frame_rate_hz if self._sources else 0.0

    def _eye_size(self, frame_size: tuple[int, int]) -> tuple[int, int]:
        width, height = frame_size
        return (width // 2, height) if self.side_by_side else (width, height)

    def _check_sizes(self) -> None:
        sizes = [s.frame_size for s in self._sources]
        if any(size == (0, 0) for size in sizes):
            return  # this source reports no size until a frame arrives: read() checks then
        if self.side_by_side and sizes[0][0] % 2:
            raise DataError(
                f"camera.opencv.source: {self._settings.source!r} is {sizes[0][0]} px wide, an "
                f"odd width cannot be split into two side-by-side images"
            )
        if len(sizes) == 2 and sizes[0] != sizes[1]:
            raise DataError(
                f"camera.opencv: left {sizes[0][0]}x{sizes[0][1]} and right "
                f"{sizes[1][0]}x{sizes[1][1]} images differ in size"
            )
        self._check_calibration(self._eye_size(sizes[0]))

    def _check_calibration(self, eye_size: tuple[int, int]) -> None:
        if self._calibration is not None and tuple(self._calibration.image_size) != eye_size:
            cw, ch = self._calibration.image_size
            raise DataError(
                f"camera.calibration: calibrated for {cw}x{ch} images, but the camera "
                f"delivers {eye_size[0]}x{eye_size[1]} per eye (recalibrate, or set "
                f"camera.opencv.width_px/height_px to the calibrated size)"
            )

    @property
    def calibration(self) -> StereoCalibration:
        """The calibration; ConfigError when the camera was opened uncalibrated."""
        if self._calibration is None:
            raise ConfigError(
                "camera.calibration: this camera was opened uncalibrated; run "
                "`wearaid calibrate` and set camera.calibration to its output"
            )
        return self._calibration

    @property
    def is_calibrated(self) -> bool:
        """True when the camera has a calibration."""
        return self._calibration is not None

    def read(self) -> StereoFrame:
        """The next stereo pair, grey, at the capture size.

        Raises
        ------
        DeviceError
            A device is missing, stopped delivering, or the two cameras stayed out of sync
            for ``max_dropped_pairs`` pairs in a row.
        EndOfStream
            A file or sequence ended.
        DataError
            The frame size does not match the calibration.
        """
        if not self._sources:
            raise DeviceError("camera.opencv: the camera is closed")
        if self.side_by_side:
            grab = self._sources[0].grab()
            frame = self._sources[0].retrieve()
            if frame.shape[1] % 2:
                raise DataError(
                    f"camera.opencv.source: a {frame.shape[1]} px wide frame cannot be split "
                    f"into two side-by-side images"
                )
            half = frame.shape[1] // 2
            left = np.ascontiguousarray(frame[:, :half])
            right = np.ascontiguousarray(frame[:, half:])
            t_s, media_t_s, skew_s = grab.t_s, grab.media_t_s, 0.0
        else:
            left, right, t_s, media_t_s, skew_s = self._read_pair()
        if self._settings.swap_eyes:
            left, right = right, left
        if left.shape != right.shape:
            raise DataError(
                f"camera.opencv: left {left.shape} and right {right.shape} images differ in size"
            )
        self._check_calibration((left.shape[1], left.shape[0]))
        self.last_skew_s = skew_s
        live = self._sources[0].live
        frame_out = StereoFrame(
            left=left,
            right=right,
            t_s=t_s,
            source_t_s=t_s if live else media_t_s,
            index=self._index,
        )
        self._index += 1
        return frame_out

    def _read_pair(
        self,
    ) -> tuple[NDArray[np.uint8], NDArray[np.uint8], float, float, float]:
        left_source, right_source = self._sources
        s = self._settings
        for _ in range(s.max_dropped_pairs):
            left_grab = left_source.grab()
            right_grab = right_source.grab()
            # A live pair is judged by when each frame was latched; a file pair by the frames'
            # own timestamps (host decode time says nothing about when they were taken).
            if left_source.live:
                skew_s = abs(right_grab.t_s - left_grab.t_s)
            else:
                skew_s = abs(right_grab.media_t_s - left_grab.media_t_s)
            if skew_s <= s.max_skew_s:
                left = left_source.retrieve()
                right = right_source.retrieve()
                t_s = 0.5 * (left_grab.t_s + right_grab.t_s)
                return left, right, t_s, left_grab.media_t_s, skew_s
            self.dropped_pairs += 1
        raise DeviceError(
            f"camera.opencv: left and right cameras out of sync: {s.max_dropped_pairs} pairs in "
            f"a row were further apart than camera.opencv.max_skew_s = {s.max_skew_s} s (last "
            f"skew {skew_s * 1000:.1f} ms)"
        )

    def close(self) -> None:
        """Release both sources; safe to call twice."""
        for source in self._sources:
            source.close()
        self._sources = []


def open_opencv_camera(
    config: Any, *, calibrated: bool = True, live: bool | None = None
) -> OpenCVStereoCamera:
    """Open the ``opencv`` camera that ``config.camera`` describes.

    Parameters
    ----------
    config : wearaid.config.Config
    calibrated : load ``camera.calibration`` and check it against the capture size; False
        opens the camera without one (to record calibration views)
    live : treat file sources as devices (failure is a DeviceError); default: by the name

    Raises
    ------
    ConfigError
        ``camera.calibration`` is empty while a calibration is required.
    DataError
        The calibration is malformed or made for another image size.
    DeviceError
        A source is missing or cannot be opened (the message names it).
    """
    calibration: StereoCalibration | None = None
    if calibrated:
        path = config.camera.calibration
        if not path:
            raise ConfigError(
                "camera.calibration: the opencv camera needs a calibration file, got ''; run "
                "`wearaid calibrate` (or record uncalibrated views with `wearaid record "
                "--uncalibrated`)"
            )
        calibration = StereoCalibration.load(Path(path))
    return OpenCVStereoCamera(config.camera.opencv, calibration, live=live)
