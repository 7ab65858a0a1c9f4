"""The opencv camera on real files, recording and replay, the IMU backends, malformed input."""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from wearaid.capture.base import FrameTruth, StereoCamera, StereoFrame
from wearaid.capture.imu import ReplayImu, open_no_imu, open_replay_imu
from wearaid.capture.opencv import OpenCVStereoCamera, open_opencv_camera
from wearaid.capture.record import record_walk
from wearaid.capture.recording import RecordingWriter, read_frames
from wearaid.capture.registry import open_camera, open_imu
from wearaid.capture.replay import RecordingCamera, frames_equal, open_replay_camera
from wearaid.cli import main
from wearaid.config import Config, config_from_mapping
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DataError, DeviceError, EndOfStream

WIDTH, HEIGHT = 64, 48  # per eye
FPS = 10.0


def textured_pairs(n: int, seed: int = 3) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]:
    rng = np.random.default_rng(seed)
    return [
        (
            rng.integers(0, 256, (HEIGHT, WIDTH), dtype=np.uint8),
            rng.integers(0, 256, (HEIGHT, WIDTH), dtype=np.uint8),
        )
        for _ in range(n)
    ]


def write_video(path: Path, frames: list[NDArray[np.uint8]], fps: float = FPS) -> None:
    """A lossless FFV1 video (this OpenCV build writes and reads it back bit-exact)."""
    height, width = frames[0].shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"FFV1"), fps, (width, height))
    assert writer.isOpened(), "this OpenCV cannot write FFV1"
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()


def write_calibration(path: Path, width: int = WIDTH, height: int = HEIGHT) -> Path:
    StereoCalibration.ideal(width, height, 66.0, 0.12).save(path)
    return path


def camera_config(tmp_path: Path, **opencv: Any) -> Config:
    calib = write_calibration(tmp_path / "calib.yaml")
    return config_from_mapping(
        {"camera": {"backend": "opencv", "calibration": str(calib), "opencv": opencv}}
    )


def read_all(camera: StereoCamera) -> list[StereoFrame]:
    frames = []
    while True:
        try:
            frames.append(camera.read())
        except EndOfStream:
            return frames


def assert_same_pairs(
    frames: list[StereoFrame], pairs: list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]
) -> None:
    assert len(frames) == len(pairs)
    for frame, (left, right) in zip(frames, pairs, strict=True):
        assert frame.left.dtype == np.uint8 and frame.left.shape == (HEIGHT, WIDTH)
        np.testing.assert_array_equal(frame.left, left)
        np.testing.assert_array_equal(frame.right, right)


# --- the opencv camera on files: the same VideoCapture path as a device -----------------------


def test_side_by_side_video_is_split_into_exact_grey_halves(tmp_path: Path) -> None:
    pairs = textured_pairs(6)
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in pairs])
    with open_camera(camera_config(tmp_path, source=str(video))) as camera:
        assert isinstance(camera, OpenCVStereoCamera) and camera.side_by_side
        assert camera.calibration.image_size == (WIDTH, HEIGHT)
        frames = read_all(camera)
        with pytest.raises(EndOfStream):
            camera.read()
    assert_same_pairs(frames, pairs)
    assert [f.index for f in frames] == list(range(6))
    # A file's frames carry their media time, not the decode time.
    np.testing.assert_allclose([f.source_t_s for f in frames], np.arange(6) / FPS, atol=1e-6)
    assert all(f.up is None and f.truth is None for f in frames)


def test_swap_eyes_exchanges_the_halves(tmp_path: Path) -> None:
    pairs = textured_pairs(2)
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in pairs])
    with open_camera(camera_config(tmp_path, source=str(video), swap_eyes=True)) as camera:
        frames = read_all(camera)
    assert_same_pairs(frames, [(r, le) for le, r in pairs])


def test_pair_of_image_sequences(tmp_path: Path) -> None:
    pairs = textured_pairs(5)
    for i, (left, right) in enumerate(pairs):
        cv2.imwrite(str(tmp_path / f"left_{i:06d}.png"), left)
        cv2.imwrite(str(tmp_path / f"right_{i:06d}.png"), right)
    config = camera_config(
        tmp_path,
        source=str(tmp_path / "left_%06d.png"),
        right_source=str(tmp_path / "right_%06d.png"),
    )
    with open_camera(config) as camera:
        assert isinstance(camera, OpenCVStereoCamera) and not camera.side_by_side
        frames = read_all(camera)
        assert camera.dropped_pairs == 0 and camera.last_skew_s == 0.0
    assert_same_pairs(frames, pairs)


