"""``wearaid calibrate`` and ``wearaid record``: calibrating the eyepiece and recording walks."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.errors import ConfigError, DataError

_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``wearaid calibrate``, ``wearaid record`` and ``wearaid imu``."""
    cal = sub.add_parser(
        "calibrate",
        help="stereo calibration from chessboard views (two image folders or a side-by-side video)",
        description="Find a chessboard in stereo views, calibrate both cameras and their pose, "
        "check the rectification, and write the calibration as plain YAML.",
    )
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument("--left", metavar="DIR", help="folder of left images (paired by sorted name)")
    src.add_argument("--sbs", metavar="VIDEO", help="side-by-side video (or image sequence)")
    cal.add_argument("--right", metavar="DIR", help="folder of right images (with --left)")
    cal.add_argument(
        "--board", required=True, metavar="COLSxROWS", help="inner corners of the board, e.g. 9x6"
    )
    cal.add_argument(
        "--square", required=True, type=float, metavar="METRES", help="side of one square"
    )
    cal.add_argument("--out", required=True, metavar="FILE", help="the calibration YAML to write")
    cal.add_argument("--config", metavar="PATH", help="config file (camera.calibrate settings)")
    cal.add_argument(
        "--min-views", type=int, metavar="N", help="override camera.calibrate.min_views"
    )
    cal.add_argument(
        "--every",
        type=int,
        metavar="N",
        help="--sbs: use every N-th frame (default camera.calibrate.video_frame_step)",
    )
    cal.add_argument(
        "--fix-intrinsics",
        action="store_true",
        help="keep each camera's own intrinsics in the stereo fit (default: refine jointly)",
    )
    cal.add_argument("--json", action="store_true", help="print the report as JSON")
    cal.set_defaults(func=_calibrate)

    rec = sub.add_parser(
        "record",
        help="record a walk from the configured camera into a replayable folder",
        description="Save both images (lossless PNG), timestamps, the up vector when an IMU "
        "gives one and the simulator's truth, in the layout the replay camera plays.",
    )
    rec.add_argument("--out", required=True, metavar="DIR", help="the recording folder (new)")
    rec.add_argument("--duration", type=float, metavar="S", help="seconds of source time")
    rec.add_argument("--frames", type=int, metavar="N", help="stop after N frames")
    rec.add_argument("--config", metavar="PATH", help="config file (default config/default.yaml)")
    rec.add_argument("--scenario", metavar="NAME", help="sim backend: the scenario to walk")
    rec.add_argument(
        "--uncalibrated",
        action="store_true",
        help="opencv backend: record without a calibration (e.g. chessboard views to calibrate)",
    )
    rec.add_argument(
        "--fast", action="store_true", help="sim and replay: as fast as possible, not in real time"
    )
    rec.add_argument("--json", action="store_true", help="print the summary as JSON")
    rec.set_defaults(func=_record)

    imu = sub.add_parser(
        "imu",
        help="check the configured IMU: the eyepiece's pitch and roll it reads",
        description="Read the configured IMU (imu.backend) for a few seconds and print the "
        "eyepiece's pitch (degrees down) and roll (degrees, right side down) from its up "
        "vector: held level and looking ahead it should read 0 and 0; a wrong "
        "imu.iio.camera_from_imu shows as a large or swapped angle.",
    )
    imu.add_argument("--config", metavar="PATH", help="config file (default config/default.yaml)")
    imu.add_argument("--seconds", type=float, default=3.0, metavar="S",
                     help="how long to read (default 3; --calibrate: seconds of walk, say 30)")
    imu.add_argument(
        "--calibrate", action="store_true",
        help="walk on level ground with the camera running: compare the IMU's up with the "
        "ground's normal and print the corrected imu.iio.camera_from_imu",
    )
    imu.add_argument("--scenario", metavar="NAME",
                     help="--calibrate on the simulated eyepiece: the walk (default sim.scenario)")
    imu.add_argument("--json", action="store_true", help="print the summary as JSON")
    imu.set_defaults(func=_imu)


def _load_config(path: str | None) -> Any:
    from wearaid.config import load_config

    return load_config(Path(path) if path else None)


def _read_grey(path: Path) -> NDArray[np.uint8] | None:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    return None if image is None else np.asarray(image, dtype=np.uint8)


