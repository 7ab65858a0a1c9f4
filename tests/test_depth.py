"""The depth stage against the renderer's truth, its input checks, and the real pairs."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from wearaid.cli import main
from wearaid.config import CONFIG_DIR, load_config
from wearaid.depth.calibration import StereoCalibration
from wearaid.depth.stereo import DepthStage
from wearaid.errors import DataError
from wearaid.evaluate.depth import (
    KITTI_BASELINE_M,
    KITTI_F_PX,
    evaluate_depth,
    kitti_pair,
    match_real_pair,
    real_pairs,
)

CONFIG = load_config(CONFIG_DIR / "sim.yaml")


def test_depth_matches_the_rendered_truth_on_flat_and_curb() -> None:
    report = evaluate_depth(CONFIG, ["flat_sidewalk", "curb_down"], real_data=False)
    assert [s["name"] for s in report["scenarios"]] == ["flat_sidewalk", "curb_down"]
    for scenario in report["scenarios"]:
        assert scenario["median_abs_error_m"]["1-2"] < 0.05
        assert scenario["valid_fraction"] > 0.6
        assert scenario["bad_pixel_rate"] < 0.15
        # Error grows with distance, as stereo's does.
        assert scenario["median_abs_error_m"]["3-5"] > scenario["median_abs_error_m"]["1-2"]


def test_cloud_is_in_the_camera_frame_and_range_limited() -> None:
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    rendered = renderer_for(load_scenario("flat_sidewalk"), CONFIG.sim).render(1.0, 0)
    stage = DepthStage(rig_calibration(CONFIG.sim), CONFIG.depth)
    result = stage.process(rendered.left, rendered.right)
    z = result.points[..., 2]
    assert np.nanmax(z) <= CONFIG.depth.max_range_m
    assert np.nanmax(z) > 5.0  # the far field is kept (the planes benchmark needs it)
    both = np.isfinite(z) & np.isfinite(rendered.depth) & (rendered.depth < 2.0)
    assert np.median(np.abs(z[both] - rendered.depth[both])) < 0.03
    # Ground below the optical axis: y (down) grows with the image row.
    y = result.points[..., 1]
    assert np.nanmedian(y[-40:-20]) > np.nanmedian(y[100:120])
    assert set(result.timings_ms) == {"rectify", "align", "disparity", "cloud"}


def test_dithered_matching_undoes_sgbms_pixel_locking() -> None:
    """Two matches half a pixel apart: sub-pixel estimates no longer pile up at whole pixels,
    and the ground's disparity is nearer the truth than one match's."""
    from dataclasses import replace

    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    renderer = renderer_for(load_scenario("curb_up"), CONFIG.sim)
    calib = rig_calibration(CONFIG.sim)
    once = DepthStage(calib, replace(CONFIG.depth, dither_px=0.0))
    dithered = DepthStage(calib, CONFIG.depth)
    assert CONFIG.depth.dither_px == 0.5
    locked, error = {}, {}
    for name, stage in (("once", once), ("dithered", dithered)):
        fracs, errs = [], []
        for t in (0.5, 2.5):
            rendered = renderer.render(t, 0)
            disp = stage.disparity(rendered.left, rendered.right)
            truth = stage.K[0, 0] * stage.baseline_m / rendered.depth
            ok = np.isfinite(disp) & np.isfinite(truth)
            fracs.append(np.abs(disp[ok] - np.round(disp[ok])))
            errs.append(np.abs(disp[ok] - truth[ok]))
        # The share within 1/8 px of a whole pixel: a quarter if the estimates were unbiased.
        locked[name] = float(np.mean(np.concatenate(fracs) < 0.125))
        error[name] = float(np.median(np.concatenate(errs)))
    assert locked["once"] > 0.40  # measured 0.45
    assert locked["dithered"] < locked["once"] - 0.08  # measured 0.32
    assert error["dithered"] < 0.9 * error["once"]


def _ramp_pair(disparity_at_row: Callable[[NDArray[np.float64]], NDArray[np.float64]],
               size: tuple[int, int] = (320, 240)) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """A textured rectified pair whose disparity changes down the rows only, each pixel the
    mean of 4 x 4 samples (the right image sees the left's texture ``d`` pixels further on)."""
    width, height, k = size[0], size[1], 4
    rng = np.random.default_rng(0)
    texture = rng.uniform(0.0, 255.0, (height * k, (width + 64) * k)).astype(np.float32)
    texture = cv2.GaussianBlur(texture, (0, 0), 3.0)
    texture = (texture - texture.mean()) / texture.std() * 30.0 + 120.0
    fine_x = (np.arange(width * k) + 0.5) / k - 0.5
    sub_rows = (np.arange(height * k) + 0.5) / k - 0.5
    shift = disparity_at_row(sub_rows)
    grid = np.arange(texture.shape[1]) / k - 32.0
    left = np.stack([np.interp(fine_x, grid, row) for row in texture])
    right = np.stack([np.interp(fine_x + d, grid, row)
                      for row, d in zip(texture, shift, strict=True)])

    def area(image: NDArray[np.float64]) -> NDArray[np.uint8]:
        mean = image.reshape(height, k, width, k).mean(axis=(1, 3))
        return np.clip(np.rint(mean), 0, 255).astype(np.uint8)

    return area(left), area(right)


def test_the_flipped_second_match_cancels_the_paths_lag_toward_the_rows_above() -> None:
    """SGBM's one-pass paths come from above: on a ramp of disparity down the rows each match
    reads the disparity of rows above it, too low where it grows downwards and too high where
    it falls. The second match upside down lags the other way."""
    calib = StereoCalibration.ideal(320, 240, 66.0, 0.12)
    slope = 0.075  # px per row: level ground 1.6 m below a 0.12 m baseline
    rows = np.arange(24, 216)
    lag = {}
    for flip in (False, True):
        stage = DepthStage(calib, replace(CONFIG.depth, dither_flip=flip))
        errors = []
        for sign, start in ((1.0, 2.0), (-1.0, 20.0)):
            def ramp(v: NDArray[np.float64], s: float = sign, d0: float = start
                     ) -> NDArray[np.float64]:
                return d0 + s * slope * v
            left, right = _ramp_pair(ramp)
            disp = stage.disparity(left, right)
            measured = np.nanmedian(disp[rows, 80:300], axis=1)
            errors.append(float(np.mean(measured - ramp(rows.astype(np.float64)))))
        # in rows: how far above its own row each estimate reads, the same on both ramps
        lag[flip] = (errors[1] - errors[0]) / (2 * slope)
    assert lag[False] > 0.4  # measured 0.72 rows
    assert abs(lag[True]) < 0.15  # -0.02


def test_bad_images_name_the_input() -> None:
    stage = DepthStage(StereoCalibration.ideal(64, 48, 60.0, 0.12), CONFIG.depth)
    grey = np.zeros((48, 64), np.uint8)
    with pytest.raises(DataError, match="right: expected 64x48 as calibrated, got 32x48"):
        stage.process(grey, np.zeros((48, 32), np.uint8))
    with pytest.raises(DataError, match=r"left: expected an \(H, W\) uint8 grey image"):
        stage.process(np.zeros((48, 64), np.float32), grey)  # type: ignore[arg-type]


def test_unrectified_calibration_is_rectified_once() -> None:
    calib = StereoCalibration.ideal(160, 120, 60.0, 0.1)
    tilted = StereoCalibration(
        calib.image_size,
        calib.K1,
        np.array([-0.2, 0.05, 0.0, 0.0, 0.0]),
        calib.K2,
        np.array([-0.2, 0.05, 0.0, 0.0, 0.0]),
        np.eye(3),
        calib.T,
        rectified=False,
    )
    stage = DepthStage(tilted, CONFIG.depth)
    assert stage.baseline_m == pytest.approx(0.1, rel=1e-6)
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (120, 160), dtype=np.uint8)
    rl, _ = stage.rectify(left, left)
    assert rl.shape == left.shape and rl.dtype == np.uint8
    assert not np.array_equal(rl, left)  # the distortion was undone


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("T", [-5.0, 0.0, 0.0], "expected a baseline of 0.01..1.0 m"),
        ("K1", [[1, 0], [0, 1]], "K1: expected shape (3, 3)"),
        ("image_size", [640], "image_size: expected [width, height]"),
        ("D1", [0.1, 0.2, 0.3], "D1: expected a list of 4 or 5 or 8 or 12 or 14 numbers"),
        ("colour", 1, "colour: unknown key"),
    ],
)
def test_calibration_file_errors_name_the_key(
    tmp_path: Path, key: str, value: object, message: str
) -> None:
    data = StereoCalibration.ideal(320, 240, 66.0, 0.12).to_mapping()
    data[key] = value
    path = tmp_path / "calib.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(
        DataError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
    ):
        StereoCalibration.load(path)


