"""The renderer against geometry: depth, labels, stereo consistency, every built-in scenario."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_NONE, LABEL_VERTICAL
from wearaid.sim.config import SimConfig, SimNoiseConfig, SimRigConfig
from wearaid.sim.render import RenderedFrame, render_frame, rig_calibration
from wearaid.sim.scenario import Scenario, builtin_scenario_names, load_scenario, parse_scenario

STILL_HEAD = {"bob_m": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0, "yaw_deg": 0.0}


def _scenario(objects: list[dict[str, Any]], **walk: Any) -> Scenario:
    mapping = {
        "name": "test_scene",
        "description": "a test",
        "walk": {"speed_mps": 1.0, "duration_s": 4.0, "head": dict(STILL_HEAD), **walk},
        "ground": {"height_m": 0.0, "texture": "grass"},
        "objects": objects,
    }
    return parse_scenario(mapping, "test")


def _rays_world(frame: RenderedFrame, sim: SimConfig) -> NDArray[np.float64]:
    """(H, W, 3) world direction of each pixel's ray with camera-frame z = 1."""
    K = rig_calibration(sim).K1
    h, w = frame.depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    rays: NDArray[np.float64] = cam @ frame.world_from_camera[:3, :3].T
    return rays


def _world_points(frame: RenderedFrame, sim: SimConfig) -> NDArray[np.float64]:
    origin = frame.world_from_camera[:3, 3]
    points: NDArray[np.float64] = origin + frame.depth[..., None].astype(np.float64) * _rays_world(
        frame, sim
    )
    return points


def test_depth_is_the_analytic_ray_plane_distance_on_ground_and_wall() -> None:
    sim = SimConfig()
    wall_z = 4.0
    scenario = _scenario(
        [{"type": "wall", "from": [-5.0, wall_z], "to": [5.0, wall_z], "height_m": 3.0}]
    )
    frame = render_frame(scenario, 0.7, sim, seed=3)
    rays = _rays_world(frame, sim)
    origin = frame.world_from_camera[:3, 3]
    with np.errstate(divide="ignore"):
        t_ground = (0.0 - origin[1]) / rays[..., 1]
        t_wall = (wall_z - origin[2]) / rays[..., 2]
    expected = np.where(
        (t_ground > 0) & (t_ground < np.where(t_wall > 0, t_wall, np.inf)), t_ground, t_wall
    )
    ground = frame.labels == LABEL_HORIZONTAL
    wall = frame.labels == LABEL_VERTICAL
    assert ground.mean() > 0.2 and wall.mean() > 0.2
    rel = np.abs(frame.depth - expected) / expected
    # pixels whose ray grazes the wall's foot can go either way; drop that one-pixel seam
    seam = cv2.dilate((ground & ~np.roll(ground, 1, axis=0)).astype(np.uint8), np.ones((3, 3)))
    interior = seam == 0
    assert np.max(rel[ground & interior]) < 1e-4
    assert np.max(rel[wall & interior]) < 1e-4
    # the depth is along the optical axis, not along the ray: corner pixels are not farther
    assert frame.depth[-1, 0] == pytest.approx(frame.depth[-1, -1], rel=1e-3)


