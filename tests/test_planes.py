"""The planar step detector: tensor voting on analytic inputs, clustering on exact geometry,
the seed's measure, and the whole stage on analytic, simulated and real frames."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scenes import ramp_cloud, stepped_cloud

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_NONE, LABEL_OTHER, LABEL_VERTICAL
from wearaid.cli import main
from wearaid.config import CONFIG_DIR, load_config
from wearaid.errors import DataError
from wearaid.evaluate.planes import misclassification
from wearaid.planes.config import PlanesConfig, TensorVotingConfig
from wearaid.planes.detector import (
    HORIZONTAL,
    VERTICAL,
    Plane,
    _angle_peaks,
    _angle_to_up,
    _fitted_tilt_only,
    _ground_noise,
    _level_consensus,
    _Segments,
    detect_planes,
)
from wearaid.planes.geometry import body_rotation
from wearaid.planes.risers import _flight_levels, plateau_risers
from wearaid.planes.tensor_voting import tensor_vote
from wearaid.planes.voxels import (
    VoxelFits,
    cell_size_px,
    fit_voxels,
    plane_from_abc,
    solve_sums,
    solve_sums_upright,
)

CONFIG = load_config(CONFIG_DIR / "sim.yaml")
TV = TensorVotingConfig()


def _angle_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    cos = np.abs(np.sum(a * b, axis=-1)) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def _perturb(normals: NDArray[np.float64], sigma_deg: float, seed: int) -> NDArray[np.float64]:
    rng = np.random.default_rng(seed)
    noisy = normals + rng.normal(0.0, math.radians(sigma_deg), normals.shape)
    return noisy / np.linalg.norm(noisy, axis=1, keepdims=True)


def _floor_grid(n: int = 20, spacing: float = 0.05, z0: float = 2.0) -> NDArray[np.float64]:
    xs, zs = np.meshgrid(np.arange(n) * spacing - n * spacing / 2, z0 + np.arange(n) * spacing)
    return np.stack([xs.ravel(), np.full(xs.size, 1.5), zs.ravel()], axis=1)


def test_noisy_plane_normals_tighten() -> None:
    centroids = _floor_grid()
    truth = np.tile([0.0, -1.0, 0.0], (len(centroids), 1))
    noisy = _perturb(truth, 15.0, seed=1)
    voted = tensor_vote(
        centroids,
        noisy,
        np.ones(len(centroids)),
        np.ones(len(centroids), bool),
        np.full(len(centroids), 0.1),
        TV,
    )
    before = np.median(_angle_deg(noisy, truth))
    after = np.median(_angle_deg(voted.normals, truth))
    assert before > 8.0
    assert after < before / 3


def test_right_angle_edge_is_kept() -> None:
    # A floor (y = 1.5) meeting a wall (z = 3.0) that rises from it.
    floor = _floor_grid(20, 0.05, 2.0)
    floor = floor[floor[:, 2] < 3.0]
    xs, ys = np.meshgrid(np.arange(20) * 0.05 - 0.5, 1.5 - np.arange(1, 16) * 0.05)
    wall = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 3.0)], axis=1)
    centroids = np.concatenate([floor, wall])
    truth = np.concatenate(
        [np.tile([0.0, -1.0, 0.0], (len(floor), 1)), np.tile([0.0, 0.0, -1.0], (len(wall), 1))]
    )
    noisy = _perturb(truth, 5.0, seed=2)
    voted = tensor_vote(
        centroids,
        noisy,
        np.ones(len(centroids)),
        np.ones(len(centroids), bool),
        np.full(len(centroids), 0.1),
        TV,
    )
    err = _angle_deg(voted.normals, truth)
    dist_to_edge = np.hypot(centroids[:, 2] - 3.0, centroids[:, 1] - 1.5)
    away = dist_to_edge > 0.25
    assert np.percentile(err[away], 95) < 4.0
    near = dist_to_edge < 0.08
    # The crease: junction saliency (λ2 - λ3) larger at the edge than on either face.
    assert np.median(voted.junction_saliency[near]) > 3 * np.median(voted.junction_saliency[away])


def test_isolated_outliers_get_low_saliency() -> None:
    plane = _floor_grid()
    rng = np.random.default_rng(3)
    outliers = plane.mean(axis=0) + rng.uniform(-0.5, 0.5, (8, 3)) + np.array([0, -1.0, 0])
    centroids = np.concatenate([plane, outliers])
    normals = np.concatenate(
        [
            np.tile([0.0, -1.0, 0.0], (len(plane), 1)),
            _perturb(np.tile([1.0, 0.0, 0.0], (8, 1)), 40.0, 4),
        ]
    )
    voted = tensor_vote(
        centroids,
        normals,
        np.ones(len(centroids)),
        np.ones(len(centroids), bool),
        np.full(len(centroids), 0.1),
        TV,
    )
    assert voted.is_outlier[len(plane) :].all()
    assert voted.is_outlier[: len(plane)].mean() < 0.05


def test_stick_vote_follows_the_osculating_circle() -> None:
    # One voter with normal +y at the origin, one receiver 20 degrees off its tangent plane.
    theta = math.radians(20.0)
    receiver = 0.1 * np.array([math.cos(theta), math.sin(theta), 0.0])
    centroids = np.array([[0.0, 0.0, 0.0], receiver]) + np.array([0.0, 0.0, 5.0])
    normals = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    cfg = dataclasses.replace(TV, passes=1, self_weight=0.0)
    voted = tensor_vote(
        centroids, normals, np.ones(2), np.array([True, False]), np.full(2, 0.1), cfg
    )
    expected = np.array([-math.sin(2 * theta), math.cos(2 * theta), 0.0])
    assert _angle_deg(voted.normals[1:2], expected[None, :])[0] < 0.5
    # Beyond 45 degrees no stick vote is cast: only the ball from the receiver reaches back.
    steep = np.array([[0.0, 0.0, 5.0], [0.03, 0.09, 5.0]])
    voted = tensor_vote(steep, normals, np.ones(2), np.array([True, False]), np.full(2, 0.1), cfg)
    assert voted.eigenvalues[1, 0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("method", ["ransac", "tensor_voting"])
def test_exact_single_step_is_classified_and_measured(method: str) -> None:
    points, labels, up, K = stepped_cloud([2.0], [0.15], noise_at_1m=0.0)
    config = dataclasses.replace(CONFIG.planes, method=method)
    model = detect_planes(points, config, up, K=K)
    mis, n = misclassification(model.labels, labels, points)
    assert n > 20000
    assert mis < 0.06
    heights = sorted(p.height_m for p in model.planes if p.cls == HORIZONTAL and p.n_points > 500)
    assert heights[0] == pytest.approx(0.0, abs=0.005)
    assert heights[-1] == pytest.approx(0.15, abs=0.01)
    assert any(p.cls == VERTICAL for p in model.planes)
    assert model.camera_height_m == pytest.approx(1.6, abs=0.01)


def test_tensor_voting_beats_ransac_on_noisy_steps() -> None:
    points, labels, up, K = stepped_cloud([2.2, 2.5], [0.16, 0.32], noise_at_1m=0.006, seed=5)
    results = {}
    for method in ("ransac", "tensor_voting"):
        model = detect_planes(points, dataclasses.replace(CONFIG.planes, method=method), up, K=K)
        results[method] = misclassification(model.labels, labels, points)[0]
    assert results["tensor_voting"] < 0.12
    assert results["tensor_voting"] <= results["ransac"]
    # At the voxel level, the refined normals of the flat ground are much tighter.
    cell = cell_size_px(points.shape[1], CONFIG.planes.voxels)
    fits = fit_voxels(points, cell, CONFIG.planes.voxels)
    ground = fits.is_stick & (fits.centroids[:, 2] < 2.0)
    voted = tensor_vote(
        fits.centroids,
        fits.normals,
        fits.counts.astype(np.float64),
        fits.is_stick,
        np.full(len(fits.counts), 0.15),
        TV,
    )
    raw_err = np.median(_angle_deg(fits.normals[ground], up[None, :]))
    tv_err = np.median(_angle_deg(voted.normals[ground], up[None, :]))
    assert tv_err < raw_err / 2


def test_voting_does_not_invent_a_slope_out_of_a_flight() -> None:
    # A flight filling the view, 1.3 m on: its cells straddle treads and risers, and the voting
    # had merged them into one 30 degree slope (30% of the points labelled tilted, 0.42 wrong).
    edges = [1.3 + 0.28 * i for i in range(14)]
    points, labels, up, K = stepped_cloud(edges, [0.17 * (i + 1) for i in range(14)],
                                          noise_at_1m=0.006, seed=3)
    results = {}
    for method in ("ransac", "tensor_voting"):
        model = detect_planes(points, dataclasses.replace(CONFIG.planes, method=method), up, K=K)
        mis, n = misclassification(model.labels, labels, points)
        results[method] = mis
        assert np.count_nonzero(model.labels == LABEL_OTHER) / n < 0.02, method
    assert results["tensor_voting"] < 0.16
    assert results["tensor_voting"] <= results["ransac"]


def test_a_real_slope_keeps_its_tilted_cluster() -> None:
    # A 23 degree slope from 1.8 to 3.2 m: its own fits are tilted, so the voting may keep it.
    points, up, K = ramp_cloud(1.8, 3.2, 0.6)
    z = points[..., 2]
    noise = np.random.default_rng(2).normal(0.0, 1.0, z.shape) * 0.006 * z
    points = (points * (1.0 + noise)[..., None]).astype(np.float32)
    height = (points.reshape(-1, 3) @ up).reshape(z.shape) + 1.6
    on_slope = np.isfinite(z) & (height > 0.05) & (height < 0.55)
    assert on_slope.sum() > 20000
    model = detect_planes(points, CONFIG.planes, up, K=K)
    assert np.mean(model.labels[on_slope] == LABEL_OTHER) > 0.85


def test_a_fitted_plane_takes_the_class_of_its_tilts_zone() -> None:
    # Clusters voted at 1, 21 (tilted) and 89 degrees: a plane fitted 15-19° from level is a
    # level, one beyond 70° upright; between the zones one rising ahead joins the nearest
    # cluster, one descending ahead below the walker (a flight down's treads, smeared) up to
    # 45° is a level.
    from wearaid.planes.detector import OTHER, _fitted_class
    from wearaid.planes.geometry import up_from_pitch

    cfg = CONFIG.planes.clustering
    assert (cfg.horizontal_max_deg, cfg.vertical_min_deg, cfg.downhill_level_max_deg) == (
        20.0, 70.0, 45.0)
    up = up_from_pitch(30.0)
    forward = body_rotation(up)[2]

    def leaning(tilt_deg: float, ahead: bool) -> NDArray[np.float64]:
        t = math.radians(tilt_deg)
        return math.cos(t) * up + (1.0 if ahead else -1.0) * math.sin(t) * forward

    tilts = [2.0, 15.0, 19.5, 21.0, 40.0, 60.0, 75.0]
    peaks = np.array([1.0, 21.0, 89.0])

    def below(ids: NDArray[np.int64]) -> NDArray[np.bool_]:  # below the walker's level
        return np.ones(len(ids), dtype=bool)

    def above(ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        return np.zeros(len(ids), dtype=bool)

    rotation = body_rotation(up)
    rising = _fitted_class(np.array([leaning(t, False) for t in tilts]), rotation, peaks, cfg,
                           below)
    assert rising.tolist() == [HORIZONTAL, HORIZONTAL, HORIZONTAL, OTHER, OTHER, VERTICAL,
                               VERTICAL]
    # (the sign of a normal does not matter: the detector's face the camera)
    descending = np.array([-leaning(t, True) for t in tilts])
    assert _fitted_class(descending, rotation, peaks, cfg, below).tolist() == [
        HORIZONTAL, HORIZONTAL, HORIZONTAL, HORIZONTAL, HORIZONTAL, VERTICAL, VERTICAL]
    # Above the walker's level (a plane across a far flight up's treads and risers), no.
    assert _fitted_class(descending, rotation, peaks, cfg, above).tolist() == rising.tolist()


def test_looking_down_a_flight_pitched_40_degrees_its_treads_are_level() -> None:
    """The eyepiece pitched 40° (a walker looking down) at the top of stairs_down_5: its treads
    fill the view and, smeared, voted a tilted cluster that made 0.463 of the points 'other'."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    config = dataclasses.replace(CONFIG, sim=dataclasses.replace(CONFIG.sim, pitch_deg=40.0))
    frame = next(scenario_frames(["stairs_down_5"], config, [6.5], seed=0))
    model, _ = run_method(frame, config, "tensor_voting")
    wrong, _ = misclassification(model.labels, frame.labels, frame.points)
    assert wrong < 0.2
    level = frame.labels == LABEL_HORIZONTAL
    assert np.mean(model.labels[level] == LABEL_OTHER) < 0.15


