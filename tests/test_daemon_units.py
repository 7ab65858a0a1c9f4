"""The daemon's parts in process: sd_notify, the newest-frame grabber, its config."""

from __future__ import annotations

import logging
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from wearaid.capture.base import Imu, ImuSample, StereoCamera, StereoFrame
from wearaid.config import config_from_mapping
from wearaid.daemon.config import DaemonConfig
from wearaid.daemon.grabber import CameraEvent, CameraState, FrameGrabber
from wearaid.daemon.notify import Notifier, monotonic_usec
from wearaid.daemon.runner import ImuHealth, SightMonitor, _changed_keys, format_summary
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DeviceError, EndOfStream
from wearaid.schema import to_plain

REPO = Path(__file__).resolve().parent.parent


# -- sd_notify ------------------------------------------------------------------------------


def _receiver(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(1.0)
    return sock


def test_notifier_speaks_the_protocol_on_a_path_socket(tmp_path: Path) -> None:
    with _receiver(tmp_path / "n.sock") as sock:
        env = {"NOTIFY_SOCKET": str(tmp_path / "n.sock")}
        notifier = Notifier(env)
        assert "NOTIFY_SOCKET" not in env  # children must not speak for the service
        assert notifier.ready("running")
        assert sock.recv(4096) == b"READY=1\nSTATUS=running"
        before = monotonic_usec()
        assert notifier.reloading()
        fields = dict(f.split("=", 1) for f in sock.recv(4096).decode().split("\n"))
        assert fields["RELOADING"] == "1"
        assert before <= int(fields["MONOTONIC_USEC"]) <= monotonic_usec()
        assert notifier.status("two\nlines")
        assert sock.recv(4096) == b"STATUS=two lines"  # one field stays one line
        notifier.watchdog()
        notifier.stopping()
        assert sock.recv(4096) == b"WATCHDOG=1"
        assert sock.recv(4096) == b"STOPPING=1\nSTATUS=stopping"
        notifier.close()
        notifier.close()
        assert notifier.sent[0] == "READY=1\nSTATUS=running" and len(notifier.sent) == 5


def test_notifier_abstract_socket_and_absent_manager() -> None:
    name = f"wearaid-test-{time.monotonic_ns()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(1.0)
        notifier = Notifier({"NOTIFY_SOCKET": "@" + name})
        assert notifier.watchdog()
        assert sock.recv(64) == b"WATCHDOG=1"
        notifier.close()
    quiet = Notifier({})
    assert not quiet.enabled and not quiet.ready("running") and quiet.sent == []


def test_notifier_never_blocks_on_a_manager_that_stopped_reading(tmp_path: Path) -> None:
    with _receiver(tmp_path / "n.sock"):
        notifier = Notifier({"NOTIFY_SOCKET": str(tmp_path / "n.sock")}, send_timeout_s=0.01)
        results = [notifier.watchdog() for _ in range(300)]
        notifier.close()
    assert any(results) and not all(results)  # the queue filled up; sends gave up, loop went on


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({"WATCHDOG_USEC": "5000000"}, 5.0),
        ({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "1"}, None),  # another process's
        ({"WATCHDOG_USEC": "x"}, None),
        ({}, None),
    ],
)
def test_watchdog_interval_from_the_environment(
    env: dict[str, str], expected: float | None
) -> None:
    assert Notifier(dict(env)).watchdog_s == expected


# -- the grabber ----------------------------------------------------------------------------


class CountingCamera(StereoCamera):
    """Frames as fast as asked, until ``lose_after`` (DeviceError) or ``end_after``."""

    def __init__(self, lose_after: int | None = None, end_after: int | None = None) -> None:
        self._calibration = StereoCalibration.ideal(
            width_px=32, height_px=24, hfov_deg=60.0, baseline_m=0.1
        )
        self.index = 0
        self.lose_after = lose_after
        self.end_after = end_after
        self.closed = 0

    @property
    def calibration(self) -> StereoCalibration:
        return self._calibration

    def read(self) -> StereoFrame:
        if self.lose_after is not None and self.index >= self.lose_after:
            raise DeviceError("unplugged")
        if self.end_after is not None and self.index >= self.end_after:
            raise EndOfStream("done")
        time.sleep(0.002)
        image = np.full((24, 32), self.index % 256, np.uint8)
        frame = StereoFrame(image, image, time.monotonic(), float(self.index), self.index)
        self.index += 1
        return frame

    def close(self) -> None:
        self.closed += 1