def test_calibration_round_trips(tmp_path: Path) -> None:
    calib = StereoCalibration.ideal(320, 240, 66.0, 0.12)
    calib.save(tmp_path / "c.yaml")
    back = StereoCalibration.load(tmp_path / "c.yaml")
    assert back.image_size == (320, 240)
    np.testing.assert_allclose(back.K1, calib.K1)
    assert back.baseline_m == pytest.approx(0.12)


def test_eval_depth_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "depth", "curb_up", "--no-real", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) >= {"scenarios", "overall"}
    assert set(report["overall"]["median_abs_error_m"]) == {"0-1", "1-2", "2-3", "3-5"}


def test_real_pairs_score(shared_data: Path) -> None:
    entries = {e["name"].split(" ")[0]: e for e in real_pairs(CONFIG, shared_data)}
    assert set(entries) == {"kitti2012_000070", "middlebury2014_motorcycle"}
    for entry in entries.values():
        assert entry["valid_fraction"] > 0.5
        assert entry["bad_pixel_rate"] < 0.25


def test_a_real_roads_faint_texture_keeps_its_depth(shared_data: Path) -> None:
    """KITTI 000070 at a quarter size (310 px wide, as the eyepiece's cloud): the asphalt ahead
    (rows 75-94% down, the middle 40% of columns, where LiDAR gives the truth) is faint, a mean
    gradient of 1.7 grey levels a pixel, yet SGBM matches it right. A texture threshold above
    that (1.5 left 57% of it matched) throws away the walker's own road."""
    pair = kitti_pair(shared_data)
    assert pair is not None
    disp, truth = match_real_pair(*pair, KITTI_F_PX, KITTI_BASELINE_M, 0.25, CONFIG)
    height, width = truth.shape
    road = np.zeros(truth.shape, dtype=bool)
    road[int(0.75 * height): height - 6, int(0.3 * width): int(0.7 * width)] = True
    road &= np.isfinite(truth)
    assert road.sum() > 1000
    matched = road & np.isfinite(disp)
    assert matched.sum() / road.sum() > 0.95
    assert np.mean(np.abs(disp[matched] - truth[matched]) <= 1.0) > 0.95