def test_labels_match_the_primitives() -> None:
    sim = SimConfig()
    riser_m, tread_m, z_start = 0.17, 0.30, 3.0
    scenario = _scenario(
        [
            {
                "type": "stairs",
                "x": [-1.2, 0.0],
                "z_start": z_start,
                "steps": 3,
                "riser_m": riser_m,
                "tread_m": tread_m,
                "direction": "up",
            },
            {"type": "ramp", "x": [0.3, 1.6], "z": [2.5, 5.5], "rise_m": 0.25},
            {"type": "pole", "at": [-0.3, 2.4], "radius_m": 0.08, "height_m": 2.5},
        ]
    )
    frame = render_frame(scenario, 0.0, sim, seed=1)
    p = _world_points(frame, sim)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    tol = 1e-3
    on_ground = (np.abs(y) < tol) & ((x > 1.7) | (z < 2.4)) & (np.hypot(x + 0.3, z - 2.4) > 0.1)
    on_riser = np.zeros_like(on_ground)
    for k in range(3):
        on_riser |= (
            (np.abs(z - (z_start + k * tread_m)) < tol)
            & (x > -1.19) & (x < -0.01)
            & (y > k * riser_m + tol) & (y < (k + 1) * riser_m - tol)
        )  # fmt: skip
    on_ramp = (
        (np.abs(y - 0.25 * (z - 2.5) / 3.0) < tol) & (x > 0.31) & (x < 1.59) & (z > 2.5) & (z < 5.5)
    )
    on_pole = (np.abs(np.hypot(x + 0.3, z - 2.4) - 0.08) < tol) & (y > 0.01)
    for mask, label, least in (
        (on_ground, LABEL_HORIZONTAL, 5000),
        (on_riser, LABEL_VERTICAL, 100),
        (on_ramp, LABEL_HORIZONTAL, 1000),
        (on_pole, LABEL_VERTICAL, 100),
    ):
        assert mask.sum() >= least
        assert np.all(frame.labels[mask] == label)
    # the ramp is one plane, each riser another: plane ids separate them
    assert len(np.unique(frame.planes[on_ramp])) == 1
    assert len(np.unique(frame.planes[on_riser])) == 3
    assert np.all(frame.planes[on_pole] == -1)


def _match_disparity(frame: RenderedFrame, row: int, col: int, guess: float) -> float:
    """Sub-pixel disparity of a left patch found in the right image near ``guess``."""
    half_h, half_w, search = 3, 16, 6
    patch = frame.left[row - half_h : row + half_h + 1, col - half_w : col + half_w + 1]
    lo = round(col - guess) - search - half_w
    strip = frame.right[row - half_h : row + half_h + 1, lo : lo + 2 * (search + half_w) + 1]
    score = cv2.matchTemplate(
        strip.astype(np.float32), patch.astype(np.float32), cv2.TM_CCOEFF_NORMED
    )[0]
    best = int(np.argmax(score))
    if 0 < best < len(score) - 1:
        a, b, c = score[best - 1], score[best], score[best + 1]
        best_f = best + 0.5 * (a - c) / (a - 2 * b + c)
    else:
        best_f = float(best)
    right_col = lo + half_w + best_f
    return float(col - right_col)


def test_stereo_pair_is_consistent_with_the_truth_depth() -> None:
    sim = dataclasses.replace(SimConfig(), noise=SimNoiseConfig(sensor_sigma=0.0, vignetting=0.0))
    frame = render_frame(_scenario([]), 1.0, sim, seed=5)
    calibration = rig_calibration(sim)
    fb = calibration.K1[0, 0] * calibration.baseline_m
    errors = []
    for row in (150, 180, 210):
        for col in (90, 160, 230):
            truth = fb / float(frame.depth[row, col])
            errors.append(_match_disparity(frame, row, col, truth) - truth)
    assert max(abs(e) for e in errors) < 0.5, errors


def test_right_camera_is_darker_and_noise_is_seeded() -> None:
    sim = SimConfig()
    scenario = _scenario([])
    a = render_frame(scenario, 0.5, sim, seed=9)
    b = render_frame(scenario, 0.5, sim, seed=9)
    c = render_frame(scenario, 0.5, sim, seed=10)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    assert np.array_equal(a.up_imu, b.up_imu)
    assert not np.array_equal(a.left, c.left)
    gain, offset = sim.noise.gain_right, sim.noise.offset_right
    assert float(a.right.mean()) == pytest.approx(gain * float(a.left.mean()) + offset, abs=3.0)
    # the IMU is tilted from the truth by about imu_sigma_deg, never wildly
    tilt = math.degrees(math.acos(float(np.clip(a.up_imu @ a.up_true, -1, 1))))
    assert 0.0 < tilt < 6 * sim.noise.imu_sigma_deg
    assert np.linalg.norm(a.up_imu) == pytest.approx(1.0)


