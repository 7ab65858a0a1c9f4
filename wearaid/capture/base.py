"""The eyepiece's interfaces: a stereo camera and an IMU, and the frame they deliver."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Self

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from wearaid.depth.calibration import StereoCalibration

#: Labels of the per-pixel classes (DESIGN.md, labelled frame format).
LABEL_NONE, LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_OTHER = 0, 1, 2, 3


@dataclass(frozen=True)
class FrameTruth:
    """What the simulator knows about a frame (absent on real cameras).

    Attributes
    ----------
    depth : (H, W) float32, metres along the optical axis, NaN where nothing is hit
    labels : (H, W) uint8, LABEL_* per pixel
    planes : (H, W) int32, plane id per pixel, -1 where none
    world_from_camera : (4, 4) float64, the left camera's pose in the scenario's world frame
    up : (3,) float64, the true gravity-up vector in the camera frame
    """

    depth: NDArray[np.float32]
    labels: NDArray[np.uint8]
    planes: NDArray[np.int32]
    world_from_camera: NDArray[np.float64]
    up: NDArray[np.float64]


@dataclass(frozen=True)
class StereoFrame:
    """One stereo pair as captured.

    Attributes
    ----------
    left, right : (H, W) uint8, grey images (rectified when the camera's calibration says so)
    t_s : capture time on ``time.monotonic()`` (used for frame-to-cue latency)
    source_t_s : time in the source's own clock (walk time in the simulator, recording time in
        a replay, equal to ``t_s`` on a live device)
    index : frame counter of the source, from 0
    up : (3,) float64 unit gravity-up vector in the camera frame from an IMU, or None
    truth : the simulator's ground truth, or None
    """

    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    t_s: float
    source_t_s: float
    index: int
    up: NDArray[np.float64] | None = None
    truth: FrameTruth | None = None


class StereoCamera(abc.ABC):
    """A source of stereo frames: a device, a recording, or the simulator."""

    @property
    @abc.abstractmethod
    def calibration(self) -> StereoCalibration:
        """The calibration that rectifies and reprojects this camera's frames."""

    @abc.abstractmethod
    def read(self) -> StereoFrame:
        """Block until the next frame and return it.

        Raises
        ------
        DeviceError
            The device is missing or stopped delivering.
        EndOfStream
            A finite source has no more frames.
        """

    def close(self) -> None:  # noqa: B027 - optional hook, safe to call twice
        """Release the device; safe to call more than once."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass(frozen=True)
class ImuSample:
    """The gravity reference at one instant: ``up`` is a unit (3,) vector in the camera frame."""

    t_s: float
    up: NDArray[np.float64]


class Imu(abc.ABC):
    """A gravity reference fixed to the eyepiece."""

    @abc.abstractmethod
    def read(self) -> ImuSample | None:
        """The newest sample, or None when the IMU has none (yet)."""

    def close(self) -> None:  # noqa: B027 - optional hook, safe to call twice
        """Release the device; safe to call more than once."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