def test_the_texture_threshold_leaves_faint_texture_and_drops_a_blank_one() -> None:
    """A wall 8 px away whose texture is faint (a mean gradient under 1 grey level a pixel, as
    far asphalt), beside a blank band (an overcast sky): the texture is matched, the blank
    band left unknown."""
    left, right = _textured_pair(8)
    faint = [((im.astype(np.float32) - 128.0) * 0.03 + 128.0) for im in (left, right)]
    left, right = (np.clip(np.rint(im), 0, 255).astype(np.uint8) for im in faint)
    left[:, 200:], right[:, 192:] = 128, 128
    grad = np.abs(cv2.Sobel(left, cv2.CV_32F, 1, 0, ksize=3))[:, 20:180] * 0.25
    assert 0.5 < float(grad.mean()) < 1.0
    K = np.array([[250.0, 0.0, 160.0], [0.0, 250.0, 120.0], [0.0, 0.0, 1.0]])
    calib = StereoCalibration((320, 240), K, np.zeros(5), K.copy(), np.zeros(5), np.eye(3),
                              np.array([-0.12, 0.0, 0.0]), rectified=True)
    disp = DepthStage(calib, replace(CONFIG.depth, num_disparities=16)).disparity(left, right)
    rows = slice(20, 220)
    textured, blank = disp[rows, 40:180], disp[rows, 215:300]
    assert np.mean(np.abs(textured - 8.0) <= 0.5) > 0.9
    assert np.isnan(blank).all()


def _textured_pair(shift_px: int) -> tuple[np.ndarray, np.ndarray]:
    """A random texture seen by both eyes ``shift_px`` apart: a wall parallel to the image."""
    import cv2

    rng = np.random.default_rng(3)
    wide = rng.integers(0, 256, (240, 320 + shift_px), dtype=np.uint8)
    wide = np.asarray(cv2.GaussianBlur(wide, (3, 3), 0.8), dtype=np.uint8)
    return wide[:, :320].copy(), wide[:, shift_px:].copy()


