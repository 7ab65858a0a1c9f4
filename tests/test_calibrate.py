"""Stereo calibration recovers a known, distorted stereo camera from rendered chessboards."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from wearaid.capture.calibrate import CalibrationResult, Chessboard, calibrate_stereo
from wearaid.capture.config import CalibrateConfig
from wearaid.cli import main
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DataError

WIDTH, HEIGHT = 480, 360
SUPERSAMPLE = 3  # sub-pixel samples per axis: the anti-aliasing of the rendered board
BOARD = Chessboard(cols=9, rows=6, square_m=0.03)
BLACK, WHITE, BACKGROUND = 35.0, 215.0, 110.0
NOISE_SIGMA = 2.0


@dataclass(frozen=True)
class TrueRig:
    """The known stereo camera the views are rendered through."""

    K1: NDArray[np.float64]
    D1: NDArray[np.float64]
    K2: NDArray[np.float64]
    D2: NDArray[np.float64]
    R: NDArray[np.float64]
    T: NDArray[np.float64]


def true_rig() -> TrueRig:
    K1 = np.array([[410.0, 0.0, 243.0], [0.0, 408.0, 176.0], [0.0, 0.0, 1.0]])
    K2 = np.array([[404.0, 0.0, 236.0], [0.0, 403.0, 183.0], [0.0, 0.0, 1.0]])
    D1 = np.array([-0.28, 0.09, 0.0008, -0.0006, 0.0])
    D2 = np.array([-0.25, 0.07, -0.0005, 0.0007, 0.0])
    R, _ = cv2.Rodrigues(np.array([0.008, -0.015, 0.004]))
    T = np.array([-0.12, 0.0015, 0.001])
    return TrueRig(K1, D1, K2, D2, np.asarray(R, np.float64), T)


def pixel_rays(K: NDArray[np.float64], D: NDArray[np.float64]) -> NDArray[np.float64]:
    """(HEIGHT*S, WIDTH*S, 2) normalized undistorted coordinates of every sub-pixel sample."""
    offsets = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    us = (np.arange(WIDTH)[:, None] + offsets[None, :]).ravel()
    vs = (np.arange(HEIGHT)[:, None] + offsets[None, :]).ravel()
    grid = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    norm = np.asarray(cv2.undistortPoints(grid, K, D, None, None, None, criteria), np.float64)
    # The renderer is only as exact as this inversion: check it against the forward model.
    sample = slice(None, None, 101)
    flat = norm.reshape(-1, 2)[sample]
    xyz = np.concatenate([flat, np.ones((len(flat), 1))], axis=1)
    back, _ = cv2.projectPoints(xyz, np.zeros(3), np.zeros(3), K, D)
    assert np.max(np.abs(back.reshape(-1, 2) - grid.reshape(-1, 2)[sample])) < 0.01
    return norm.reshape(len(vs), len(us), 2)


def render(
    rays: NDArray[np.float64],
    board_R: NDArray[np.float64],
    board_t: NDArray[np.float64],
    rng: np.random.Generator,
) -> NDArray[np.uint8]:
    """The chessboard at pose (board_R, board_t) in this camera's frame, anti-aliased, noisy."""
    d = np.concatenate([rays, np.ones((*rays.shape[:2], 1))], axis=-1)
    normal = board_R[:, 2]
    depth = (normal @ board_t) / (d @ normal)
    points = d * depth[..., None] - board_t
    local = points @ board_R  # board coordinates: x along cols, y along rows
    x, y = local[..., 0] / BOARD.square_m, local[..., 1] / BOARD.square_m
    on_squares = (x >= -1) & (x < BOARD.cols) & (y >= -1) & (y < BOARD.rows)
    on_board = (x >= -2) & (x < BOARD.cols + 1) & (y >= -2) & (y < BOARD.rows + 1)
    dark = (np.floor(x).astype(np.int64) + np.floor(y).astype(np.int64)) % 2 == 0
    value = np.where(on_board, WHITE, BACKGROUND)
    value = np.where(on_squares & dark, BLACK, value)
    value = np.where(depth > 0, value, BACKGROUND)
    image = value.reshape(HEIGHT, SUPERSAMPLE, WIDTH, SUPERSAMPLE).mean(axis=(1, 3))
    image = image + rng.normal(0.0, NOISE_SIGMA, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def board_poses(
    n: int, rng: np.random.Generator
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Varied poses of the board in the left camera's frame, spread over the image."""
    poses = []
    centre = np.array([BOARD.cols - 1, BOARD.rows - 1, 0.0]) * BOARD.square_m / 2
    for i in range(n):
        angles = np.radians([rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-20, 20)])
        Rb, _ = cv2.Rodrigues(angles)
        distance = rng.uniform(0.55, 0.8)
        # Walk the board's centre around the image so the distortion at the edges is seen.
        phase = 2 * math.pi * i / n
        target = np.array([0.08 * math.cos(phase), 0.06 * math.sin(phase), distance])
        target[0] += 0.06  # between the two cameras, so both see it whole
        t = target - Rb @ centre
        poses.append((np.asarray(Rb, np.float64), t))
    return poses


def render_views(n: int, seed: int = 7) -> list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]]:
    rig = true_rig()
    rng = np.random.default_rng(seed)
    rays_left, rays_right = pixel_rays(rig.K1, rig.D1), pixel_rays(rig.K2, rig.D2)
    views = []
    for i, (Rb, tb) in enumerate(board_poses(n, rng)):
        left = render(rays_left, Rb, tb, rng)
        right = render(rays_right, rig.R @ Rb, rig.R @ tb + rig.T, rng)
        views.append((f"view{i:02d}", left, right))
    return views


