"""The walker: where the eyepiece is at each moment of a scenario's walk, and what it should see.

The path is straight lines at ``walk.speed_mps`` with heading changes (``walk.turns``) eased over
``sim.walker.turn_duration_s``; the walker halts after ``walk.stop_after_m``. The eyepiece rides
at the mount height above the walkable surface under the walker, smoothed over
``sim.walker.height_smoothing_s`` (a step up lifts the head over a few tenths of a second), and
moves with the gait: vertical bob and nodding at the step frequency, roll at half of it (the
body sways once per stride), and a slow yaw scan that goes on when the walker halts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from wearaid.sim.config import SimConfig
from wearaid.sim.geometry import Scene, build_scene
from wearaid.sim.scenario import ExpectedHazard, Scenario

#: Integration step of the path.
_PATH_DT_S = 0.01
#: Samples averaged over the height-smoothing window.
_HEIGHT_SAMPLES = 7
#: The gait fades out over this time when the walker halts.
_GAIT_FADE_S = 0.5
#: A hazard's height is looked up this far on the walker's side of its edge.
_EDGE_SIDE_M = 0.02


@dataclass(frozen=True)
class ExpectedHazardView:
    """An expected hazard as seen from the walker at one moment, in the body frame.

    Attributes
    ----------
    type : hazard type (DESIGN.md)
    distance_m : horizontal distance from the body origin to its nearest point
    bearing_deg : 0 ahead (the optical axis' horizontal projection), positive right, (-180, 180]
    x_m, z_m : body-frame coordinates of that nearest point
    height_m, steps, riser_m, tread_m : as in the scenario's ``expect``
    in_view : the nearest point lies in front of the left camera and inside its image: on the
        walkable surface (an obstacle or a wall: anywhere up its height; a head obstacle: at its
        ``height_m``); occlusion is not considered
    """

    type: str
    distance_m: float
    bearing_deg: float
    x_m: float
    z_m: float
    height_m: float | None
    steps: int | None
    riser_m: float | None
    tread_m: float | None
    in_view: bool = False


@lru_cache(maxsize=32)
def scene_of(scenario: Scenario, sim: SimConfig) -> Scene:
    """The scenario's geometry (cached: scenarios and configs are frozen)."""
    return build_scene(scenario, sim.render)


def _heading_deg(
    scenario: Scenario, t_s: NDArray[np.float64], sim: SimConfig
) -> NDArray[np.float64]:
    heading = np.full_like(t_s, scenario.walk.heading_deg)
    ease = sim.walker.turn_duration_s
    for turn in scenario.walk.turns:
        if ease > 0:
            frac = np.clip((t_s - turn.at_s) / ease, 0.0, 1.0)
            frac = frac * frac * (3.0 - 2.0 * frac)
        else:
            frac = (t_s >= turn.at_s).astype(np.float64)
        heading = heading + frac * (turn.heading_deg - heading)
    return heading


def _stop_time_s(scenario: Scenario) -> float:
    walk = scenario.walk
    if walk.stop_after_m is None or walk.speed_mps <= 0:
        return math.inf if walk.speed_mps > 0 else 0.0
    return walk.stop_after_m / walk.speed_mps


def positions_xz(
    scenario: Scenario, t_s: NDArray[np.float64], sim: SimConfig
) -> NDArray[np.float64]:
    """The walker's ground position at each time.

    Parameters
    ----------
    t_s : (N,) float64 walk times (clipped to [0, duration])

    Returns
    -------
    (N, 2) float64 world [x, z]
    """
    walk = scenario.walk
    t_s = np.clip(np.asarray(t_s, dtype=np.float64), 0.0, walk.duration_s)
    moving_until = min(_stop_time_s(scenario), walk.duration_s)
    t_end = float(min(np.max(t_s, initial=0.0), moving_until))
    n = max(2, math.ceil(t_end / _PATH_DT_S) + 1)
    grid = np.linspace(0.0, t_end, n)
    heading = np.radians(_heading_deg(scenario, grid, sim))
    vx, vz = walk.speed_mps * np.sin(heading), walk.speed_mps * np.cos(heading)
    dt = np.diff(grid)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)])
    z = np.concatenate([[0.0], np.cumsum(0.5 * (vz[1:] + vz[:-1]) * dt)])
    tc = np.minimum(t_s, t_end)
    return np.stack(
        [walk.start[0] + np.interp(tc, grid, x), walk.start[1] + np.interp(tc, grid, z)], axis=1
    )


def _gait_weight(scenario: Scenario, t_s: float) -> float:
    stop = _stop_time_s(scenario)
    if not math.isfinite(stop):
        return 1.0
    return float(np.clip((stop - t_s) / _GAIT_FADE_S, 0.0, 1.0))


