"""The sim backends honour the camera and IMU contracts; the walker's truth moves as it walks."""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wearaid.capture.registry import open_camera, open_imu
from wearaid.config import Config, config_from_mapping
from wearaid.errors import DeviceError, EndOfStream
from wearaid.sim.camera import SimStereoCamera, open_sim_camera, open_sim_imu
from wearaid.sim.config import SimConfig
from wearaid.sim.scenario import load_scenario
from wearaid.sim.walker import camera_pose, expected_hazards_at

SMALL_RIG = {"width_px": 128, "height_px": 96, "fps": 20.0}


def _config(**sim: Any) -> Config:
    return config_from_mapping(
        {"camera": {"backend": "sim"}, "imu": {"backend": "sim"}, "sim": {"rig": SMALL_RIG, **sim}}
    )


def test_unpaced_walk_delivers_every_frame_then_ends() -> None:
    config = _config(realtime=False)
    with open_sim_camera(config, scenario="curb_up", duration_s=0.2) as camera:
        frames = []
        while True:
            try:
                frames.append(camera.read())
            except EndOfStream:
                break
        with pytest.raises(EndOfStream):
            camera.read()
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert [f.source_t_s for f in frames] == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2])
    assert all(f.up is None and f.truth is not None for f in frames)
    first = frames[0]
    assert first.left.shape == (96, 128) and first.left.dtype == np.uint8
    assert first.truth is not None and first.truth.depth.shape == (96, 128)
    assert camera.calibration.rectified and camera.calibration.image_size == (128, 96)
    times = [f.t_s for f in frames]
    assert times == sorted(times)
    # walking forward: the camera's world z grows frame by frame
    zs = [f.truth.world_from_camera[2, 3] for f in frames if f.truth is not None]
    assert all(b > a for a, b in itertools.pairwise(zs)) and len(zs) == 5


def test_paced_walk_keeps_the_rigs_rate() -> None:
    config = _config(realtime=True)
    # Build the scenario's textures first (0.4 s once per seed): pacing is anchored at the
    # first frame, and a slow first render would leave the next frames overdue.
    with open_sim_camera(_config(realtime=False), scenario="flat_sidewalk", duration_s=0.1) as warm:
        warm.read()
    with open_sim_camera(config, scenario="flat_sidewalk", duration_s=0.3) as camera:
        start = time.monotonic()
        frames, returned = [], []
        for _ in range(4):
            frames.append(camera.read())
            returned.append(time.monotonic() - start)
        elapsed = time.monotonic() - start
    # frame i is due i / fps after the first: the read of frame 3 cannot come before 0.15 s
    assert elapsed >= 3 / SMALL_RIG["fps"] - 0.005
    # No frame comes before it is due. (Not "evenly spaced": a reader that a slow render has
    # left behind gets the frame due now at once, as from a live camera; the CI machine's
    # load did that once, and a spacing assertion failed there.)
    assert all(
        t >= f.index / SMALL_RIG["fps"] - 0.005 for f, t in zip(frames, returned, strict=True)
    )
    assert [f.source_t_s * SMALL_RIG["fps"] for f in frames] == pytest.approx(
        [f.index for f in frames]
    )


def test_close_twice_then_read_raises_device_error() -> None:
    camera = open_sim_camera(_config(realtime=False), scenario="pole")
    camera.read()
    camera.close()
    camera.close()
    with pytest.raises(DeviceError):
        camera.read()


def test_registry_opens_the_sim_backends_from_config() -> None:
    config = _config(realtime=False, scenario="step_down")
    camera = open_camera(config, duration_s=0.1)
    assert isinstance(camera, SimStereoCamera) and camera.scenario.name == "step_down"
    imu = open_imu(config, camera=camera)
    assert imu is not None
    with camera, imu:
        assert imu.read() is None  # nothing captured yet
        frame = camera.read()
        sample = imu.read()
        assert sample is not None and frame.truth is not None
        tilt = math.degrees(math.acos(float(np.clip(sample.up @ frame.truth.up, -1.0, 1.0))))
        assert tilt < 6 * config.sim.noise.imu_sigma_deg
    with pytest.raises(DeviceError):
        imu.read()


def test_sim_imu_refuses_a_camera_that_is_not_simulated() -> None:
    class Other:
        pass

    with pytest.raises(DeviceError, match=r"camera\.backend: sim"):
        open_sim_imu(_config(), camera=Other())  # type: ignore[arg-type]