class FixedImu(Imu):
    def read(self) -> ImuSample | None:
        return ImuSample(time.monotonic(), np.array([0.0, -1.0, 0.0]))


def _grabber(factory: object, events: list[CameraEvent]) -> FrameGrabber:
    return FrameGrabber(factory, retry_initial_s=0.01, retry_max_s=0.04,  # type: ignore[arg-type]
                        on_event=events.append)  # fmt: skip


def test_grabber_hands_over_only_the_newest_frame_and_counts_drops() -> None:
    camera = CountingCamera(end_after=200)
    events: list[CameraEvent] = []
    grabber = _grabber(lambda: (camera, FixedImu()), events)
    grabber.start()
    taken = []
    while True:
        frame = grabber.take(0.5)
        if frame is None:
            break
        taken.append(frame)
        time.sleep(0.02)  # a slow consumer: about ten frames arrive meanwhile
    assert grabber.stop(2.0)
    indices = [f.index for f in taken]
    assert indices == sorted(set(indices))  # never an older frame after a newer one
    assert indices[-1] == 199  # the last frame read is the one handed over
    assert grabber.frames_read == 200
    assert grabber.frames_dropped == 200 - len(taken)  # each stale frame counted once
    assert grabber.frames_dropped > len(taken)
    assert all(f.up is not None and f.up[1] == -1.0 for f in taken)  # the IMU rode along
    assert [e.state for e in events] == [CameraState.STREAMING, CameraState.ENDED]
    assert camera.closed >= 1


class FlakyImu(Imu):
    """Reads fail from the 5th to the 44th; the others give a level camera's up."""

    def __init__(self) -> None:
        self.reads = 0

    def read(self) -> ImuSample | None:
        self.reads += 1
        if 5 <= self.reads < 45:
            raise DeviceError("i2c: no ack")
        return ImuSample(time.monotonic(), np.array([0.0, -1.0, 0.0]))


def test_grabber_goes_on_without_a_failing_imu_and_logs_it_twice(
    caplog: pytest.LogCaptureFixture,
) -> None:
    camera, imu = CountingCamera(end_after=60), FlakyImu()
    events: list[CameraEvent] = []
    grabber = _grabber(lambda: (camera, imu), events)
    taken: list[StereoFrame] = []
    failing_seen = False
    with caplog.at_level(logging.WARNING, logger="wearaid.daemon.grabber"):
        grabber.start()
        while (frame := grabber.take(0.5)) is not None:
            taken.append(frame)
            failing_seen |= grabber.imu_failing
    assert grabber.stop(2.0)
    assert grabber.frames_read == 60 and grabber.imu_failures == 40
    assert failing_seen and not grabber.imu_failing  # reads came back
    assert any(f.up is None for f in taken) and taken[-1].up is not None
    imu_lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("imu:")]
    assert imu_lines == ["imu: reads failing, up is estimated from the cloud: i2c: no ack",
                         "imu: reads back (40 failed so far)"]  # fmt: skip


def test_grabber_reopens_a_lost_camera_with_backoff() -> None:
    opened: list[float] = []
    events: list[CameraEvent] = []

    def factory() -> tuple[StereoCamera, None]:
        opened.append(time.monotonic())
        if len(opened) in (2, 3, 4):
            raise DeviceError("not there yet")
        return CountingCamera(lose_after=3 if len(opened) == 1 else None), None

    grabber = _grabber(factory, events)
    grabber.start()
    deadline = time.monotonic() + 5.0
    while CameraState.STREAMING not in [e.state for e in events[1:]]:
        assert time.monotonic() < deadline, events
        time.sleep(0.01)
    assert grabber.stop(2.0)
    states = [e.state for e in events]
    assert states[:5] == [CameraState.STREAMING, CameraState.LOST, CameraState.LOST,
                          CameraState.LOST, CameraState.LOST]  # fmt: skip
    assert [e.attempt for e in events[2:5]] == [1, 2, 3]
    assert "not there yet" in events[2].error
    waits = np.diff(opened[:5])
    assert waits[1] >= 0.018 and waits[2] >= 0.035  # 0.01, 0.02, 0.04 s: doubling, capped