def test_pairs_further_apart_than_the_skew_bound_are_dropped(tmp_path: Path) -> None:
    pairs = textured_pairs(12)
    write_video(tmp_path / "l.avi", [p[0] for p in pairs], fps=10.0)
    # The right camera runs at twice the rate: its frame k is taken at k/20 s, the left's at
    # k/10 s, so only the first pair is simultaneous.
    write_video(tmp_path / "r.avi", [p[1] for p in pairs], fps=20.0)
    config = camera_config(
        tmp_path,
        source=str(tmp_path / "l.avi"),
        right_source=str(tmp_path / "r.avi"),
        max_skew_s=0.02,
        max_dropped_pairs=4,
    )
    with open_camera(config) as camera:
        assert isinstance(camera, OpenCVStereoCamera)
        first = camera.read()
        np.testing.assert_array_equal(first.left, pairs[0][0])
        with pytest.raises(DeviceError, match=r"out of sync: 4 pairs .*max_skew_s = 0.02"):
            camera.read()
        assert camera.dropped_pairs == 4


def test_calibration_for_another_size_is_refused(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(2)])
    calib = write_calibration(tmp_path / "other.yaml", 320, 240)
    config = config_from_mapping(
        {"camera": {"calibration": str(calib), "opencv": {"source": str(video)}}}
    )
    with pytest.raises(DataError, match=r"camera.calibration: calibrated for 320x240.*64x48"):
        open_opencv_camera(config)


def test_missing_sources_are_device_errors_naming_them(tmp_path: Path) -> None:
    cases = {
        str(tmp_path / "nothing.avi"): "does not exist",
        "/dev/video97": "missing",
        str(tmp_path / "seq_%06d.png"): "cannot open",
    }
    for source, reason in cases.items():
        with pytest.raises(DeviceError, match=reason) as info:
            open_opencv_camera(camera_config(tmp_path, source=source))
        assert repr(source) in str(info.value)
        assert "camera.opencv.source" in str(info.value)
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(1)])
    missing_right = str(tmp_path / "right.avi")
    with pytest.raises(DeviceError, match=r"camera.opencv.right_source: .*right.avi"):
        open_opencv_camera(camera_config(tmp_path, source=str(video), right_source=missing_right))


def test_a_live_source_that_stops_delivering_is_a_device_error(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(2)])
    # The file stands in for a camera that is unplugged after two frames.
    with open_opencv_camera(camera_config(tmp_path, source=str(video)), live=True) as camera:
        camera.read()
        camera.read()
        with pytest.raises(DeviceError, match=r"stopped delivering frames"):
            camera.read()


def test_calibration_is_required_unless_opened_uncalibrated(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(1)])
    config = config_from_mapping({"camera": {"opencv": {"source": str(video)}}})
    with pytest.raises(ConfigError, match=r"camera.calibration: .* got ''"):
        open_opencv_camera(config)
    with open_opencv_camera(config, calibrated=False) as camera:
        assert not camera.is_calibrated
        assert camera.read().left.shape == (HEIGHT, WIDTH)
        with pytest.raises(ConfigError, match="uncalibrated"):
            _ = camera.calibration


def test_fourcc_must_be_four_characters() -> None:
    with pytest.raises(ConfigError, match=r"camera.opencv.fourcc: .* got 'MJPEG'"):
        config_from_mapping({"camera": {"opencv": {"fourcc": "MJPEG"}}})
    config_from_mapping({"camera": {"opencv": {"fourcc": "MJPG"}}})


def test_close_is_safe_twice(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(1)])
    camera = open_opencv_camera(camera_config(tmp_path, source=str(video)))
    camera.close()
    camera.close()
    with pytest.raises(DeviceError, match="closed"):
        camera.read()


# --- recording and replay ----------------------------------------------------------------------


