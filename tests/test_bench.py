"""wearaid bench: the report's structure and sane numbers (speed itself is never asserted)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from wearaid.bench.config import PeerConfig
from wearaid.bench.daemon import daemon_latency, find_latency, run_parser
from wearaid.bench.peer import class_of_normal, open3d_problem, segment_plane_labels
from wearaid.bench.speed import (
    BENCH_STAGES,
    config_at,
    frame_plan,
    median_p95,
    parse_resolution,
    rig_disparities,
)
from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_OTHER, LABEL_VERTICAL
from wearaid.cli import main
from wearaid.config import CONFIG_DIR, load_config
from wearaid.errors import ConfigError, DataError
from wearaid.evaluate.planes import misclassification
from wearaid.planes.config import ClusterConfig

UP = np.array([0.0, -1.0, 0.0])  # camera level: up is -y in OpenCV's frame


def _json_out(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict[str, object]:
    status = main(argv)
    out = capsys.readouterr().out
    assert status == 0
    report: dict[str, object] = json.loads(out)
    return report


def test_speed_report_has_every_stage_with_sane_numbers(
    capsys: pytest.CaptureFixture[str],
) -> None:
    report = _json_out(
        capsys,
        [
            "bench",
            "--resolution",
            "160x120",
            "--frames",
            "3",
            "--scenarios",
            "step_up",
            "box_obstacle",
            "--json",
        ],
    )
    runs = report["runs"]
    assert isinstance(runs, list) and len(runs) == 1
    run = runs[0]
    assert run["resolution"] == [160, 120]
    assert run["frames"] == 3
    assert run["num_disparities"] == 32  # 64 at 320 px, scaled with the width
    assert list(run["stages_ms"]) == list(BENCH_STAGES)
    for stage, figures in run["stages_ms"].items():
        assert set(figures) == {"median", "p95"}, stage
        assert 0.0 <= figures["median"] <= figures["p95"] < 60_000.0, stage
    total = run["total_ms"]
    assert 0.0 < total["median"] <= total["p95"]
    # the total holds every stage: it is at least the largest stage's median
    assert total["median"] >= max(f["median"] for f in run["stages_ms"].values())
    assert total["median"] >= run["pipeline_total_ms"]["median"]
    assert math.isclose(run["fps"], 1000.0 / total["median"], rel_tol=1e-9)
    assert 0.0 < run["cpu_ms"]["median"] <= run["cpu_ms"]["p95"]
    # a Python process with numpy, OpenCV and numba: tens to hundreds of MB, never zero
    assert 30.0 < run["peak_rss_mb"] < 8000.0
    assert len(run["warmup_ms"]) == 2
    assert report["scenarios"] == ["step_up", "box_obstacle"]
    assert report["machine"]["cpus"] >= 1
    assert isinstance(report["machine"]["source"]["changed"], list)


def test_speed_table_is_readable(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["bench", "--resolution", "160x120", "--frames", "1", "--scenarios", "flat_sidewalk"])
        == 0
    )
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["stage", "(ms)", "160x120", "median", "160x120", "p95"]
    stage_rows = [line.split()[0] for line in lines[2 : 2 + len(BENCH_STAGES) + 1]]
    assert stage_rows == [*BENCH_STAGES, "total"]
    assert "machine: " in out


def test_resolution_parsing_and_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert parse_resolution("640x480") == (640, 480)
    assert parse_resolution(" 320X240 ") == (320, 240)
    with pytest.raises(ConfigError, match=r"--resolution: expected WIDTHxHEIGHT.*'640by480'"):
        parse_resolution("640by480")
    assert main(["bench", "--resolution", "640by480"]) == 2
    assert "640by480" in capsys.readouterr().err


def test_frames_out_of_range_is_a_config_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--frames", "0", "--resolution", "160x120"]) == 2
    err = capsys.readouterr().err
    assert "bench.frames" in err and "0" in err


def test_config_at_scales_the_disparity_range_with_the_width() -> None:
    config = load_config(CONFIG_DIR / "sim.yaml")
    assert config.sim.rig.width_px == 320 and config.depth.num_disparities == 0  # automatic
    assert rig_disparities(config) == 64
    vga = config_at(config, 640, 480)
    assert (vga.sim.rig.width_px, vga.sim.rig.height_px) == (640, 480)
    # a 640 px pair is matched at 320 px (depth.process_width_px): the same 64 px there
    assert config.depth.process_width_px == 320 and rig_disparities(vga) == 64
    native = replace(config, depth=replace(config.depth, process_width_px=0))
    assert rig_disparities(config_at(native, 640, 480)) == 128
    assert rig_disparities(config_at(config, 200, 150)) == 48  # 40 rounded up to a multiple of 16
    # An explicit range is scaled with the width of the cloud.
    fixed = replace(config, depth=replace(config.depth, num_disparities=64))
    assert config_at(fixed, 640, 480).depth.num_disparities == 64
    fixed_native = replace(fixed, depth=replace(fixed.depth, process_width_px=0))
    assert config_at(fixed_native, 640, 480).depth.num_disparities == 128
    assert config_at(fixed, 200, 150).depth.num_disparities == 48
    assert config_at(config, 320, 240).depth == config.depth
    # nothing else changes
    assert vga.planes == config.planes and vga.sim.rig.hfov_deg == config.sim.rig.hfov_deg


def test_frame_plan_shares_frames_evenly() -> None:
    assert frame_plan(["a", "b", "c"], 5) == [("a", 2), ("b", 2), ("c", 1)]
    assert frame_plan(["a", "b", "c"], 2) == [("a", 1), ("b", 1)]
    with pytest.raises(ConfigError, match="--scenarios"):
        frame_plan([], 4)


def test_median_p95_of_known_values() -> None:
    figures = median_p95(float(v) for v in range(1, 101))
    assert figures["median"] == pytest.approx(50.5)
    assert figures["p95"] == pytest.approx(95.05)
    assert all(math.isnan(v) for v in median_p95([]).values())


def test_planes_are_classified_with_our_thresholds() -> None:
    cluster = ClusterConfig()
    assert (cluster.horizontal_max_deg, cluster.vertical_min_deg) == (20.0, 70.0)

    def tilted(deg: float) -> np.ndarray:
        rad = np.radians(deg)
        return np.array([0.0, -np.cos(rad), np.sin(rad)])

    assert class_of_normal(tilted(0.0), UP, cluster) == LABEL_HORIZONTAL
    assert class_of_normal(-tilted(19.0), UP, cluster) == LABEL_HORIZONTAL  # either sign
    assert class_of_normal(tilted(21.0), UP, cluster) == LABEL_OTHER
    assert class_of_normal(tilted(69.0), UP, cluster) == LABEL_OTHER
    assert class_of_normal(tilted(71.0), UP, cluster) == LABEL_VERTICAL
    assert class_of_normal(3.0 * tilted(90.0), UP, cluster) == LABEL_VERTICAL  # any length
    with pytest.raises(DataError, match="normal"):
        class_of_normal(np.zeros(3), UP, cluster)


def _ground_and_wall() -> tuple[np.ndarray, np.ndarray]:
    """An organized (60, 80, 3) cloud: ground 1.5 m below a level camera, a wall at 4 m."""
    rng = np.random.default_rng(0)
    height, width = 60, 80
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x_dir = (u - width / 2) / 60.0
    y_dir = (v - height / 2 + 0.5) / 60.0
    points = np.full((height, width, 3), np.nan, dtype=np.float32)
    labels = np.zeros((height, width), dtype=np.uint8)
    with np.errstate(divide="ignore"):
        z_ground = np.where(y_dir > 0, 1.5 / y_dir, np.inf)
    on_ground = z_ground < 4.0
    z = np.where(on_ground, z_ground, 4.0)
    points[..., 0] = x_dir * z
    points[..., 1] = y_dir * z
    points[..., 2] = z + rng.normal(0.0, 0.003, z.shape)
    labels[on_ground] = LABEL_HORIZONTAL
    labels[~on_ground] = LABEL_VERTICAL
    points[0, :10] = np.nan  # unknown pixels are not scored
    return points, labels


@pytest.mark.skipif(open3d_problem() is not None, reason=str(open3d_problem()))
def test_open3d_segment_plane_labels_ground_and_wall() -> None:
    points, labels = _ground_and_wall()
    predicted, planes = segment_plane_labels(points, UP, PeerConfig(), ClusterConfig())
    assert predicted.shape == labels.shape and predicted.dtype == np.uint8
    assert planes == 2
    mis, n = misclassification(predicted, labels, points)
    assert n == labels.size - 10
    assert mis < 0.02
    assert np.all(predicted[0, :10] == 0)


@pytest.mark.skipif(open3d_problem() is not None, reason=str(open3d_problem()))
def test_peer_report_on_one_rendered_frame(capsys: pytest.CaptureFixture[str]) -> None:
    report = _json_out(
        capsys, ["bench", "--peer", "--peer-scenarios", "step_up", "--peer-times", "2.8", "--json"]
    )
    peer = report["peer"]
    assert peer["available"] is True
    methods = ["ransac", "tensor_voting", "open3d_segment_plane", "open3d_planar_patches"]
    assert peer["methods"] == methods
    assert [f["name"] for f in peer["frames"]] == ["step_up@2.8s"]
    for method in methods:
        entry = peer["frames"][0][method]
        assert 0.0 <= entry["misclassification"] <= 1.0, method
        assert entry["ms"] > 0.0 and entry["scored_points"] > 1000, method
        assert peer["summary"][method]["mean"] == entry["misclassification"]
    # every method scored the same points of the same cloud
    assert len({peer["frames"][0][m]["scored_points"] for m in methods}) == 1
    assert "runs" not in report


def test_peer_skips_cleanly_without_open3d(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "open3d", None)  # `import open3d` now fails
    report = _json_out(capsys, ["bench", "--peer", "--json"])
    assert report == {"peer": {"available": False, "reason": open3d_problem()}}
    assert "open3d is not installed" in str(open3d_problem())
    assert main(["bench", "--peer"]) == 0
    assert "peer comparison: skipped (open3d is not installed" in capsys.readouterr().out


def test_latency_is_found_in_a_daemon_summary() -> None:
    summary = {
        "frames": 150,
        "stages_ms": {"total": {"p50": 30.0, "p99": 50.0, "max": 60.0}},
        "latency": {
            "frame_to_cue_ms": {"p50_ms": 41.0, "p99_ms": 77.5, "max_ms": 90.0, "count": 12}
        },
    }
    assert find_latency(summary) == {"p50": 41.0, "p99": 77.5, "max": 90.0, "count": 12.0}
    assert find_latency({"frame_to_cue_latency_ms": {"p50": 1, "p99": 2, "max": 3}}) == {
        "p50": 1.0,
        "p99": 2.0,
        "max": 3.0,
    }
    assert find_latency({"latency": {"p50": 1.0}}) is None  # p99 and max missing
    assert find_latency({"stages_ms": {"p50": 1, "p99": 2, "max": 3}}) is None  # not latency


@pytest.mark.skipif(run_parser() is not None, reason="`wearaid run` exists: see benchmarks/run")
def test_daemon_latency_is_reported_unavailable_without_the_daemon() -> None:
    messages: list[str] = []
    report = daemon_latency(CONFIG_DIR / "sim.yaml", "curb_down", 2.0, messages.append)
    assert report["available"] is False
    assert "`wearaid run`" in report["reason"] and "not registered" in report["reason"]
    assert "p99_ms" not in report


@pytest.mark.slow
@pytest.mark.skipif(run_parser() is None, reason="`wearaid run` (the daemon) is not registered")
def test_daemon_latency_comes_from_the_daemons_summary(tmp_path: Path) -> None:
    messages: list[str] = []
    report = daemon_latency(
        CONFIG_DIR / "sim.yaml", "box_obstacle", 3.0, messages.append, out_dir=tmp_path
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert messages and "run --out" in messages[0]
    if not report["available"]:  # a walk without a cue has no latency, and says so
        assert summary["frame_to_cue_ms"]["n"] == 0
        assert "no cue" in report["reason"]
        return
    cue = summary["frame_to_cue_ms"]
    assert (report["p50_ms"], report["p99_ms"], report["max_ms"]) == (
        cue["p50"],
        cue["p99"],
        cue["max"],
    )
    assert 0.0 < report["p50_ms"] <= report["p99_ms"] <= report["max_ms"]
    assert report["cues"] == cue["n"] >= 1