def test_an_imu_mounted_wrong_reads_its_mount_error_as_pitch() -> None:
    """sim.noise.imu_mount_error_deg: an IMU whose camera_from_imu was set 2 degrees off."""
    from wearaid.capture.cli import pitch_roll_deg

    exact = SimConfig(noise=SimNoiseConfig(imu_sigma_deg=0.0))
    wrong = SimConfig(noise=SimNoiseConfig(imu_sigma_deg=0.0, imu_mount_error_deg=(2.0, 0.0)))
    scenario = _scenario([])
    for t in (0.3, 1.1):
        a, b = render_frame(scenario, t, exact, seed=4), render_frame(scenario, t, wrong, seed=4)
        assert np.allclose(a.up_imu, a.up_true) and np.allclose(b.up_true, a.up_true)
        pitch_a, roll_a = pitch_roll_deg(a.up_imu)
        pitch_b, roll_b = pitch_roll_deg(b.up_imu)
        assert pitch_b - pitch_a == pytest.approx(2.0, abs=1e-6)
        assert roll_b == pytest.approx(roll_a, abs=0.1)


def test_up_is_gravity_in_the_camera_frame() -> None:
    sim = SimConfig()
    frame = render_frame(_scenario([]), 0.0, sim, seed=0)
    pitch = math.radians(sim.pitch_deg)
    # y points down and z forward-down: a camera pitched down by p sees up as (0, -cos p, -sin p)
    assert frame.up_true == pytest.approx([0.0, -math.cos(pitch), -math.sin(pitch)], abs=1e-9)


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_every_builtin_renders_sane_content(name: str) -> None:
    sim = SimConfig()
    scenario = load_scenario(name)
    frame = render_frame(scenario, 1.0, sim, seed=0)
    h, w = sim.rig.height_px, sim.rig.width_px
    assert frame.left.shape == frame.right.shape == (h, w)
    assert frame.left.dtype == np.uint8 and frame.depth.dtype == np.float32
    valid = np.isfinite(frame.depth)
    assert valid.mean() > 0.7
    assert np.all(frame.depth[valid] > 0)
    assert np.all((frame.labels == LABEL_NONE) == ~valid)
    assert (frame.labels == LABEL_HORIZONTAL).mean() > 0.3
    assert 30 < frame.left.mean() < 220 and frame.left.std() > 4
    hazards = {h.type for h in scenario.expect}
    if hazards & {"step_up", "step_down", "stairs_up", "stairs_down", "wall", "obstacle"}:
        assert (frame.labels == LABEL_VERTICAL).sum() > 200


def test_painted_edges_are_bright_bands_of_the_same_plane() -> None:
    sim = dataclasses.replace(SimConfig(), noise=SimNoiseConfig(sensor_sigma=0.0, shadows=False))
    scenario = _scenario(
        [
            {
                "type": "level",
                "x": [-3, 3],
                "z": [3.0, 20],
                "height_m": -0.15,
                "texture": "asphalt",
                "edge_paint_m": 0.2,
            }
        ]
    )
    frame = render_frame(scenario, 0.0, sim, seed=2)
    p = _world_points(frame, sim)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    on_ground = (np.abs(y) < 1e-3) & (np.abs(x) < 2.5)
    band = on_ground & (z > 2.82) & (z < 2.98)
    before = on_ground & (z > 2.3) & (z < 2.7)
    assert band.sum() > 100 and before.sum() > 100
    assert float(frame.left[band].mean()) > 1.5 * float(frame.left[before].mean())
    assert set(np.unique(frame.planes[band | before]).tolist()) == {0}


def test_a_block_casts_its_shadow_away_from_the_sun() -> None:
    sim = dataclasses.replace(SimConfig(), noise=SimNoiseConfig(sensor_sigma=0.0, vignetting=0.0))
    scenario = parse_scenario(
        {
            "name": "shadow_test",
            "walk": {"duration_s": 2.0, "head": dict(STILL_HEAD)},
            "ground": {"texture": "plaster"},
            "objects": [{"type": "box", "min": [-0.3, 0.0, 3.0], "max": [0.3, 0.5, 3.3]}],
            "lighting": {"sun_elevation_deg": 45.0, "sun_azimuth_deg": 90.0},
        },
        "test",
    )
    frame = render_frame(scenario, 0.0, sim, seed=0)
    p = _world_points(frame, sim)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    ground = (np.abs(y) < 1e-3) & (x > -0.75) & (x < -0.35)
    # the sun is to the right at 45 degrees: the 0.5 m block shades 0.5 m of ground to its left
    shaded = ground & (z > 3.05) & (z < 3.25)
    sunlit = ground & (z > 2.5) & (z < 2.9)
    assert shaded.sum() > 100 and sunlit.sum() > 100
    ratio = float(frame.left[shaded].mean()) / float(frame.left[sunlit].mean())
    ambient = sim.light.ambient
    direct = math.sin(math.radians(45.0))
    assert ratio == pytest.approx(ambient / (ambient + (1 - ambient) * direct), abs=0.08)