def test_automatic_disparity_range_reaches_the_nearest_match_of_any_camera() -> None:
    # A long-focus camera (f 500 px, baseline 0.1 m) and a wall 0.556 m away: 90 px of
    # disparity, beyond the sim rig's 64.
    K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
    calib = StereoCalibration((320, 240), K, np.zeros(5), K.copy(), np.zeros(5), np.eye(3),
                              np.array([-0.1, 0.0, 0.0]), rectified=True)
    left, right = _textured_pair(90)
    auto = DepthStage(calib, CONFIG.depth)
    assert CONFIG.depth.num_disparities == 0
    assert auto.num_disparities == 112  # 50 px m / 0.47 m = 106 px, to a multiple of 16
    z = auto.process(left, right).points[..., 2]
    inner = z[40:200, 150:300]
    assert np.mean(np.isfinite(inner)) > 0.8
    assert abs(float(np.nanmedian(inner)) - 50.0 / 90.0) < 0.01
    # A fixed 64 px range cannot reach it: no point of it is measured right.
    fixed = DepthStage(calib, replace(CONFIG.depth, num_disparities=64))
    assert fixed.num_disparities == 64
    z64 = fixed.process(left, right).points[..., 2][40:200, 150:300]
    with np.errstate(invalid="ignore"):
        right_there = np.abs(z64 - 50.0 / 90.0) < 0.02
    assert right_there.mean() < 0.05
    # On the simulated rig the automatic range is the 64 px it was tuned with.
    from wearaid.sim.render import rig_calibration

    assert DepthStage(rig_calibration(CONFIG.sim), CONFIG.depth).num_disparities == 64


def test_automatic_disparity_range_rejects_a_degenerate_calibration() -> None:
    from wearaid.depth.stereo import resolve_num_disparities

    with pytest.raises(DataError, match="focal length x baseline"):
        resolve_num_disparities(CONFIG.depth, 0.0)
    assert resolve_num_disparities(CONFIG.depth, 1000.0) == 256  # capped
    assert resolve_num_disparities(replace(CONFIG.depth, num_disparities=32), 1000.0) == 32


def _wide_pair(shift_px: int, size: tuple[int, int] = (640, 480)) -> tuple[np.ndarray, np.ndarray]:
    """A random texture ``shift_px`` apart in a pair of ``size``: a wall parallel to the image."""
    import cv2

    rng = np.random.default_rng(5)
    wide = rng.integers(0, 256, (size[1], size[0] + shift_px), dtype=np.uint8)
    wide = np.asarray(cv2.GaussianBlur(wide, (3, 3), 0.8), dtype=np.uint8)
    return wide[:, : size[0]].copy(), wide[:, shift_px:].copy()


def test_a_wide_pair_makes_a_reduced_cloud_with_its_near_rows_at_full_size() -> None:
    """A 640x480 camera with process_width_px 320: a 320x240 cloud whose intrinsics are the
    camera's halved (pixel centres kept), the fine rows matched at 640x480. A wall 40 px apart
    at full size is 20 px apart in the cloud, in the reduced rows and the fine rows alike."""
    calib = StereoCalibration.ideal(640, 480, 66.0, 0.12)
    stage = DepthStage(calib, CONFIG.depth)
    assert CONFIG.depth.process_width_px == 320 and CONFIG.depth.fine_rows == (0.45, 1.0)
    assert stage.factor == 2 and stage.size == (320, 240)
    assert stage.K[0, 0] == pytest.approx(calib.K1[0, 0] / 2)
    assert stage.K[0, 2] == pytest.approx((calib.K1[0, 2] + 0.5) / 2 - 0.5)
    assert stage.fine_rows == (216, 480)  # 0.45 of 240 rows, in full-size rows
    # the fine search reaches fine_nearest_m (1 m): 493 px x 0.12 m / 1 m = 59 px -> 64
    assert stage.fine_num_disparities == 64
    left, right = _wide_pair(40)
    result = stage.process(left, right)
    assert result.points.shape == (240, 320, 3) and result.left.shape == (240, 320)
    disp = result.disparity
    for rows in (slice(20, 100), slice(120, 220)):  # reduced, then fine rows
        inner = disp[rows, 60:300]
        assert np.mean(np.isfinite(inner)) > 0.9
        assert abs(float(np.nanmedian(inner)) - 20.0) < 0.1


