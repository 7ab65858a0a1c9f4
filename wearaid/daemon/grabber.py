"""Capture in its own thread, handing over only the newest frame.

Latency beats throughput: when the vision stages fall behind, the frame that nobody took is
replaced by the newer one (and counted as dropped), never queued. A lost camera is closed,
reported, and reopened with a doubling backoff until it comes back or the grabber stops.
"""

from __future__ import annotations

import enum
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from wearaid.capture.base import Imu, StereoCamera, StereoFrame
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DataError, DeviceError, EndOfStream

log = logging.getLogger(__name__)


class CameraState(enum.Enum):
    """Where the grabber's camera is."""

    OPENING = "opening"
    STREAMING = "streaming"
    LOST = "lost"
    ENDED = "ended"


@dataclass(frozen=True)
class CameraEvent:
    """A change of the camera's state, for the main loop.

    Attributes
    ----------
    state : the new state
    t_s : ``time.monotonic()`` when it happened
    error : the error that caused LOST (or the end of a finite source)
    attempt : reopening attempts since the camera was last streaming
    """

    state: CameraState
    t_s: float
    error: str = ""
    attempt: int = 0


class FrameGrabber:
    """Reads a camera on a thread; :meth:`take` returns the newest frame not yet taken.

    Parameters
    ----------
    open_camera : opens the camera and the IMU riding on it, or None for no IMU (raises
        DeviceError when missing); called again after a loss. Each frame gets the IMU's
        newest up vector, read just after the frame.
    retry_initial_s, retry_max_s : backoff between reopening attempts
    on_event : called on the grabber's thread with each state change; must not block
    """

    def __init__(
        self,
        open_camera: Callable[[], tuple[StereoCamera, Imu | None]],
        *,
        retry_initial_s: float,
        retry_max_s: float,
        on_event: Callable[[CameraEvent], None],
    ) -> None:
        self._open = open_camera
        self.retry_initial_s = retry_initial_s
        self.retry_max_s = retry_max_s
        self._on_event = on_event
        self._cond = threading.Condition()
        self._newest: StereoFrame | None = None
        self._stop = threading.Event()
        self._camera: StereoCamera | None = None
        self._imu: Imu | None = None
        self._thread: threading.Thread | None = None
        self.frames_read = 0
        self.frames_dropped = 0  # read but replaced before anyone took them
        self.bad_frames = 0
        self.frames_skipped = 0  # never delivered by the source (index gaps: it fell behind)
        self.imu_failures = 0  # IMU reads that raised (those frames went without an up)
        self.imu_failing = False  # the last IMU read raised: up comes from the cloud meanwhile
        self._last_index: int | None = None
        self.last_attempt_s: float | None = None
        self.state = CameraState.OPENING

    def start(self) -> None:
        """Start the capture thread."""
        self._thread = threading.Thread(target=self._run, name="wearaid-capture", daemon=True)
        self._thread.start()

    def take(self, timeout_s: float) -> StereoFrame | None:
        """The newest frame not yet taken, waiting up to ``timeout_s``; None if none came."""
        with self._cond:
            if self._newest is None:
                self._cond.wait(timeout_s)
            frame, self._newest = self._newest, None
            return frame

    def stop(self, join_s: float) -> bool:
        """Stop reading and close the camera; True if the thread ended within ``join_s``.

        A thread still inside a camera read is left to finish on its own (it is a daemon
        thread): the caller is shutting down and must not wait on a device.
        """
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is None:
            return True
        self._thread.join(join_s)
        return not self._thread.is_alive()

    @property
    def calibration(self) -> StereoCalibration | None:
        """The calibration of the camera open now (None while there is none)."""
        camera = self._camera
        return camera.calibration if camera is not None else None

    @property
    def alive(self) -> bool:
        """Whether the capture thread is running."""
        return self._thread is not None and self._thread.is_alive()

    def _with_up(self, imu: Imu, frame: StereoFrame) -> StereoFrame:
        """The frame with the IMU's up vector; without one where the read fails (the planes
        stage then estimates it from the cloud). A failing IMU is logged when it starts and
        when it ends, not at every frame."""
        try:
            sample = imu.read()
        except DeviceError as exc:
            self.imu_failures += 1
            if not self.imu_failing:
                self.imu_failing = True
                log.warning("imu: reads failing, up is estimated from the cloud: %s", exc)
            return frame
        if self.imu_failing:
            self.imu_failing = False
            log.warning("imu: reads back (%d failed so far)", self.imu_failures)
        return frame if sample is None else replace(frame, up=sample.up)

    def _emit(self, state: CameraState, error: str = "", attempt: int = 0) -> None:
        self.state = state
        self._on_event(CameraEvent(state, time.monotonic(), error, attempt))

    def _run(self) -> None:
        delay = self.retry_initial_s
        attempt = 0
        try:
            while not self._stop.is_set():
                self.last_attempt_s = time.monotonic()
                try:
                    self._camera, self._imu = self._open()
                except (DeviceError, ConfigError) as exc:
                    attempt += 1
                    self._emit(CameraState.LOST, f"{type(exc).__name__}: {exc}", attempt)
                else:
                    ended, streamed = self._stream(self._camera)
                    self._close_camera()
                    if ended:
                        break
                    if streamed:  # it worked for a while: a fresh loss starts a fresh backoff
                        delay, attempt = self.retry_initial_s, 0
                if self._stop.wait(delay):
                    break
                delay = min(2 * delay, self.retry_max_s)
        finally:
            self._close_camera()

    def _stream(self, camera: StereoCamera) -> tuple[bool, bool]:
        """Read until stopped, lost or ended: (ended or stopped, delivered any frame)."""
        streamed = False
        while not self._stop.is_set():
            try:
                frame = camera.read()
            except EndOfStream as exc:
                self._emit(CameraState.ENDED, str(exc))
                with self._cond:
                    self._cond.notify_all()
                return True, streamed
            except DeviceError as exc:
                self._emit(CameraState.LOST, f"DeviceError: {exc}")
                return False, streamed
            except DataError as exc:
                # One corrupt frame: skip it, the device is still there.
                self.bad_frames += 1
                log.warning("camera: bad frame skipped: %s", exc)
                continue
            if self._imu is not None and frame.up is None:
                frame = self._with_up(self._imu, frame)
            if not streamed:
                self._emit(CameraState.STREAMING)
                streamed = True
                self._last_index = None
            if self._last_index is not None and frame.index > self._last_index + 1:
                self.frames_skipped += frame.index - self._last_index - 1
            self._last_index = frame.index
            with self._cond:
                self.frames_read += 1
                if self._newest is not None:
                    self.frames_dropped += 1
                self._newest = frame
                self._cond.notify_all()
        return True, streamed

    def _close_camera(self) -> None:
        imu, self._imu = self._imu, None
        if imu is not None:
            try:
                imu.close()
            except OSError as exc:
                log.warning("imu: close failed: %s", exc)
        camera, self._camera = self._camera, None
        if camera is not None:
            try:
                camera.close()
            except OSError as exc:
                log.warning("camera: close failed: %s", exc)
