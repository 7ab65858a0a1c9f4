"""The ``iio`` IMU backend: a Linux IIO accelerometer and gyroscope, fused into the up vector.

No IIO device exists on a test machine, so each test writes the sysfs files a kernel driver
would (``in_accel_x_raw``, ``in_accel_scale``, ...) into a temporary folder; the backend reads
them exactly as it reads /sys/bus/iio/devices.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from iio_device import ACCEL_SCALE, MOUNT, make_device, still_gravity, write_accel

from wearaid.capture.iio import STANDARD_GRAVITY_MPS2, IioImu, fuse_up
from wearaid.capture.mount import mount_correction, rotation_between
from wearaid.capture.registry import open_imu
from wearaid.config import config_from_mapping
from wearaid.errors import ConfigError, DataError, DeviceError
from wearaid.planes.geometry import up_from_pitch

REPO = Path(__file__).resolve().parent.parent


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def config(root: Path, **iio: object) -> object:
    # The test's files hold still values, which a live sensor's noise never does: not stuck.
    settings = {"device": "bmi160", "sysfs_root": str(root), "camera_from_imu": MOUNT,
                "stale_s": 0.2, "stuck_s": 0.0, **iio}
    return config_from_mapping({"imu": {"backend": "iio", "iio": settings}})


def wait_for(predicate, timeout_s: float = 2.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_a_still_eyepiece_reads_its_pitch_through_the_mount(tmp_path: Path) -> None:
    up_cam, accel = still_gravity(30.0)
    make_device(tmp_path, 0, "bmi160", accel)
    imu = open_imu(config(tmp_path, filter_tau_s=0.2))
    assert isinstance(imu, IioImu)
    with imu:
        sample = imu.read()
        # the counts' rounding is all that is lost (2.4 mm/s² of 9.8 m/s²)
        assert angle_deg(sample.up, up_cam) < 0.05
        # the eyepiece pitched further down: the filter follows within its time constant
        up_45, accel_45 = still_gravity(45.0)
        write_accel(tmp_path / "iio:device0", accel_45)
        assert wait_for(lambda: angle_deg(imu.read().up, up_45) < 0.5, 5.0)


def test_without_a_gyroscope_the_accelerometer_is_followed_at_its_own_time_constant(
    tmp_path: Path,
) -> None:
    _, accel = still_gravity(30.0)
    device = make_device(tmp_path, 0, "bmi160", accel, gyro=False)
    with open_imu(config(tmp_path)) as imu:  # filter_tau_s 1 s, accel_only_tau_s 0.02 s
        up_45, accel_45 = still_gravity(45.0)
        write_accel(device, accel_45)
        # 15 degrees to within 0.5 at 0.02 s: a few samples (at 1 s it would take 3.4 s)
        assert wait_for(lambda: angle_deg(imu.read().up, up_45) < 0.5, 1.0)


def test_a_device_is_found_by_name_and_a_wrong_name_lists_those_there_are(
    tmp_path: Path,
) -> None:
    _, accel = still_gravity(20.0)
    make_device(tmp_path, 0, "ak8975", accel, gyro=False)
    make_device(tmp_path, 1, "bmi160", accel)
    with open_imu(config(tmp_path)) as imu:
        assert "iio:device1" in imu._where  # which device it opened
    with pytest.raises(ConfigError) as err:
        open_imu(config(tmp_path, device="mpu6050"), strict=True)
    text = str(err.value)
    assert "imu.iio.device" in text and "'mpu6050'" in text
    assert "iio:device0 (ak8975)" in text and "iio:device1 (bmi160)" in text
    with pytest.raises(ConfigError, match=r"imu.iio.device: '/nowhere': no such IIO device"):
        open_imu(config(tmp_path, device="/nowhere"), strict=True)


def test_a_mount_that_is_not_a_rotation_is_refused_naming_the_key(tmp_path: Path) -> None:
    mirrored = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))
    with pytest.raises(ConfigError) as err:
        config(tmp_path, camera_from_imu=mirrored)
    assert "imu.iio.camera_from_imu: expected a rotation" in str(err.value)
    assert "determinant -1" in str(err.value)
    with pytest.raises(ConfigError, match=r"imu.iio.camera_from_imu\[1\]"):
        config(tmp_path, camera_from_imu=((1, 0, 0), (0, 1), (0, 0, 1)))


def test_a_wrong_scale_is_refused_when_the_imu_opens(tmp_path: Path) -> None:
    _, accel = still_gravity(30.0)
    device = make_device(tmp_path, 0, "bmi160", accel)
    (device / "in_accel_scale").write_text(f"{ACCEL_SCALE * 1000}\n")  # milli-g units, say
    with pytest.raises(DeviceError, match=r"not about 1 g .*in_accel_scale"):
        open_imu(config(tmp_path), strict=True)
    # the daemon's open does not fail: its reads do, saying why, which the walker is told
    with open_imu(config(tmp_path)) as imu, pytest.raises(DeviceError, match=r"not about 1 g"):
        imu.read()
    (device / "in_accel_scale").write_text("n/a\n")
    with pytest.raises(DeviceError, match=r"in_accel_scale: expected a number, got 'n/a\\n'"):
        open_imu(config(tmp_path), strict=True)


@contextlib.contextmanager
def reading_imu(tmp_path: Path) -> Iterator[tuple[IioImu, Path, np.ndarray, np.ndarray]]:
    """An IMU pitched 30 degrees, opened and read once: (imu, device, up, accelerometer)."""
    up_cam, accel = still_gravity(30.0)
    device = make_device(tmp_path, 0, "bmi160", accel)
    with open_imu(config(tmp_path)) as imu:
        assert isinstance(imu, IioImu)
        imu.read()
        yield imu, device, up_cam, accel


def test_a_value_that_is_not_a_number_fails_the_reads_until_it_is_one_again(
    tmp_path: Path,
) -> None:
    with reading_imu(tmp_path) as (imu, device, up_cam, accel):
        (device / "in_accel_y_raw").write_text("garbage\n")
        time.sleep(0.35)  # beyond stale_s (0.2 s) without a good sample
        with pytest.raises(DeviceError) as err:
            imu.read()
        assert "in_accel_y_raw: expected a number, got 'garbage\\n'" in str(err.value)
        assert imu.errors > 0
        write_accel(device, accel)
        assert wait_for(lambda: _reads(imu))
        assert angle_deg(imu.read().up, up_cam) < 0.05


def test_an_imu_whose_values_stop_moving_is_stuck_until_they_move_again(tmp_path: Path) -> None:
    """A live sensor's noise moves its last bits at every sample; a sensor gone to sleep (or a
    driver handing back its last reading) repeats them. Every value the same for stuck_s
    (0.3 s here) and the reads fail, naming it; moving again, they are good again."""
    up_cam, accel = still_gravity(30.0)
    device = make_device(tmp_path, 0, "bmi160", accel)
    rng = np.random.default_rng(0)

    def breathe(seconds: float) -> None:
        """The accelerometer's noise: two counts, a new sample every 10 ms."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            write_accel(device, accel + rng.normal(0.0, 2 * ACCEL_SCALE, 3))
            time.sleep(0.01)

    with open_imu(config(tmp_path, stuck_s=0.3)) as imu:
        breathe(0.6)  # twice stuck_s: a breathing sensor is never stuck
        assert angle_deg(imu.read().up, up_cam) < 0.1
        time.sleep(0.3 + 0.2 + 0.15)  # the files hold still: stuck_s, then stale_s
        with pytest.raises(DeviceError, match=r"every value the same for \d\.\d s .* stuck"):
            imu.read()
        breathe(0.1)
        assert _reads(imu)
        assert angle_deg(imu.read().up, up_cam) < 0.1