class ScriptedCamera(StereoCamera):
    """A finite camera whose frames carry irregular timestamps, up vectors and truth."""

    def __init__(self, n: int, seed: int = 11) -> None:
        rng = np.random.default_rng(seed)
        self.frames: list[StereoFrame] = []
        t = 0.0
        for i, (left, right) in enumerate(textured_pairs(n, seed)):
            t += 1 / 15 + float(rng.uniform(-1e-3, 1e-3))  # not representable in short decimals
            up = rng.normal(size=3)
            up /= np.linalg.norm(up)
            depth = rng.uniform(0.3, 9.0, (HEIGHT, WIDTH)).astype(np.float32)
            depth[rng.random((HEIGHT, WIDTH)) < 0.1] = np.nan
            truth = FrameTruth(
                depth=depth,
                labels=rng.integers(0, 4, (HEIGHT, WIDTH), dtype=np.uint8),
                planes=rng.integers(-1, 7, (HEIGHT, WIDTH)).astype(np.int32),
                world_from_camera=rng.normal(size=(4, 4)),
                up=up.copy(),
            )
            self.frames.append(StereoFrame(left, right, 100.0 + t, t, i, up, truth))
        self._next = 0
        self._calibration = StereoCalibration.ideal(WIDTH, HEIGHT, 66.0, 0.12)

    @property
    def calibration(self) -> StereoCalibration:
        return self._calibration

    def read(self) -> StereoFrame:
        if self._next >= len(self.frames):
            raise EndOfStream("scripted camera: no more frames")
        self._next += 1
        return self.frames[self._next - 1]


def record_scripted(root: Path, n: int = 8) -> ScriptedCamera:
    camera = ScriptedCamera(n)
    with RecordingWriter(
        root, calibration=camera.calibration, source={"backend": "scripted"}, fps=15.0
    ) as writer:
        summary = record_walk(camera, writer)
    assert summary.frames == n and summary.with_truth == n and summary.with_up == n
    assert summary.ended_by == "end of stream"
    return ScriptedCamera(n)  # a fresh copy of what was recorded


def replay_config(path: Path, realtime: bool = False, **camera: Any) -> Config:
    return config_from_mapping(
        {
            "camera": {"backend": "replay", "replay": {"path": str(path), "realtime": realtime}}
            | camera,
            "imu": {"backend": "none"},
        }
    )