def _folder_views(
    left_dir: Path, right_dir: Path
) -> tuple[list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]], list[str]]:
    """Pairs of images from two folders, by sorted file name; and the unreadable ones."""
    for flag, folder in (("--left", left_dir), ("--right", right_dir)):
        if not folder.is_dir():
            raise ConfigError(f"{flag}: expected a folder of images, got {str(folder)!r}")

    def images(folder: Path) -> list[Path]:
        return sorted(p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)

    lefts, rights = images(left_dir), images(right_dir)
    if len(lefts) != len(rights):
        raise DataError(
            f"calibrate: {len(lefts)} images in {str(left_dir)!r} but {len(rights)} in "
            f"{str(right_dir)!r}; the views are paired by sorted name, so the counts must match"
        )
    views, unreadable = [], []
    for lp, rp in zip(lefts, rights, strict=True):
        name = lp.name if lp.name == rp.name else f"{lp.name}|{rp.name}"
        left, right = _read_grey(lp), _read_grey(rp)
        if left is None or right is None:
            unreadable.append(name)
            continue
        views.append((name, left, right))
    return views, unreadable


def _video_views(
    video: str, step: int, config: Any
) -> list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]]:
    from wearaid.capture.opencv import VideoSource, parse_source
    from wearaid.errors import EndOfStream

    source = VideoSource(parse_source(video), config.camera.opencv, key="--sbs", live=False)
    views = []
    try:
        index = 0
        while True:
            try:
                source.grab()
            except EndOfStream:
                break
            if index % step == 0:
                frame = source.retrieve()
                if frame.shape[1] % 2:
                    raise DataError(
                        f"--sbs: {video!r} is {frame.shape[1]} px wide; an odd width cannot be "
                        f"split into two side-by-side images"
                    )
                half = frame.shape[1] // 2
                views.append(
                    (
                        f"frame {index}",
                        np.ascontiguousarray(frame[:, :half]),
                        np.ascontiguousarray(frame[:, half:]),
                    )
                )
            index += 1
    finally:
        source.close()
    return views


def _fmt(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.3f}"


