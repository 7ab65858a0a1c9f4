"""The daemon in process when the eyepiece's cable comes loose mid-walk and is plugged back.

The camera is the simulated eyepiece behind a wrapper that raises DeviceError after some
frames, as a USB camera does when unplugged; the daemon is given it through its constructor
(``camera_opener``). Sound goes to the ``wav`` sink and the belt is the emulator.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from wearaid.capture.base import StereoCamera, StereoFrame
from wearaid.capture.registry import open_camera
from wearaid.config import Config, load_config
from wearaid.daemon.logs import JsonLines
from wearaid.daemon.runner import Daemon, RunOptions
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import DeviceError

REPO = Path(__file__).resolve().parent.parent


class LooseEyepiece(StereoCamera):
    """The simulated eyepiece, unplugged after ``lose_after`` frames (None: never)."""

    def __init__(self, inner: StereoCamera, lose_after: int | None) -> None:
        self.inner = inner
        self.lose_after = lose_after
        self.frames = 0

    @property
    def calibration(self) -> StereoCalibration:
        return self.inner.calibration

    def read(self) -> StereoFrame:
        if self.lose_after is not None and self.frames >= self.lose_after:
            raise DeviceError("eyepiece: the USB device went away")
        frame = self.inner.read()
        self.frames += 1
        return frame

    def close(self) -> None:
        self.inner.close()


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def _run(config: Config, config_path: Path, out: Path,
         opener: Callable[[Config], StereoCamera]) -> tuple[Daemon, list[dict[str, Any]]]:
    """The daemon run to the camera's end in process; it and its log's records."""
    log = io.StringIO()
    daemon = Daemon(config, RunOptions(config_path=config_path, out_dir=out),
                    log_out=JsonLines(log), environ={}, camera_opener=opener)  # fmt: skip
    assert daemon.run() == 0
    return daemon, [json.loads(line) for line in log.getvalue().splitlines()]


def test_camera_lost_mid_walk_is_announced_retried_and_restored(tmp_path: Path) -> None:
    config_path = tmp_path / "wearaid.yaml"
    config_path.write_text(
        f"extends: {REPO / 'config' / 'sim.yaml'}\n"
        "imu: {backend: none}\n"
        "daemon: {camera_retry_initial_s: 0.1, camera_retry_max_s: 0.2, "
        "annotate_every_frames: 0}\n",
        encoding="utf-8",
    )
    config = load_config(config_path)
    opened: list[float] = []

    def opener(cfg: Config) -> StereoCamera:
        opened.append(time.monotonic())
        if len(opened) == 1:
            walk = open_camera(cfg, scenario="box_obstacle", duration_s=4.0)
            return LooseEyepiece(walk, lose_after=12)
        if len(opened) in (2, 3):
            raise DeviceError("eyepiece: no such device")
        # plugged back: a short walk, whose end ends the run
        return LooseEyepiece(open_camera(cfg, scenario="box_obstacle", duration_s=1.5), None)

    out = tmp_path / "out"
    daemon, records = _run(config, config_path, out, opener)
    lost = [r for r in records if r["event"] == "camera_lost"]
    assert [r["attempt"] for r in lost] == [0, 1, 2]
    assert "went away" in lost[0]["error"] and "no such device" in lost[1]["error"]
    assert len(opened) == 4
    assert opened[3] - opened[2] >= 0.18  # backoff doubled from 0.1 s to 0.2 s
    names = [r["event"] for r in records]
    assert names.count("camera_streaming") == 2
    assert names.count("vision_offline") == 1 and names.count("vision_restored") == 1
    t_offline = next(r["t_s"] for r in records if r["event"] == "vision_offline")
    t_restored = next(r["t_s"] for r in records if r["event"] == "vision_restored")

    events = _jsonl(out / "events.jsonl")
    status = [e["status"] for e in events if e["event"] == "status"]
    assert status == ["system_ready", "vision_offline", "vision_restored"]
    heard = [r["key"] for r in _jsonl(out / "cues.jsonl") if r["event"] == "start"]
    assert "vision_offline" in heard and "vision_restored" in heard
    # the belt's vision-offline pattern: every motor, while the eyepiece was away
    belt = _jsonl(out / "belt.jsonl")
    assert any(all(m == 128 for m in e["motors"]) for e in belt
               if t_offline - 0.05 <= e["t"] <= t_restored)  # fmt: skip
    # frames flowed again: the first eyepiece gave 12 frames (one of them the warm-up)
    assert daemon.stats.frames_processed > 12
    assert daemon.final_summary is not None and daemon.final_summary["degraded_at_end"] == []


class KnockedEyepiece(StereoCamera):
    """The simulated eyepiece whose right camera is knocked 1.5 degrees (a roll) between two
    frame counts, then seated again: its images are resampled as that camera would see them."""

    def __init__(self, inner: StereoCamera, knocked: range) -> None:
        self.inner = inner
        self.knocked = knocked
        self.frames = 0
        K = inner.calibration.K1
        a = math.radians(1.5)
        roll = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                         [0.0, 0.0, 1.0]])
        self.warp = K @ roll @ np.linalg.inv(K)

    @property
    def calibration(self) -> StereoCalibration:
        return self.inner.calibration

    def read(self) -> StereoFrame:
        frame = self.inner.read()
        self.frames += 1
        if self.frames - 1 not in self.knocked:
            return frame
        h, w = frame.right.shape
        right = np.asarray(cv2.warpPerspective(
            frame.right, self.warp, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE), dtype=np.uint8)
        return dataclasses.replace(frame, right=right)

    def close(self) -> None:
        self.inner.close()


def test_a_rig_knocked_mid_walk_goes_offline_and_comes_back_when_seated(tmp_path: Path) -> None:
    """Knocked at frame 20 and seated again at frame 50, measured every 5 frames and judged on
    the median of 3: vision goes offline (announced, the belt's pattern, nothing cued from the
    misaligned depth), and comes back after the seating."""
    config_path = tmp_path / "wearaid.yaml"
    config_path.write_text(
        f"extends: {REPO / 'config' / 'sim.yaml'}\n"
        "imu: {backend: none}\n"
        "depth: {align_every_frames: 5, align_history: 3}\n"
        "sim: {realtime: false}\n"
        "daemon: {annotate_every_frames: 0}\n",
        encoding="utf-8",
    )
    config = load_config(config_path)

    def opener(cfg: Config) -> StereoCamera:
        return KnockedEyepiece(open_camera(cfg, scenario="flat_sidewalk", duration_s=6.0),
                               knocked=range(20, 50))

    out = tmp_path / "out"
    daemon, records = _run(config, config_path, out, opener)
    names = [r["event"] for r in records]
    assert names.count("camera_misaligned") == 1 and names.count("camera_realigned") == 1
    knocked = next(r for r in records if r["event"] == "camera_misaligned")
    assert knocked["roll_deg"] == pytest.approx(1.5, abs=0.1)
    assert names.index("camera_misaligned") < names.index("vision_offline") \
        < names.index("camera_realigned") < names.index("vision_restored")
    events = _jsonl(out / "events.jsonl")
    status = [e["status"] for e in events if e["event"] == "status"]
    assert status == ["system_ready", "vision_offline", "vision_restored"]
    t_offline = next(r["t_s"] for r in records if r["event"] == "vision_offline")
    t_restored = next(r["t_s"] for r in records if r["event"] == "vision_restored")
    cued = [e for e in events if e["event"] == "cue" and e.get("reason") == "cue"]
    assert not any(t_offline < e["t_s"] < t_restored for e in cued)
    belt = _jsonl(out / "belt.jsonl")
    assert any(all(m == 128 for m in e["motors"]) for e in belt
               if t_offline - 0.05 <= e["t"] <= t_restored)  # fmt: skip
    assert daemon.final_summary is not None and daemon.final_summary["degraded_at_end"] == []