def _reads(imu: IioImu) -> bool:
    try:
        imu.read()
    except DeviceError:
        return False
    return True


def test_an_unplugged_imu_fails_its_reads_and_is_read_again_when_plugged_back(
    tmp_path: Path,
) -> None:
    with reading_imu(tmp_path) as (imu, device, up_cam, accel):
        shutil.rmtree(device)
        time.sleep(0.35)
        with pytest.raises(DeviceError) as err:
            imu.read()
        # the files gone, then the device looked for by its name
        assert "cannot read" in str(err.value) or "no IIO device named 'bmi160'" in str(err.value)
        assert wait_for(lambda: "no IIO device named 'bmi160'" in _failure(imu), 3.0)
        make_device(tmp_path, 3, "bmi160", accel)  # back, enumerated anew
        assert wait_for(lambda: _reads(imu), 3.0)
        assert angle_deg(imu.read().up, up_cam) < 0.05 and imu.connections == 2


def test_an_imu_missing_at_start_is_read_once_it_appears(tmp_path: Path) -> None:
    up_cam, accel = still_gravity(30.0)
    with open_imu(config(tmp_path)) as imu:
        with pytest.raises(DeviceError, match=r"imu.iio.device: no IIO device named 'bmi160'"):
            imu.read()
        make_device(tmp_path, 0, "bmi160", accel)
        assert wait_for(lambda: _reads(imu), 3.0)
        assert angle_deg(imu.read().up, up_cam) < 0.05 and imu.connections == 1


