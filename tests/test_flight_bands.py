"""A far flight's treads and risers from the image's bands (wearaid/planes/flight_bands.py)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scenes import stepped_cloud
from scipy.ndimage import binary_erosion, uniform_filter1d

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
from wearaid.config import load_config
from wearaid.errors import DataError
from wearaid.planes.config import FlightBandsConfig
from wearaid.planes.flight_bands import label_far_flight_bands

CFG = load_config(None).planes.flight_bands
CAMERA_HEIGHT_M = 1.65


def _smeared(points: NDArray[np.float32], rows: int = 9) -> NDArray[np.float32]:
    """The cloud with each column's inverse depth averaged over ``rows`` rows, as a matching
    window that straddles several treads and risers returns it: one slope, no steps."""
    z = points[..., 2].astype(np.float64)
    ok = np.isfinite(z)
    w = np.where(ok, 1.0 / np.where(ok, z, 1.0), 0.0)
    num = uniform_filter1d(w, rows, axis=0, mode="nearest")
    den = uniform_filter1d(ok.astype(np.float64), rows, axis=0, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        z_new = den / num
    out = points * (z_new / np.where(ok, z, 1.0))[..., None]
    out[~ok] = np.nan
    return out.astype(np.float32)


def _image(points: NDArray[np.float32], truth: NDArray[np.uint8], up: NDArray[np.float64],
           tread: float, riser: float, ground: float = 130.0, seed: int = 0) -> (
        NDArray[np.uint8]):
    """Shade the surfaces (tread, riser and ground grey levels) over a smooth random texture."""
    height = points @ up.astype(np.float32) + np.float32(CAMERA_HEIGHT_M)
    grey = np.full(truth.shape, 200.0)  # beyond range: sky
    grey[truth == LABEL_HORIZONTAL] = tread
    grey[(truth == LABEL_HORIZONTAL) & (height < 0.02)] = ground
    grey[truth == LABEL_VERTICAL] = riser
    texture = uniform_filter1d(np.random.default_rng(seed).normal(0.0, 12.0, truth.shape), 3,
                               axis=1)
    return np.clip(grey + texture, 0, 255).astype(np.uint8)


def _far_flight(tread: float = 175.0, riser: float = 95.0, start_m: float = 5.0,
                seed: int = 0, steps: int = 6, going_m: float = 0.33) -> tuple[
        NDArray[np.float32], NDArray[np.uint8], NDArray[np.float64], NDArray[np.uint8]]:
    """``steps`` 15 cm steps on ``going_m`` treads from ``start_m`` on: the smeared cloud, the
    truth, up and the image."""
    edges = [start_m + going_m * k for k in range(steps)]
    heights = [0.15 * (k + 1) for k in range(steps)]
    points, truth, up, _ = stepped_cloud(edges, heights, camera_height_m=CAMERA_HEIGHT_M,
                                         noise_at_1m=0.002, max_range_m=7.5, seed=seed)
    image = _image(points, truth, up, tread, riser, seed=seed)
    return _smeared(points), truth, up, image


def _read_level(truth: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """What the planar model makes of the smeared flight: one level surface."""
    return np.where(truth > 0, np.uint8(LABEL_HORIZONTAL), np.uint8(0))


def _flight_accuracy(labels: NDArray[np.uint8], truth: NDArray[np.uint8],
                     points: NDArray[np.float32], up: NDArray[np.float64]) -> float:
    height = points @ up.astype(np.float32) + np.float32(CAMERA_HEIGHT_M)
    # the flight's pixels: its risers, and the treads above the ground
    flight = (truth == LABEL_VERTICAL) | ((truth == LABEL_HORIZONTAL) & (height > 0.1))
    return float(np.mean(labels[flight] == truth[flight]))


@pytest.mark.parametrize(("tread", "riser"), [(175.0, 95.0), (95.0, 175.0)])
def test_a_far_flights_treads_and_risers_come_from_the_images_bands(tread: float,
                                                                     riser: float) -> None:
    # Lit from above (treads brighter) or from the front (risers brighter): the rule reads
    # the bands' thickness, which perspective sets, not their shading.
    points, truth, up, image = _far_flight(tread, riser)
    before = _read_level(truth)
    out, flight = label_far_flight_bands(points, before, image, up, CAMERA_HEIGHT_M, CFG)
    acc_before = _flight_accuracy(before, truth, points, up)
    acc_after = _flight_accuracy(out, truth, points, up)
    assert acc_before < 0.45  # the treads alone
    assert acc_after > 0.85
    # the ground before the flight keeps its class and is not marked
    height = points @ up.astype(np.float32) + np.float32(CAMERA_HEIGHT_M)
    ground = (truth == LABEL_HORIZONTAL) & (height < 0.02) & (points[..., 2] < 4.8)
    assert np.all(out[ground] == LABEL_HORIZONTAL)
    assert not flight[ground].any()
    steps = (truth == LABEL_VERTICAL) | ((truth == LABEL_HORIZONTAL) & (height > 0.1))
    assert np.mean(flight[steps]) > 0.85
    np.testing.assert_array_equal(before, _read_level(truth))  # the input is not changed


def _rolled(points: NDArray[np.float32], truth: NDArray[np.uint8], up: NDArray[np.float64],
            image: NDArray[np.uint8], roll_deg: float) -> tuple[
        NDArray[np.float32], NDArray[np.uint8], NDArray[np.float64], NDArray[np.uint8]]:
    """The same view from a camera rolled by ``roll_deg`` about its optical axis (nearest
    pixels: a rotated grid of the cloud, its points turned with it)."""
    height, width = truth.shape
    turn = cv2.getRotationMatrix2D(((width - 1) / 2, (height - 1) / 2), roll_deg, 1.0)

    def warp(a: NDArray[Any], interpolation: int) -> NDArray[Any]:
        return np.asarray(cv2.warpAffine(a, turn, (width, height), flags=interpolation,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0))

    known = warp(np.isfinite(points[..., 2]).astype(np.uint8), cv2.INTER_NEAREST) > 0
    pts = np.stack([warp(np.nan_to_num(points[..., k]).astype(np.float32), cv2.INTER_NEAREST)
                    for k in range(3)], axis=-1)
    a = math.radians(roll_deg)
    rot = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0],
                    [0.0, 0.0, 1.0]])
    pts = (pts @ rot.T).astype(np.float32)
    pts[~known] = np.nan
    return pts, warp(truth, cv2.INTER_NEAREST), rot @ up, warp(image, cv2.INTER_LINEAR)


def test_a_rolled_heads_flight_is_read_along_the_horizon() -> None:
    # A head rolled 10 degrees tilts every edge by 2.8 rows over a 16 column strip, more than
    # a far tread's height: the strip's rows follow the horizon (without that, 0.81-0.83 of the
    # flight right on these seeds; with it 0.93).
    for seed in range(3):
        points, truth, up, image = _rolled(*_far_flight(seed=seed), roll_deg=10.0)
        out, _ = label_far_flight_bands(points, _read_level(truth), image, up,
                                        CAMERA_HEIGHT_M, CFG)
        assert _flight_accuracy(out, truth, points, up) > 0.88


def test_a_near_flight_is_left_to_the_planar_model() -> None:
    # 2.5 m away the cloud resolves the steps (the rendered risers' business), and a tread
    # seen from head height may be the thicker band.
    points, truth, up, image = _far_flight(start_m=2.5)
    before = _read_level(truth)
    out, _ = label_far_flight_bands(points, before, image, up, CAMERA_HEIGHT_M, CFG)
    far = points[..., 2] >= CFG.min_distance_m
    np.testing.assert_array_equal(out[~far], before[~far])


def _nearer_than(points: NDArray[np.float32], up: NDArray[np.float64], lo: float,
                 hi: float) -> NDArray[np.bool_]:
    """Pixels whose horizontal distance from the camera lies in [lo, hi) metres."""
    p = np.nan_to_num(points.astype(np.float64))
    along = p @ up
    dist = np.sqrt(np.maximum((p * p).sum(axis=-1) - along * along, 0.0))
    return (dist >= lo) & (dist < hi) & np.isfinite(points[..., 2])


def test_a_far_flights_run_goes_on_nearer_while_its_bands_alternate() -> None:
    # Eight steps from 3.6 m: the run found beyond 4.5 m goes on down the flight toward
    # extend_to_m (3.5 m) while its treads are still the thinner bands; stopped at 4.5 m, the
    # steps 4-4.5 m away stay the level the smeared cloud reads (measured on seeds 0-3: 0.46
    # right before, 0.55-0.57 stopped, 0.85-0.87 going on).
    assert CFG.extend_to_m < CFG.min_distance_m
    stopped = dataclasses.replace(CFG, extend_to_m=CFG.min_distance_m)
    for seed in (0, 3):
        points, truth, up, image = _far_flight(start_m=3.6, steps=8, seed=seed)
        before = _read_level(truth)
        out, flight = label_far_flight_bands(points, before, image, up, CAMERA_HEIGHT_M, CFG)
        out_stopped, _ = label_far_flight_bands(points, before, image, up, CAMERA_HEIGHT_M,
                                                stopped)
        near = _nearer_than(points, up, 4.0, CFG.min_distance_m) & (truth > 0)
        assert np.mean(before[near] == truth[near]) < 0.5
        assert np.mean(out_stopped[near] == truth[near]) < 0.65
        assert np.mean(out[near] == truth[near]) > 0.8
        assert flight[near].mean() > 0.5
        nearest = _nearer_than(points, up, 3.5, 4.0) & (truth > 0)
        assert np.mean(out[nearest] == truth[nearest]) >= np.mean(before[nearest] == truth[nearest])
        assert _flight_accuracy(out, truth, points, up) > _flight_accuracy(out_stopped, truth,
                                                                            points, up)


def test_garden_steps_are_not_inverted_where_their_treads_outgrow_the_risers() -> None:
    # 45 cm treads on 15 cm risers, 3.0-6.6 m away: beyond about 5 m the tread is the thinner
    # band, nearer than about 4 m it is as thick as the riser (f g (H - h) / z^2 against
    # f r / z), and nearer than 2.6 m it would be thicker. A run that goes on nearer must stop
    # where the bands no longer alternate: whatever the rule changes nearer than 4.5 m, it
    # changes to the truth, even allowed down to 3 m.
    points, truth, up, image = _far_flight(start_m=3.0, steps=8, going_m=0.45)
    before = _read_level(truth)
    deep = dataclasses.replace(CFG, extend_to_m=3.0)
    for cfg in (CFG, deep):
        out, _ = label_far_flight_bands(points, before, image, up, CAMERA_HEIGHT_M, cfg)
        near = _nearer_than(points, up, 2.5, CFG.min_distance_m) & (truth > 0)
        changed = near & (out != before)
        assert np.mean(out[changed] == truth[changed]) > 0.8 if changed.any() else True
        assert np.mean(out[near] == truth[near]) >= np.mean(before[near] == truth[near])


def test_bands_on_level_ground_are_no_flight() -> None:
    # A zebra crossing 4.5-7 m ahead: 50 cm stripes on a level road (the heights do not rise).
    points, truth, up, _ = stepped_cloud([], [], camera_height_m=CAMERA_HEIGHT_M,
                                         max_range_m=7.5)
    stripe = np.floor(np.nan_to_num(points[..., 2]) / 0.5).astype(np.int64) % 2 == 0
    image = np.where(stripe, 210, 60).astype(np.uint8)
    labels = _read_level(truth)
    out, flight = label_far_flight_bands(points, labels, image, up, CAMERA_HEIGHT_M, CFG)
    np.testing.assert_array_equal(out, labels)
    assert not flight.any()


@pytest.mark.parametrize("model_reads", [LABEL_VERTICAL, LABEL_HORIZONTAL])
def test_a_brick_walls_courses_are_no_flight(model_reads: int) -> None:
    # A wall 5 m ahead, 2.5 m tall, with a mortar line every 7.5 cm (thin dark bands between
    # thick bright ones, as a far flight's): its points do not climb away from the walker,
    # and a model that reads it upright keeps it so.
    points, truth, up, _ = stepped_cloud([5.0], [2.5], camera_height_m=CAMERA_HEIGHT_M,
                                         max_range_m=7.5)
    height = points @ up.astype(np.float32) + np.float32(CAMERA_HEIGHT_M)
    mortar = np.mod(height, 0.075) < 0.015
    image = np.where(mortar, 70, 170).astype(np.uint8)
    labels = np.where(truth == LABEL_VERTICAL, np.uint8(model_reads), truth)
    out, flight = label_far_flight_bands(points, labels, image, up, CAMERA_HEIGHT_M, CFG)
    np.testing.assert_array_equal(out, labels)
    assert not flight.any()


def test_the_rule_can_be_switched_off_and_checks_the_image() -> None:
    points, truth, up, image = _far_flight()
    before = _read_level(truth)
    off = dataclasses.replace(CFG, enabled=False)
    for out, flight in (label_far_flight_bands(points, before, image, up, CAMERA_HEIGHT_M, off),
                        label_far_flight_bands(points, before, image, up, float("nan"), CFG)):
        np.testing.assert_array_equal(out, before)
        assert not flight.any()
    with pytest.raises(DataError, match="image"):
        label_far_flight_bands(points, before, image[:, :100], up, CAMERA_HEIGHT_M, CFG)


def test_slope_bounds_must_be_ordered() -> None:
    with pytest.raises(ValueError, match=r"slope_deg.*\[72.0, 12.0\]"):
        FlightBandsConfig(slope_deg=(72.0, 12.0))


def test_the_overlay_outlines_the_far_flight() -> None:
    from wearaid.evaluate.planes import _FLIGHT_OUTLINE, class_panel, colour_labels
    from wearaid.planes.detector import PlanarModel
    from wearaid.planes.geometry import body_rotation

    points, truth, up, image = _far_flight()
    labels, flight = label_far_flight_bands(points, _read_level(truth), image, up,
                                            CAMERA_HEIGHT_M, CFG)
    valid = np.isfinite(points).all(axis=2)

    def panel(far_flight: NDArray[np.bool_] | None) -> NDArray[np.uint8]:
        model = PlanarModel([], np.full(labels.shape, -1, dtype=np.int32), labels, up, "imu",
                            CAMERA_HEIGHT_M, -1, body_rotation(up), far_flight=far_flight)
        return class_panel(model, valid)

    np.testing.assert_array_equal(panel(None), colour_labels(labels, valid))
    white = np.all(panel(flight) == _FLIGHT_OUTLINE, axis=2)
    # the outline runs along the flight's edge, not through it
    inner = binary_erosion(flight, structure=np.ones((3, 3), dtype=bool))
    assert white.sum() > 100 and inner.sum() > 2 * white.sum()
    assert np.all(flight[white])
    assert not (white & inner).any()
