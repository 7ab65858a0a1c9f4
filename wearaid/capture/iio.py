"""The ``iio`` IMU backend: gravity from a Linux Industrial I/O accelerometer (and gyroscope).

An IMU with a kernel IIO driver appears as ``/sys/bus/iio/devices/iio:deviceN``; each channel's
value is ``(raw + offset) * scale`` (the sysfs ABI: acceleration in m/s², angular velocity in
rad/s), from ``in_accel_x_raw`` and ``in_accel_scale`` (or ``in_accel_x_scale``), likewise
``in_anglvel_*``. A thread reads them at ``rate_hz`` and fuses them with a complementary filter:

- the gyroscope carries the up between samples: a body turning at ω sees a world-fixed vector
  turn by ``-ω dt``;
- an accelerometer at rest reads the specific force, ``+g`` along up, so each sample within
  ``accel_tolerance_g`` of 1 g pulls the up toward its direction with weight
  ``dt / (filter_tau_s + dt)``. A footfall's jolt (well off 1 g) corrects nothing; the walk's
  smaller accelerations average out over the time constant.

Without a gyroscope the filter is the accelerometer's low-pass alone, with the shorter
``accel_only_tau_s``: smoothing more lags a nod by more than it removes of the gait's sway.
The up is turned into the camera's frame by ``camera_from_imu``. A read raises
:class:`~wearaid.errors.DeviceError` once no good sample has come for ``stale_s`` (the device
unplugged, its files unreadable, its values not numbers, or every value unchanged for
``stuck_s``: a live sensor's noise moves its last bits at every sample), naming the file and
what was in it:
the daemon then tells the walker the IMU is offline and estimates up from the cloud.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import Imu, ImuSample
from wearaid.capture.config import IioImuConfig
from wearaid.errors import ConfigError, DataError, DeviceError

STANDARD_GRAVITY_MPS2 = 9.80665
AXES = ("x", "y", "z")
#: How often the reading thread checks that the device's files are still there (a read of an
#: open file can outlive its device folder; sysfs's fail with ENODEV, a test's do not).
CHECK_EVERY_S = 0.25
#: How often a lost (or never found) device is looked for again.
RECONNECT_EVERY_S = 1.0


class VectorChannel:
    """The three axes of one IIO channel type: value = (raw + offset) * scale.

    The raw files stay open and are re-read from offset 0 (as sysfs attributes are meant to
    be: a twelfth of the cost of opening each); :meth:`check` stats them, so that a device
    whose folder is gone fails even where an open file would still read.
    """

    def __init__(self, raw: tuple[Path, Path, Path], scale: tuple[float, float, float],
                 offset: tuple[float, float, float]) -> None:
        self.raw, self.scale, self.offset = raw, scale, offset
        self._fds: list[int] = []

    def read(self) -> NDArray[np.float64]:
        """The current value of the three axes (a DataError names a file holding no number,
        a DeviceError one that cannot be read)."""
        if not self._fds:
            self._open()
        values = []
        for path, fd, s, o in zip(self.raw, self._fds, self.scale, self.offset, strict=True):
            try:
                text = os.pread(fd, 64, 0)
            except OSError as exc:
                self.close()
                raise DeviceError(f"{path}: cannot read: {exc.strerror or exc}") from exc
            values.append((parse_number(path, text.decode("ascii", errors="replace")) + o) * s)
        return np.array(values)

    def check(self) -> None:
        """Raise DeviceError (and close the files) where a raw file is gone."""
        for path in self.raw:
            try:
                os.stat(path)
            except OSError as exc:
                self.close()
                raise DeviceError(f"{path}: cannot read: {exc.strerror or exc}") from exc

    def _open(self) -> None:
        fds = []
        try:
            for path in self.raw:
                fds.append(os.open(path, os.O_RDONLY))
        except OSError as exc:
            for fd in fds:
                os.close(fd)
            raise DeviceError(f"{path}: cannot read: {exc.strerror or exc}") from exc
        self._fds = fds

    def close(self) -> None:
        """Close the raw files (they are opened again by the next read)."""
        fds, self._fds = self._fds, []
        for fd in fds:
            os.close(fd)


def read_number(path: Path) -> float:
    """One sysfs attribute as a number."""
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise DeviceError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    return parse_number(path, text)


def parse_number(path: Path, text: str) -> float:
    """The number a sysfs attribute ``path`` held (a DataError names the file and the text)."""
    try:
        value = float(text.strip())
    except ValueError:
        raise DataError(f"{path}: expected a number, got {text[:40]!r}") from None
    if not math.isfinite(value):
        raise DataError(f"{path}: expected a finite number, got {text.strip()[:40]!r}")
    return value


def find_device(spec: str, root: Path, key: str) -> Path:
    """The IIO device directory ``spec`` names (a path, or the content of a device's
    ``name`` file under ``root``); a ConfigError names ``key`` and what was found."""
    if not spec:
        raise ConfigError(f"{key}: empty; give the IIO device's directory or name "
                          f"({_listing(root)})")
    if spec.startswith("/"):
        path = Path(spec)
        if not path.is_dir():
            raise ConfigError(f"{key}: {spec!r}: no such IIO device directory "
                              f"({_listing(root)})")
        return path
    for name, path in _named_devices(root):
        if name == spec:
            return path
    raise ConfigError(f"{key}: no IIO device named {spec!r} ({_listing(root)})")


def _named_devices(root: Path) -> list[tuple[str, Path]]:
    try:
        entries = sorted(p for p in root.iterdir() if p.is_dir())
    except OSError:
        return []
    found = []
    for path in entries:
        try:
            found.append(((path / "name").read_text(encoding="utf-8").strip(), path))
        except OSError:
            continue
    return found


def _listing(root: Path) -> str:
    named = _named_devices(root)
    if not named:
        return f"no IIO devices under {root}"
    return f"under {root}: " + ", ".join(f"{p.name} ({n})" for n, p in named)


def vector_channel(device: Path, kind: str) -> VectorChannel | None:
    """The ``in_<kind>_{x,y,z}`` channel of a device; None where it has none."""
    raw = tuple(device / f"in_{kind}_{a}_raw" for a in AXES)
    if not all(p.exists() for p in raw):
        return None

    def attribute(what: str, axis: str, default: float | None) -> float:
        for name in (f"in_{kind}_{axis}_{what}", f"in_{kind}_{what}"):
            if (device / name).exists():
                return read_number(device / name)
        if default is None:
            raise DeviceError(f"{device}: has in_{kind}_{axis}_raw but neither "
                              f"in_{kind}_{axis}_{what} nor in_{kind}_{what}")
        return default

    return VectorChannel(
        raw=(raw[0], raw[1], raw[2]),
        scale=(attribute("scale", "x", None), attribute("scale", "y", None),
               attribute("scale", "z", None)),
        offset=(attribute("offset", "x", 0.0), attribute("offset", "y", 0.0),
                attribute("offset", "z", 0.0)),
    )


def rotate(v: NDArray[np.float64], rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """``v`` turned by the rotation vector ``rotvec`` (axis times angle, Rodrigues)."""
    rx, ry, rz = float(rotvec[0]), float(rotvec[1]), float(rotvec[2])
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return v
    kx, ky, kz = rx / angle, ry / angle, rz / angle
    vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
    c, s = math.cos(angle), math.sin(angle)
    dot = (kx * vx + ky * vy + kz * vz) * (1.0 - c)
    return np.array([vx * c + (ky * vz - kz * vy) * s + kx * dot,
                     vy * c + (kz * vx - kx * vz) * s + ky * dot,
                     vz * c + (kx * vy - ky * vx) * s + kz * dot])


def fuse_up(
    up: NDArray[np.float64], accel: NDArray[np.float64] | None, gyro: NDArray[np.float64] | None,
    dt_s: float, tau_s: float, tolerance_g: float,
) -> NDArray[np.float64]:
    """One complementary-filter step of the unit up vector in the IMU's axes.

    Parameters
    ----------
    up : the up before the step
    accel : the accelerometer's reading (m/s², the specific force), or None
    gyro : the gyroscope's (rad/s, the body's rotation in its own axes), or None
    dt_s : time since the previous step
    tau_s : the accelerometer's time constant (0: each good sample replaces the up)
    tolerance_g : samples further than this from 1 g do not correct
    """
    if gyro is not None:
        up = rotate(up, -gyro * dt_s)
    ux, uy, uz = float(up[0]), float(up[1]), float(up[2])
    if accel is not None:
        ax, ay, az = float(accel[0]), float(accel[1]), float(accel[2])
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if abs(norm / STANDARD_GRAVITY_MPS2 - 1.0) <= tolerance_g:
            alpha = dt_s / (tau_s + dt_s) if tau_s + dt_s > 0 else 1.0
            ux = (1.0 - alpha) * ux + alpha * ax / norm
            uy = (1.0 - alpha) * uy + alpha * ay / norm
            uz = (1.0 - alpha) * uz + alpha * az / norm
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    return np.array([ux / n, uy / n, uz / n])


Channels = tuple[VectorChannel, VectorChannel | None, str]


class IioImu(Imu):
    """The gravity-up of an IIO accelerometer (and gyroscope), fused in a thread.

    The device is found and opened by ``connect``, then and whenever it has been lost (no good
    sample for ``stale_s`` and the last failure the device's, not a value's), every
    ``RECONNECT_EVERY_S``: an IMU unplugged, or missing when the daemon starts, is read again
    once it is back (by name it may come back as another iio:deviceN). Meanwhile reads fail.

    Parameters
    ----------
    connect : finds the device: (accelerometer, gyroscope or None, where, for messages);
        raises ConfigError or DeviceError (or DataError: a scale that is not a number)
    config : the ``imu.iio`` settings
    strict : raise at once when the first connection fails (``wearaid imu``), instead of
        reading on without the device
    clock : monotonic seconds (tests may pass their own)

    Raises
    ------
    ConfigError, DeviceError
        With ``strict``: the device is not found or cannot be read, or its first reading is
        not about 1 g (the eyepiece shaken while it starts, or a wrong scale).
    """

    def __init__(self, connect: Callable[[], Channels], config: IioImuConfig, *,
                 strict: bool = False, clock: Callable[[], float] = time.monotonic) -> None:
        self._connect, self._config, self._clock = connect, config, clock
        self._rotation = np.array(config.camera_from_imu, dtype=np.float64)
        self._lock = threading.Lock()
        self._accel: VectorChannel | None = None
        self._gyro: VectorChannel | None = None
        self._where = config.device
        self._up = np.array([0.0, 0.0, 1.0])
        self._t_ok = -math.inf
        self._values: NDArray[np.float64] | None = None  # the last sample's, every channel
        self._changed_t = -math.inf  # when a value last changed
        self._last_error = ""
        self.errors = 0  # samples that failed to read
        self.connections = 0  # times the device was found and opened
        try:
            self._try_connect()
        except (ConfigError, DeviceError) as exc:
            if strict:
                raise
            self._last_error = str(exc)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="imu-iio", daemon=True)
        self._thread.start()

    def _try_connect(self) -> None:
        try:
            accel, gyro, where = self._connect()
        except DataError as exc:  # a scale or offset file holding no number
            raise DeviceError(f"imu: {exc}") from exc
        try:
            first = accel.read()
        except (DataError, DeviceError) as exc:
            accel.close()
            raise DeviceError(f"imu: {where}: {exc}") from exc
        norm = float(np.linalg.norm(first))
        if not 0.5 <= norm / STANDARD_GRAVITY_MPS2 <= 1.5:
            accel.close()
            raise DeviceError(
                f"imu: {where}: the accelerometer reads {norm:.2f} m/s² ({first.round(3).tolist()}"
                f"), not about 1 g ({STANDARD_GRAVITY_MPS2} m/s²): check in_accel_scale, or "
                "hold the eyepiece still while it starts")
        with self._lock:
            self._accel, self._gyro, self._where = accel, gyro, where
            self._up = first / norm
            self._t_ok = self._changed_t = self._clock()
            self._values = None
            self._last_error = ""
            self.connections += 1

    def _disconnect(self) -> None:
        with self._lock:
            channels, self._accel, self._gyro = (self._accel, self._gyro), None, None
        for channel in channels:
            if channel is not None:
                channel.close()

    def _step(self, accel_ch: VectorChannel, gyro_ch: VectorChannel | None,
              t_prev: float) -> float:
        accel = accel_ch.read()
        gyro = gyro_ch.read() if gyro_ch is not None else None
        now = self._clock()
        dt = min(max(now - t_prev, 0.0), 0.5)
        tau = self._config.filter_tau_s if gyro is not None else self._config.accel_only_tau_s
        values = accel if gyro is None else np.concatenate([accel, gyro])
        with self._lock:
            self._up = fuse_up(self._up, accel, gyro, dt, tau, self._config.accel_tolerance_g)
            if self._values is None or not np.array_equal(values, self._values):
                self._changed_t = now
            self._values = values
            unchanged = now - self._changed_t
            if 0 < self._config.stuck_s < unchanged:  # not a good sample: the reads go stale
                self._last_error = (
                    f"imu: {self._where}: every value the same for {unchanged:.1f} s (the "
                    f"accelerometer at {accel.round(4).tolist()} m/s²): stuck, a sensor asleep "
                    "or a driver handing back its last reading (imu.iio.stuck_s)")
            else:
                self._t_ok = now
        return now

    def _run(self) -> None:
        period = 1.0 / self._config.rate_hz
        t_prev = checked = attempted = self._clock()
        while not self._stop.wait(period):
            accel, gyro = self._accel, self._gyro
            if accel is None:
                if self._clock() - attempted >= RECONNECT_EVERY_S:
                    attempted = self._clock()
                    try:
                        self._try_connect()
                        t_prev = checked = self._t_ok
                    except (ConfigError, DeviceError) as exc:
                        with self._lock:
                            self._last_error = str(exc)
                continue
            try:
                if t_prev - checked >= CHECK_EVERY_S:  # is the device still there?
                    checked = t_prev
                    for channel in (accel, gyro):
                        if channel is not None:
                            channel.check()
                t_prev = self._step(accel, gyro, t_prev)
            except (DeviceError, DataError) as exc:
                with self._lock:
                    self.errors += 1
                    self._last_error = str(exc)
                if isinstance(exc, DeviceError) and \
                        self._clock() - self._t_ok > self._config.stale_s:
                    self._disconnect()  # found again by its name or path, when it is back
                    attempted = self._clock()

    def read(self) -> ImuSample:
        """The newest fused up, in the camera's frame.

        Raises
        ------
        DeviceError
            No good sample for ``stale_s``, or the device not found (the message says why).
        """
        with self._lock:
            up, t_ok, error, where = self._up.copy(), self._t_ok, self._last_error, self._where
            connected = self._accel is not None
        if not connected:
            raise DeviceError(error or f"imu: {where}: not connected")
        age = self._clock() - t_ok
        if age > self._config.stale_s or not self._thread.is_alive():
            why = error or "the reading thread stopped"
            raise DeviceError(f"imu: {where}: no good sample for {age:.2f} s: {why}")
        cam = self._rotation @ up
        return ImuSample(t_s=t_ok, up=cam / np.linalg.norm(cam))

    def close(self) -> None:
        """Stop the reading thread and close the device; safe to call twice."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        if not self._thread.is_alive():
            self._disconnect()