def _failure(imu: IioImu) -> str:
    try:
        imu.read()
    except DeviceError as exc:
        return str(exc)
    return ""


def _walk(gyro: bool, tau_s: float) -> tuple[float, float]:
    """A head nodding 20 degrees down and back (1 Hz) while footfalls jolt the accelerometer:
    the fused up's mean and largest error in degrees, sampled at 100 Hz for 3 s."""
    rng = np.random.default_rng(0)
    dt, up, errors = 0.01, np.array([0.0, 0.0, 1.0]), []
    for i in range(300):
        t = i * dt
        pitch = math.radians(10.0 * (1.0 - math.cos(2 * math.pi * t)))
        rate = math.radians(10.0) * 2 * math.pi * math.sin(2 * math.pi * t)  # d pitch / dt
        true_up = np.array([math.sin(pitch), 0.0, math.cos(pitch)])  # IMU pitching about y
        accel = STANDARD_GRAVITY_MPS2 * true_up + rng.normal(0.0, 0.3, 3)  # the gait's sway
        if i % 50 < 5:  # a footfall every half second: 0.6 g up for 50 ms
            accel = accel + 0.6 * STANDARD_GRAVITY_MPS2 * np.array([0.0, 0.0, 1.0])
        # the body turns by -rate about y for its world-fixed up to turn by +rate
        gyro_reading = np.array([0.0, -rate, 0.0]) + rng.normal(0.0, 0.005, 3)
        up = fuse_up(up, accel, gyro_reading if gyro else None, dt, tau_s, 0.15)
        errors.append(angle_deg(up, true_up))
    return float(np.mean(errors)), float(np.max(errors))


def test_the_gyroscope_carries_the_up_through_nods_and_footfalls() -> None:
    fused_mean, fused_max = _walk(gyro=True, tau_s=1.0)
    lowpass_mean, lowpass_max = _walk(gyro=False, tau_s=1.0)
    assert fused_max < 1.0 and fused_mean < 0.5
    # the accelerometer alone, low-passed as much, lags the nod by degrees
    assert lowpass_max > 5.0 and lowpass_mean > 3 * fused_mean
    # ... and low-passed less it follows the gait's sway instead
    assert _walk(gyro=False, tau_s=0.02)[0] > 2 * fused_mean