def _calibrate(args: argparse.Namespace) -> int:
    from wearaid.capture.calibrate import Chessboard, calibrate_stereo

    config = _load_config(args.config)
    settings = config.camera.calibrate
    if args.min_views is not None:
        if args.min_views < 3:
            raise ConfigError(f"--min-views: expected an integer >= 3, got {args.min_views!r}")
        settings = dataclasses.replace(settings, min_views=args.min_views)
    if args.fix_intrinsics:
        settings = dataclasses.replace(settings, refine_intrinsics=False)
    board = Chessboard.parse(args.board, args.square)
    unreadable: list[str] = []
    if args.left is not None:
        if args.right is None:
            raise ConfigError("--right: required with --left")
        views, unreadable = _folder_views(Path(args.left), Path(args.right))
    else:
        if args.right is not None:
            raise ConfigError("--right: only with --left, not with --sbs")
        step = settings.video_frame_step if args.every is None else args.every
        if step < 1:
            raise ConfigError(f"--every: expected an integer >= 1, got {step!r}")
        views = _video_views(args.sbs, step, config)
    print(
        f"calibrate: {len(views)} views, board {board.cols}x{board.rows} inner corners "
        f"of {board.square_m} m",
        file=sys.stderr,
    )
    for name in unreadable:
        print(f"calibrate: {name}: unreadable image, skipped", file=sys.stderr)

    def progress(line: str) -> None:
        print(f"calibrate: {line}", file=sys.stderr)

    result = calibrate_stereo(views, board, settings, progress=progress)
    calib = result.calibration
    rect_note = (
        "refined jointly in the stereo fit"
        if result.refined_intrinsics
        else ("fixed at each camera's own calibration")
    )
    summary = {
        "views": len(views) + len(unreadable),
        "used_views": result.used_views,
        "not_found": [v.name for v in result.views if not v.used],
        "unreadable": unreadable,
        "rms_px": result.rms_px,
        "left_rms_px": result.left_rms_px,
        "right_rms_px": result.right_rms_px,
        "rectified_row_error_rms_px": result.row_error_rms_px,
        "rectified_row_error_max_px": result.row_error_max_px,
        "intrinsics": "refined" if result.refined_intrinsics else "fixed",
        "image_size": list(calib.image_size),
        "focal_px": [
            float(calib.K1[0, 0]),
            float(calib.K1[1, 1]),
            float(calib.K2[0, 0]),
            float(calib.K2[1, 1]),
        ],
        "baseline_m": calib.baseline_m,
        "problems": result.problems,
        "out": None if result.problems else str(args.out),
        "per_view": [
            {
                "name": v.name,
                "found_left": v.found_left,
                "found_right": v.found_right,
                "used": v.used,
                "error_left_px": None if math.isnan(v.error_left_px) else v.error_left_px,
                "error_right_px": None if math.isnan(v.error_right_px) else v.error_right_px,
            }
            for v in result.views
        ],
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        width = max([4, *(len(v.name) for v in result.views)])
        print(f"{'view':<{width}}  left       right      used  err L px  err R px")
        for v in result.views:
            print(
                f"{v.name:<{width}}  {'found' if v.found_left else 'not found':<9}  "
                f"{'found' if v.found_right else 'not found':<9}  {'yes' if v.used else 'no':<4}  "
                f"{_fmt(v.error_left_px):>8}  {_fmt(v.error_right_px):>8}"
            )
        for name in unreadable:
            print(f"{name:<{width}}  unreadable")
        print(f"views used             {result.used_views} of {summary['views']}")
        print(f"stereo RMS error       {result.rms_px:.3f} px (intrinsics {rect_note})")
        print(
            f"per-camera RMS error   left {result.left_rms_px:.3f} px, "
            f"right {result.right_rms_px:.3f} px"
        )
        print(
            f"rectified row error    RMS {result.row_error_rms_px:.3f} px, "
            f"max {result.row_error_max_px:.3f} px"
        )
        print(
            f"focal length           left {calib.K1[0, 0]:.2f} x {calib.K1[1, 1]:.2f} px, "
            f"right {calib.K2[0, 0]:.2f} x {calib.K2[1, 1]:.2f} px"
        )
        print(f"baseline               {calib.baseline_m * 1000:.2f} mm")
    if result.problems:
        for problem in result.problems:
            print(f"wearaid: error: calibrate: {problem}", file=sys.stderr)
        print(f"calibrate: nothing written to {args.out}", file=sys.stderr)
        return 1
    # Validate what is written the way every reader will load it.
    from wearaid.depth.calibration import StereoCalibration

    StereoCalibration.from_mapping(calib.to_mapping(), source="calibrate result")
    calib.save(Path(args.out))
    print(f"calibrate: wrote {args.out}", file=sys.stderr)
    return 0


def _record(args: argparse.Namespace) -> int:
    from wearaid.capture.opencv import OpenCVStereoCamera
    from wearaid.capture.record import record_walk
    from wearaid.capture.recording import RecordingWriter
    from wearaid.capture.registry import open_camera, open_imu
    from wearaid.capture.replay import RecordingCamera

    config = _load_config(args.config)
    backend = config.camera.backend
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration: expected seconds > 0, got {args.duration!r}")
    if args.frames is not None and args.frames < 1:
        raise ConfigError(f"--frames: expected an integer >= 1, got {args.frames!r}")
    if args.scenario is not None and backend != "sim":
        raise ConfigError(
            f"--scenario: only for camera.backend 'sim', the config selects {backend!r}"
        )
    options: dict[str, Any] = {}
    if backend == "sim":
        if args.scenario is not None:
            options["scenario"] = args.scenario
        if args.duration is not None:
            options["duration_s"] = args.duration
        if args.fast:
            options["realtime"] = False
    elif backend == "opencv":
        options["calibrated"] = not args.uncalibrated
    elif backend == "replay":
        options["calibrated"] = not args.uncalibrated
        if args.fast:
            options["realtime"] = False
    camera = open_camera(config, **options)
    try:
        # The sim and replay IMUs ride on their camera (its latest frame's up vector).
        imu_options: dict[str, Any] = (
            {"camera": camera} if config.imu.backend in ("sim", "replay") else {"strict": True})
        imu = open_imu(config, **imu_options)
        try:
            try:
                calibration = camera.calibration
            except ConfigError:
                calibration = None
            fps = 0.0
            source: dict[str, Any] = {"backend": backend, "imu": config.imu.backend}
            if isinstance(camera, OpenCVStereoCamera):
                fps = camera.frame_rate_hz
                source.update(
                    left=config.camera.opencv.source, right=config.camera.opencv.right_source
                )
            elif isinstance(camera, RecordingCamera):
                fps = camera.info.fps
                source["replayed"] = str(camera.root)
            elif backend == "sim":
                fps = float(config.sim.rig.fps)
                source["scenario"] = args.scenario or config.sim.scenario
            elif backend == "replay":
                source["replayed"] = config.camera.replay.path

            def progress(frames: int, span_s: float) -> None:
                if frames % config.camera.record.progress_every_frames == 0:
                    print(f"record: {frames} frames, {span_s:.1f} s", file=sys.stderr)

            with RecordingWriter(
                Path(args.out),
                calibration=calibration,
                source=source,
                fps=fps,
                png_compression=config.camera.record.png_compression,
            ) as writer:
                summary = record_walk(
                    camera,
                    writer,
                    imu=imu,
                    duration_s=args.duration,
                    max_frames=args.frames,
                    progress=progress,
                )
        finally:
            if imu is not None:
                imu.close()
    finally:
        camera.close()
    if args.json:
        print(json.dumps({**dataclasses.asdict(summary), "root": str(summary.root)}, indent=2))
    else:
        print(f"recording        {summary.root}")
        print(f"frames           {summary.frames}")
        print(f"source time      {summary.span_s:.2f} s")
        print(f"wall time        {summary.wall_s:.2f} s")
        print(f"with up vector   {summary.with_up}")
        print(f"with truth       {summary.with_truth}")
        print(f"ended by         {summary.ended_by}")
        print(f"calibration      {'stored' if calibration is not None else 'none'}")
    return 0


def pitch_roll_deg(up: NDArray[np.float64]) -> tuple[float, float]:
    """The eyepiece's pitch (down positive) and roll (right side down positive) from the up
    vector in the camera frame (x right, y down, z forward)."""
    pitch = math.degrees(math.atan2(-float(up[2]), -float(up[1])))
    roll = -math.degrees(math.asin(max(-1.0, min(1.0, float(up[0])))))
    return pitch, roll


def _imu(args: argparse.Namespace) -> int:
    import time

    from wearaid.capture.registry import open_imu
    from wearaid.errors import DeviceError

    config = _load_config(args.config)
    backend = config.imu.backend
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ConfigError(f"--seconds: expected seconds > 0, got {args.seconds!r}")
    if args.calibrate:
        return _imu_calibrate(args, config)
    if args.scenario is not None:
        raise ConfigError("--scenario: only with --calibrate")
    if backend in ("none", "sim", "replay"):
        raise ConfigError(
            f"imu.backend: {backend!r}: no device to check (sim and replay follow their "
            "camera's frames, none has no IMU); set imu.backend: iio and imu.iio.device"
        )
    imu = open_imu(config, strict=True)
    assert imu is not None
    pitches: list[float] = []
    rolls: list[float] = []
    failures: list[str] = []
    end = time.monotonic() + args.seconds
    with imu:
        while time.monotonic() < end:
            try:
                sample = imu.read()
                if sample is None:
                    raise DeviceError("no sample yet")
            except DeviceError as exc:
                failures.append(str(exc))
                print(f"imu: read failed: {exc}", file=sys.stderr)
            else:
                pitch, roll = pitch_roll_deg(sample.up)
                pitches.append(pitch)
                rolls.append(roll)
                print(f"imu: up {np.round(sample.up, 4).tolist()}  pitch {pitch:6.2f} deg  "
                      f"roll {roll:6.2f} deg", file=sys.stderr)
            time.sleep(0.1)

    def spread(values: list[float]) -> dict[str, float]:
        if not values:
            return {"mean": float("nan"), "min": float("nan"), "max": float("nan")}
        return {"mean": float(np.mean(values)), "min": min(values), "max": max(values)}

    report = {"backend": backend, "samples": len(pitches), "failed": len(failures),
              "pitch_deg": spread(pitches), "roll_deg": spread(rolls),
              "last_failure": failures[-1] if failures else ""}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{'':10s}  {'mean':>8s}  {'min':>8s}  {'max':>8s}")
        for key, label in (("pitch_deg", "pitch deg"), ("roll_deg", "roll deg")):
            r = report[key]
            print(f"{label:10s}  {r['mean']:8.2f}  {r['min']:8.2f}  {r['max']:8.2f}")
        print(f"samples {len(pitches)}, failed reads {len(failures)}")
    return 0 if pitches else 1


def _imu_calibrate(args: argparse.Namespace, config: Any) -> int:
    """``wearaid imu --calibrate``: the IMU's up against the ground's normal over a walk."""
    from wearaid.capture.mount import mount_correction
    from wearaid.capture.registry import open_camera, open_imu
    from wearaid.errors import DeviceError, EndOfStream
    from wearaid.evaluate.planes import angle_deg
    from wearaid.pipeline import Pipeline

    if config.imu.backend == "none":
        raise ConfigError("imu.backend: 'none': no IMU to calibrate")
    options: dict[str, Any] = {}
    if config.camera.backend == "sim":
        options = {"scenario": args.scenario, "duration_s": args.seconds, "realtime": False}
    elif args.scenario is not None:
        raise ConfigError(f"--scenario: only for camera.backend 'sim', the config selects "
                          f"{config.camera.backend!r}")
    cluster = config.planes.clustering
    ups: list[NDArray[np.float64]] = []
    grounds: list[NDArray[np.float64]] = []
    read = failed = 0
    with open_camera(config, **options) as camera:
        if camera.calibration is None:
            raise ConfigError("camera.calibration: the camera needs its calibration for depth")
        imu = open_imu(config, **({"strict": True} if config.imu.backend == "iio"
                                  else {"camera": camera}))
        assert imu is not None
        pipeline = Pipeline(camera.calibration, config)
        t0: float | None = None
        try:
            while True:
                try:
                    frame = camera.read()
                except EndOfStream:
                    break
                t0 = frame.source_t_s if t0 is None else t0
                if frame.source_t_s - t0 >= args.seconds:
                    break
                read += 1
                try:
                    sample = imu.read()
                except DeviceError as exc:
                    failed += 1
                    print(f"imu: read failed: {exc}", file=sys.stderr)
                    continue
                if sample is None:
                    failed += 1
                    continue
                model = pipeline.process(frame, sample.up).model
                if model.ground_id < 0:
                    continue
                ground = model.planes[model.ground_id]
                if ground.n_points >= cluster.up_min_plane_points and \
                        angle_deg(ground.normal, sample.up) <= cluster.up_correction_max_deg:
                    ups.append(np.asarray(sample.up, dtype=np.float64))
                    grounds.append(np.asarray(ground.normal, dtype=np.float64))
                if read % 15 == 0:
                    print(f"imu calibrate: {read} frames, {len(ups)} with level ground",
                          file=sys.stderr)
        finally:
            imu.close()
    correction = mount_correction(ups, grounds)
    mount = np.asarray(config.imu.iio.camera_from_imu, dtype=np.float64)
    corrected = correction.rotation @ mount
    mean_up = np.mean(ups, axis=0)
    pitch_imu, roll_imu = pitch_roll_deg(mean_up / np.linalg.norm(mean_up))
    mean_ground = np.mean(grounds, axis=0)
    pitch_g, roll_g = pitch_roll_deg(mean_ground / np.linalg.norm(mean_ground))
    report = {
        "backend": config.imu.backend, "frames_read": read, "frames_used": correction.frames,
        "imu_failures": failed, "angle_deg": correction.angle_deg,
        "rotation_vector_deg": correction.rotation_vector_deg.tolist(),
        "pitch_deg": {"imu": pitch_imu, "ground": pitch_g},
        "roll_deg": {"imu": roll_imu, "ground": roll_g},
        "residual_deg": {"median": float(np.median(correction.residual_deg)),
                         "p95": float(np.percentile(correction.residual_deg, 95))},
        "camera_from_imu": np.round(corrected, 5).tolist(),
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"frames: {read} read, {correction.frames} with level ground near the walker used")
    print(f"{'':10s}  {'imu':>8s}  {'ground':>8s}")
    print(f"{'pitch deg':10s}  {pitch_imu:8.2f}  {pitch_g:8.2f}")
    print(f"{'roll deg':10s}  {roll_imu:8.2f}  {roll_g:8.2f}")
    print(f"the mounting is {correction.angle_deg:.2f} deg off (rotation vector "
          f"{np.round(correction.rotation_vector_deg, 2).tolist()} deg about the camera's x, y, "
          f"z); each frame after correcting: median {report['residual_deg']['median']:.2f}, "
          f"p95 {report['residual_deg']['p95']:.2f} deg")
    if config.imu.backend == "iio":
        rows = ", ".join("[" + ", ".join(f"{v:.5f}" for v in row) + "]" for row in corrected)
        print(f"corrected: imu.iio.camera_from_imu: [{rows}]")
    return 0