def test_grabber_stop_is_prompt_while_retrying() -> None:
    events: list[CameraEvent] = []

    def factory() -> tuple[StereoCamera, None]:
        raise DeviceError("no camera")

    grabber = FrameGrabber(factory, retry_initial_s=5.0, retry_max_s=5.0, on_event=events.append)
    grabber.start()
    while not events:
        time.sleep(0.01)
    assert grabber.stop(1.0)  # it was waiting 5 s to retry: the stop cut the wait
    assert not grabber.alive


# -- config and reporting ----------------------------------------------------------------------


def test_daemon_config_checks_name_the_key() -> None:
    with pytest.raises(ConfigError) as err:
        config_from_mapping({"daemon": {"camera_retry_initial_s": 2.0, "camera_retry_max_s": 1.0}})
    assert any(p.startswith("daemon.camera_retry_max_s:") and "2.0" in p
               for p in err.value.problems)  # fmt: skip
    with pytest.raises(ConfigError) as err:
        config_from_mapping({"daemon": {"frame_wait_s": "soon"}})
    assert err.value.problems[0].startswith("daemon.frame_wait_s:")


def test_shipped_daemon_section_matches_the_defaults() -> None:
    data = yaml.safe_load((REPO / "config" / "default.yaml").read_text(encoding="utf-8"))
    assert data["daemon"] == to_plain(DaemonConfig())


def test_changed_keys_are_dotted_paths() -> None:
    old = {"belt": {"policy": {"max_intensity": 1.0, "near_m": 0.5}}, "cues": {"x": 1}}
    new = {"belt": {"policy": {"max_intensity": 0.5, "near_m": 0.5}}, "cues": {"x": 1, "y": 2}}
    assert _changed_keys(old, new) == ["belt.policy.max_intensity", "cues.y"]
    assert _changed_keys(old, old) == []


def test_human_summary_shows_latency_and_drops() -> None:
    text = format_summary({
        "scenario": "box_obstacle", "hazards_met": {"obstacle": 1}, "cues_given": {"obstacle": 4},
        "announcements": {"system_ready": 1}, "belt_commands": 10,
        "frame_to_cue_ms": {"p50": 104.6, "p99": 107.2, "max": 107.3, "n": 3},
        "frame_to_hazards_ms": {"p50": None, "p99": None, "max": None, "n": 0},
        "frames_processed": 41, "frames_dropped": 9, "frames_skipped_by_source": 11,
        "bad_frames": 0, "degraded_at_end": [],
    })  # fmt: skip
    lines = {line[:24].strip(): line[24:] for line in text.splitlines()}
    assert lines["frame-to-cue latency"].strip() == "p50 105 / p99 107 / max 107 ms (n=3)"
    assert lines["frame-to-hazards"].strip() == "none"
    assert lines["frames dropped (stale)"].strip() == "9"