def test_a_scenario_file_path_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "lamp.yaml"
    path.write_text(
        "name: lamp\ndescription: d\nwalk: {duration_s: 1}\nground: {}\n"
        "objects: [{type: pole, at: [0, 3]}]\nexpect: [{type: obstacle, at: [0, 3]}]\n",
        encoding="utf-8",
    )
    with open_sim_camera(_config(realtime=False), scenario=str(path)) as camera:
        assert camera.scenario.name == "lamp"
        assert camera.frame_count == 21


def test_expected_hazards_get_nearer_as_the_walker_approaches() -> None:
    sim = SimConfig()
    scenario = load_scenario("curb_up")
    distances = [expected_hazards_at(scenario, t, sim)[0].distance_m for t in (0, 1, 2, 3, 4, 5)]
    assert all(b < a for a, b in itertools.pairwise(distances))
    assert distances[0] == pytest.approx(5.5, abs=0.05)  # the curb is 5.5 m ahead at the start
    assert distances[0] - distances[4] == pytest.approx(4.0, abs=0.05)  # at 1 m/s
    view = expected_hazards_at(scenario, 1.0, sim)[0]
    assert view.type == "step_up" and view.height_m == 0.15
    assert -30.0 < view.bearing_deg < 30.0
    assert view.in_view
    # walked past it: the curb is behind, out of view
    behind = expected_hazards_at(scenario, 8.0, sim)[0]
    assert not behind.in_view and abs(behind.bearing_deg) > 90.0


def test_bearing_follows_head_yaw_and_halted_walker_keeps_distance() -> None:
    sim = SimConfig()
    scenario = load_scenario("pole")
    stop_s = 4.8  # walk.stop_after_m / speed
    later = [expected_hazards_at(scenario, t, sim)[0] for t in (stop_s + 0.5, stop_s + 2.5)]
    assert later[0].distance_m == pytest.approx(later[1].distance_m, abs=1e-6)
    assert later[0].distance_m == pytest.approx(6.0 - 0.07 - 4.8, abs=0.05)
    # the head scans: the same post is seen at different bearings
    bearings = [expected_hazards_at(scenario, stop_s + dt, sim)[0].bearing_deg for dt in range(5)]
    assert max(bearings) - min(bearings) > 4.0


def test_camera_rides_above_the_walkable_surface() -> None:
    sim = SimConfig()
    scenario = load_scenario("stairs_up")
    start_y = camera_pose(scenario, 0.0, sim)[1, 3]
    top_y = camera_pose(scenario, 9.5, sim)[1, 3]  # 7.6 m walked: on the landing
    assert start_y == pytest.approx(sim.camera_height_m, abs=0.03)
    assert top_y - start_y == pytest.approx(4 * 0.17, abs=0.03)
    pose = camera_pose(scenario, 2.0, sim)
    rotation = pose[:3, :3]
    assert rotation.T @ rotation == pytest.approx(np.eye(3), abs=1e-9)
    assert np.linalg.det(rotation) == pytest.approx(-1.0)  # OpenCV camera in a y-up world


def test_a_frozen_camera_hands_over_its_first_image_of_the_interval_again() -> None:
    """``sim.noise.frozen_s``: from the first frame at or after its start until its end the
    pair is that frame's, bit for bit, in new arrays with fresh timestamps; then the walk
    goes on as rendered."""
    import dataclasses

    sim = SimConfig()
    sim = dataclasses.replace(sim, noise=dataclasses.replace(sim.noise, frozen_s=(0.2, 0.5)))
    camera = SimStereoCamera(load_scenario("step_up"), sim, realtime=False, duration_s=0.8)
    frames = [camera.read() for _ in range(camera.frame_count)]
    walk = [round(f.source_t_s, 3) for f in frames]
    inside = [f for f in frames if 0.2 <= f.source_t_s < 0.5]
    assert [round(f.source_t_s, 3) for f in inside] == [0.2, 0.267, 0.333, 0.4, 0.467]
    first = inside[0]
    for f in inside[1:]:
        assert np.array_equal(f.left, first.left) and np.array_equal(f.right, first.right)
        assert f.left is not first.left and f.t_s > first.t_s
    before, after = frames[walk.index(0.133)], frames[walk.index(0.533)]
    assert not np.array_equal(before.left, first.left)
    assert not np.array_equal(after.left, first.left)
    # every other frame differs from the one before it (the sensor's noise alone would)
    for a, b in itertools.pairwise(frames):
        if not (0.2 < b.source_t_s < 0.5):
            assert not np.array_equal(a.left, b.left)