def test_a_wider_camera_has_its_fine_rows_matched_at_twice_the_clouds_size() -> None:
    """1280x960: a 320x240 cloud (k = 4), its fine rows matched at 640x480 (not 1280x960,
    which would take four times as long), their range that of 640 px. A wall 80 px apart at
    full size is 20 px apart in the cloud, in the reduced rows and the fine rows alike."""
    calib = StereoCalibration.ideal(1280, 960, 66.0, 0.12)
    stage = DepthStage(calib, CONFIG.depth)
    assert stage.factor == 4 and stage.size == (320, 240)
    assert stage.fine_rows == (216, 480)  # rows of the 640x480 image
    assert stage.fine_num_disparities == 64  # as for a 640x480 camera
    left, right = _wide_pair(80, (1280, 960))
    disp = stage.process(left, right).disparity
    assert disp.shape == (240, 320)
    for rows in (slice(20, 100), slice(120, 220)):
        inner = disp[rows, 60:300]
        assert np.mean(np.isfinite(inner)) > 0.9
        assert abs(float(np.nanmedian(inner)) - 20.0) < 0.1


def test_the_fine_rows_leave_a_point_nearer_than_their_reach_to_the_reduced_match() -> None:
    """A wall 100 px apart at full size is beyond the fine rows' 64 px search (it would be a
    false far match there) but within the reduced match's 64 px (50 px): it stays 50 px."""
    stage = DepthStage(StereoCalibration.ideal(640, 480, 66.0, 0.12), CONFIG.depth)
    left, right = _wide_pair(100)
    disp = stage.process(left, right).disparity
    inner = disp[120:220, 80:300]
    assert np.mean(np.isfinite(inner)) > 0.9
    assert abs(float(np.nanmedian(inner)) - 50.0) < 0.2
    assert float(np.nanpercentile(np.abs(inner - 50.0), 99)) < 1.0


def test_block_median_takes_only_known_values() -> None:
    from wearaid.depth.stereo import _block_median

    image = np.array([[1, 2, 5, np.nan, np.nan, np.nan],
                      [3, 4, np.nan, np.nan, np.nan, 7]], dtype=np.float32)
    median, count = _block_median(image, 2)
    assert count.tolist() == [[4, 1, 1]]
    assert median[0, :2].tolist() == [2.5, 5.0] and median[0, 2] == 7.0


def test_the_fine_rows_measure_a_flight_downs_treads_better() -> None:
    """stairs_down 1.6 m before its edge, on the 640x480 eyepiece (config/sim640.yaml): on the
    level pixels of the fine rows (the near ground and the treads beyond the edge) the median
    depth error with those rows at full size, against the reduced match alone (measured 0.018
    and 0.027 m)."""
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    config = load_config(CONFIG_DIR / "sim640.yaml")
    rendered = renderer_for(load_scenario("stairs_down"), config.sim).render(5.0, 0)
    error = {}
    for name, rows in (("fine", config.depth.fine_rows), ("reduced", (0.0, 0.0))):
        stage = DepthStage(rig_calibration(config.sim), replace(config.depth, fine_rows=rows))
        z = stage.process(rendered.left, rendered.right).points[..., 2]
        truth, labels = stage.sample(rendered.depth), stage.sample(rendered.labels)
        ok = np.isfinite(z) & np.isfinite(truth) & (labels == 1)
        ok[: int(0.45 * z.shape[0])] = False
        error[name] = float(np.median(np.abs(z[ok] - truth[ok])))
    assert error["fine"] < 0.85 * error["reduced"], error


def test_fine_rows_must_run_top_to_bottom() -> None:
    with pytest.raises(ValueError, match=r"fine_rows: expected \[top, bottom\].*\[0.8, 0.2\]"):
        replace(CONFIG.depth, fine_rows=(0.8, 0.2))