@pytest.fixture(scope="module")
def views() -> list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]]:
    return render_views(12)


@pytest.fixture(scope="module")
def result(views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]]) -> CalibrationResult:
    return calibrate_stereo(views, BOARD, CalibrateConfig())


def test_recovers_focal_length_baseline_and_low_rms(result: CalibrationResult) -> None:
    rig = true_rig()
    calib = result.calibration
    assert result.used_views == 12
    for K_est, K_true in ((calib.K1, rig.K1), (calib.K2, rig.K2)):
        for axis in (0, 1):
            error = abs(K_est[axis, axis] - K_true[axis, axis]) / K_true[axis, axis]
            assert error < 0.01, (K_est[axis, axis], K_true[axis, axis])
    baseline_true = float(np.linalg.norm(rig.T))
    assert abs(calib.baseline_m - baseline_true) / baseline_true < 0.01
    assert result.rms_px < 0.5
    assert calib.rms_px == pytest.approx(result.rms_px)
    assert result.row_error_rms_px < 0.5
    assert result.problems == []
    # The distortion is really modelled, not absorbed elsewhere: k1 recovered to 10 %.
    assert calib.D1[0] == pytest.approx(rig.D1[0], rel=0.1)
    assert calib.D2[0] == pytest.approx(rig.D2[0], rel=0.1)


def test_per_view_report_lists_errors(result: CalibrationResult) -> None:
    assert len(result.views) == 12
    for view in result.views:
        assert view.used
        assert 0.0 < view.error_left_px < 1.0
        assert 0.0 < view.error_right_px < 1.0


def test_views_without_the_board_are_listed_not_fatal(
    views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]],
) -> None:
    blank = np.full((HEIGHT, WIDTH), int(BACKGROUND), np.uint8)
    mixed = [*views[:10], ("blank_left", blank, views[10][2]), ("blank_both", blank, blank)]
    out = calibrate_stereo(mixed, BOARD, CalibrateConfig())
    names = {v.name: v for v in out.views}
    assert out.used_views == 10
    assert not names["blank_left"].used and names["blank_left"].found_right
    assert not names["blank_both"].found_left and not names["blank_both"].found_right
    assert math.isnan(names["blank_both"].error_left_px)


