"""The pair's disparity offset read off the ground against gravity (a right camera yawed since
calibration): the geometry on exact planes, the stream's median, and simulated walks."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from wearaid.capture.base import StereoFrame
from wearaid.config import load_config
from wearaid.depth.offset import OffsetState, ground_offset_px, update_offset
from wearaid.pipeline import Pipeline
from wearaid.sim.render import renderer_for, rig_calibration
from wearaid.sim.scenario import load_scenario

CONFIG = load_config(Path(__file__).resolve().parents[1] / "config" / "sim.yaml")
FB = 246.0 * 0.12  # the eyepiece's focal length (px) times its baseline (m)


def _up(pitch_deg: float, roll_deg: float) -> NDArray[np.float64]:
    """Gravity-up in the frame of a camera pitched down and rolled (x right, y down)."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    up = np.array([math.sin(r) * math.cos(p), -math.cos(r) * math.cos(p), -math.sin(p)])
    return up / np.linalg.norm(up)


def _ground(up: NDArray[np.float64], height_m: float, offset_px: float) -> tuple[
    NDArray[np.float64], float
]:
    """The ground h below the camera as a pair with a disparity offset reconstructs it:
    (normal, offset) of ``normal . P + offset = 0``."""
    abc = -up / height_m + np.array([0.0, 0.0, offset_px / FB])  # inverse depth over (X, Y, 1)
    norm = float(np.linalg.norm(abc))
    return abc / norm, -1.0 / norm


@pytest.mark.parametrize(("pitch", "roll", "height", "offset"), [
    (30.0, 0.0, 1.65, 0.0), (30.0, 0.0, 1.65, 0.86), (20.0, 4.0, 1.45, -0.5),
    (45.0, -3.0, 1.9, 2.0),
])
def test_the_offset_of_an_exact_ground_is_recovered(pitch: float, roll: float, height: float,
                                                   offset: float) -> None:
    up = _up(pitch, roll)
    normal, d = _ground(up, height, offset)
    assert ground_offset_px(normal, d, up, FB) == pytest.approx(offset, abs=1e-9)
    # the plane's other orientation (its normal facing away) reads the same
    assert ground_offset_px(-normal, -d, up, FB) == pytest.approx(offset, abs=1e-9)


def test_a_degree_of_gravity_error_reads_as_a_third_of_a_pixel() -> None:
    """What a walker's IMU costs the reading: at 30 degrees and 1.65 m, 0.36 px a degree."""
    normal, d = _ground(_up(30.0, 0.0), 1.65, 0.0)
    tilted = ground_offset_px(normal, d, _up(31.0, 0.0), FB)
    assert tilted is not None and abs(tilted) == pytest.approx(0.36, abs=0.02)


def test_no_reading_where_the_geometry_cannot_tell() -> None:
    down = np.array([0.0, 0.0, -1.0])  # looking straight down: gravity along the optical axis
    assert ground_offset_px(np.array([0.0, 0.0, -1.0]), 1.6, down, FB) is None
    assert ground_offset_px(np.array([0.0, -1.0, 0.0]), 0.0, _up(30.0, 0.0), FB) is None


def test_a_stream_reports_the_median_once_enough_frames_read() -> None:
    depth = dataclasses.replace(CONFIG.depth, offset_history=5, offset_min_frames=3,
                                offset_max_px=1.0)
    state = OffsetState()
    state = update_offset(state, 0.2, depth)
    state = update_offset(state, None, depth)  # a frame without a reading changes nothing
    state = update_offset(state, 5.0, depth)
    assert state.estimate is None and state.measured == (0.2, 5.0)
    state = update_offset(state, 0.4, depth)
    assert state.estimate == pytest.approx(0.4) and not state.drifted
    for reading in (1.3, 1.4, 1.5):
        state = update_offset(state, reading, depth)
    assert state.measured == (5.0, 0.4, 1.3, 1.4, 1.5)  # the latest offset_history
    assert state.estimate == pytest.approx(1.4) and state.drifted


def _walk_offset(yaw_deg: float, frames: int) -> tuple[float | None, bool]:
    noise = dataclasses.replace(CONFIG.sim.noise, right_misalignment_deg=(0.0, yaw_deg, 0.0))
    sim = dataclasses.replace(CONFIG.sim, noise=noise)
    depth = dataclasses.replace(CONFIG.depth, offset_history=frames, offset_min_frames=10)
    config = dataclasses.replace(CONFIG, sim=sim, depth=depth)
    pipeline = Pipeline(rig_calibration(sim), config)
    renderer = renderer_for(load_scenario("flat_sidewalk"), sim)
    result = None
    for index in range(frames):
        t = 0.5 + index / 5.0
        frame = renderer.render(t, 0)
        result = pipeline.process(StereoFrame(left=frame.left, right=frame.right, index=index,
                                              t_s=t, source_t_s=t, up=frame.up_imu))
    assert result is not None
    return result.offset.estimate, result.offset.drifted


def test_a_walk_reads_a_yawed_right_camera_and_not_an_aligned_one() -> None:
    """Rendered frames of a walk with the simulated IMU (1 degree of noise a sample): a right
    camera yawed 0.4 degrees (1.72 px) reads as drifted, an aligned one near nothing."""
    turned, turned_drifted = _walk_offset(0.4, 16)
    aligned, aligned_drifted = _walk_offset(0.0, 16)
    assert turned is not None and aligned is not None
    assert turned == pytest.approx(1.72, abs=0.5) and turned_drifted
    assert abs(aligned) < 0.5 and not aligned_drifted
