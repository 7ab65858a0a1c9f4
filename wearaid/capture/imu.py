"""IMU backends that need no hardware: ``none`` and the replay of recorded up vectors.

A real IMU is added as another backend (a class deriving from :class:`wearaid.capture.base.Imu`
and a factory in the registry); nothing else changes.
"""

from __future__ import annotations

from typing import Any

from wearaid.capture.base import Imu, ImuSample
from wearaid.errors import ConfigError


def open_no_imu(config: Any, **options: Any) -> None:
    """The ``none`` backend: no IMU; the planes stage estimates the up vector from the data."""
    return None


class ReplayImu(Imu):
    """The up vectors recorded with a walk, in step with the replay camera that plays it.

    Parameters
    ----------
    camera : the replay camera; each read returns the up vector of the frame it last delivered
    """

    def __init__(self, camera: Any) -> None:
        if not hasattr(camera, "last_up"):
            raise ConfigError(
                "imu.backend: 'replay' follows a replay camera; open it with "
                f"open_imu(config, camera=<replay camera>), got {type(camera).__name__}"
            )
        self._camera: Any = camera

    def read(self) -> ImuSample | None:
        """The recorded up of the last delivered frame; None before the first or without one."""
        if self._camera is None:
            return None
        sample: ImuSample | None = self._camera.last_up
        return sample

    def close(self) -> None:
        """Forget the camera (which its owner closes); safe to call twice."""
        self._camera = None


def open_replay_imu(config: Any, *, camera: Any = None) -> ReplayImu:
    """The ``replay`` IMU backend: the up vectors of the recording ``camera`` plays.

    Raises
    ------
    ConfigError
        No replay camera was given.
    """
    if camera is None:
        raise ConfigError(
            "imu.backend: 'replay' needs the replay camera it follows: "
            "open_imu(config, camera=camera)"
        )
    return ReplayImu(camera)