def assert_identical_streams(a: list[StereoFrame], b: list[StereoFrame]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert frames_equal(x, y), f"frame {x.index} differs"


def test_record_then_replay_is_bit_identical(tmp_path: Path) -> None:
    root = tmp_path / "walk"
    original = record_scripted(root)
    with open_camera(replay_config(root)) as camera:
        assert isinstance(camera, RecordingCamera) and len(camera) == 8
        imu = open_replay_imu(replay_config(root), camera=camera)
        assert imu.read() is None  # nothing delivered yet
        replayed = []
        for _ in range(8):
            frame = camera.read()
            sample = imu.read()
            assert sample is not None and frame.up is not None
            assert np.array_equal(sample.up, frame.up)
            replayed.append(frame)
        with pytest.raises(EndOfStream):
            camera.read()
        imu.close()
        imu.close()
        assert camera.calibration.image_size == (WIDTH, HEIGHT)
        assert camera.calibration.baseline_m == 0.12
    assert_identical_streams(replayed, original.frames)
    for x, y in zip(replayed, original.frames, strict=True):
        assert x.source_t_s == y.source_t_s  # exact float equality, not approx
        assert x.up is not None and y.up is not None
        assert x.up.tobytes() == y.up.tobytes()
        assert x.truth is not None and y.truth is not None
        assert x.truth.depth.tobytes() == y.truth.depth.tobytes()  # NaNs included


def test_the_comparison_notices_a_difference(tmp_path: Path) -> None:
    root = tmp_path / "walk"
    original = record_scripted(root, n=2)
    with open_replay_camera(replay_config(root)) as camera:
        frame = camera.read()
    frame.left[0, 0] ^= 1
    assert not frames_equal(frame, original.frames[0])


def test_realtime_replay_keeps_the_recorded_spacing(tmp_path: Path) -> None:
    root = tmp_path / "walk"
    original = record_scripted(root, n=5)
    start = time.monotonic()
    with open_replay_camera(replay_config(root, realtime=True)) as camera:
        frames = read_all(camera)
    elapsed = time.monotonic() - start
    span = original.frames[-1].source_t_s - original.frames[0].source_t_s
    assert len(frames) == 5
    # Each frame leaves no earlier than its recorded time after the first (a lower bound: a busy
    # machine is later; a late frame is followed by a shorter gap, keeping to the schedule).
    delivered = np.array([f.t_s for f in frames]) - frames[0].t_s
    recorded = np.array([f.source_t_s for f in original.frames]) - original.frames[0].source_t_s
    assert np.all(delivered >= recorded - 2e-3)
    assert elapsed >= span - 2e-3


def test_record_command_rerecords_a_replay_bit_identically(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = tmp_path / "first"
    original = record_scripted(first)
    config_path = tmp_path / "replay.yaml"
    config_path.write_text(
        yaml.safe_dump(
            {
                "extends": str(Path(__file__).resolve().parent.parent / "config/default.yaml"),
                "camera": {"backend": "replay", "calibration": "", "replay": {"path": str(first)}},
                # The replayed frames carry their recorded up vectors themselves.
                "imu": {"backend": "none"},
            }
        )
    )
    second = tmp_path / "second"
    status = main(
        ["record", "--out", str(second), "--config", str(config_path), "--fast", "--json"]
    )
    assert status == 0
    out = capsys.readouterr().out
    assert '"frames": 8' in out and '"with_up": 8' in out
    with open_replay_camera(replay_config(second)) as camera:
        assert_identical_streams(read_all(camera), original.frames)
    header = yaml.safe_load((second / "recording.yaml").read_text())
    assert header["frames"] == 8 and header["source"]["backend"] == "replay"
    assert header["calibration"]["T"] == [-0.12, 0.0, 0.0]


def test_record_command_from_a_video_uncalibrated(tmp_path: Path) -> None:
    pairs = textured_pairs(4)
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in pairs])
    config_path = tmp_path / "cam.yaml"
    config_path.write_text(
        yaml.safe_dump({"camera": {"backend": "opencv", "opencv": {"source": str(video)}}})
    )
    out = tmp_path / "rec"
    assert main(["record", "--out", str(out), "--config", str(config_path)]) == 2  # no calib
    assert not out.exists()
    status = main(
        [
            "record",
            "--out",
            str(out),
            "--config",
            str(config_path),
            "--uncalibrated",
            "--frames",
            "3",
        ]
    )
    assert status == 0
    with open_replay_camera(replay_config(out)) as camera:
        frames = read_all(camera)
        with pytest.raises(ConfigError, match="uncalibrated"):
            _ = camera.calibration
    assert_same_pairs(frames, pairs[:3])
    # The recorded folders are what `wearaid calibrate --left --right` takes.
    assert sorted(p.name for p in (out / "left").iterdir())[0] == "000000.png"


def test_record_refuses_a_folder_that_is_not_empty(tmp_path: Path) -> None:
    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "keep.txt").write_text("mine")
    with pytest.raises(DataError, match="not empty"):
        RecordingWriter(tmp_path / "rec", calibration=None, source={}, fps=0.0)


def test_replay_of_a_side_by_side_video_at_a_given_rate(tmp_path: Path) -> None:
    pairs = textured_pairs(4)
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in pairs])
    calib = write_calibration(tmp_path / "calib.yaml")
    config = config_from_mapping(
        {
            "camera": {
                "backend": "replay",
                "calibration": str(calib),
                "replay": {"path": str(video), "realtime": False, "fps": 4.0},
            }
        }
    )
    with open_camera(config) as camera:
        frames = read_all(camera)
    assert_same_pairs(frames, pairs)
    assert [f.source_t_s for f in frames] == [0.0, 0.25, 0.5, 0.75]


def test_replay_of_a_pair_of_image_sequences(tmp_path: Path) -> None:
    pairs = textured_pairs(3)
    for i, (left, right) in enumerate(pairs):
        cv2.imwrite(str(tmp_path / f"l{i:04d}.png"), left)
        cv2.imwrite(str(tmp_path / f"r{i:04d}.png"), right)
    config = config_from_mapping(
        {
            "camera": {
                "backend": "replay",
                "calibration": str(write_calibration(tmp_path / "c.yaml")),
                "replay": {
                    "path": str(tmp_path / "l%04d.png"),
                    "right_path": str(tmp_path / "r%04d.png"),
                    "realtime": False,
                },
            }
        }
    )
    with open_camera(config) as camera:
        assert_same_pairs(read_all(camera), pairs)