def camera_pose(scenario: Scenario, t_s: float, sim: SimConfig) -> NDArray[np.float64]:
    """The left camera's pose at walk time ``t_s``.

    Returns
    -------
    (4, 4) float64 world_from_camera: columns 0-2 are the camera's x (right), y (down) and
    z (optical axis) in the world frame (y up), column 3 its centre. The camera frame is
    OpenCV's (right-handed) and the world's y is up, so the rotation part has determinant -1.
    """
    walk, head = scenario.walk, scenario.walk.head
    scene = scene_of(scenario, sim)
    window = sim.walker.height_smoothing_s
    times = np.array([t_s]) if window <= 0 else np.linspace(t_s - window, t_s, _HEIGHT_SAMPLES)
    times = np.clip(times, 0.0, None)
    xz = positions_xz(scenario, times, sim)
    surface_y = float(np.mean([scene.surface_height(x, z) for x, z in xz]))
    x_now, z_now = xz[-1]

    step_hz = head.step_hz if head.step_hz is not None else sim.walker.step_hz
    gait = _gait_weight(scenario, t_s) if walk.speed_mps > 0 else 0.0
    phase = 2.0 * math.pi * step_hz * t_s
    bob = gait * head.bob_m * math.cos(phase)
    pitch_wobble = gait * head.pitch_deg * math.sin(phase + 0.6)
    roll = gait * head.roll_deg * math.sin(0.5 * phase)
    scan = 2.0 * math.pi * t_s / sim.walker.scan_period_s
    # two incommensurate sines: scanning is not a metronome
    yaw = head.yaw_deg * (0.8 * math.sin(scan) + 0.2 * math.sin(2.7 * scan + 1.3))

    height = (
        scenario.camera.height_m if scenario.camera.height_m is not None else sim.camera_height_m
    )
    pitch = scenario.camera.pitch_deg if scenario.camera.pitch_deg is not None else sim.pitch_deg
    heading = float(_heading_deg(scenario, np.array([t_s]), sim)[0]) + yaw

    psi, theta, phi = math.radians(heading), math.radians(pitch + pitch_wobble), math.radians(roll)
    forward0 = np.array([math.sin(psi), 0.0, math.cos(psi)])
    right0 = np.array([math.cos(psi), 0.0, -math.sin(psi)])
    down0 = np.array([0.0, -1.0, 0.0])
    forward = math.cos(theta) * forward0 + math.sin(theta) * down0
    down1 = math.cos(theta) * down0 - math.sin(theta) * forward0
    right = math.cos(phi) * right0 + math.sin(phi) * down1
    down = math.cos(phi) * down1 - math.sin(phi) * right0
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = right, down, forward
    pose[:3, 3] = (x_now, surface_y + height + bob, z_now)
    return pose


def up_in_camera(world_from_camera: NDArray[np.float64]) -> NDArray[np.float64]:
    """The gravity-up unit vector in the camera frame, (3,) float64."""
    return np.asarray(world_from_camera[:3, :3].T @ np.array([0.0, 1.0, 0.0]), dtype=np.float64)


def _nearest_on(hazard: ExpectedHazard, px: float, pz: float) -> tuple[float, float]:
    ax, az = hazard.at
    if hazard.to is None:
        return ax, az
    bx, bz = hazard.to
    dx, dz = bx - ax, bz - az
    length2 = dx * dx + dz * dz
    s = 0.0 if length2 == 0 else min(1.0, max(0.0, ((px - ax) * dx + (pz - az) * dz) / length2))
    return ax + s * dx, az + s * dz


def expected_hazards_at(scenario: Scenario, t_s: float, sim: SimConfig) -> list[ExpectedHazardView]:
    """Every expected hazard of the scenario in the body frame at walk time ``t_s``.

    The body frame (DESIGN.md) has its origin on the ground under the camera and its z along
    the horizontal projection of the optical axis, so head yaw changes bearings.
    """
    pose = camera_pose(scenario, t_s, sim)
    scene = scene_of(scenario, sim)
    camera_from_world = np.linalg.inv(pose)
    rig = sim.rig
    focal = (rig.width_px / 2.0) / math.tan(math.radians(rig.hfov_deg) / 2.0)
    cx, cz = float(pose[0, 3]), float(pose[2, 3])
    fx, fz = float(pose[0, 2]), float(pose[2, 2])
    norm = math.hypot(fx, fz)
    fx, fz = fx / norm, fz / norm
    rx, rz = fz, -fx
    views = []
    for hazard in scenario.expect:
        qx, qz = _nearest_on(hazard, cx, cz)
        dx, dz = qx - cx, qz - cz
        bx, bz = dx * rx + dz * rz, dx * fx + dz * fz
        bearing = math.degrees(math.atan2(bx, bz))
        if bearing <= -180.0:
            bearing += 360.0
        if hazard.type == "head_obstacle" and hazard.height_m is not None:
            heights = [hazard.height_m]
        else:
            # the surface just on the walker's side of the edge (an obstacle's foot) ...
            reach = max(math.hypot(dx, dz), 1e-9)
            foot = scene.surface_height(
                qx - _EDGE_SIDE_M * dx / reach, qz - _EDGE_SIDE_M * dz / reach
            )
            heights = [foot]
            if hazard.type in ("obstacle", "wall") and hazard.height_m is not None:
                # ... or any point up its height
                heights += [foot + f * hazard.height_m for f in (0.25, 0.5, 0.75, 1.0)]
        in_view = False
        for qy in heights:
            p = camera_from_world @ np.array([qx, qy, qz, 1.0])
            if p[2] > sim.render.near_m:
                u = focal * p[0] / p[2] + (rig.width_px - 1) / 2.0
                v = focal * p[1] / p[2] + (rig.height_px - 1) / 2.0
                in_view |= bool(0 <= u <= rig.width_px - 1 and 0 <= v <= rig.height_px - 1)
        views.append(
            ExpectedHazardView(
                type=hazard.type,
                distance_m=math.hypot(dx, dz),
                bearing_deg=bearing,
                x_m=bx,
                z_m=bz,
                height_m=hazard.height_m,
                steps=hazard.steps,
                riser_m=hazard.riser_m,
                tread_m=hazard.tread_m,
                in_view=in_view,
            )
        )
    return views