def _segment_scene(faces: list[tuple[NDArray[np.float64], int, float]]) -> tuple[
    NDArray[np.float32], _Segments, NDArray[np.float64]
]:
    """Segments over a ground 1.6 m below a level camera, 3 m ahead. Each face (200 heights
    above the ground, class, height of the level under it) is a 10 x 20 px block side by side
    on rows 0-9, with that level on rows 10-19 under it: the ground (segment 0) when 0, else a
    level of its own."""
    camera_height = 1.6
    width = 20 * len(faces)
    points = np.full((20, width, 3), np.nan, dtype=np.float32)
    seg_img = np.full((20, width), -1, dtype=np.int32)
    planes: list[Plane] = []

    def add(rows: slice, cols: slice, heights: NDArray[np.float64], cls: int, at: float) -> int:
        if at == 0.0 and cls == HORIZONTAL and planes:
            sid = 0
        else:
            sid = len(planes)
            planes.append(Plane(id=sid, normal=np.zeros(3), offset=0.0, cls=cls, n_points=0,
                                centroid_body=np.zeros(3),
                                extent_min_body=np.array([-1.0, heights.min(), 3.0]),
                                extent_max_body=np.array([1.0, heights.max(), 3.0]),
                                area_m2=0.0, height_m=at,
                                tilt_deg=90.0 if cls == VERTICAL else 0.0))
        block = points[rows, cols]
        x = np.linspace(-1.0, 1.0, block.shape[1])[None, :] + np.zeros(block.shape[:2])
        block[...] = np.stack([x, camera_height - heights.reshape(block.shape[:2]),
                               np.full(block.shape[:2], 3.0)], axis=2)
        seg_img[rows, cols] = sid
        return sid

    add(slice(10, 20), slice(0, 20), np.zeros(200), HORIZONTAL, 0.0)  # segment 0: the ground
    for j, (heights, cls, under) in enumerate(faces):
        cols = slice(20 * j, 20 * j + 20)
        add(slice(0, 10), cols, heights, cls, float(np.median(heights)))
        add(slice(10, 20), cols, np.full(200, under), HORIZONTAL, under)
    segs = _Segments(seg_img, np.arange(len(planes)), planes, 0, camera_height)
    return points, segs, np.array([0.0, -1.0, 0.0])


def test_an_upright_segment_straddling_the_ground_is_its_noise() -> None:
    """Far, dark ground: depth noise along the rays scatters its points above and below its
    level, and an upright plane may gather some. A face rising from the ground lies above it, a
    riser down below it, and the top of a face falling from the ground's level to a lower one
    beyond it has that level, not the ground, under it in the image: only the noise rejoins
    the ground."""
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 0.01, 200)
    straddling = rng.normal(0.0, 0.08, 200)
    faces = [
        (straddling, VERTICAL, 0.0),  # upright noise on the ground: straddles it
        (np.linspace(0.0, 0.15, 200) + noise, VERTICAL, 0.0),  # a 15 cm riser up
        (np.linspace(-0.18, 0.0, 200) + noise, VERTICAL, 0.0),  # a riser down
        (np.linspace(0.0, 2.0, 200) + noise, VERTICAL, 0.0),  # a pole
        (np.linspace(-0.12, 0.12, 200), HORIZONTAL, 0.0),  # a straddling level (not upright)
        (straddling, VERTICAL, -0.6),  # a sunken square's far wall, its landing under it
        (straddling + 0.12, VERTICAL, 0.0),  # off the ground's level by more than the bound
    ]
    points, segs, up = _segment_scene(faces)
    cfg = CONFIG.planes.clustering
    flagged = _ground_noise(points, segs, up, cfg)
    assert flagged[:10, :20].all()
    assert flagged.sum() == 200
    off = dataclasses.replace(cfg, ground_straddle_m=0.0)
    assert not _ground_noise(points, segs, up, off).any()