def test_video_replay_needs_a_calibration(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(1)])
    with pytest.raises(ConfigError, match=r"camera.calibration: replaying"):
        open_replay_camera(replay_config(video))
    with pytest.raises(ConfigError, match=r"camera.replay.path: .* got ''"):
        open_replay_camera(config_from_mapping({"camera": {"backend": "replay"}}))


# --- malformed recordings ----------------------------------------------------------------------


def rewrite_csv(root: Path, edit: Any) -> None:
    path = root / "frames.csv"
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    edit(rows)
    with path.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)


def open_recording(root: Path) -> RecordingCamera:
    camera = open_replay_camera(replay_config(root))
    assert isinstance(camera, RecordingCamera)
    return camera


def test_malformed_recordings_name_the_file_and_line(tmp_path: Path) -> None:
    def fresh(name: str) -> Path:
        root = tmp_path / name
        record_scripted(root, n=3)
        return root

    root = fresh("bad_number")
    rewrite_csv(root, lambda rows: rows[2].__setitem__(1, "soon"))
    with pytest.raises(DataError, match=r"frames.csv:3: source_t_s: expected a number, got 'soon'"):
        open_recording(root)

    root = fresh("short_row")
    rewrite_csv(root, lambda rows: rows[3].pop())
    with pytest.raises(DataError, match=r"frames.csv:4: expected 9 columns, got 8"):
        open_recording(root)

    root = fresh("bad_header")
    rewrite_csv(root, lambda rows: rows[0].__setitem__(0, "frame"))
    with pytest.raises(DataError, match=r"frames.csv:1: expected the header index,"):
        open_recording(root)

    root = fresh("not_unit")
    rewrite_csv(root, lambda rows: rows[1].__setitem__(5, "3.0"))
    with pytest.raises(DataError, match=r"frames.csv:2: up_x..up_z: expected a unit vector"):
        open_recording(root)

    root = fresh("backwards")
    rewrite_csv(root, lambda rows: rows[3].__setitem__(1, "0.0"))
    with pytest.raises(DataError, match=r"frames.csv:4: source_t_s: expected time not to go"):
        open_recording(root)

    root = fresh("missing_png")
    (root / "right" / "000001.png").unlink()
    with pytest.raises(DataError, match=r"frames.csv:3: right: file .*000001.png' is missing"):
        open_recording(root)

    root = fresh("count")
    rewrite_csv(root, lambda rows: rows.pop())
    with pytest.raises(DataError, match=r"recording.yaml: frames: says 3, but .* has 2 rows"):
        open_recording(root)

    root = fresh("no_header")
    (root / "recording.yaml").unlink()
    with pytest.raises(DataError, match=r"not a recording \(recording.yaml is missing\)"):
        open_recording(root)

    root = fresh("version")
    header = yaml.safe_load((root / "recording.yaml").read_text())
    header["version"] = 99
    (root / "recording.yaml").write_text(yaml.safe_dump(header))
    with pytest.raises(
        DataError, match=r"recording.yaml: version: expected an integer 1..1, got 99"
    ):
        open_recording(root)


def test_malformed_images_and_truth_fail_when_read(tmp_path: Path) -> None:
    root = tmp_path / "size"
    record_scripted(root, n=3)
    cv2.imwrite(str(root / "left" / "000001.png"), np.zeros((10, 10), np.uint8))
    with open_recording(root) as camera:
        camera.read()
        with pytest.raises(DataError, match=r"000001.png: expected 64x48 .* got 10x10 .*:3"):
            camera.read()

    root = tmp_path / "colour"
    record_scripted(root, n=2)
    cv2.imwrite(str(root / "left" / "000000.png"), np.zeros((HEIGHT, WIDTH, 3), np.uint8))
    with open_recording(root) as camera, pytest.raises(DataError, match="8-bit grey PNG"):
        camera.read()

    root = tmp_path / "truth"
    record_scripted(root, n=2)
    np.savez(root / "truth" / "000000.npz", depth=np.zeros((HEIGHT, WIDTH), np.float32))
    with (
        open_recording(root) as camera,
        pytest.raises(DataError, match=r"missing arrays \['labels'"),
    ):
        camera.read()

    root = tmp_path / "garbage"
    record_scripted(root, n=2)
    (root / "left" / "000000.png").write_bytes(b"not a png")
    with open_recording(root) as camera, pytest.raises(DataError, match="cannot read the image"):
        camera.read()