def open_iio_imu(config: Any, *, strict: bool = False, **_options: Any) -> IioImu:
    """The ``iio`` IMU backend: ``config.imu.iio`` names the device.

    An IMU missing or unreadable at start is not an error (unless ``strict``): its reads fail,
    which the daemon announces, until it is found.

    Raises
    ------
    ConfigError
        With ``strict``: the device is not found (the message lists the IIO devices there
        are), or has no accelerometer.
    DeviceError
        With ``strict``: its files cannot be read, or its first reading is not about 1 g.
    """
    cfg: IioImuConfig = config.imu.iio
    return IioImu(lambda: find_channels(cfg), cfg, strict=strict)


def find_channels(cfg: IioImuConfig) -> Channels:
    """The accelerometer and gyroscope channels ``cfg`` names, and where they are."""
    root = Path(cfg.sysfs_root)
    accel_dir = find_device(cfg.device, root, "imu.iio.device")
    accel = vector_channel(accel_dir, "accel")
    if accel is None:
        raise ConfigError(f"imu.iio.device: {cfg.device!r} ({accel_dir}) has no accelerometer "
                          "(no in_accel_x_raw, in_accel_y_raw, in_accel_z_raw)")
    gyro_dir = find_device(cfg.gyro_device, root, "imu.iio.gyro_device") \
        if cfg.gyro_device else accel_dir
    gyro = vector_channel(gyro_dir, "anglvel")
    if gyro is None and cfg.gyro_device:
        raise ConfigError(f"imu.iio.gyro_device: {cfg.gyro_device!r} ({gyro_dir}) has no "
                          "gyroscope (no in_anglvel_x_raw, in_anglvel_y_raw, in_anglvel_z_raw)")
    where = str(accel_dir) if gyro_dir == accel_dir else f"{accel_dir} + {gyro_dir}"
    return accel, gyro, where
