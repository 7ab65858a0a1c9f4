"""The on-disk layout of a recorded walk, written by ``wearaid record``, read by ``replay``.

A recording is a folder::

    DIR/recording.yaml     format, version, image_size, fps, source, calibration, frames, ...
    DIR/frames.csv         one row per frame (header first), see CSV_COLUMNS
    DIR/left/000000.png    the left grey image, 8-bit PNG (lossless)
    DIR/right/000000.png   the right grey image
    DIR/truth/000000.npz   optional: the simulator's truth (depth, labels, planes,
                           world_from_camera, up) so a replay can be evaluated

``frames.csv`` columns: ``index`` (0, 1, ...), ``source_t_s`` (the source's clock: walk time of
the simulator, device time of a camera), ``capture_t_s`` (host monotonic time since the first
frame), ``left``, ``right`` (image paths relative to DIR), ``up_x, up_y, up_z`` (the unit
gravity-up vector in the camera frame, empty without an IMU), ``truth`` (relative path of the
truth file, or empty). Floats are written with Python's ``repr``, which reads back to the same
float64, so a replay delivers bit-identical timestamps and up vectors.
"""

from __future__ import annotations

import csv
import datetime
import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from wearaid.capture.base import FrameTruth, StereoFrame
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import DataError

#: The ``format`` value of recording.yaml.
RECORDING_FORMAT = "wearaid-recording"
#: The version this code writes; it reads versions up to it.
RECORDING_VERSION = 1
#: The columns of frames.csv, in order.
CSV_COLUMNS = (
    "index",
    "source_t_s",
    "capture_t_s",
    "left",
    "right",
    "up_x",
    "up_y",
    "up_z",
    "truth",
)
_TRUTH_KEYS = ("depth", "labels", "planes", "world_from_camera", "up")
_UNIT_TOLERANCE = 1e-3  # a recorded up vector must be unit to this (it was one when written)


@dataclass(frozen=True)
class RecordingInfo:
    """The header of a recording (recording.yaml).

    Attributes
    ----------
    image_size : (width, height) of each eye's images, pixels
    fps : the nominal frame rate of the source, Hz (0 when unknown)
    source : what was recorded (backend, scenario, sources), free-form
    calibration : the camera's calibration at recording time, or None (uncalibrated views)
    frames : the number of frames, or None when the recording was cut short
    """

    version: int
    image_size: tuple[int, int]
    fps: float
    source: dict[str, Any]
    calibration: StereoCalibration | None
    frames: int | None
    created: str


@dataclass(frozen=True)
class RecordedFrame:
    """One row of frames.csv.

    Attributes
    ----------
    left, right : paths relative to the recording folder
    up : (3,) float64 or None
    truth : relative path of the truth .npz, or None
    line : the row's line number in frames.csv (for error messages)
    """

    index: int
    source_t_s: float
    capture_t_s: float
    left: str
    right: str
    up: NDArray[np.float64] | None
    truth: str | None
    line: int


def _yaml_path(root: Path) -> Path:
    return root / "recording.yaml"


def _csv_path(root: Path) -> Path:
    return root / "frames.csv"