def test_a_bad_frame_is_logged_and_skipped_and_the_next_one_processed() -> None:
    import dataclasses
    import io
    import json

    from wearaid.capture.registry import open_camera
    from wearaid.config import load_config
    from wearaid.daemon.logs import JsonLines
    from wearaid.daemon.runner import Daemon, RunOptions, check_frame
    from wearaid.errors import DataError
    from wearaid.pipeline import Pipeline

    config = load_config(REPO / "config" / "sim.yaml")
    with open_camera(config, scenario="box_obstacle", realtime=False, duration_s=0.1) as camera:
        good = camera.read()
        calibration = camera.calibration
    truncated = dataclasses.replace(good, index=1, right=good.right[:-3])
    with pytest.raises(DataError, match=r"frame 1: right: expected shape \(240, 320\)"):
        check_frame(truncated, calibration)
    stream = io.StringIO()
    daemon = Daemon(config, RunOptions(config_path=REPO / "config" / "sim.yaml"),
                    log_out=JsonLines(stream), environ={})  # fmt: skip
    daemon._pipeline = Pipeline(calibration, config)
    daemon._process(truncated)
    daemon._process(dataclasses.replace(good, index=2))
    assert daemon.stats.bad_frames == 1 and daemon.stats.frames_processed == 1
    records = [json.loads(line) for line in stream.getvalue().splitlines()]
    bad = [r for r in records if r["event"] == "bad_frame"]
    assert len(bad) == 1 and bad[0]["index"] == 1 and "(240, 320)" in bad[0]["error"]


def test_a_flapping_imu_is_announced_offline_once_and_back_once_it_holds() -> None:
    health = ImuHealth(restored_after_s=2.0)
    # (seconds, reads failing) as the daemon's loop sees them
    timeline = [(0.0, False), (1.0, True), (1.1, True), (1.5, False), (2.0, True),
                (2.4, False), (3.0, False), (4.3, False), (4.4, False), (9.0, False)]
    said = [(t, c) for t, failing in timeline if (c := health.update(failing, t)) is not None]
    # offline at the first failure; the flaps at 1.5 and 2.0 s say nothing; back 2 s after
    # the reads last came back (2.4 s)
    assert said == [(1.0, "imu_offline"), (4.4, "imu_restored")]


def test_the_eyepiece_is_blocked_after_a_second_of_too_little_sight_and_back_after_one_of_enough(
) -> None:
    sight = SightMonitor(min_fraction=0.25, lost_after_s=1.0, restored_fraction=0.4,
                         restored_after_s=1.0)
    # (seconds, the frame's sight) as the daemon sees them: one dark frame at 0.5 s, then a
    # hand from 1.0 s (a frame at 1.6 s sees a little more, still under 0.25), gone at 2.5 s
    timeline = [(0.0, 0.75), (0.5, 0.05), (0.6, 0.74), (1.0, 0.06), (1.6, 0.12), (1.9, 0.05),
                (2.0, 0.04), (2.5, 0.30), (2.6, 0.75), (3.0, 0.75), (3.5, 0.76), (3.6, 0.75)]
    said = [(t, c) for t, s in timeline if (c := sight.update(s, t)) is not None]
    # 0.30 at 2.5 s is above the minimum but under the restored fraction: it neither ends
    # the blocked state nor starts the second of seeing again
    assert said == [(2.0, "blocked"), (3.6, "clear")]
    assert not sight.blocked


def test_a_camera_repeating_its_image_for_a_second_is_frozen_and_moving_at_the_next_new_one(
) -> None:
    from wearaid.daemon.runner import FrozenMonitor

    rng = np.random.default_rng(0)
    pairs = [(rng.integers(0, 255, (4, 6), dtype=np.uint8),
              rng.integers(0, 255, (4, 6), dtype=np.uint8)) for _ in range(3)]
    a, b, c = pairs
    frozen = FrozenMonitor(after_s=1.0)
    # (seconds, pair): a, then b handed over again from 0.1 to 1.3 s, then c; a copy of b
    # repeats it (the same bytes, not the same array)
    timeline = [(0.0, a), (0.1, b), (0.2, (b[0].copy(), b[1].copy())), (0.6, b), (1.0, b),
                (1.1, b), (1.2, b), (1.3, c), (1.4, (c[0], b[1]))]
    seen = [(t, *frozen.update(left, right, t)) for t, (left, right) in timeline]
    assert [t for t, repeat, _ in seen if repeat] == [0.2, 0.6, 1.0, 1.1, 1.2]
    # the same image since 0.1 s: frozen at 1.1 s, moving with the first new pair at 1.3 s;
    # a pair is new when either eye is
    assert [(t, change) for t, _, change in seen if change] == [(1.1, "frozen"), (1.3, "moving")]
    assert not frozen.frozen