def _pole_scene(fattened_px: int, occluded_px: int, contrast: int) -> tuple[
        NDArray[np.float32], NDArray[np.uint8]]:
    """A row-wise scene: textured pavement at 5 px of disparity, a pole at 20 px over columns
    40-59 (``contrast`` grey levels brighter), whose disparity the matcher has spread
    ``fattened_px`` columns onto the pavement each side; the ``occluded_px`` columns left of
    that unknown (the pavement the right camera cannot see)."""
    rng = np.random.default_rng(3)
    image = np.clip(100 + rng.normal(0, 2, (30, 100)), 0, 255)
    image[:, 40:60] += contrast
    disp = np.full((30, 100), 5.0, dtype=np.float32) + rng.normal(0, 0.05, (30, 100)).astype(
        np.float32)
    disp[:, 40 - fattened_px: 60 + fattened_px] = 20.0
    disp[:, 40 - fattened_px - occluded_px: 40 - fattened_px] = np.nan
    return disp, np.clip(image, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("occluded_px", [0, 6, 20])
def test_the_pavement_beside_a_pole_that_took_the_poles_disparity_is_dropped(
        occluded_px: int) -> None:
    from wearaid.depth.stereo import fattened

    disp, image = _pole_scene(fattened_px=4, occluded_px=occluded_px, contrast=60)
    out = fattened(disp, image, CONFIG.depth)
    # the four fattened columns each side, every row; the pole and the pavement kept
    assert out[:, 36:40].all() and out[:, 60:64].all()
    assert not out[:, 40:60].any()
    assert not out[:, :36 - occluded_px].any() and not out[:, 64:].any()


def test_no_outline_or_no_depth_edge_no_trim() -> None:
    from wearaid.depth.stereo import fattened

    # A pole the colour of the pavement: where its outline is cannot be told, nothing goes.
    disp, image = _pole_scene(fattened_px=4, occluded_px=6, contrast=0)
    assert not fattened(disp, image, CONFIG.depth).any()
    # A ground sloping away (disparity falling 0.35 px a row, as a 1.65 m high camera with
    # KITTI's baseline sees it), with strong texture edges: a slope is no depth edge.
    rows = np.arange(60, dtype=np.float32)[:, None]
    disp = np.broadcast_to(30.0 - 0.35 * rows, (60, 80)).astype(np.float32).copy()
    stripes = np.where((np.arange(60) // 3) % 2 == 0, 60, 160)[:, None]
    image = np.broadcast_to(stripes, (60, 80)).astype(np.uint8).copy()
    assert not fattened(disp, image, CONFIG.depth).any()
    assert not fattened(disp.T.copy(), image.T.copy(), CONFIG.depth).any()


def test_the_trim_drops_mostly_wrong_matches_at_a_rendered_poles_edges() -> None:
    """The pole walk and the cluttered street through the whole depth stage, with the trim and
    without: of the matches it drops, most were more than a pixel off the rendered truth."""
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    for name, t_s in (("pole", 3.0), ("cluttered_street", 6.5)):
        rendered = renderer_for(load_scenario(name), CONFIG.sim).render(t_s, 0)
        disps = {}
        for reach in (CONFIG.depth.fattening_reach_px, 0):
            stage = DepthStage(rig_calibration(CONFIG.sim),
                               replace(CONFIG.depth, fattening_reach_px=reach))
            disps[reach] = stage.process(rendered.left, rendered.right).disparity
            truth = stage.K[0, 0] * stage.baseline_m / rendered.depth
        kept, untrimmed = disps[CONFIG.depth.fattening_reach_px], disps[0]
        dropped = np.isfinite(untrimmed) & ~np.isfinite(kept) & np.isfinite(truth)
        assert not (np.isfinite(kept) & ~np.isfinite(untrimmed)).any()
        assert dropped.sum() > 300
        wrong = np.abs(untrimmed[dropped] - truth[dropped]) > 1.0
        assert wrong.mean() > 0.6, (name, wrong.mean())
        assert dropped.sum() < 0.05 * np.isfinite(untrimmed).sum()


def test_the_trim_lowers_the_real_pairs_bad_matches(shared_data: Path) -> None:
    """KITTI 000070 and Middlebury's motorcycle: the trim drops more bad matches than good."""
    off = replace(CONFIG, depth=replace(CONFIG.depth, fattening_reach_px=0))
    for on, untrimmed in zip(real_pairs(CONFIG, shared_data), real_pairs(off, shared_data),
                             strict=True):
        bad_on = on["valid_fraction"] * on["bad_pixel_rate"]
        bad_off = untrimmed["valid_fraction"] * untrimmed["bad_pixel_rate"]
        dropped = untrimmed["valid_fraction"] - on["valid_fraction"]
        assert 0 < dropped < 0.05, on["name"]
        # of the matches dropped, the share that were bad (KITTI 0.37, Middlebury 0.59): 8.5 and
        # 5.9 times the pair's own rate
        assert (bad_off - bad_on) / dropped > 3 * untrimmed["bad_pixel_rate"], on["name"]
