"""The ``sim`` backends of the StereoCamera and Imu interfaces: a scenario walked in time.

The camera renders frame i at walk time i / sim.rig.fps. When ``realtime`` it paces reads to
the rig's rate on ``time.monotonic()`` (a reader that falls behind gets the frame due *now*,
as from a live device that drops what nobody read), otherwise it renders each frame as soon
as it is asked for. The IMU reports the noisy gravity-up vector of the camera's latest frame.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

from wearaid.capture.base import FrameTruth, Imu, ImuSample, StereoCamera, StereoFrame
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import DeviceError, EndOfStream
from wearaid.sim.config import SimConfig
from wearaid.sim.render import RenderedFrame, render_frame, rig_calibration
from wearaid.sim.scenario import Scenario, load_scenario


class SimStereoCamera(StereoCamera):
    """A simulated eyepiece walking one scenario.

    Parameters
    ----------
    scenario : the street and the walk
    sim : rig, noise and lighting
    realtime : pace reads to ``sim.rig.fps``
    duration_s : stop after this much walk time (default: the scenario's duration)
    """

    def __init__(
        self,
        scenario: Scenario,
        sim: SimConfig,
        *,
        realtime: bool,
        duration_s: float | None = None,
    ) -> None:
        self.scenario = scenario
        self.sim = sim
        self.realtime = realtime
        self.duration_s = scenario.walk.duration_s if duration_s is None else duration_s
        if not (math.isfinite(self.duration_s) and self.duration_s >= 0):
            raise ValueError(f"duration_s: expected a number >= 0 s, got {duration_s!r}")
        self._calibration = rig_calibration(sim)
        self._index = 0
        self._start: float | None = None
        self._closed = False
        self.latest: RenderedFrame | None = None
        self._frozen: RenderedFrame | None = None  # the image sim.noise.frozen_s repeats

    @property
    def calibration(self) -> StereoCalibration:
        """The ideal, rectified rig."""
        return self._calibration

    @property
    def frame_count(self) -> int:
        """Frames in the walk (those with walk time <= duration)."""
        return math.floor(self.duration_s * self.sim.rig.fps + 1e-9) + 1

    def read(self) -> StereoFrame:
        """Render and return the next frame.

        Raises
        ------
        DeviceError
            After close().
        EndOfStream
            Past the walk's duration.
        """
        if self._closed:
            raise DeviceError("sim camera: read() after close()")
        fps = self.sim.rig.fps
        if self.realtime:
            now = time.monotonic()
            if self._start is None:
                self._start = now
            due = self._start + self._index / fps
            if due > now:
                time.sleep(due - now)
            else:
                # behind: deliver the frame due now, as a live camera would
                self._index = max(self._index, math.floor((now - self._start) * fps))
        if self._index >= self.frame_count:
            raise EndOfStream(
                f"sim camera: the walk of {self.scenario.name!r} ended at {self.duration_s:g} s"
            )
        index = self._index
        walk_t = index / fps
        start, end = self.sim.noise.frozen_s
        if start <= walk_t < end and self._frozen is not None:
            # a stale buffer handed over again: the same bytes in a new array
            rendered = replace(self._frozen, left=self._frozen.left.copy(),
                               right=self._frozen.right.copy())
        else:
            rendered = render_frame(self.scenario, walk_t, self.sim, self.sim.seed)
            self._frozen = rendered if start <= walk_t < end else None
        self._index += 1
        self.latest = rendered
        return StereoFrame(
            left=rendered.left,
            right=rendered.right,
            t_s=time.monotonic(),
            source_t_s=walk_t,
            index=index,
            up=None,
            truth=FrameTruth(
                depth=rendered.depth,
                labels=rendered.labels,
                planes=rendered.planes,
                world_from_camera=rendered.world_from_camera,
                up=rendered.up_true,
            ),
        )

    def close(self) -> None:
        """Stop the walk; safe to call more than once."""
        self._closed = True


class SimImu(Imu):
    """The IMU fixed to a simulated eyepiece: the noisy up of its latest frame."""

    def __init__(self, camera: SimStereoCamera) -> None:
        self.camera = camera
        self._closed = False

    def read(self) -> ImuSample | None:
        """The latest frame's IMU sample, or None before the first frame.

        Raises
        ------
        DeviceError
            After close().
        """
        if self._closed:
            raise DeviceError("sim imu: read() after close()")
        latest = self.camera.latest
        if latest is None:
            return None
        return ImuSample(t_s=time.monotonic(), up=latest.up_imu.copy())

    def close(self) -> None:
        """Safe to call more than once."""
        self._closed = True


def open_sim_camera(
    config: Any,
    *,
    scenario: str | None = None,
    realtime: bool | None = None,
    duration_s: float | None = None,
) -> SimStereoCamera:
    """The ``sim`` camera backend.

    Parameters
    ----------
    config : a wearaid.config.Config (its ``sim`` section is used)
    scenario : a built-in name or a .yaml path (default: ``config.sim.scenario``)
    realtime : pace to the rig's fps (default: ``config.sim.realtime``)
    duration_s : walk time to deliver (default: the scenario's duration)
    """
    sim: SimConfig = config.sim
    chosen = load_scenario(scenario if scenario is not None else sim.scenario)
    return SimStereoCamera(
        chosen,
        sim,
        realtime=sim.realtime if realtime is None else realtime,
        duration_s=duration_s,
    )


def open_sim_imu(config: Any, *, camera: SimStereoCamera) -> SimImu:
    """The ``sim`` IMU backend: it must ride on a simulated camera.

    Raises
    ------
    DeviceError
        ``camera`` is not a simulated camera.
    """
    if not isinstance(camera, SimStereoCamera):
        raise DeviceError(
            f"imu.backend 'sim' needs the sim camera (camera.backend: sim), got "
            f"{type(camera).__name__}"
        )
    return SimImu(camera)