class RecordingWriter:
    """Writes a recording folder frame by frame.

    Parameters
    ----------
    root : the folder; created, and must be empty if it exists
    calibration : the camera's calibration, or None
    source : free-form description of what is recorded (backend, scenario, ...)
    fps : nominal frame rate of the source, Hz (0 when unknown)
    png_compression : zlib level 0..9 (every level is lossless)
    """

    def __init__(
        self,
        root: Path,
        *,
        calibration: StereoCalibration | None,
        source: dict[str, Any],
        fps: float,
        png_compression: int = 1,
    ) -> None:
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise DataError(f"{root}: the output folder exists and is not empty")
        self.root = root
        self.frames = 0
        self._calibration = calibration
        self._source = dict(source)
        self._fps = float(fps)
        self._png_params = [cv2.IMWRITE_PNG_COMPRESSION, int(png_compression)]
        self._image_size: tuple[int, int] | None = None
        self._first_t_s: float | None = None
        self._created = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        for sub in ("left", "right"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        self._csv_file: TextIO | None = _csv_path(root).open("w", encoding="utf-8", newline="")
        self._csv = csv.writer(self._csv_file, lineterminator="\n")
        self._csv.writerow(CSV_COLUMNS)
        self._write_header(complete=False)

    def _write_header(self, complete: bool) -> None:
        size = self._image_size
        header = {
            "format": RECORDING_FORMAT,
            "version": RECORDING_VERSION,
            "created": self._created,
            "image_size": None if size is None else [size[0], size[1]],
            "fps": self._fps,
            "frames": self.frames if complete else None,
            "source": self._source,
            "calibration": None if self._calibration is None else self._calibration.to_mapping(),
        }
        text = yaml.safe_dump(header, sort_keys=False)
        tmp = self.root / "recording.yaml.tmp"
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(_yaml_path(self.root))

    def write(self, frame: StereoFrame, up: NDArray[np.float64] | None = None) -> None:
        """Append one frame (its images, timestamps, up vector and any truth).

        Parameters
        ----------
        frame : the frame as read from the camera
        up : (3,) float64 gravity-up in the camera frame from an IMU; default ``frame.up``
        """
        if self._csv_file is None:
            raise DataError(f"{self.root}: the recording is closed")
        size = (int(frame.left.shape[1]), int(frame.left.shape[0]))
        if self._image_size is None:
            self._image_size = size
            self._write_header(complete=False)
        if frame.left.shape != frame.right.shape or size != self._image_size:
            raise DataError(
                f"{self.root}: frame {frame.index}: images of {frame.left.shape} and "
                f"{frame.right.shape}, the recording's are {self._image_size}"
            )
        name = f"{self.frames:06d}"
        left_rel, right_rel = f"left/{name}.png", f"right/{name}.png"
        for rel, image in ((left_rel, frame.left), (right_rel, frame.right)):
            if image.dtype != np.uint8 or image.ndim != 2:
                raise DataError(
                    f"{self.root}: frame {frame.index}: expected (H, W) uint8 grey images, "
                    f"got {image.dtype} {image.shape}"
                )
            if not cv2.imwrite(str(self.root / rel), image, self._png_params):
                raise DataError(f"{self.root / rel}: cannot write the image")
        truth_rel = ""
        if frame.truth is not None:
            truth_rel = f"truth/{name}.npz"
            (self.root / "truth").mkdir(exist_ok=True)
            t = frame.truth
            _check_truth(t, size, f"{self.root}: frame {frame.index}: truth")
            np.savez_compressed(
                self.root / truth_rel,
                depth=t.depth,
                labels=t.labels,
                planes=t.planes,
                world_from_camera=t.world_from_camera,
                up=t.up,
            )
        up_vec = frame.up if up is None else up
        up_cells = ["", "", ""] if up_vec is None else [repr(float(v)) for v in up_vec]
        if self._first_t_s is None:
            self._first_t_s = frame.t_s
        self._csv.writerow(
            [
                str(self.frames),
                repr(float(frame.source_t_s)),
                repr(float(frame.t_s - self._first_t_s)),
                left_rel,
                right_rel,
                *up_cells,
                truth_rel,
            ]
        )
        self._csv_file.flush()
        self.frames += 1

    def close(self) -> None:
        """Finish the recording (frame count in recording.yaml); safe to call twice."""
        if self._csv_file is None:
            return
        self._csv_file.close()
        self._csv_file = None
        self._write_header(complete=True)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_recording(path: Path) -> bool:
    """True when ``path`` is a folder holding a recording.yaml."""
    return path.is_dir() and _yaml_path(path).is_file()


def read_info(root: Path) -> RecordingInfo:
    """Read and validate recording.yaml.

    Raises
    ------
    DataError
        Naming the file and the bad key.
    """
    path = _yaml_path(root)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DataError(f"{path}: cannot read the recording header: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise DataError(f"{path}: invalid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a mapping, got {data!r}")
    if data.get("format") != RECORDING_FORMAT:
        raise DataError(
            f"{path}: format: expected {RECORDING_FORMAT!r}, got {data.get('format')!r}"
        )
    version = data.get("version")
    if (
        not isinstance(version, int)
        or isinstance(version, bool)
        or not 1 <= version <= RECORDING_VERSION
    ):
        raise DataError(
            f"{path}: version: expected an integer 1..{RECORDING_VERSION}, got {version!r}"
        )
    size = data.get("image_size")
    if (
        not isinstance(size, list)
        or len(size) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
    ):
        raise DataError(f"{path}: image_size: expected [width, height] in pixels, got {size!r}")
    fps = data.get("fps", 0.0)
    if (
        not isinstance(fps, int | float)
        or isinstance(fps, bool)
        or not math.isfinite(fps)
        or fps < 0
    ):
        raise DataError(f"{path}: fps: expected a number >= 0, got {fps!r}")
    frames = data.get("frames")
    if frames is not None and (
        not isinstance(frames, int) or isinstance(frames, bool) or frames < 0
    ):
        raise DataError(f"{path}: frames: expected an integer >= 0 or null, got {frames!r}")
    source = data.get("source") or {}
    if not isinstance(source, dict):
        raise DataError(f"{path}: source: expected a mapping, got {source!r}")
    calib_data = data.get("calibration")
    calibration = (
        None
        if calib_data is None
        else StereoCalibration.from_mapping(calib_data, source=f"{path}: calibration")
    )
    if calibration is not None and tuple(calibration.image_size) != (size[0], size[1]):
        raise DataError(
            f"{path}: calibration.image_size {list(calibration.image_size)} differs from the "
            f"recording's image_size {size}"
        )
    return RecordingInfo(
        version=version,
        image_size=(size[0], size[1]),
        fps=float(fps),
        source=source,
        calibration=calibration,
        frames=frames,
        created=str(data.get("created", "")),
    )


def _float_cell(path: Path, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DataError(f"{path}:{line}: {column}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise DataError(f"{path}:{line}: {column}: expected a finite number, got {text!r}")
    return value


def _relative_cell(root: Path, path: Path, line: int, column: str, text: str) -> str:
    rel = Path(text)
    if not text or rel.is_absolute() or ".." in rel.parts:
        raise DataError(
            f"{path}:{line}: {column}: expected a path inside the recording, got {text!r}"
        )
    if not (root / rel).is_file():
        raise DataError(f"{path}:{line}: {column}: file {str(root / rel)!r} is missing")
    return text


def read_frames(root: Path) -> list[RecordedFrame]:
    """Read and validate frames.csv (every row; images are checked when read).

    Raises
    ------
    DataError
        Naming the file, the line and the bad column.
    """
    path = _csv_path(root)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataError(f"{path}: cannot read the frame list: {exc.strerror or exc}") from exc
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows or tuple(rows[0]) != CSV_COLUMNS:
        got = rows[0] if rows else []
        raise DataError(f"{path}:1: expected the header {','.join(CSV_COLUMNS)}, got {got!r}")
    frames: list[RecordedFrame] = []
    previous_t = -math.inf
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(CSV_COLUMNS):
            raise DataError(
                f"{path}:{line}: expected {len(CSV_COLUMNS)} columns, got {len(row)}: {row!r}"
            )
        cells = dict(zip(CSV_COLUMNS, row, strict=True))
        if cells["index"] != str(len(frames)):
            raise DataError(f"{path}:{line}: index: expected {len(frames)}, got {cells['index']!r}")
        source_t = _float_cell(path, line, "source_t_s", cells["source_t_s"])
        if source_t < previous_t:
            raise DataError(
                f"{path}:{line}: source_t_s: expected time not to go backwards, got "
                f"{source_t!r} after {previous_t!r}"
            )
        previous_t = source_t
        capture_t = _float_cell(path, line, "capture_t_s", cells["capture_t_s"])
        up_text = [cells["up_x"], cells["up_y"], cells["up_z"]]
        up: NDArray[np.float64] | None = None
        if any(up_text):
            up = np.array(
                [
                    _float_cell(path, line, c, t)
                    for c, t in zip(("up_x", "up_y", "up_z"), up_text, strict=True)
                ],
                dtype=np.float64,
            )
            norm = float(np.linalg.norm(up))
            if abs(norm - 1.0) > _UNIT_TOLERANCE:
                raise DataError(
                    f"{path}:{line}: up_x..up_z: expected a unit vector, got length {norm:.6g}"
                )
        truth = cells["truth"] or None
        frames.append(
            RecordedFrame(
                index=len(frames),
                source_t_s=source_t,
                capture_t_s=capture_t,
                left=_relative_cell(root, path, line, "left", cells["left"]),
                right=_relative_cell(root, path, line, "right", cells["right"]),
                up=up,
                truth=None if truth is None else _relative_cell(root, path, line, "truth", truth),
                line=line,
            )
        )
    return frames


def read_image(root: Path, rel: str, size: tuple[int, int], where: str) -> NDArray[np.uint8]:
    """Read one recorded grey image, checking it is (H, W) uint8 of the recording's size.

    Parameters
    ----------
    where : "frames.csv:LINE" of the row that names it, for the error message
    """
    path = root / rel
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(f"{path}: cannot read the image (named at {where})")
    if image.dtype != np.uint8 or image.ndim != 2:
        raise DataError(
            f"{path}: expected an 8-bit grey PNG, got {image.dtype} of shape {image.shape} "
            f"(named at {where})"
        )
    if (image.shape[1], image.shape[0]) != size:
        raise DataError(
            f"{path}: expected {size[0]}x{size[1]} (recording.yaml image_size), got "
            f"{image.shape[1]}x{image.shape[0]} (named at {where})"
        )
    return np.asarray(image, dtype=np.uint8)


def _truth_layout(size: tuple[int, int]) -> dict[str, tuple[tuple[int, ...], type[np.generic]]]:
    width, height = size
    return {
        "depth": ((height, width), np.float32),
        "labels": ((height, width), np.uint8),
        "planes": ((height, width), np.int32),
        "world_from_camera": ((4, 4), np.float64),
        "up": ((3,), np.float64),
    }


def _check_truth(truth: FrameTruth, size: tuple[int, int], where: str) -> None:
    """Refuse at record time what the replay would refuse: the FrameTruth shapes and dtypes."""
    for key, (shape, dtype) in _truth_layout(size).items():
        arr = getattr(truth, key)
        if not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype != dtype:
            raise DataError(
                f"{where}.{key}: expected {np.dtype(dtype).name} of shape {shape}, got "
                f"{getattr(arr, 'dtype', type(arr).__name__)} of shape "
                f"{getattr(arr, 'shape', None)}"
            )


def read_truth(root: Path, rel: str, size: tuple[int, int], where: str) -> FrameTruth:
    """Read one recorded truth file back into a FrameTruth, checking keys, shapes and dtypes."""
    path = root / rel
    expected = _truth_layout(size)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: np.array(data[key]) for key in _TRUTH_KEYS if key in data.files}
            missing = [key for key in _TRUTH_KEYS if key not in data.files]
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise DataError(f"{path}: cannot read the truth file (named at {where}): {exc}") from exc
    if missing:
        raise DataError(f"{path}: missing arrays {missing} (named at {where})")
    for key, (shape, dtype) in expected.items():
        arr = arrays[key]
        if arr.shape != shape or arr.dtype != dtype:
            raise DataError(
                f"{path}: {key}: expected {np.dtype(dtype).name} of shape {shape}, got "
                f"{arr.dtype} of shape {arr.shape} (named at {where})"
            )
    return FrameTruth(
        depth=arrays["depth"],
        labels=arrays["labels"],
        planes=arrays["planes"],
        world_from_camera=arrays["world_from_camera"],
        up=arrays["up"],
    )