def test_far_ground_pitched_20_degrees_is_not_read_upright() -> None:
    """The eyepiece pitched 20° (looking ahead) at curb_down 5.2 s: most of the view is far,
    dark asphalt, whose noisy depth upright planes gathered (measured: 0.10 of the level points
    beyond 2.5 m read upright, the frame's error 0.125; with the straddle rule 0.060, 0.090)."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    config = dataclasses.replace(CONFIG, sim=dataclasses.replace(CONFIG.sim, pitch_deg=20.0))
    frame = next(scenario_frames(["curb_down"], config, [5.2], seed=0))
    model, _ = run_method(frame, config, "tensor_voting")
    wrong, _ = misclassification(model.labels, frame.labels, frame.points)
    assert wrong < 0.1
    far_level = (frame.labels == LABEL_HORIZONTAL) & (frame.points[..., 2] > 2.5)
    assert np.mean(model.labels[far_level] == LABEL_VERTICAL) < 0.08


def test_a_sunken_squares_far_wall_is_not_ground_noise() -> None:
    """stairs_down_5 at 5.75 s: over the flight, the far wall of the square it leads into rises
    to the ground's level 4.2 m away, and its noisy top straddles that level; the landing under
    it in the image keeps it a face (measured: 0.025 wrong; taken as the ground's noise, 0.077)."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    frame = next(scenario_frames(["stairs_down_5"], CONFIG, [5.75], seed=0))
    model, _ = run_method(frame, CONFIG, "tensor_voting")
    wrong, _ = misclassification(model.labels, frame.labels, frame.points)
    assert wrong < 0.04
    far_wall = (frame.labels == LABEL_VERTICAL) & (frame.points[..., 2] > 3.8)
    assert np.mean(model.labels[far_wall] == LABEL_VERTICAL) > 0.7


def _fits_at_angles(angle_weight: list[tuple[float, int]]) -> VoxelFits:
    """Stick voxels whose normals stand the given angles from up (0, -1, 0), with counts."""
    tilt = np.radians([a for a, _ in angle_weight])
    normals = np.stack([np.zeros_like(tilt), -np.cos(tilt), -np.sin(tilt)], axis=1)
    n = len(tilt)
    return VoxelFits(cell=12, rows=1, cols=n, cell_of=np.arange(n), sums=np.zeros((n, 10)),
                     centroids=np.zeros((n, 3)), normals=normals,
                     counts=np.array([w for _, w in angle_weight], dtype=np.int64),
                     residual_m=np.zeros(n), is_stick=np.ones(n, dtype=bool),
                     pixel_voxel=np.zeros((1, 1), dtype=np.int32))


def test_a_tilted_cluster_needs_a_hump_of_its_own_in_the_fits() -> None:
    # A flight's straddling cells: fits falling away from level (e^-a/20 per degree) with a
    # ripple at 23-25 degrees that is a local maximum holding half the votes within the
    # window, as the share rule asks, but stands only 6% above the valley before it.
    up = np.array([0.0, -1.0, 0.0])
    cfg = CONFIG.planes.clustering
    voted = np.array([2.5, 24.5])
    shoulder = _fits_at_angles([(a + 0.5, round(100 * math.exp(-a / 20)
                                                 + (20 if 23 <= a <= 25 else 0)))
                                for a in range(61)])
    own = _angle_peaks(_angle_to_up(shoulder.normals, up), shoulder.counts * 1.0, cfg)
    assert np.any((own > 20) & (own < 70))  # a tilted peak by the share rule alone
    assert list(_fitted_tilt_only(voted, shoulder, up, cfg)) == [2.5]
    # A real slope beside level ground: a hump of its own, well clear of the valley.
    hump = _fits_at_angles([(a + 0.5, round(100 * math.exp(-a / 3)
                                            + 60 * math.exp(-0.5 * ((a - 24) / 4) ** 2)))
                            for a in range(61)])
    assert list(_fitted_tilt_only(voted, hump, up, cfg)) == [2.5, 24.5]


def _sums_of(points: NDArray[np.float64]) -> NDArray[np.float64]:
    x, y, w = points[:, 0] / points[:, 2], points[:, 1] / points[:, 2], 1.0 / points[:, 2]
    return np.array([[len(x), x.sum(), y.sum(), w.sum(), (x * x).sum(), (x * y).sum(),
                      (y * y).sum(), (x * w).sum(), (y * w).sum(), (w * w).sum()]])


def test_upright_fit_is_exactly_upright_and_recovers_a_wall() -> None:
    up = np.array([0.0, -math.cos(math.radians(30)), -math.sin(math.radians(30))])
    forward = np.cross(np.array([1.0, 0.0, 0.0]), up)  # horizontal, away from the camera
    rng = np.random.default_rng(3)
    # A wall 2 m ahead, 1.2 m wide and 0.15 m tall (a riser's thin band), noise along the rays.
    a, b = rng.uniform(-0.6, 0.6, 400), rng.uniform(-1.5, -1.35, 400)
    side = np.cross(up, forward)
    wall = 2.0 * forward + a[:, None] * side + b[:, None] * up
    wall *= (1.0 + rng.normal(0.0, 0.004, 400))[:, None]
    sums = _sums_of(wall)
    free, ok = solve_sums(sums)
    fitted, ok_upright = solve_sums_upright(sums, up)
    assert ok[0] and ok_upright[0]
    n_free, _ = plane_from_abc(free)
    n_up, d_up = plane_from_abc(fitted)
    assert abs(float(n_up[0] @ up)) < 1e-9  # exactly upright
    assert _angle_deg(n_up, forward[None, :])[0] < 1.0
    assert d_up[0] == pytest.approx(2.0, abs=0.02)
    # The thin band leaves the free fit's tilt loose; the constrained one has none to lose.
    assert _angle_deg(n_free, forward[None, :])[0] >= _angle_deg(n_up, forward[None, :])[0]


def test_riser_planes_are_upright_in_the_model() -> None:
    points, labels, up, K = stepped_cloud([2.2, 2.5], [0.16, 0.32], noise_at_1m=0.006, seed=11)
    model = detect_planes(points, CONFIG.planes, up, K=K)
    risers = [p for p in model.planes if p.cls == VERTICAL and p.n_points > 100]
    assert risers
    assert all(p.tilt_deg == pytest.approx(90.0, abs=0.01) for p in risers)
    mis, _ = misclassification(model.labels, labels, points)
    loose = detect_planes(points, dataclasses.replace(CONFIG.planes, clustering=dataclasses.replace(
        CONFIG.planes.clustering, upright_snap_deg=0.0)), up, K=K)
    assert mis <= misclassification(loose.labels, labels, points)[0] + 0.005


def test_up_is_estimated_without_an_imu() -> None:
    points, _, up, K = stepped_cloud([3.0], [-0.15], pitch_deg=36.0, noise_at_1m=0.004, seed=6)
    model = detect_planes(points, CONFIG.planes, None, K=K)
    assert model.up_source == "estimated"
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 1.5
    assert model.camera_height_m == pytest.approx(1.6, abs=0.03)


def test_up_is_estimated_at_a_flights_foot_without_an_imu() -> None:
    # Six 15 cm steps from 1.6 m, 33 cm treads: the voting smooths them into one 24° ramp,
    # whose normals had been taken for the level (the estimate was 23° off).
    edges = [1.6 + 0.33 * k for k in range(6)]
    points, labels, up, K = stepped_cloud(edges, [0.15 * (k + 1) for k in range(6)],
                                          noise_at_1m=0.004, seed=3)
    model = detect_planes(points, CONFIG.planes, None, K=K)
    assert model.up_source == "estimated"
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 1.0
    assert model.camera_height_m == pytest.approx(1.6, abs=0.03)
    assert misclassification(model.labels, labels, points)[0] < 0.1


def test_noisy_imu_up_is_corrected_by_the_ground() -> None:
    points, _, up, K = stepped_cloud([3.0], [0.15], noise_at_1m=0.004, seed=7)
    tilt = np.array(
        [[1, 0, 0], [0, math.cos(0.05), -math.sin(0.05)], [0, math.sin(0.05), math.cos(0.05)]]
    )
    model = detect_planes(points, CONFIG.planes, tilt @ up, K=K)  # 2.9 degrees off
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 0.5


def test_a_strip_of_ground_corrects_the_imu_up_only_within_an_imus_error() -> None:
    # Right in front of a flight, the near levels are strips 30 cm deep (the ground 20 cm of
    # it): stereo's smear at their edges tilts them by degrees, so they may not move the IMU's
    # up further than an IMU's own error (up_strip_correction_max_deg), however many passes the
    # clustering makes, and the strip with a step up beyond it is no ground to refine up on.
    edges = [1.3, 1.6, 1.9, 2.2, 2.5]
    heights = [0.15, 0.30, 0.45, 0.60, 0.75]

    def tilt(rad: float) -> NDArray[np.float64]:
        c, s = math.cos(rad), math.sin(rad)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    cfg = CONFIG.planes.clustering
    assert 0.6 < cfg.up_strip_correction_max_deg < 3.4 < cfg.up_correction_max_deg
    points, _, up, K = stepped_cloud(edges, heights, noise_at_1m=0.002, seed=8)
    imu = tilt(0.06) @ up  # 3.4 degrees off: more than the strip may correct
    model = detect_planes(points, CONFIG.planes, imu, K=K)
    # (only its roll may move the up, the strip being metres wide: by a hundredth of a degree)
    assert _angle_deg(model.up[None, :], imu[None, :])[0] < 0.05
    imu = tilt(0.01) @ up  # 0.6 degrees off: within it, the strip refines the IMU
    model = detect_planes(points, CONFIG.planes, imu, K=K)
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 0.3
    # The larger error with a ground 2 m deep before the flight is corrected.
    points, _, up, K = stepped_cloud([e + 2.0 for e in edges], heights, noise_at_1m=0.002, seed=8)
    model = detect_planes(points, CONFIG.planes, tilt(0.06) @ up, K=K)
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 0.3


def _roll_pitch_deg(vec: NDArray[np.float64], up: NDArray[np.float64]) -> tuple[float, float]:
    """How far ``vec`` leans from ``up`` sideways (roll) and forwards (pitch), in degrees."""
    body = body_rotation(up) @ vec
    return (math.degrees(math.atan2(body[0], body[1])),
            math.degrees(math.atan2(body[2], body[1])))


def test_a_strip_of_ground_corrects_the_imus_roll_but_not_its_pitch() -> None:
    # Right in front of a flight the near levels are strips 30 cm deep but metres wide: across,
    # their fit has all the leverage a pitch lacks. An IMU rolled 1.7° and pitched 3.4° keeps
    # its pitch (beyond what a strip may correct) and loses its roll; a strip as narrow as
    # up_min_span_m across gives neither.
    edges = [1.3, 1.6, 1.9, 2.2, 2.5]
    heights = [0.15, 0.30, 0.45, 0.60, 0.75]
    points, _, up, K = stepped_cloud(edges, heights, noise_at_1m=0.002, seed=8)
    forward = body_rotation(up)[2]
    imu = _rotation_about(forward, math.radians(1.7)) @ _rotation_about(
        body_rotation(up)[0], math.radians(3.4)) @ up
    imu_roll, imu_pitch = _roll_pitch_deg(imu, up)
    assert abs(abs(imu_roll) - 1.7) < 0.1 and abs(abs(imu_pitch) - 3.4) < 0.1
    model = detect_planes(points, CONFIG.planes, imu, K=K)
    roll, pitch = _roll_pitch_deg(model.up, up)
    assert abs(roll) < 0.2, (roll, pitch)
    assert abs(pitch - imu_pitch) < 0.05, (roll, pitch)
    assert model.up_source == "imu"
    # The same strips 25 cm wide (columns 140-180 at 1.3-1.6 m): the IMU's up stands.
    narrow = points.copy()
    narrow[:, :140] = np.nan
    narrow[:, 180:] = np.nan
    width = np.nanpercentile(narrow[..., 0], 95) - np.nanpercentile(narrow[..., 0], 5)
    assert width < CONFIG.planes.clustering.up_min_span_m
    model = detect_planes(narrow, CONFIG.planes, imu, K=K)
    assert _angle_deg(model.up[None, :], imu[None, :])[0] < 1e-6


def test_a_ground_fit_that_follows_a_merged_step_loses_to_the_up_it_corrects() -> None:
    # The near ground and, from 2.3 m, a kerb's top 15 cm up, taken as one level (the offset
    # vote merged them on curb_up, where the fit put the up 4.7-5.3° off an IMU 1.1° off): a
    # plane through both is tilted, and fewer of the points lie on one height along its normal
    # than along the true up. On the ground alone, the fit beats an IMU 2° off.
    points, _, up, _ = stepped_cloud([2.3], [0.15], noise_at_1m=0.004, seed=3)
    flat = points.reshape(-1, 3).astype(np.float64)
    near = flat[np.isfinite(flat[:, 2]) & (flat[:, 2] < 3.0)]

    def fitted_up(sample: NDArray[np.float64]) -> NDArray[np.float64]:
        _, _, vt = np.linalg.svd(sample - sample.mean(axis=0), full_matrices=False)
        return vt[2] * np.sign(vt[2] @ up)

    cfg = CONFIG.planes.clustering
    merged = fitted_up(near)
    assert _angle_deg(merged[None, :], up[None, :])[0] > 1.5
    assert _level_consensus(near, merged, cfg) < 0.8 * _level_consensus(near, up, cfg)
    ground = near[np.abs(near @ up + 1.6) < 0.05]
    imu = _rotation_about(body_rotation(up)[0], math.radians(2.0)) @ up
    fit = fitted_up(ground)
    assert _angle_deg(fit[None, :], up[None, :])[0] < 0.2
    assert _level_consensus(ground, fit, cfg) > 1.05 * _level_consensus(ground, imu, cfg)


def _rotation_about(axis: NDArray[np.float64], angle_rad: float) -> NDArray[np.float64]:
    """The rotation by ``angle_rad`` about a unit ``axis``."""
    matrix, _ = cv2.Rodrigues(np.asarray(axis, dtype=np.float64) * angle_rad)
    return np.asarray(matrix, dtype=np.float64)


def test_a_strip_of_ground_before_a_drop_refines_the_up_only_within_an_imus_error() -> None:
    # The near ground a strip half a metre deep before a 30 cm drop (pitched 20°, curb_down
    # reads so 2.4-3.0 m ahead): stereo's depth bias tilts a strip's pitch by degrees (here
    # 2.5°, a few centimetres at its ends; curb_down's had put the up 3.7° off). Even fitted
    # through thousands of points, such a strip may move the IMU's up only within an IMU's own
    # error (up_strip_correction_max_deg).
    points, _, up, K = stepped_cloud([1.6], [-0.30], noise_at_1m=0.002, seed=4)
    p = points.astype(np.float64)
    forward = np.array([0.0, 0.0, 1.0]) - up[2] * up
    forward /= np.linalg.norm(forward)
    height, along = p @ up + 1.6, p @ forward
    ground = (np.abs(height) < 0.02) & (along < 1.6)
    depth = p[..., 2][ground]
    assert 0.3 < np.percentile(depth, 95) - np.percentile(depth, 5) < 0.6
    assert ground.sum() > 3000
    lift = np.where(ground, (along - 1.35) * math.tan(math.radians(2.5)), 0.0)
    dist = np.linalg.norm(p, axis=-1)
    p *= ((dist - lift / ((p @ up) / dist)) / dist)[..., None]
    tilted = p.astype(np.float32)
    model = detect_planes(tilted, CONFIG.planes, up, K=K)
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 0.3
    # Unbounded, the strip's tilt becomes the up's.
    loose = dataclasses.replace(CONFIG.planes, clustering=dataclasses.replace(
        CONFIG.planes.clustering, up_strip_correction_max_deg=6.0))
    model = detect_planes(tilted, loose, up, K=K)
    assert _angle_deg(model.up[None, :], up[None, :])[0] > 1.5


def test_a_level_a_step_up_is_no_ground_for_the_up_where_its_riser_smears_into_it() -> None:
    # 1.6 m before a 17 cm step up the walker's own level is a strip at the bottom of the view
    # and the upper level has more points: it is the ground the up is refined on. Stereo smears
    # the riser's top into its near part (here 2 cm low over the first 25 cm, along the rays,
    # as step_up reads 1.8 m ahead): fitted with those points it tilted the up by 2.5° (and put
    # the camera 6 cm low); without them what is left is a strip, and the IMU's up stands.
    # Beyond, 3 m on, the walker's level again (a curb up and down): the offset vote makes one
    # plane of both parts of it, so only its near part tells where the riser stands.
    edge, rise = 1.6, 0.17
    points, _, up, K = stepped_cloud([edge, edge + 3.0], [rise, 0.0], noise_at_1m=0.002, seed=3)
    p = points.astype(np.float64)
    forward = np.array([0.0, 0.0, 1.0]) - up[2] * up
    forward /= np.linalg.norm(forward)
    height, along = p @ up + 1.6, p @ forward
    smeared = (np.abs(height - rise) < 0.03) & (along >= edge) & (along < edge + 0.25)
    assert smeared.sum() > 3000
    dist = np.linalg.norm(p, axis=-1)
    ray_up = (p @ up) / dist
    p *= np.where(smeared, (dist - 0.02 / ray_up) / dist, 1.0)[..., None]
    c, s = math.cos(0.005), math.sin(0.005)
    imu = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ up  # 0.3 degrees off
    model = detect_planes(p.astype(np.float32), CONFIG.planes, imu, K=K)
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 0.3
    assert model.camera_height_m == pytest.approx(1.6, abs=0.015)


def test_misclassification_counts_unassigned_points() -> None:
    truth = np.array([[LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_HORIZONTAL, 0]], dtype=np.uint8)
    predicted = np.array([[LABEL_HORIZONTAL, 0, LABEL_VERTICAL, LABEL_VERTICAL]], dtype=np.uint8)
    points = np.ones((1, 4, 3), dtype=np.float32)
    mis, n = misclassification(predicted, truth, points)
    assert n == 3
    assert mis == pytest.approx(2 / 3)
    points[0, 2] = np.nan  # a point without a valid 3D point is not scored
    assert misclassification(predicted, truth, points) == (0.5, 2)


def test_bad_clouds_are_data_errors() -> None:
    with pytest.raises(DataError, match="points: expected an \\(H, W, 3\\) array"):
        detect_planes(np.zeros((10, 10), dtype=np.float32), PlanesConfig())
    with pytest.raises(DataError, match="up: expected a finite non-zero 3-vector"):
        detect_planes(
            np.zeros((48, 64, 3), dtype=np.float32), PlanesConfig(), np.array([0.0, np.nan, 1.0])
        )
    empty = detect_planes(np.full((48, 64, 3), np.nan, dtype=np.float32), PlanesConfig())
    assert empty.planes == []
    assert not empty.labels.any()


def test_eval_planes_scores_a_labelled_frame_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    points, labels, up, K = stepped_cloud([2.0], [0.15], noise_at_1m=0.003, seed=8)
    path = tmp_path / "step.npz"
    np.savez(path, points=points, labels=labels, up=up, K=K)
    assert main(["eval", "planes", str(path), "--json", "--overlay", str(tmp_path / "ov")]) == 0
    report = json.loads(capsys.readouterr().out)
    frame = report["frames"][0]
    assert frame["name"] == "step"
    assert 0.0 <= frame["tensor_voting"]["misclassification"] < 0.1
    assert frame["ransac"]["planes"] >= 2
    assert set(report["summary"]) >= {"ransac", "tensor_voting", "range_m"}
    import cv2

    figure = cv2.imread(str(tmp_path / "ov" / "step.png"))
    # two rows (the classes; where each method is wrong) of four panels with their titles
    assert figure.shape == (2 * (points.shape[0] + 22), 4 * points.shape[1], 3)


def test_the_error_panel_marks_each_kind_of_wrong_point() -> None:
    from wearaid.evaluate.planes import _ERROR_COLOURS, EvalFrame, error_image

    truth = np.array([[LABEL_HORIZONTAL, LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_VERTICAL, 0,
                       LABEL_HORIZONTAL]], dtype=np.uint8)
    predicted = np.array([[LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_HORIZONTAL, 0,
                           LABEL_VERTICAL, LABEL_VERTICAL]], dtype=np.uint8)
    points = np.ones((1, 6, 3), dtype=np.float32)
    points[0, 5] = np.nan  # not scored: stays dim
    frame = EvalFrame("row", points, truth, None, None, None, 1.6)
    base = np.full((1, 6, 3), 90, dtype=np.uint8)
    img = error_image(base, frame, predicted)
    dim = (30, 30, 30)
    expected = [dim, _ERROR_COLOURS["level read upright"], _ERROR_COLOURS["upright read level"],
                _ERROR_COLOURS["unassigned"], dim, dim]
    assert [tuple(int(c) for c in px) for px in img[0]] == expected


def test_eval_planes_reports_the_up_vectors_error_where_gravity_is_known() -> None:
    from wearaid.evaluate.planes import EvalFrame, evaluate_frames, scenario_frames

    report = evaluate_frames(scenario_frames(["curb_up"], CONFIG, [1.0, 3.0], seed=0), CONFIG,
                             ["tensor_voting"], None)
    for frame in report["frames"]:
        # the simulated IMU is about a degree off; the ground's fit brings the model nearer
        assert 0.0 < frame["imu_up_error_deg"] < 3.0
        assert 0.0 <= frame["tensor_voting"]["up_error_deg"] < frame["imu_up_error_deg"]
    up = report["summary"]["tensor_voting"]["up_error_deg"]
    assert up["mean"] <= up["p95"] <= up["max"] < report["summary"]["imu_up_error_deg"]["max"]
    # A frame file carries no gravity truth: no up error is claimed.
    points, labels, imu, K = stepped_cloud([2.0], [0.15], noise_at_1m=0.003, seed=8)
    plain = EvalFrame("step", points, labels, imu, K, None, 1.6)
    report = evaluate_frames(iter([plain]), CONFIG, ["tensor_voting"], None)
    assert "up_error_deg" not in report["frames"][0]["tensor_voting"]
    assert "imu_up_error_deg" not in report["summary"]


def test_wrong_points_by_depth_band_add_up_to_the_measure() -> None:
    from wearaid.evaluate.planes import EvalFrame, evaluate_frames, wrong_by_depth

    # one wrong point in each band, one right, one unscored (no truth) and one without a point
    truth = np.array([[LABEL_HORIZONTAL] * 6 + [0, LABEL_VERTICAL]], dtype=np.uint8)
    predicted = np.array([[LABEL_VERTICAL, LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_HORIZONTAL,
                           0, LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_HORIZONTAL]], dtype=np.uint8)
    points = np.zeros((1, 8, 3), dtype=np.float32)
    points[0, :, 2] = [1.0, 2.9, 3.0, 4.9, 5.0, 5.9, 2.0, np.nan]
    assert wrong_by_depth(predicted, truth, points) == {
        "0-3 m": {"scored": 2, "wrong": 1}, "3-5 m": {"scored": 2, "wrong": 1},
        "5 m+": {"scored": 2, "wrong": 1}}
    # through the evaluation, on a stepped cloud: the bands hold every scored point, and their
    # contributions add up to the frame's misclassification (one frame: pooled = its own)
    cloud, labels, up, K = stepped_cloud([2.5, 4.0], [0.15, 0.30], noise_at_1m=0.004, seed=3)
    report = evaluate_frames(iter([EvalFrame("two steps", cloud, labels, up, K, None, 1.6)]),
                             CONFIG, ["tensor_voting", "ransac"], None)
    for method in ("tensor_voting", "ransac"):
        entry = report["frames"][0][method]
        assert sum(b["scored"] for b in entry["by_depth"].values()) == entry["scored_points"]
        assert min(b["scored"] for b in entry["by_depth"].values()) > 0
        pooled = report["summary"][method]["by_depth"]
        assert sum(b["share_of_points"] for b in pooled.values()) == pytest.approx(1.0)
        assert sum(b["contribution"] for b in pooled.values()) == pytest.approx(
            entry["misclassification"])
        for b in pooled.values():
            assert b["contribution"] == pytest.approx(b["error_rate"] * b["share_of_points"])


def test_walk_times_cover_the_walk_at_the_given_spacing() -> None:
    from wearaid.evaluate.planes import walk_times

    assert walk_times(10.0, None) == pytest.approx([0.5, 3.5, 6.5])
    every = walk_times(4.2, 0.5)
    assert every[0] == pytest.approx(0.25) and every[-1] == pytest.approx(4.25 - 0.5)
    assert np.allclose(np.diff(every), 0.5) and len(every) == 8


def test_eval_planes_every_scores_frames_across_the_walk(
    capsys: pytest.CaptureFixture[str]
) -> None:
    from wearaid.sim.scenario import load_scenario

    duration = load_scenario("curb_up").walk.duration_s
    assert main(["eval", "planes", "curb_up", "--every", "2.0", "--method", "tensor_voting",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    names = [f["name"] for f in report["frames"]]
    assert names == [f"curb_up@{t:.1f}s" for t in np.arange(1.0, duration, 2.0)]
    # the summary per walk: its frames, mean, max and how many are above 0.05
    walk = report["summary"]["walks"]["curb_up"]
    values = [f["tensor_voting"]["misclassification"] for f in report["frames"]]
    assert walk["frames"] == len(names)
    assert walk["tensor_voting"]["mean"] == pytest.approx(np.mean(values))
    assert walk["tensor_voting"]["max"] == pytest.approx(max(values))
    assert walk["tensor_voting"]["over_0.05"] == sum(v > 0.05 for v in values)
    assert report["summary"]["tensor_voting"]["over_0.05"] == walk["tensor_voting"]["over_0.05"]
    assert main(["eval", "planes", "curb_up", "--every", "-1"]) == 2
    assert "--every: expected seconds above 0, got -1.0" in capsys.readouterr().err
    assert main(["eval", "planes", "curb_up", "--every", "1", "--times", "2"]) == 2
    assert "give --times or --every, not both" in capsys.readouterr().err


def test_eval_planes_no_imu_estimates_the_up_and_reports_its_error(
    capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", "planes", "stairs_up_6", "--times", "4.2", "--no-imu",
                 "--method", "tensor_voting", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    frame = report["frames"][0]
    assert frame["tensor_voting"]["up_source"] == "estimated"
    assert "imu_up_error_deg" not in frame  # no IMU was read
    assert 0.0 <= frame["tensor_voting"]["up_error_deg"] < 5.0
    assert frame["tensor_voting"]["misclassification"] < 0.3


def test_eval_planes_rejects_a_malformed_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.npz"
    np.savez(path, points=np.zeros((4, 4), dtype=np.float32))
    assert main(["eval", "planes", str(path)]) == 1
    assert "points: expected 3 dimensions" in capsys.readouterr().err


def test_simulated_curb_heights(capsys: pytest.CaptureFixture[str]) -> None:
    from wearaid.evaluate.planes import run_method, scenario_frames

    frame = next(scenario_frames(["curb_up"], CONFIG, [3.0], seed=0))
    model, _ = run_method(frame, CONFIG, "tensor_voting")
    assert misclassification(model.labels, frame.labels, frame.points)[0] < 0.08
    level = [p for p in model.planes if p.cls == HORIZONTAL and p.n_points > 1000]
    heights = sorted(p.height_m for p in level)
    assert heights[0] == pytest.approx(0.0, abs=0.01)
    assert any(abs(h - 0.15) < 0.02 for h in heights), heights


def test_kinect_stairs(shared_data: Path, tmp_path: Path) -> None:
    from wearaid.evaluate.frames import import_kinect_stairs, load_labelled_frame

    paths = import_kinect_stairs(shared_data / "kinect2_stairs", tmp_path)
    assert len(paths) == 2
    for path in paths:
        frame = load_labelled_frame(path)
        assert frame.up is not None and frame.labels is not None and frame.points is not None
        # The cloud's gravity: the camera looks down, so up has a negative y component.
        assert frame.up[1] < -0.2
        model = detect_planes(
            frame.points, CONFIG.planes, frame.up, K=frame.K, expected_camera_height_m=1.0
        )
        mis, n = misclassification(model.labels, frame.labels, frame.points)
        assert n > 50000
        assert mis < 0.1


def test_far_lower_level_votes_its_own_offset_peak() -> None:
    """cluttered_street 2.5 m before its curb down: the road beyond (dark asphalt, 3.7-6 m) is a
    level of its own. Its voxels' offset uncertainty is capped (offset_sigma_max_m 0.04) so that
    their bump is not a shoulder of the sidewalk's peak; with the old cap, 0.05, it was."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    frame = next(scenario_frames(["cluttered_street"], CONFIG, [8.0], seed=0))
    found = {}
    for cap in (CONFIG.planes.clustering.offset_sigma_max_m, 0.05):
        clustering = dataclasses.replace(CONFIG.planes.clustering, offset_sigma_max_m=cap)
        config = dataclasses.replace(
            CONFIG, planes=dataclasses.replace(CONFIG.planes, clustering=clustering)
        )
        model, _ = run_method(frame, config, "tensor_voting")
        found[cap] = sum(p.n_points for p in model.planes if p.cls == HORIZONTAL
                         and p.n_points > 300 and abs(p.height_m + 0.15) < 0.03)
    assert CONFIG.planes.clustering.offset_sigma_max_m == 0.04
    assert found[0.04] > 800, found
    assert found[0.05] == 0, found


def _with_risers(enabled: bool) -> PlanesConfig:
    return dataclasses.replace(
        CONFIG.planes, risers=dataclasses.replace(CONFIG.planes.risers, enabled=enabled)
    )


def test_risers_are_rendered_between_adjacent_levels() -> None:
    """A 15 cm step 2 m ahead, 4 mm noise at 1 m: tensor voting hands the riser's points to the
    treads; rendering the face where the two levels meet gives most of them back (measured:
    riser pixels labelled vertical 0.00 -> 0.83, misclassification 0.064 -> 0.012)."""
    points, labels, up, K = stepped_cloud([2.0], [0.15], noise_at_1m=0.004, seed=1)
    riser = labels == LABEL_VERTICAL
    result = {}
    for enabled in (False, True):
        model = detect_planes(points, _with_risers(enabled), up, K=K)
        result[enabled] = (misclassification(model.labels, labels, points)[0],
                           float(np.mean(model.labels[riser] == LABEL_VERTICAL)))
    assert result[False][1] < 0.1
    assert result[True][1] > 0.7
    assert result[True][0] < 0.3 * result[False][0]


def test_no_riser_is_rendered_where_none_faces_the_walker() -> None:
    """A step down (its riser faces away) and a flat ground: the rendering changes no label."""
    for edges, heights in (([2.0], [-0.15]), ([], [])):
        points, _, up, K = stepped_cloud(edges, heights, noise_at_1m=0.004, seed=2)
        with_r = detect_planes(points, _with_risers(True), up, K=K)
        without = detect_planes(points, _with_risers(False), up, K=K)
        assert np.array_equal(with_r.labels, without.labels)


@pytest.mark.xfail(strict=True, reason="known gap (twenty-second session): a step up of 5-8 cm "
                   "merges into the ground; see the README's planar detector section")
@pytest.mark.parametrize("rise_m", [0.06, 0.08])
def test_a_low_step_up_is_a_level_of_its_own(rise_m: float) -> None:
    """A low step (a raised slab, a low kerb, a threshold) 2 m ahead, analytic and barely noisy,
    the up exact: its upper level should be a level of its own. Today it is not: the voxels'
    first correction of the up fits both levels as one ground (the up 2.7° / 3.6° off), and even
    with the up left exact the offset vote, whose kernels are 2-4 cm wide there, finds one peak.
    10 cm steps are found at 1.6-3 m (0.088-0.099 m). Strict: when it passes, drop the mark."""
    points, _, up, K = stepped_cloud([2.0], [rise_m], noise_at_1m=0.004, seed=1)
    model = detect_planes(points, CONFIG.planes, up, K=K)
    levels = [p.height_m for p in model.planes if p.cls == HORIZONTAL and p.n_points > 2000]
    assert any(abs(h - rise_m) <= 0.02 for h in levels), levels
    assert _angle_deg(model.up[None, :], up[None, :])[0] < 0.5


@pytest.mark.parametrize(
    ("scenario", "t_s", "truth_m"),
    # the frames where the scenario's step is 2.0 m ahead
    [("step_up", 4.0, 0.17), ("curb_up", 3.5, 0.15), ("step_down", 3.8, -0.18),
     ("curb_down", 3.5, -0.15)],
)
def test_step_heights_2m_ahead_are_within_1cm(scenario: str, t_s: float, truth_m: float) -> None:
    """Issue 3's height criterion, through our own depth stage. Before a step up the ground's
    band in front of the riser is left out of the up fit (its smeared foot had tilted up and put
    the upper level 3 cm low: 0.138 m for step_up's 0.17)."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    frame = next(scenario_frames([scenario], CONFIG, [t_s], seed=0))
    model, _ = run_method(frame, CONFIG, "tensor_voting")
    heights = [p.height_m for p in model.planes if p.cls == HORIZONTAL and p.n_points > 5000]
    assert any(abs(h) < 0.01 for h in heights), heights
    assert any(abs(h - truth_m) <= 0.01 for h in heights), heights


def test_segments_are_the_8_connected_components_of_each_plane() -> None:
    from scipy import ndimage

    from wearaid.planes._kernels import label_segments

    rng = np.random.default_rng(0)
    eight = np.ones((3, 3))
    for trial in range(200):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        img = rng.integers(-1, int(rng.integers(1, 5)), (h, w)).astype(np.int32)
        if trial % 2:  # blobs of 3x3 px, so that components are large and wind about
            img = np.kron(img[: h // 3 + 1, : w // 3 + 1], np.ones((3, 3), np.int32))[:h, :w]
            img = np.ascontiguousarray(img)
        seg, seg_plane = label_segments(img, 4)
        expected = 0
        for pid in np.unique(img[img >= 0]):
            comp, _count = ndimage.label(img == pid, structure=eight)
            expected += int(np.sum(np.bincount(comp.ravel())[1:] >= 4))
        assert len(seg_plane) == expected
        for s, pid in enumerate(seg_plane):
            mask = seg == s
            assert mask.sum() >= 4 and np.all(img[mask] == pid)
            assert ndimage.label(mask, structure=eight)[1] == 1


def test_closed_form_eigen_matches_lapack() -> None:
    from wearaid.planes._kernels import eigen_sym3

    rng = np.random.default_rng(4)
    a = rng.normal(size=(2000, 3, 3))
    n = rng.normal(size=(2000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    outer = n[:, :, None] * n[:, None, :]
    cases = {
        "general": a @ a.transpose(0, 2, 1),
        "stick": outer * rng.uniform(0.1, 100.0, (2000, 1, 1)),
        "near stick": outer * 50.0 + 1e-3 * (a @ a.transpose(0, 2, 1)),
        "plate": (np.eye(3) - outer) * 3.0,
        "ball": np.eye(3)[None] * rng.uniform(1.0, 10.0, (2000, 1, 1)),
    }
    for name, t in cases.items():
        sym = np.stack([t[:, 0, 0], t[:, 0, 1], t[:, 0, 2], t[:, 1, 1], t[:, 1, 2], t[:, 2, 2]],
                       axis=1)
        vals, vecs = eigen_sym3(sym)
        ref_vals, ref_vecs = np.linalg.eigh(t)
        scale = np.abs(ref_vals).max(axis=1)
        assert np.all(np.abs(vals - ref_vals[:, ::-1]) <= 1e-7 * scale[:, None]), name
        assert np.allclose(np.linalg.norm(vecs, axis=1), 1.0), name
        # T v = λ1 v, whatever the multiplicity of λ1
        residual = np.linalg.norm(np.einsum("nij,nj->ni", t, vecs) - vals[:, :1] * vecs, axis=1)
        assert np.all(residual <= 1e-7 * scale), name
        distinct = (ref_vals[:, 2] - ref_vals[:, 1]) > 1e-6 * scale
        if np.any(distinct):
            cos = np.abs(np.einsum("ij,ij->i", vecs[distinct], ref_vecs[distinct, :, 2]))
            assert np.all(cos > 1.0 - 1e-9), name


def test_cell_candidates_list_own_planes_then_neighbours_without_repeats() -> None:
    from wearaid.planes._kernels import cell_candidates

    rng = np.random.default_rng(7)
    order = [(0, 0), (-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    for _trial in range(60):
        rows, cols = (int(v) for v in rng.integers(1, 12, 2))
        n_vox = int(rng.integers(0, 2 * rows * cols + 1))
        cell_of = rng.integers(0, rows * cols, n_vox)
        vox_plane = rng.integers(-1, int(rng.integers(1, 20)), n_vox)
        n_cand = int(rng.integers(1, 8))
        cand = cell_candidates(cell_of, vox_plane, rows, cols, n_cand)
        own: dict[int, list[int]] = {}
        for c, pid in zip(cell_of.tolist(), vox_plane.tolist(), strict=True):
            if pid >= 0 and len(own.setdefault(c, [])) < 3:
                own[c].append(pid)
        for r in range(rows):
            for c in range(cols):
                listed: list[int] = []
                for dr, dc in order:
                    if 0 <= r + dr < rows and 0 <= c + dc < cols:
                        for pid in own.get((r + dr) * cols + c + dc, []):
                            if pid not in listed:
                                listed.append(pid)
                listed = listed[:n_cand]
                expected = listed + [-1] * (n_cand - len(listed))
                assert cand[r * cols + c].tolist() == expected


def _plateau(enabled: bool, flight: bool = False, cast_steps: int = -1) -> PlanesConfig:
    return dataclasses.replace(CONFIG.planes, risers=dataclasses.replace(
        CONFIG.planes.risers, plateau_enabled=enabled, flight_enabled=flight,
        flight_extend_steps=cast_steps))


def _flight_heights(treads_m: list[float], per_tread: int, sigma_m: float,
                    seed: int) -> NDArray[np.float32]:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(h, sigma_m, per_tread) for h in treads_m]).astype(
        np.float32)


def test_a_regular_flight_merges_a_split_tread_and_takes_its_steps_heights() -> None:
    # Measured on stairs_up at 3.5 s (seed 0): the tread at 18 cm came out as two levels, at
    # 15.4 and 24.2 cm, the one at 54 cm as 51.9 and 54.9. The points' heights are spread 3 cm
    # about the true treads (smeared risers).
    level_h = np.array([0.0, 0.154, 0.242, 0.364, 0.519, 0.549, 0.719])
    heights = _flight_heights([0.0, 0.18, 0.36, 0.54, 0.72], 3000, 0.03, seed=4)
    found = _flight_levels(level_h, heights, CONFIG.planes.risers)
    assert found is not None
    step, step_h = found
    assert step.tolist() == [0, 1, 1, 2, 3, 3, 4]
    assert np.allclose(step_h, [0.0, 0.18, 0.36, 0.54, 0.72], atol=0.01)


def test_levels_at_no_regular_rise_are_no_flight() -> None:
    # Ground, a 12 cm curb and a 50 cm wall top: three levels, but two steps missing between
    # the curb and the wall at the rise that fits them; and a ground with one curb.
    risers = CONFIG.planes.risers
    level_h = np.array([0.0, 0.12, 0.50])
    assert _flight_levels(level_h, _flight_heights(list(level_h), 3000, 0.01, seed=5),
                          risers) is None
    level_h = np.array([0.0, 0.15])
    assert _flight_levels(level_h, _flight_heights(list(level_h), 3000, 0.01, seed=6),
                          risers) is None


def _flight_scores(edges: list[float], rise_m: float, configs: dict[str, PlanesConfig],
                   seed: int) -> dict[str, tuple[float, float, NDArray[np.uint8]]]:
    points, labels, up, K = stepped_cloud(edges, [rise_m * (i + 1) for i in range(len(edges))],
                                          noise_at_1m=0.004, seed=seed)
    scores = {}
    for name, cfg in configs.items():
        model = detect_planes(points, cfg, up, K=K)
        mis, _n = misclassification(model.labels, labels, points)
        riser = float(np.mean(model.labels[labels == LABEL_VERTICAL] == LABEL_VERTICAL))
        scores[name] = (mis, riser, model.labels)
    return scores


def test_a_flights_risers_are_rendered_parallel_and_evenly_spaced() -> None:
    # Four 17 cm steps from 3 m (the plateau search and the casting off): the faces fitted one
    # by one are off by centimetres each; as one flight they give most riser pixels back.
    scores = _flight_scores([3.0 + 0.3 * i for i in range(4)], 0.17, {
        "levels": _plateau(False), "flight": _plateau(False, flight=True)}, seed=3)
    assert scores["levels"][0] > 0.10 and scores["levels"][1] < 0.6  # measured 0.112, 0.52
    assert scores["flight"][0] < 0.05 and scores["flight"][1] > 0.75  # 0.037, 0.81


def test_steps_at_equal_rises_but_uneven_treads_are_no_flight() -> None:
    # Three 15 cm steps 0.6 and 1.0 m apart: their levels lie at a flight's heights, but the
    # middle face is 14 cm off the model of all three (two always agree): left as they are.
    scores = _flight_scores([2.0, 2.6, 3.6], 0.15, {
        "levels": _plateau(True), "flight": _plateau(True, flight=True, cast_steps=4)}, seed=3)
    assert scores["levels"][0] < 0.02  # measured 0.012
    assert scores["flight"][0] <= scores["levels"][0] + 0.002  # 0.009 (0.101 without the check)


def test_a_flight_cast_whole_labels_its_far_steps_and_stops_at_its_landing() -> None:
    # Eight 16 cm steps from 2.5 m: the far ones come out as no level of their own, but their
    # points lie on the flight cast on beyond its highest level. Four 17 cm steps from 3 m
    # end in a landing: casting them on would cut it with risers, and the points say so.
    far = _flight_scores([2.5 + 0.3 * i for i in range(8)], 0.16, {
        "faces": _plateau(False, flight=True), "levels": _plateau(False, True, cast_steps=0),
        "on": _plateau(False, True, cast_steps=4)}, seed=3)
    assert far["faces"][0] > 0.1  # measured 0.115
    assert far["levels"][0] < 0.085  # 0.074: the steps that have a level
    assert far["on"][0] < 0.06 and far["on"][1] > 0.95  # 0.053, 0.98
    landing = _flight_scores([3.0 + 0.3 * i for i in range(4)], 0.17, {
        "levels": _plateau(False, True, cast_steps=0),
        "on": _plateau(False, True, cast_steps=4)}, seed=3)
    assert landing["levels"][0] < 0.01  # 0.001
    assert np.array_equal(landing["levels"][2], landing["on"][2])


def test_risers_are_found_inside_treads_fitted_tilted() -> None:
    # Four 17 cm steps from 3 m: each cell holds a tread and the riser above it, fitted as one
    # tilted plane; down each column the risers' inverse depth stays nearly constant.
    edges = [3.0 + 0.3 * i for i in range(4)]
    points, labels, up, K = stepped_cloud(edges, [0.17 * (i + 1) for i in range(4)],
                                          noise_at_1m=0.004, seed=3)
    results = {}
    for enabled in (False, True):
        model = detect_planes(points, _plateau(enabled), up, K=K)
        mis, _n = misclassification(model.labels, labels, points)
        riser = float(np.mean(model.labels[labels == LABEL_VERTICAL] == LABEL_VERTICAL))
        level = float(np.mean(model.labels[labels == LABEL_HORIZONTAL] == LABEL_HORIZONTAL))
        results[enabled] = (mis, riser, level)
    assert results[False][0] > 0.10 and results[False][1] < 0.55  # measured 0.112, 0.52
    assert results[True][0] < 0.085 and results[True][1] > 0.65  # 0.073, 0.72
    assert results[True][2] >= results[False][2] - 0.005  # the treads keep their class


def test_an_upright_fitted_far_from_upright_is_searched_as_a_level() -> None:
    # The same four steps, all of the flight in one plane that the clustering called upright
    # although it was fitted 50 degrees from level: its treads become level and its risers
    # are found again; a plane fitted 80 degrees from level, as a wall may be, is left alone.
    edges = [3.0 + 0.3 * i for i in range(4)]
    points, truth, up, K = stepped_cloud(edges, [0.17 * (i + 1) for i in range(4)],
                                         noise_at_1m=0.004, seed=3)
    rotation = body_rotation(up)
    height = points @ rotation[1] + 1.6
    with np.errstate(invalid="ignore"):
        flight = (height > 0.03) & (height < 0.66) & (points[..., 2] < 4.5)  # the searched
    seg_img = np.where(flight, 0, -1).astype(np.int32)
    labels = np.where(flight, LABEL_VERTICAL, truth).astype(np.uint8)
    zero = np.zeros(3)

    def relabelled(tilt_deg: float) -> NDArray[np.uint8]:
        plane = Plane(id=0, normal=np.array([0.0, 0.0, -1.0]), offset=3.0, cls=VERTICAL,
                      n_points=int(flight.sum()), centroid_body=zero, extent_min_body=zero,
                      extent_max_body=zero, area_m2=1.0, height_m=0.3, tilt_deg=tilt_deg)
        return plateau_risers(points, seg_img, [plane], labels, rotation, float(K[1, 1]),
                              CONFIG.planes.risers)

    slumped = relabelled(50.0)
    assert np.mean(labels[flight] != truth[flight]) > 0.38  # all upright: measured 0.394
    assert np.mean(slumped[flight] != truth[flight]) < 0.26  # 0.235
    assert np.mean(slumped[flight & (truth == LABEL_HORIZONTAL)] == LABEL_HORIZONTAL) > 0.95
    assert np.mean(slumped[flight & (truth == LABEL_VERTICAL)] == LABEL_VERTICAL) > 0.55  # 0.62
    assert np.array_equal(relabelled(80.0), labels)


def test_level_ground_is_not_searched_for_risers() -> None:
    # Only levels fitted tilted are searched: noisy level ground has none, and keeps its labels
    # (searched anyway, its noise would make risers of it).
    points, _labels, up, K = stepped_cloud([], [], noise_at_1m=0.012, seed=4)
    off = detect_planes(points, _plateau(False), up, K=K)
    on = detect_planes(points, _plateau(True), up, K=K)
    min_tilt = CONFIG.planes.risers.plateau_min_tilt_deg
    assert not any(p.cls == HORIZONTAL and p.tilt_deg >= min_tilt for p in on.planes)
    assert np.array_equal(off.labels, on.labels)


def test_unassigned_points_take_their_nearest_classed_neighbours_class() -> None:
    """``fill_unassigned``: a point with no class takes the nearest classed pixel's within the
    radius (so a hole in a level stays level and one beside a face takes the face's); a
    point farther than that, or no point at all, stays unclassed, and a filled pixel passes
    nothing on."""
    from wearaid.planes import _kernels

    height, width = 20, 30
    points = np.ones((height, width, 3), dtype=np.float32)
    labels = np.full((height, width), LABEL_NONE, dtype=np.uint8)
    labels[:, :10] = LABEL_HORIZONTAL
    labels[:, 20:] = LABEL_VERTICAL
    points[0, 15] = np.nan  # no point there: nothing to classify
    out = _kernels.fill_unassigned(points, labels, LABEL_NONE, 3)
    assert (out[:, 10:13] == LABEL_HORIZONTAL).all()  # within 3 px of the level
    assert (out[:, 17:20] == LABEL_VERTICAL).all()  # within 3 px of the face
    assert (out[1:, 13:17] == LABEL_NONE).all()  # 4 px or more from both: left alone
    assert out[0, 15] == LABEL_NONE
    np.testing.assert_array_equal(out[:, :10], labels[:, :10])


def test_the_detector_leaves_no_point_unassigned_that_has_a_classed_neighbour() -> None:
    """On a rendered frame the final labels leave no point unclassed within
    ``clustering.fill_unassigned_px`` of a classed one; with 0 some are left (cluttered_street
    at 0.5 s: 568 points, its box's and pole's outlier voxels; 18 with it, and the frame 0.063 ->
    0.056 wrong), and they were wrong by definition."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    frame = next(scenario_frames(["cluttered_street"], CONFIG, [0.5], seed=0))
    off = dataclasses.replace(
        CONFIG, planes=dataclasses.replace(CONFIG.planes, clustering=dataclasses.replace(
            CONFIG.planes.clustering, fill_unassigned_px=0.0)))
    valid = np.isfinite(frame.points[..., 2])
    left = {}
    mis = {}
    for name, config in (("on", CONFIG), ("off", off)):
        model, _ = run_method(frame, config, "tensor_voting")
        left[name] = int((valid & (model.labels == LABEL_NONE)).sum())
        mis[name] = misclassification(model.labels, frame.labels, frame.points)[0]
    assert left["off"] > 100
    assert left["on"] < 0.2 * left["off"]
    assert mis["on"] < mis["off"]


def _riser_over_tread(boundary_row: int, edge_row: int | None, contrast: float = 80.0,
                      width: int = 320) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Labels upright above ``boundary_row`` and level from it down; an image lit darker above
    ``edge_row`` (a shaded riser over a lit tread, None: no edge), with sensor noise."""
    rng = np.random.default_rng(5)
    labels = np.full((40, width), LABEL_HORIZONTAL, dtype=np.uint8)
    labels[:boundary_row] = LABEL_VERTICAL
    image = 120.0 + rng.normal(0.0, 2.0, labels.shape)
    if edge_row is not None:
        image[:edge_row] -= contrast
    return labels, np.clip(image, 0, 255).astype(np.uint8)


def test_a_class_boundary_moves_to_the_image_edge_within_its_reach() -> None:
    from wearaid.planes.detector import snap_to_image_edges

    cfg = CONFIG.planes.clustering
    reach = round(cfg.edge_snap_px)
    for offset in (-reach, -2, 2, reach):  # the depth edge above or below the image's
        labels, image = _riser_over_tread(20, 20 + offset)
        out = snap_to_image_edges(labels, image, cfg)
        assert (out[: 20 + offset] == LABEL_VERTICAL).all(), offset
        assert (out[20 + offset:] == LABEL_HORIZONTAL).all(), offset
    # beyond the reach, with no edge at all, or with one too faint: left where it was
    for edge_row, contrast in ((20 + reach + 2, 80.0), (None, 0.0), (23, 2.0)):
        labels, image = _riser_over_tread(20, edge_row, contrast)
        np.testing.assert_array_equal(snap_to_image_edges(labels, image, cfg), labels)
    # across rows too: a pole's side, off its outline by the reach, moves onto it
    edge = 20 + reach
    labels, image = _riser_over_tread(20, edge, width=40)
    labels, image = np.tile(labels.T, (1, 8)), np.tile(image.T, (1, 8))  # 320 wide
    out = snap_to_image_edges(labels, image, cfg)
    for k in range(8):
        assert (out[:, 40 * k: 40 * k + edge] == LABEL_VERTICAL).all()
        assert (out[:, 40 * k + edge: 40 * k + 40] == LABEL_HORIZONTAL).all()


def test_speckled_classes_are_not_moved_and_a_wrong_image_is_named() -> None:
    from wearaid.planes.detector import snap_to_image_edges

    cfg = CONFIG.planes.clustering
    labels, image = _riser_over_tread(20, 22)
    # rows 18-21 a checkerboard of the two classes (a curved car body's): every run there is a
    # pixel long, in both directions, so the image's edge at row 22, a row below the last
    # boundary, moves nothing (with edge_snap_min_run_px 1 it would take row 21 upright)
    rows, cols = np.mgrid[18:22, 0:labels.shape[1]]
    labels[18:22] = np.where((rows + cols) % 2 == 0, LABEL_VERTICAL, LABEL_HORIZONTAL)
    np.testing.assert_array_equal(snap_to_image_edges(labels, image, cfg), labels)
    with pytest.raises(DataError, match="image: expected"):
        snap_to_image_edges(labels, image[:, :100], cfg)


def test_snapping_to_the_image_lowers_a_rendered_flights_misclassification() -> None:
    """stairs_up at 3.5 s and stairs_up_6 at 4.2 s (seed 2; 0.061 -> 0.035, 0.170 -> 0.141):
    the depth stage blurs each riser's top and bottom over a few rows; with the image the
    boundaries move onto the shading edges where tread and riser meet."""
    from wearaid.evaluate.planes import run_method, scenario_frames

    off = dataclasses.replace(
        CONFIG, planes=dataclasses.replace(CONFIG.planes, clustering=dataclasses.replace(
            CONFIG.planes.clustering, edge_snap_px=0.0)))
    frames = [*scenario_frames(["stairs_up"], CONFIG, [3.5], seed=2),
              *scenario_frames(["stairs_up_6"], CONFIG, [4.2], seed=2)]
    for frame in frames:
        mis = {name: misclassification(run_method(frame, config, "tensor_voting")[0].labels,
                                       frame.labels, frame.points)[0]
               for name, config in (("on", CONFIG), ("off", off))}
        assert mis["on"] < 0.85 * mis["off"], (frame.name, mis)
