"""Settings of the eyepiece capture, its calibration procedure, recording, replay and the IMU."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class OpenCVCameraConfig:
    """A stereo camera read through ``cv2.VideoCapture`` (devices, video files, image sequences).

    With ``right_source`` empty, ``source`` delivers both eyes side by side in one frame (the
    cheap UVC stereo cameras do); otherwise ``source`` is the left eye and ``right_source`` the
    right, grabbed together and paired only when their skew is small.
    """

    source: str = param(
        "0",
        help="device index ('0'), device path ('/dev/video0'), video file or image-sequence "
        "pattern ('dir/left_%06d.png'); the side-by-side source, or the left eye",
    )
    right_source: str = param(
        "", help="the right eye's source for two separate cameras; empty: side by side"
    )
    swap_eyes: bool = param(
        False, help="the left image is the right half (or right_source) of the capture"
    )
    width_px: int = param(
        0,
        help="frame width requested from each device (side by side: both halves); 0 keeps "
        "the device's",
        unit="px",
        min=0,
        max=8192,
    )
    height_px: int = param(
        0,
        help="frame height requested from each device; 0 keeps the device's",
        unit="px",
        min=0,
        max=8192,
    )
    fps: float = param(
        0.0,
        help="frame rate requested from each device; 0 keeps the device's",
        unit="Hz",
        min=0.0,
        max=240.0,
    )
    fourcc: str = param(
        "",
        help="pixel format requested from each device, four characters ('MJPG', 'YUYV'); "
        "empty keeps the device's",
    )
    read_timeout_s: float = param(
        2.0,
        help="a live device that delivers no frame for this long has stopped (DeviceError)",
        unit="s",
        min=0.0,
        max=60.0,
        min_exclusive=True,
    )
    max_skew_s: float = param(
        0.010,
        help="two cameras: a pair whose grab times differ by more is dropped",
        unit="s",
        min=0.0,
        max=1.0,
    )
    max_dropped_pairs: int = param(
        30,
        help="two cameras: this many pairs dropped in a row for skew is a DeviceError",
        min=1,
        max=10000,
    )
    buffer_frames: int = param(
        1,
        help="frames a live device may queue (1: always the newest, latency beats throughput)",
        min=1,
        max=32,
    )

    def __post_init__(self) -> None:
        if self.fourcc and (len(self.fourcc) != 4 or not self.fourcc.isascii()):
            raise ValueError(
                f"fourcc: expected four ASCII characters such as 'MJPG', or empty, "
                f"got {self.fourcc!r}"
            )


@dataclass(frozen=True)
class ReplayConfig:
    """Playing back a recording folder, a side-by-side video file or a pair of image sequences."""

    path: str = param(
        "",
        help="a recording folder (from wearaid record), a side-by-side video file, or the "
        "left image-sequence pattern",
    )
    right_path: str = param(
        "", help="the right image-sequence (or video) pattern when path is the left eye's"
    )
    realtime: bool = param(
        True, help="deliver frames at the recorded speed (false: as fast as they are read)"
    )
    prefer_recorded_calibration: bool = param(
        True,
        help="a recording that stores its calibration replays with it, ignoring "
        "camera.calibration (false: camera.calibration overrides it)",
    )
    fps: float = param(
        0.0,
        help="frame rate of a video or image sequence; 0 takes the file's own (recordings "
        "carry their timestamps)",
        unit="Hz",
        min=0.0,
        max=240.0,
    )


@dataclass(frozen=True)
class RecordConfig:
    """How ``wearaid record`` writes a walk."""

    png_compression: int = param(
        1, help="PNG zlib level of the recorded images (lossless at every level)", min=0, max=9
    )
    progress_every_frames: int = param(
        30, help="print a progress line every this many frames", min=1, max=100000
    )


@dataclass(frozen=True)
class CalibrateConfig:
    """The chessboard stereo calibration of ``wearaid calibrate``."""

    min_views: int = param(
        8, help="fewest stereo views with the board found in both images", min=3, max=1000
    )
    subpix_window_px: int = param(
        5,
        help="half-size of the corner refinement window (keep below half a square's size)",
        unit="px",
        min=1,
        max=50,
    )
    subpix_max_iterations: int = param(
        50, help="iterations of the sub-pixel corner refinement", min=1, max=1000
    )
    subpix_epsilon_px: float = param(
        0.001,
        help="the corner refinement stops when a step moves less than this",
        unit="px",
        min=0.0,
        max=1.0,
        min_exclusive=True,
    )
    refine_intrinsics: bool = param(
        True,
        help="stereo calibration refines both cameras' intrinsics jointly with R, T (false: "
        "keeps each camera's own calibration fixed)",
    )
    rational_model: bool = param(
        False, help="fit 8 distortion coefficients (wide-angle lenses) instead of 5"
    )
    fix_k3: bool = param(
        False, help="hold the third radial coefficient at 0 (narrow lenses, few views)"
    )
    max_rms_px: float = param(
        1.0,
        help="a stereo RMS reprojection error above this is an error (nothing is written)",
        unit="px",
        min=0.0,
        max=100.0,
        min_exclusive=True,
    )
    max_row_error_px: float = param(
        1.0,
        help="after rectification, an RMS vertical offset of matching corners above this is "
        "an error",
        unit="px",
        min=0.0,
        max=100.0,
        min_exclusive=True,
    )
    video_frame_step: int = param(
        15,
        help="--sbs VIDEO: use every this many frames (neighbours are near duplicates)",
        min=1,
        max=10000,
    )


@dataclass(frozen=True)
class CameraConfig:
    """Which stereo camera backend is used and how it is opened."""

    backend: str = param("opencv", help="stereo camera backend: sim, opencv or replay")
    calibration: str = param(
        "",
        help="path of the stereo calibration YAML (opencv: required unless opened "
        "uncalibrated; replay: for videos, and for recordings without their own)",
    )
    opencv: OpenCVCameraConfig = param(
        factory=OpenCVCameraConfig, help="the cv2.VideoCapture camera"
    )
    replay: ReplayConfig = param(factory=ReplayConfig, help="playing back a recorded walk")
    record: RecordConfig = param(factory=RecordConfig, help="recording a walk")
    calibrate: CalibrateConfig = param(
        factory=CalibrateConfig, help="the chessboard stereo calibration"
    )


Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float],
                tuple[float, float, float]]


@dataclass(frozen=True)
class IioImuConfig:
    """An IMU read through the Linux Industrial I/O sysfs interface (``imu.backend: iio``).

    Any accelerometer (and, optionally, gyroscope) with a kernel IIO driver (BMI160, BMI088,
    MPU-6050, LSM6DS3, ADXL345, ...) shows up as ``/sys/bus/iio/devices/iio:deviceN`` with
    ``in_accel_{x,y,z}_raw`` and a scale; ``in_anglvel_*`` where it has a gyroscope.
    """

    device: str = param(
        "", help="the IIO device: its sysfs directory (/sys/bus/iio/devices/iio:device0) or the "
        "name in its 'name' file (bmi160); the accelerometer's, and the gyroscope's if separate",
    )
    gyro_device: str = param(
        "", help="the gyroscope's IIO device where it is a separate one; empty: the same device "
        "(or none, if it has no in_anglvel channels: the accelerometer alone, low-passed)",
    )
    sysfs_root: str = param(
        "/sys/bus/iio/devices", help="where IIO devices are listed (a device given by name is "
        "looked for here)",
    )
    camera_from_imu: Matrix3 = param(
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        help="rotation taking a vector in the IMU's axes to the left camera's (x right, y down, "
        "z forward): rows are the camera's axes in IMU coordinates; orthonormal, determinant +1",
    )
    rate_hz: float = param(100.0, help="how often the channels are read", unit="Hz", min=1.0,
                           max=2000.0)
    filter_tau_s: float = param(
        1.0, help="time constant with which the accelerometer's gravity corrects the "
        "gyroscope's", unit="s", min=0.0, max=60.0,
    )
    accel_only_tau_s: float = param(
        0.02, help="without a gyroscope: the time constant of the accelerometer's low-pass "
        "(longer lags a nod more than it calms the gait's sway)", unit="s", min=0.0, max=60.0,
    )
    accel_tolerance_g: float = param(
        0.15, help="accelerometer samples further than this from 1 g (a footfall's jolt) leave "
        "the estimate to the gyroscope", unit="g", min=0.01, max=1.0,
    )
    stale_s: float = param(
        0.5, help="a read fails (the walker is told the IMU is offline) when no sample has "
        "been read for this long", unit="s", min=0.05, max=10.0,
    )
    stuck_s: float = param(
        1.0, help="a read fails too when every channel's value has stayed exactly the same for "
        "this long: a live sensor's noise moves its last bits at every sample, a sensor gone "
        "to sleep or a driver handing back its last reading does not; 0: never", unit="s",
        min=0.0, max=60.0,
    )

    def __post_init__(self) -> None:
        m = [list(r) for r in self.camera_from_imu]
        gram = [[sum(m[i][k] * m[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        off = max(abs(gram[i][j] - (1.0 if i == j else 0.0)) for i in range(3) for j in range(3))
        det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
               - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
               + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
        if off > 1e-3 or det < 0:
            raise ValueError(
                f"camera_from_imu: expected a rotation (orthonormal rows, determinant +1), got "
                f"{[list(r) for r in self.camera_from_imu]} (rows off orthonormal by {off:.3g}, "
                f"determinant {det:.3g})"
            )


@dataclass(frozen=True)
class ImuConfig:
    """Which IMU backend gives the gravity-up vector."""

    backend: str = param(
        "none",
        help="IMU backend: iio (a Linux IIO accelerometer/gyroscope), sim, replay (the up "
        "vectors of the replayed recording) or none (up estimated from the data)",
    )
    iio: IioImuConfig = param(factory=IioImuConfig, help="the iio backend's device and filter")