def test_too_few_views_is_a_clear_error(
    views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]],
) -> None:
    with pytest.raises(DataError, match=r"only 5 of 5 views.*min_views = 8"):
        calibrate_stereo(views[:5], BOARD, CalibrateConfig())


def test_board_parsing_names_the_flag() -> None:
    assert Chessboard.parse("9x6", 0.03) == BOARD
    with pytest.raises(ConfigError, match=r"--board: .* got '9-6'"):
        Chessboard.parse("9-6", 0.03)
    with pytest.raises(ConfigError, match=r"--square: .* got 0.0"):
        Chessboard.parse("9x6", 0.0)


def test_calibrate_command_writes_plain_yaml(
    views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    left_dir, right_dir = tmp_path / "left", tmp_path / "right"
    left_dir.mkdir()
    right_dir.mkdir()
    for i, (_, left, right) in enumerate(views):
        cv2.imwrite(str(left_dir / f"{i:06d}.png"), left)
        cv2.imwrite(str(right_dir / f"{i:06d}.png"), right)
    blank = np.full((HEIGHT, WIDTH), int(BACKGROUND), np.uint8)
    cv2.imwrite(str(left_dir / "000099.png"), blank)
    cv2.imwrite(str(right_dir / "000099.png"), blank)
    out = tmp_path / "calib.yaml"
    status = main(
        [
            "calibrate",
            "--left",
            str(left_dir),
            "--right",
            str(right_dir),
            "--board",
            "9x6",
            "--square",
            "0.03",
            "--out",
            str(out),
        ]
    )
    assert status == 0
    calib = StereoCalibration.load(out)
    assert calib.image_size == (WIDTH, HEIGHT)
    assert calib.rms_px is not None and calib.rms_px < 0.5
    assert abs(calib.baseline_m - 0.12) / 0.12 < 0.01
    text = out.read_text()
    assert "!!" not in text and "%YAML" not in text  # plain YAML, no OpenCV/python tags
    report = capsys.readouterr().out
    assert "000099.png" in report and "not found" in report
    assert "RMS" in report


def test_calibrate_command_from_side_by_side_video(
    views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    video = tmp_path / "boards.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"FFV1"), 5.0, (2 * WIDTH, HEIGHT))
    assert writer.isOpened()
    for _, left, right in views:
        writer.write(cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_GRAY2BGR))
    writer.release()
    out = tmp_path / "calib.yaml"
    argv = ["calibrate", "--sbs", str(video), "--every", "1", "--board", "9x6"]
    status = main([*argv, "--square", "0.03", "--out", str(out), "--json", "--fix-intrinsics"])
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert report["intrinsics"] == "fixed" and report["used_views"] == 12
    assert report["rms_px"] < 0.5 and len(report["per_view"]) == 12
    calib = StereoCalibration.load(out)
    assert abs(calib.K1[0, 0] - 410.0) / 410.0 < 0.01
    assert abs(calib.baseline_m - 0.12) / 0.12 < 0.01


def test_calibrate_command_too_few_views_exits_with_error(
    views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    left_dir, right_dir = tmp_path / "l", tmp_path / "r"
    left_dir.mkdir()
    right_dir.mkdir()
    for i, (_, left, right) in enumerate(views[:4]):
        cv2.imwrite(str(left_dir / f"{i}.png"), left)
        cv2.imwrite(str(right_dir / f"{i}.png"), right)
    out = tmp_path / "calib.yaml"
    status = main(
        [
            "calibrate",
            "--left",
            str(left_dir),
            "--right",
            str(right_dir),
            "--board",
            "9x6",
            "--square",
            "0.03",
            "--out",
            str(out),
        ]
    )
    assert status == 1
    assert not out.exists()
    assert "min_views" in capsys.readouterr().err