@settings(max_examples=15, deadline=None)
@given(
    height_m=st.floats(0.8, 2.0),
    pitch_deg=st.floats(5.0, 70.0),
    heading_deg=st.floats(-180.0, 180.0),
    t_s=st.floats(0.0, 3.0),
)
def test_ground_depth_matches_ray_plane_for_any_pose(
    height_m: float, pitch_deg: float, heading_deg: float, t_s: float
) -> None:
    sim = dataclasses.replace(
        SimConfig(), rig=SimRigConfig(width_px=64, height_px=48, hfov_deg=70.0)
    )
    scenario = parse_scenario(
        {
            "name": "pose_test",
            "camera": {"height_m": height_m, "pitch_deg": pitch_deg},
            "walk": {"duration_s": 3.0, "heading_deg": heading_deg},  # default head motion
            "ground": {"height_m": 0.3},
        },
        "test",
    )
    frame = render_frame(scenario, t_s, sim, seed=0)
    rays = _rays_world(frame, sim)
    origin = frame.world_from_camera[:3, 3]
    assert origin[1] == pytest.approx(0.3 + height_m, abs=0.03)  # head bob is 2 cm
    with np.errstate(divide="ignore"):
        t_ground = (0.3 - origin[1]) / rays[..., 1]
    hit = np.isfinite(frame.depth)
    expected_hit = (t_ground > 0) & (t_ground < 150.0)
    ground = hit & expected_hit
    assert ground.sum() > 0.9 * min(expected_hit.sum(), hit.sum())
    rel = np.abs(frame.depth[ground] - t_ground[ground]) / t_ground[ground]
    assert np.max(rel) < 1e-4
    assert np.all(frame.labels[ground] == LABEL_HORIZONTAL)


def test_patches_flush_with_the_ground_are_the_ground_plane() -> None:
    sim = SimConfig()
    frame = render_frame(load_scenario("crosswalk"), 0.0, sim, seed=0)
    p = _world_points(frame, sim)
    x, z = p[..., 0], p[..., 2]
    central = np.abs(x) < 2.5
    stripe = central & (((z > 3.05) & (z < 3.45)) | ((z > 4.05) & (z < 4.45)))
    gap = central & (((z > 3.55) & (z < 3.95)) | ((z > 4.55) & (z < 4.95)))
    assert stripe.sum() > 500 and gap.sum() > 500
    assert float(frame.left[stripe].mean()) > 1.5 * float(frame.left[gap].mean())
    # painted stripes are texture, not geometry: one plane, all horizontal
    assert np.all(frame.planes[np.isfinite(frame.depth)] == 0)
    assert np.all(frame.labels[np.isfinite(frame.depth)] == LABEL_HORIZONTAL)