# --- IMU backends ------------------------------------------------------------------------------


def test_imu_backends() -> None:
    config = config_from_mapping({"imu": {"backend": "none"}})
    assert open_imu(config) is None
    assert open_no_imu(config) is None
    with pytest.raises(ConfigError, match="needs the replay camera"):
        open_replay_imu(config)
    with pytest.raises(ConfigError, match="follows a replay camera"):
        ReplayImu(object())


# --- the simulator, recorded and replayed -------------------------------------------------------


def test_recorded_simulated_walk_replays_bit_identically(tmp_path: Path) -> None:
    sim = pytest.importorskip("wearaid.sim.camera", reason="the simulator is not written yet")
    config = config_from_mapping(
        {"camera": {"backend": "sim", "calibration": ""}, "imu": {"backend": "sim"}}
    )

    def sim_walk() -> Any:
        return sim.open_sim_camera(config, scenario="curb_down", realtime=False, duration_s=0.6)

    # The live run: what the pipeline would see, frames plus the IMU's up after each.
    live: list[StereoFrame] = []
    with sim_walk() as camera, open_imu(config, camera=camera) as imu:
        while True:
            try:
                frame = camera.read()
            except EndOfStream:
                break
            sample = imu.read()
            live.append(dataclasses.replace(frame, up=None if sample is None else sample.up))
    assert len(live) >= 9 and all(f.truth is not None and f.up is not None for f in live)
    root = tmp_path / "sim_walk"
    with (
        sim_walk() as camera,
        open_imu(config, camera=camera) as imu,
        RecordingWriter(
            root, calibration=camera.calibration, source={"backend": "sim"}, fps=15.0
        ) as writer,
    ):
        summary = record_walk(camera, writer, imu=imu)
    assert summary.frames == len(live) and summary.with_up == len(live)
    with open_replay_camera(replay_config(root)) as replay:
        replay_imu = open_replay_imu(config, camera=replay)
        replayed = []
        for _ in range(len(live)):
            replayed.append(replay.read())
            sample = replay_imu.read()
            assert sample is not None and np.array_equal(sample.up, replayed[-1].up)
        with pytest.raises(EndOfStream):
            replay.read()
        calib = replay.calibration
    assert calib.rectified and calib.baseline_m == pytest.approx(config.sim.rig.baseline_m)
    assert_identical_streams(replayed, live)


def test_record_command_on_the_simulator(tmp_path: Path) -> None:
    pytest.importorskip("wearaid.sim.camera", reason="the simulator is not written yet")
    sim_yaml = Path(__file__).resolve().parent.parent / "config" / "sim.yaml"
    out = tmp_path / "rec"
    argv = ["record", "--out", str(out), "--config", str(sim_yaml), "--scenario", "curb_down"]
    status = main([*argv, "--duration", "0.4", "--fast"])
    assert status == 0
    header = yaml.safe_load((out / "recording.yaml").read_text())
    assert header["source"] == {"backend": "sim", "imu": "sim", "scenario": "curb_down"}
    assert header["fps"] == 15.0 and header["frames"] == 6  # walk times 0 .. 0.333 s
    with open_replay_camera(replay_config(out)) as camera:
        frames = read_all(camera)
    assert len(frames) == 6
    assert all(f.truth is not None and f.up is not None for f in frames)
    assert [f.source_t_s for f in frames] == [i / 15.0 for i in range(6)]


def test_truth_of_the_wrong_dtype_is_refused_when_recorded(tmp_path: Path) -> None:
    frame = ScriptedCamera(1).frames[0]
    assert frame.truth is not None
    bad = StereoFrame(
        frame.left,
        frame.right,
        frame.t_s,
        frame.source_t_s,
        0,
        frame.up,
        FrameTruth(
            frame.truth.depth.astype(np.float64),
            frame.truth.labels,
            frame.truth.planes,
            frame.truth.world_from_camera,
            frame.truth.up,
        ),
    )
    with (
        RecordingWriter(tmp_path / "rec", calibration=None, source={}, fps=0.0) as writer,
        pytest.raises(DataError, match=r"frame 0: truth.depth: expected float32"),
    ):
        writer.write(bad)


# --- one contract, every camera backend that runs here ---------------------------------------


