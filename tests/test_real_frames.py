"""Real frames made into labelled frames: a LiDAR's sparse truth (KITTI) labelled from its own
geometry, the road's up, the calibration read, and the KITTI street through `eval planes`;
Middlebury's motorcycle labelled from its dense truth, through `eval planes` too."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
from wearaid.cli import main
from wearaid.config import CONFIG_DIR
from wearaid.errors import DataError
from wearaid.evaluate.frames import (
    ground_up,
    import_kitti_stereo,
    import_middlebury_stereo,
    label_by_neighbours,
    load_labelled_frame,
    read_kitti_calib,
)

CAMERA_HEIGHT_M = 1.65
WALL_Z_M = 12.0


def street_scan(
    tilt_deg: float = 0.0, keep: float = 0.5, noise_m: float = 0.01, seed: int = 0
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """A level camera 1.65 m over a road that meets a wall 12 m ahead, seen as KITTI's LiDAR
    truth sees it: a random ``keep`` of the pixels have a point (its 000070 has 40-55% in the
    road's rows), 1 cm of noise. With ``tilt_deg`` the camera is pitched down by that much.
    Returns the cloud and its true classes (1 road, 2 wall)."""
    height, width, f = 160, 320, 300.0
    u, v = np.meshgrid(np.arange(width) - width / 2 + 0.5, np.arange(height) - height / 2 + 0.5)
    rays = np.stack([u / f, v / f, np.ones_like(u)], axis=-1)
    t = np.radians(tilt_deg)  # the camera pitched down: its rays turned up by t in the world
    rot = np.array([[1, 0, 0], [0, np.cos(t), np.sin(t)], [0, -np.sin(t), np.cos(t)]])
    world = rays @ rot.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s_road = np.where(world[..., 1] > 0, CAMERA_HEIGHT_M / world[..., 1], np.inf)
        s_wall = np.where(world[..., 2] > 0, WALL_Z_M / world[..., 2], np.inf)
    road = s_road < s_wall
    s = np.minimum(s_road, s_wall)
    rng = np.random.default_rng(seed)
    points = (rays * s[..., None] + rng.normal(0.0, noise_m, rays.shape)).astype(np.float32)
    truth = np.where(road, LABEL_HORIZONTAL, LABEL_VERTICAL).astype(np.uint8)
    points[rng.random((height, width)) > keep] = np.nan
    return points, truth


def test_sparse_scan_lines_are_labelled_from_their_neighbours() -> None:
    points, truth = street_scan()
    up = np.array([0.0, -1.0, 0.0])
    labels = label_by_neighbours(points, up)
    seen = np.isfinite(points).all(axis=2)
    labelled = labels > 0
    # Most of the sparse points get a label (0.78 measured), nearly all of them right.
    assert labelled[seen].mean() > 0.7
    assert (labels[labelled] == truth[labelled]).mean() > 0.995
    for cls in (LABEL_HORIZONTAL, LABEL_VERTICAL):
        assert (labels[seen & (truth == cls)] == cls).mean() > 0.75
    # Where the road meets the wall the neighbourhood is no plane: left unlabelled.
    edge = np.zeros_like(seen)
    edge[:-2] |= truth[2:] != truth[:-2]
    edge[2:] |= truth[:-2] != truth[2:]
    assert labelled[edge & seen].mean() < 0.5


def test_one_scan_line_alone_is_no_surface() -> None:
    """A single line of points fits any plane through it: it must stay unlabelled."""
    points, _ = street_scan(keep=1.0)
    lone = np.full_like(points, np.nan)
    lone[120] = points[120]  # one row of road, nothing above or below it
    labels = label_by_neighbours(lone, np.array([0.0, -1.0, 0.0]))
    assert np.isfinite(lone).all(axis=2).sum() > 300
    assert (labels > 0).sum() == 0


def test_ground_up_finds_the_road_and_the_camera_height() -> None:
    points, _ = street_scan(tilt_deg=3.0)
    up, height = ground_up(points, first_row=100)
    t = np.radians(3.0)
    truth = np.array([0.0, -np.cos(t), -np.sin(t)])  # the world's up, pitched camera
    assert np.degrees(np.arccos(np.clip(up @ truth, -1, 1))) < 0.3
    assert height == pytest.approx(CAMERA_HEIGHT_M, abs=0.01)


def test_ground_up_refuses_a_plane_that_is_no_road() -> None:
    points, _ = street_scan()
    wall_only = points.copy()
    wall_only[100:] = np.nan  # the rows below hold only the wall
    with pytest.raises(DataError, match="no road there"):
        ground_up(wall_only, first_row=0)


def test_kitti_calibration_errors_name_the_key(tmp_path: Path) -> None:
    good = tmp_path / "good.txt"
    good.write_text("P0: 700 0 600 0 0 700 180 0 0 0 1 0\nP1: 700 0 600 -378 0 700 180 0 0 0 1 0\n")
    K, baseline = read_kitti_calib(good)
    assert K[0, 0] == 700.0 and K[1, 2] == 180.0
    assert baseline == pytest.approx(0.54)
    short = tmp_path / "short.txt"
    short.write_text("P0: 700 0 600 0 0 700 180 0 0 0 1 0\nP1: 700 0 600\n")
    with pytest.raises(DataError, match="P1: expected 12 numbers, got '700 0 600'"):
        read_kitti_calib(short)
    missing = tmp_path / "missing.txt"
    missing.write_text("P0: 700 0 600 0 0 700 180 0 0 0 1 0\n")
    with pytest.raises(DataError, match="P1: missing"):
        read_kitti_calib(missing)


def test_import_kitti_names_a_folder_that_is_not_kitti(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["frames", "import-kitti", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    assert "no image_0/*_10.png" in capsys.readouterr().err


def test_kitti_street_through_eval_planes(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """KITTI 2012 000070 (a real street, real stereo): labelled from its LiDAR, scored through
    our own depth stage at the car rig's range (config/kitti.yaml)."""
    paths = import_kitti_stereo(shared_data / "kitti2012_000070", tmp_path)
    assert [p.name for p in paths] == ["kitti_000070.npz"]
    frame = load_labelled_frame(paths[0])
    assert frame.labels is not None and frame.up is not None and frame.points is None
    assert frame.baseline_m == pytest.approx(0.537, abs=0.001)
    # KITTI's cameras are level and 1.65 m up: the road's up is within a few degrees of -y.
    assert np.degrees(np.arccos(-frame.up[1])) < 4.0
    assert (frame.labels == LABEL_HORIZONTAL).sum() > 30000
    assert (frame.labels == LABEL_VERTICAL).sum() > 30000
    assert main(["eval", "planes", str(paths[0]), "--config",
                 str(CONFIG_DIR / "kitti.yaml"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    scored = report["frames"][0]
    assert scored["tensor_voting"]["scored_points"] > 20000
    assert scored["ransac"]["misclassification"] < 0.1
    assert scored["tensor_voting"]["misclassification"] < 0.07


def test_import_middlebury_names_a_folder_that_is_not_middleburys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["frames", "import-middlebury", str(tmp_path), "--out",
                 str(tmp_path / "o")]) == 1
    assert "no motorcycle_left.png" in capsys.readouterr().err


def test_middlebury_motorcycle_through_eval_planes(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Middlebury's motorcycle (an indoor pair, dense truth) at 370x250: labelled from its
    truth, the floor's up, scored through our own depth stage (config/middlebury.yaml)."""
    paths = import_middlebury_stereo(shared_data / "middlebury2014_motorcycle", tmp_path)
    frame = load_labelled_frame(paths[0])
    assert frame.left is not None and frame.left.shape == (250, 370)
    assert frame.labels is not None and frame.up is not None and frame.points is None
    # the camera looks about 15 degrees down at the floor
    assert 10.0 < np.degrees(np.arccos(-frame.up[1])) < 20.0
    assert (frame.labels == LABEL_HORIZONTAL).sum() > 20000  # the floor, the seat
    assert (frame.labels == LABEL_VERTICAL).sum() > 25000  # the back wall, shelves, the bike
    assert main(["eval", "planes", str(paths[0]), "--config",
                 str(CONFIG_DIR / "middlebury.yaml"), "--json"]) == 0
    scored = json.loads(capsys.readouterr().out)["frames"][0]
    assert scored["tensor_voting"]["scored_points"] > 40000
    assert scored["ransac"]["misclassification"] < 0.12
    assert scored["tensor_voting"]["misclassification"] < 0.1