def test_motion_blur_smears_along_the_heads_motion_and_leaves_a_still_walker_sharp() -> None:
    """30 ms of exposure: a walker who stands still is rendered exactly as without it; one
    who nods (3 degrees at the step frequency, no scanning) loses more vertical detail than
    horizontal, at every moment of the nod."""
    sharp = dataclasses.replace(SimConfig(), noise=SimNoiseConfig(sensor_sigma=0.0))
    blurred = dataclasses.replace(sharp, noise=dataclasses.replace(sharp.noise,
                                                                   exposure_ms=30.0))
    still = _scenario([], speed_mps=0.0)
    a, b = render_frame(still, 1.0, sharp, seed=0), render_frame(still, 1.0, blurred, seed=0)
    np.testing.assert_array_equal(a.left, b.left)
    np.testing.assert_array_equal(a.right, b.right)

    def detail(image: NDArray[np.uint8], dx: int, dy: int) -> float:
        grad = cv2.Sobel(image.astype(np.float32), cv2.CV_32F, dx, dy)
        return float(np.abs(grad)[20:-20, 20:-20].mean())

    nodding = _scenario([], head={**STILL_HEAD, "pitch_deg": 3.0})
    for t_s in (1.0, 1.1, 1.3, 1.6):
        a, b = render_frame(nodding, t_s, sharp, seed=0), render_frame(nodding, t_s, blurred,
                                                                        seed=0)
        vertical = detail(b.left, 0, 1) / detail(a.left, 0, 1)
        horizontal = detail(b.left, 1, 0) / detail(a.left, 1, 0)
        assert vertical < 0.9
        assert vertical < horizontal - 0.04
        # the truth is the frame's own moment: blur moves no label or depth
        np.testing.assert_array_equal(a.labels, b.labels)


def test_jpeg_compression_blocks_both_images_and_moves_no_truth() -> None:
    """``sim.noise.jpeg_quality``: both images come back from JPEG at that quality: near the
    rendered ones, with the 8x8 block seams a compressed stream shows, the truth untouched."""
    plain = SimConfig()
    squeezed = dataclasses.replace(plain, noise=dataclasses.replace(plain.noise,
                                                                    jpeg_quality=50))
    scene = load_scenario("curb_up")
    a, b = render_frame(scene, 1.0, plain, seed=0), render_frame(scene, 1.0, squeezed, seed=0)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.depth, b.depth)

    def seam_ratio(image: NDArray[np.uint8]) -> float:
        """Mean |horizontal step| across the 8-px block seams over that within blocks."""
        steps = np.abs(np.diff(image.astype(np.float32), axis=1))  # step c -> c + 1
        seams = steps[:, 7::8]
        inside = np.delete(steps, np.s_[7::8], axis=1)
        return float(seams.mean() / inside.mean())

    for rendered, compressed in ((a.left, b.left), (a.right, b.right)):
        diff = np.abs(rendered.astype(np.int16) - compressed.astype(np.int16))
        assert 0.5 < float(diff.mean()) < 5.0
        assert seam_ratio(rendered) < 1.03
        assert seam_ratio(compressed) > 1.5


def test_a_covered_eyepiece_sees_an_even_grey_of_noise_and_nothing_else() -> None:
    """``sim.noise.covered_s``: inside the interval both images lose the scene (no texture
    left but the sensor's noise and the vignette), outside it they are as before; the truth
    (what is in front of the lens) is untouched."""
    plain = SimConfig()
    covered = dataclasses.replace(plain, noise=dataclasses.replace(plain.noise,
                                                                   covered_s=(1.0, 2.0)))
    scene = load_scenario("step_up")
    seen, hidden = render_frame(scene, 1.5, plain, seed=0), render_frame(scene, 1.5, covered, 0)
    after = render_frame(scene, 2.0, covered, seed=0)  # the end is not covered
    np.testing.assert_array_equal(after.left, render_frame(scene, 2.0, plain, seed=0).left)
    np.testing.assert_array_equal(hidden.depth, seen.depth)
    noise = 2.0 * plain.noise.sensor_sigma / math.sqrt(math.pi)  # E|a - b|, a, b noise
    for image in (hidden.left, hidden.right):
        # pixel to pixel only the sensor's noise varies (measured 3.38-3.40 against 3.385),
        # and across the image only the vignette (std 6.2-6.5; the scene's is 16.9)
        fine = np.abs(np.diff(image.astype(np.float32), axis=1))
        assert float(fine.mean()) == pytest.approx(noise, rel=0.03)
        assert float(image.std()) < 8.0
    assert float(seen.left.std()) > 12.0


def test_covered_s_must_be_an_interval() -> None:
    with pytest.raises(ValueError, match=r"covered_s: expected \[start, end\] with start <= end"):
        SimNoiseConfig(covered_s=(2.0, 1.0))