def _opencv_sbs(tmp_path: Path) -> StereoCamera:
    video = tmp_path / "sbs.avi"
    write_video(video, [np.hstack(p) for p in textured_pairs(4)])
    return open_camera(camera_config(tmp_path, source=str(video)))


def _opencv_pair(tmp_path: Path) -> StereoCamera:
    for i, (left, right) in enumerate(textured_pairs(4)):
        cv2.imwrite(str(tmp_path / f"l{i:03d}.png"), left)
        cv2.imwrite(str(tmp_path / f"r{i:03d}.png"), right)
    return open_camera(
        camera_config(
            tmp_path,
            source=str(tmp_path / "l%03d.png"),
            right_source=str(tmp_path / "r%03d.png"),
        )
    )


def _replay_recording(tmp_path: Path) -> StereoCamera:
    record_scripted(tmp_path / "walk", n=4)
    return open_camera(replay_config(tmp_path / "walk"))


@pytest.mark.parametrize("opener", [_opencv_sbs, _opencv_pair, _replay_recording])
def test_camera_contract(opener: Any, tmp_path: Path) -> None:
    camera = opener(tmp_path)
    with camera:
        size = camera.calibration.image_size
        frames = read_all(camera)
        with pytest.raises(EndOfStream):
            camera.read()
    camera.close()  # a second close is harmless
    assert len(frames) == 4
    assert [f.index for f in frames] == [0, 1, 2, 3]
    for frame in frames:
        assert frame.left.dtype == np.uint8 and frame.left.ndim == 2
        assert frame.left.shape == frame.right.shape == (size[1], size[0])
        assert frame.left.flags["C_CONTIGUOUS"] and frame.right.flags["C_CONTIGUOUS"]
    source_times = [f.source_t_s for f in frames]
    assert source_times == sorted(source_times)


# --- the frame list keeps every float exactly ---------------------------------------------------

_component = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(
    times=st.lists(st.floats(0.0, 1e6, allow_nan=False), min_size=1, max_size=4),
    ups=st.lists(
        st.tuples(_component, _component, _component).filter(
            lambda v: max(abs(c) for c in v) > 1e-3
        ),
        min_size=4,
        max_size=4,
    ),
)
def test_frames_csv_round_trips_floats_exactly(
    times: list[float], ups: list[tuple[float, float, float]]
) -> None:
    import tempfile

    image = np.zeros((2, 3), np.uint8)
    frames = []
    for i, t in enumerate(sorted(times)):
        up = np.array(ups[i], dtype=np.float64)
        up /= np.linalg.norm(up)
        frames.append(StereoFrame(image, image, t, t, i, up))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "rec"
        with RecordingWriter(root, calibration=None, source={}, fps=0.0) as writer:
            for frame in frames:
                writer.write(frame)
        rows = read_frames(root)
    assert len(rows) == len(frames)
    for row, frame in zip(rows, frames, strict=True):
        assert row.source_t_s == frame.source_t_s
        assert row.up is not None and frame.up is not None
        assert row.up.tobytes() == frame.up.tobytes()


def test_a_recording_replays_with_its_own_calibration_unless_told(tmp_path: Path) -> None:
    root = tmp_path / "walk"
    record_scripted(root, n=2)
    other = StereoCalibration.ideal(WIDTH, HEIGHT, 50.0, 0.2)
    other.save(tmp_path / "other.yaml")
    preferred = replay_config(root, calibration=str(tmp_path / "other.yaml"))
    with open_replay_camera(preferred) as camera:
        assert camera.calibration.baseline_m == 0.12  # the recorded one
    overridden = config_from_mapping(
        {
            "camera": {
                "backend": "replay",
                "calibration": str(tmp_path / "other.yaml"),
                "replay": {"path": str(root), "prefer_recorded_calibration": False},
            }
        }
    )
    with open_replay_camera(overridden) as camera:
        assert camera.calibration.baseline_m == 0.2
    # The wearable's default config names a calibration that does not exist here; a recording
    # still replays with its own.
    from wearaid.config import load_config

    default = load_config()
    config = dataclasses.replace(
        default,
        camera=dataclasses.replace(
            default.camera,
            backend="replay",
            replay=dataclasses.replace(default.camera.replay, path=str(root), realtime=False),
        ),
    )
    with open_camera(config) as camera:
        assert camera.calibration.baseline_m == 0.12
        assert len(read_all(camera)) == 2
