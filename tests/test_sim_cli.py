"""``wearaid sim list / render / walk`` through the real command line entry point."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from wearaid.cli import main
from wearaid.sim.scenario import builtin_scenario_names


def _config(tmp_path: Path) -> Path:
    path = tmp_path / "sim.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "camera": {"backend": "sim"},
                "imu": {"backend": "sim"},
                "sim": {"rig": {"width_px": 160, "height_px": 120, "fps": 5.0}},
            }
        ),
        encoding="utf-8",
    )
    return path


def test_list_prints_every_scenario_with_its_description(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["sim", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(builtin_scenario_names()) >= 12
    assert all(len(line.split(None, 1)) == 2 for line in lines)
    assert any(line.startswith("curb_down_oblique ") and "20 degrees" in line for line in lines)


def test_render_writes_the_labelled_frame_and_previews(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    status = main(
        ["sim", "render", "curb_down", "--time", "1.5", "--out", str(out),
         "--config", str(_config(tmp_path)), "--seed", "4"]
    )  # fmt: skip
    assert status == 0
    frame = np.load(out / "curb_down_t1.50.npz")
    keys = {"left", "right", "points", "depth", "labels", "planes", "up", "up_true", "K",
            "world_from_camera"}  # fmt: skip
    assert keys <= set(frame.files)
    assert frame["left"].shape == frame["right"].shape == (120, 160)
    assert frame["left"].dtype == np.uint8
    assert frame["points"].shape == (120, 160, 3) and frame["points"].dtype == np.float32
    assert frame["depth"].dtype == np.float32 and frame["labels"].dtype == np.uint8
    assert frame["planes"].dtype == np.int32 and frame["K"].shape == (3, 3)
    assert frame["up"].shape == (3,) and frame["world_from_camera"].shape == (4, 4)
    # the depth stage's points agree with the truth where both exist
    z, truth = frame["points"][..., 2], frame["depth"]
    both = np.isfinite(z) & np.isfinite(truth) & (truth < 3.0)
    assert both.sum() > 500
    assert float(np.median(np.abs(z[both] - truth[both]))) < 0.1
    for name in ("left", "right", "labels", "depth"):
        assert (out / f"curb_down_t1.50_{name}.png").stat().st_size > 100
    assert "curb_down_t1.50.npz" in capsys.readouterr().out


def test_a_wide_rig_writes_its_frame_at_the_clouds_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 320x240 rig matched at 160 px wide (depth.process_width_px): the frame file holds
    the reduced pair, the cloud, its intrinsics and the truth sampled on the cloud's grid, so
    that `eval planes` scores it like any frame."""
    config = tmp_path / "wide.yaml"
    config.write_text(yaml.safe_dump({
        "camera": {"backend": "sim"}, "imu": {"backend": "sim"},
        "sim": {"rig": {"width_px": 320, "height_px": 240, "fps": 5.0}},
        "depth": {"process_width_px": 160},
    }), encoding="utf-8")
    out = tmp_path / "frame"
    assert main(["sim", "render", "curb_down", "--time", "1.5", "--out", str(out),
                 "--config", str(config)]) == 0
    frame = np.load(out / "curb_down_t1.50.npz")
    for key in ("left", "right", "depth", "labels", "planes"):
        assert frame[key].shape == (120, 160), key
    assert frame["points"].shape == (120, 160, 3)
    assert frame["K"][0, 0] == pytest.approx(0.5 * 160 / np.tan(np.radians(33.0)), rel=1e-3)
    z, truth = frame["points"][..., 2], frame["depth"]
    both = np.isfinite(z) & np.isfinite(truth) & (truth < 3.0)
    assert both.sum() > 2000
    assert float(np.median(np.abs(z[both] - truth[both]))) < 0.1
    capsys.readouterr()
    assert main(["eval", "planes", str(out / "curb_down_t1.50.npz"), "--json"]) == 0
    scored = json.loads(capsys.readouterr().out)["frames"][0]["tensor_voting"]
    assert scored["misclassification"] < 0.05  # measured 0.0004


def test_render_rejects_a_time_outside_the_walk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        ["sim", "render", "pole", "--time", "99", "--out", str(tmp_path),
         "--config", str(_config(tmp_path))]
    )  # fmt: skip
    assert status == 2
    assert "--time: expected 0..8 s" in capsys.readouterr().err


def test_walk_renders_every_nth_frame_with_a_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "walk"
    status = main(
        ["sim", "walk", "box_obstacle", "--out", str(out), "--every", "10",
         "--config", str(_config(tmp_path)), "--json"]
    )  # fmt: skip
    assert status == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert [row["frame"] for row in report["frames"]] == [0, 10, 20, 30, 40]
    assert report["summary"]["frames"] == 5
    assert sorted(p.name for p in out.glob("*.npz")) == [
        f"box_obstacle_f{i:04d}.npz" for i in (0, 10, 20, 30, 40)
    ]
    distances = [row["nearest_distance_m"] for row in report["frames"]]
    assert distances[0] > distances[1]  # approaching the crate
    assert "frame 5/5" in captured.err


def test_bench_times_every_nth_frame_of_each_walk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        ["sim", "bench", "pole", "ramp", "--every", "20", "--config", str(_config(tmp_path)),
         "--json"]
    )  # fmt: skip
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    # 8 s and 9 s walks at 5 fps: frames 0, 20 and 40 of each
    assert [(r["scenario"], r["frames"]) for r in report["scenarios"]] == [("pole", 3), ("ramp", 3)]
    assert report["overall"]["frames"] == 6 and report["overall"]["size"] == "160x120"
    assert 0 < report["overall"]["median_ms"] <= report["overall"]["p90_ms"]