def test_wearaid_imu_prints_the_pitch_and_roll_it_reads(tmp_path: Path) -> None:
    _, accel = still_gravity(30.0)
    make_device(tmp_path, 0, "bmi160", accel)
    settings = {"device": "bmi160", "sysfs_root": str(tmp_path), "camera_from_imu":
                [list(r) for r in MOUNT]}
    (tmp_path / "imu.yaml").write_text(json.dumps({"imu": {"backend": "iio", "iio": settings}}))
    run = subprocess.run(
        [sys.executable, "-m", "wearaid", "imu", "--config", str(tmp_path / "imu.yaml"),
         "--seconds", "0.5", "--json"], check=False, capture_output=True, text=True, timeout=60,
        cwd=REPO,
    )
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert report["backend"] == "iio" and report["samples"] >= 3 and report["failed"] == 0
    assert abs(report["pitch_deg"]["mean"] - 30.0) < 0.1
    assert abs(report["roll_deg"]["mean"]) < 0.1
    missing = subprocess.run(
        [sys.executable, "-m", "wearaid", "imu", "--config", str(REPO / "config" / "default.yaml")],
        check=False, capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert missing.returncode == 2
    assert "imu.backend: 'none'" in missing.stderr


def test_a_mounting_error_is_found_from_pairs_of_imu_up_and_ground_normal() -> None:
    rng = np.random.default_rng(3)
    truth = rotation_between(up_from_pitch(30.0), up_from_pitch(33.0))  # 3 deg of pitch
    grounds, ups = [], []
    for _ in range(50):
        g = up_from_pitch(30.0 + rng.normal(0.0, 3.0))  # the head nods
        grounds.append(g + rng.normal(0.0, 0.005, 3))  # a plane fit's scatter
        ups.append(truth @ g + rng.normal(0.0, 0.01, 3))  # the IMU's noise, mounted wrong
    found = mount_correction(ups, grounds)
    # within the noise of 50 frames (the IMU's 0.6 deg a frame, a fit's 0.3)
    assert found.angle_deg == pytest.approx(3.0, abs=0.35)
    assert angle_deg(found.rotation @ truth @ up_from_pitch(30.0), up_from_pitch(30.0)) < 0.35
    assert found.rotation_vector_deg[0] == pytest.approx(-3.0, abs=0.35)  # back about x
    with pytest.raises(DataError, match=r"3 frames with level ground .* at least 10"):
        mount_correction(ups[:3], grounds[:3])


def _calibrate(tmp_path: Path, mount_error: str) -> dict[str, object]:
    config = tmp_path / f"cal{mount_error}.yaml"
    config.write_text(f"extends: {REPO / 'config' / 'sim.yaml'}\n"
                      f"sim:\n  noise:\n    imu_mount_error_deg: [{mount_error}, 0.0]\n")
    run = subprocess.run(
        [sys.executable, "-m", "wearaid", "imu", "--calibrate", "--config", str(config),
         "--scenario", "flat_sidewalk", "--seconds", "4", "--json"],
        check=False, capture_output=True, text=True, timeout=120, cwd=REPO,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    report: dict[str, object] = json.loads(run.stdout)
    return report


def test_wearaid_imu_calibrate_finds_a_mounting_error_on_a_simulated_walk(
    tmp_path: Path,
) -> None:
    """The simulated IMU mounted 2 degrees off in pitch (sim.noise.imu_mount_error_deg), 4 s
    of flat_sidewalk: the correction found is 2 degrees back about the camera's x axis, beside
    the walk with the IMU mounted right (the ground's own fit reads 0.25 deg of pitch here)."""
    right, wrong = _calibrate(tmp_path, "0.0"), _calibrate(tmp_path, "2.0")
    assert wrong["frames_used"] >= 40 and right["frames_used"] >= 40  # type: ignore[operator]
    x_right, y_wrong = right["rotation_vector_deg"], wrong["rotation_vector_deg"]
    assert isinstance(x_right, list) and isinstance(y_wrong, list)
    assert y_wrong[0] - x_right[0] == pytest.approx(-2.0, abs=0.15)
    assert abs(y_wrong[1]) < 0.3 and abs(y_wrong[2]) < 0.3
    assert float(right["angle_deg"]) < 0.6  # type: ignore[arg-type]
