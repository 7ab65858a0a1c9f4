"""``wearaid run`` with the eyepiece missing: a degraded mode announced, never a simulated one.

The camera is a real opencv backend pointed at a file that does not exist; the belt is the
daemon's own emulator (``belt.port: emulator``), which the test unplugs by SIGKILL to see the
daemon plug it back in. The walker must be told, by sound and by the belt, that vision is off.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from wearaid.config import load_config
from wearaid.sim.render import rig_calibration

REPO = Path(__file__).resolve().parent.parent
MISSING = "/nonexistent/wearaid-eyepiece.mkv"


def _jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def _emulator_children(pid: int) -> list[int]:
    """Pids of belt emulators whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and "firmware_bridge.emulator" in cmdline:
            found.append(int(entry.name))
    return found


@dataclass
class Degraded:
    returncode: int
    notify: list[tuple[float, str]]
    log: list[dict[str, Any]]
    events: list[dict[str, Any]]
    cues: list[dict[str, Any]]
    belt: list[dict[str, Any]]
    t_ready: float
    t_unplug: float
    summary: dict[str, Any]
    stderr: str


@pytest.fixture(scope="module")
def degraded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Degraded]:
    tmp = tmp_path_factory.mktemp("degraded")
    calibration = tmp / "calibration.yaml"
    rig_calibration(load_config(REPO / "config" / "sim.yaml").sim).save(calibration)
    config = tmp / "wearaid.yaml"
    config.write_text(
        f"extends: {REPO / 'config' / 'sim.yaml'}\n"
        f"camera:\n  backend: opencv\n  calibration: {calibration}\n"
        f"  opencv: {{source: {MISSING}}}\n"
        "imu: {backend: none}\n"
        "daemon: {camera_retry_initial_s: 0.2, camera_retry_max_s: 0.8, watchdog_interval_s: 0.5,"
        " emulator_replug_s: 0.3}\n",
        encoding="utf-8",
    )
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(tmp / "notify.sock"))
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify.sock"), WATCHDOG_USEC="2000000")
    out = tmp / "out"
    with (tmp / "stderr.txt").open("wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wearaid", "run", "--config", str(config), "--out", str(out),
             "--log", str(tmp / "daemon.jsonl")],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr, env=env,
        )  # fmt: skip
    messages: list[tuple[float, str]] = []

    def pump(until_s: float) -> None:
        while time.monotonic() < until_s and proc.poll() is None:
            sock.settimeout(0.05)
            with contextlib.suppress(TimeoutError):
                messages.append((time.monotonic(), sock.recv(4096).decode()))

    try:
        deadline = time.monotonic() + 60.0
        while not any("READY=1" in m for _, m in messages) and time.monotonic() < deadline:
            pump(time.monotonic() + 0.1)
            if proc.poll() is not None:
                break
        t_ready = next(t for t, m in messages if "READY=1" in m)
        pump(t_ready + 1.5)
        children = _emulator_children(proc.pid)
        assert len(children) == 1, children
        t_unplug = time.monotonic()
        os.kill(children[0], signal.SIGKILL)  # the belt's cable pulled out
        # wait until the daemon has plugged it back in and the belt pulses again
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline and proc.poll() is None:
            pump(time.monotonic() + 0.2)
            belt = _jsonl(out / "belt.jsonl")
            if any(e["t"] > t_unplug + 0.1 and any(e["motors"]) for e in belt):
                break
        pump(time.monotonic() + 0.3)
        proc.send_signal(signal.SIGTERM)
        proc.wait(10.0)
        yield Degraded(
            returncode=proc.returncode, notify=messages, log=_jsonl(tmp / "daemon.jsonl"),
            events=_jsonl(out / "events.jsonl"), cues=_jsonl(out / "cues.jsonl"),
            belt=_jsonl(out / "belt.jsonl"), t_ready=t_ready, t_unplug=t_unplug,
            summary=json.loads((out / "summary.json").read_text(encoding="utf-8")),
            stderr=(tmp / "stderr.txt").read_text(encoding="utf-8"),
        )  # fmt: skip
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sock.close()


def test_missing_camera_is_a_logged_device_error_and_no_simulation(degraded: Degraded) -> None:
    assert degraded.returncode == 0, degraded.stderr[-2000:]
    lost = [r for r in degraded.log if r["event"] == "camera_lost"]
    assert lost and all("DeviceError" in r["error"] and MISSING in r["error"] for r in lost)
    assert len(lost) >= 3  # retried, with backoff
    attempts = [r["attempt"] for r in lost]
    assert attempts == list(range(1, len(attempts) + 1))
    assert degraded.summary["frames_read"] == 0  # nothing was rendered instead
    assert degraded.summary["degraded_at_end"] == ["vision offline"]


def test_ready_announces_the_degraded_mode(degraded: Degraded) -> None:
    ready = [m for _, m in degraded.notify if "READY=1" in m.split("\n")]
    assert len(ready) == 1 and "STATUS=degraded: vision offline" in ready[0]
    # the loop is alive and retrying the camera: the watchdog is fed (see DaemonConfig)
    pings = [t for t, m in degraded.notify if m == "WATCHDOG=1"]
    assert len(pings) >= 3 and min(pings) >= degraded.t_ready - 0.05


def test_the_walker_hears_and_feels_vision_offline(degraded: Degraded) -> None:
    heard = [r["key"] for r in degraded.cues if r["event"] == "start"]
    assert heard[0] == "vision_offline"
    assert "system_ready" not in heard
    # the vision-offline belt pattern: every motor at once, at belt.vision_offline.intensity
    all_on = [e for e in degraded.belt if all(m == 128 for m in e["motors"])]
    assert all_on and all_on[0]["t"] < degraded.t_unplug


def test_a_dead_simulated_belt_is_plugged_back_in(degraded: Degraded) -> None:
    events = [r["event"] for r in degraded.log]
    assert "belt_emulator_died" in events and "belt_emulator_replug" in events
    states = [r["state"] for r in degraded.log if r["event"] == "belt_state"]
    assert states[-2:] == ["lost", "connected"] or states[-1] == "connected"
    assert "lost" in states
    again = [e for e in degraded.belt if e["t"] > degraded.t_unplug and all(e["motors"])]
    assert again, "the vision-offline pattern was not played again after the replug"
    status = [e["status"] for e in degraded.events if e["event"] == "status"]
    assert status.index("belt_offline") < status.index("belt_restored")
    assert not any(degraded.belt[-1]["motors"])  # and off at the end


def test_sigterm_during_start_up_exits_promptly(tmp_path: Path) -> None:
    log_path = tmp_path / "daemon.jsonl"
    with (tmp_path / "stderr.txt").open("wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wearaid", "run", "--config", str(REPO / "config" / "sim.yaml"),
             "--scenario", "box_obstacle", "--out", str(tmp_path / "out"), "--log",
             str(log_path)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while not any(r["event"] == "starting" for r in _jsonl(log_path)):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.02)
        time.sleep(0.2)  # inside the cue bank's rendering (about a second or more here)
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(10.0)
        t_exit = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()[-2000:]
    assert t_exit - t_term < 1.0
    events = [r["event"] for r in _jsonl(log_path)]
    assert "ready" not in events and events[-1] == "stopped"
    assert "belt_open" not in events  # cut short while rendering, before any device opened


def test_a_belt_missing_at_start_is_announced_then_opened_when_plugged_in(tmp_path: Path) -> None:
    from firmware_bridge.spawn import spawn_emulator

    port = tmp_path / "wearaid-belt"  # nothing there yet
    config = tmp_path / "wearaid.yaml"
    config.write_text(
        f"extends: {REPO / 'config' / 'sim.yaml'}\nbelt: {{port: {port}}}\n"
        "daemon: {belt_retry_initial_s: 0.2, belt_retry_max_s: 0.4}\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    log_path = tmp_path / "daemon.jsonl"
    with (tmp_path / "stderr.txt").open("wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wearaid", "run", "--config", str(config), "--scenario",
             "box_obstacle", "--out", str(out), "--log", str(log_path)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr,
        )  # fmt: skip
    emulator = None
    try:
        deadline = time.monotonic() + 60.0
        while not any(r["event"] == "ready" for r in _jsonl(log_path)):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        # sound alone until the obstacle has been cued
        deadline = time.monotonic() + 8.0
        while not any(e["event"] == "cue" and e["name"] == "obstacle"
                      for e in _jsonl(out / "events.jsonl")):  # fmt: skip
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
        t_plug = time.monotonic()
        emulator = spawn_emulator(motors=8, link_path=port)  # the belt plugged in
        on = emulator.wait_for(lambda s: any(s.motors), 6.0)
        proc.send_signal(signal.SIGTERM)
        proc.wait(10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if emulator is not None:
            emulator.stop()
    assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()[-2000:]
    log = _jsonl(log_path)
    ready = next(r for r in log if r["event"] == "ready")
    assert ready["status"] == "degraded: belt offline"
    missing = [r for r in log if r["event"] == "belt_offline"]
    assert missing and str(port) in missing[0]["error"] and "does not exist" in missing[0]["error"]
    assert not (out / "belt.jsonl").exists()  # no emulator stood in for the missing belt
    opened = [r for r in log if r["event"] == "belt_open"]
    assert len(opened) == 1 and opened[0]["t_s"] > t_plug
    assert on is not None and on.t > t_plug  # the daemon drove the belt once it was there
    status = [e["status"] for e in _jsonl(out / "events.jsonl") if e["event"] == "status"]
    assert status[:1] == ["belt_offline"] and "belt_restored" in status


def _walk(tmp_path: Path, config_yaml: str, duration_s: float = 3.0) -> tuple[
    list[dict[str, Any]], Path
]:
    """`wearaid run` on a simulated walk of step_up, config/sim.yaml extended by
    ``config_yaml``: the log's records and the output folder."""
    config = tmp_path / "wearaid.yaml"
    config.write_text(f"extends: {REPO / 'config' / 'sim.yaml'}\n{config_yaml}", encoding="utf-8")
    out, log = tmp_path / "out", tmp_path / "daemon.jsonl"
    done = subprocess.run(
        [sys.executable, "-m", "wearaid", "run", "--config", str(config), "--scenario",
         "step_up", "--duration", f"{duration_s:g}", "--out", str(out), "--log", str(log)],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return _jsonl(log), out


def _walk_turned(tmp_path: Path, roll_deg: float, yaw_deg: float = 0.0,
                 more: str = "") -> tuple[list[dict[str, Any]], Path]:
    """A 3 s walk (:func:`_walk`) with the right camera rolled ``roll_deg`` and yawed
    ``yaw_deg`` from its calibration (``more``: YAML appended to the config)."""
    return _walk(tmp_path, f"sim:\n  noise:\n    right_misalignment_deg: [0.0, {yaw_deg}, "
                 f"{roll_deg}]\n{more}")


def test_a_camera_turned_within_reach_is_corrected_and_said_in_the_log(tmp_path: Path) -> None:
    records, out = _walk_turned(tmp_path, 0.5)
    corrected = [r for r in records if r["event"] == "camera_alignment"]
    assert len(corrected) == 1 and corrected[0]["corrected"] is True
    assert corrected[0]["roll_deg"] == pytest.approx(0.5, abs=0.05)
    assert not any(r["event"] in ("camera_misaligned", "vision_offline") for r in records)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["degraded_at_end"] == []
    rows = summary["stereo_rows"]
    assert rows["corrected"] and not rows["misaligned"] and rows["measurements"] >= 2
    assert rows["roll_deg"] == pytest.approx(0.5, abs=0.05)
    # the roll corrected, nothing is left for the disparity: no offset beyond its bound
    assert not any(r["event"] == "disparity_offset" for r in records)
    assert summary["disparity_offset"] is None or not summary["disparity_offset"]["drifted"]


def test_a_camera_yawed_since_calibration_is_read_off_the_ground_and_logged(
    tmp_path: Path,
) -> None:
    """A right camera yawed 0.4 degrees adds 1.72 px to every disparity, which rows cannot
    show: the stream reads it off its ground against the IMU's gravity and the daemon logs it
    (and says it in the summary), while the walk goes on undegraded."""
    records, out = _walk_turned(tmp_path, 0.0, yaw_deg=0.4,
                                more="depth:\n  offset_min_frames: 15\n")
    logged = [r for r in records if r["event"] == "disparity_offset"]
    assert len(logged) == 1 and logged[0]["level"] == "warning"
    assert logged[0]["offset_px"] == pytest.approx(1.72, abs=0.6)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    offset = summary["disparity_offset"]
    assert offset["drifted"] and offset["offset_px"] == pytest.approx(1.72, abs=0.6)
    assert offset["frames"] >= 15 and summary["degraded_at_end"] == []


def test_a_camera_turned_beyond_repair_is_vision_offline_announced(tmp_path: Path) -> None:
    """The right camera rolled 1.5 degrees since calibration (6 px of vertical disparity at
    the image's sides): the stream measures it on its first frame, the walker is told vision
    is off in place of "ready", the belt plays the vision-offline pattern, and no hazard is
    cued from that depth."""
    records, out = _walk_turned(tmp_path, 1.5)
    turned = [r for r in records if r["event"] == "camera_misaligned"]
    assert len(turned) == 1
    assert turned[0]["roll_deg"] == pytest.approx(1.5, abs=0.1)
    assert abs(turned[0]["pitch_deg"]) < 0.15
    offline = next(r for r in records if r["event"] == "vision_offline")
    assert "recalibrate" in offline["reason"] and "depth.align_max_deg" in offline["reason"]
    ready = next(r for r in records if r["event"] == "ready")
    assert ready["status"] == "degraded: vision offline, camera misaligned (recalibrate)"
    heard = [r["key"] for r in _jsonl(out / "cues.jsonl") if r["event"] == "start"]
    assert heard == ["vision_offline"]  # no "ready", and no hazard from misaligned depth
    belt = _jsonl(out / "belt.jsonl")
    assert any(all(m == 128 for m in e["motors"]) for e in belt)
    assert not any(belt[-1]["motors"])
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["degraded_at_end"] == ["vision offline", "camera misaligned (recalibrate)"]
    assert summary["frames_processed"] >= 10  # it kept measuring, and did not stop
    assert summary["stereo_rows"]["misaligned"] and not summary["stereo_rows"]["corrected"]


def test_an_imu_missing_at_start_is_announced_and_so_is_its_arrival(tmp_path: Path) -> None:
    """The iio IMU backend on a device folder the test writes (a kernel IIO driver's files),
    not there when the daemon starts: vision runs (the up from each cloud) and the walker hears
    that the tilt sensor is offline; plugged in mid-walk, that it is back."""
    from iio_device import make_device, still_gravity

    sysfs = tmp_path / "iio"
    _, accel = still_gravity(30.0)  # the simulated eyepiece's pitch
    saved = make_device(tmp_path / "drawer", 0, "bmi160", accel)
    sysfs.mkdir()
    config = tmp_path / "wearaid.yaml"
    config.write_text(f"extends: {REPO / 'config' / 'sim.yaml'}\n"
                      f"imu:\n  backend: iio\n  iio: {{device: bmi160, sysfs_root: {sysfs}, "
                      "stale_s: 0.2, stuck_s: 0}\n", encoding="utf-8")  # its files hold still
    out, log = tmp_path / "out", tmp_path / "daemon.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wearaid", "run", "--config", str(config), "--scenario",
         "flat_sidewalk", "--duration", "8", "--out", str(out), "--log", str(log)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 90.0
        while not any(r["event"] == "imu_offline" for r in _jsonl(log)):
            assert time.monotonic() < deadline and proc.poll() is None, "no imu_offline"
            time.sleep(0.1)
        time.sleep(0.5)
        saved.rename(sysfs / "iio:device0")  # plugged in
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr[-2000:]
    records = _jsonl(log)
    assert next(r for r in records if r["event"] == "starting")["imu"] == "iio"
    events = [r["event"] for r in records]
    assert "vision_offline" not in events  # the eyepiece works without its IMU
    assert events.index("ready") < events.index("imu_restored")
    assert events.index("imu_offline") < events.index("imu_restored")
    failing = next(r for r in records if r["event"] == "imu_offline")
    assert failing["level"] == "error"
    heard = [r["key"] for r in _jsonl(out / "cues.jsonl") if r["event"] == "start"]
    assert heard.count("imu_offline") == 1 and heard.count("imu_restored") == 1
    assert heard.index("imu_offline") < heard.index("imu_restored")
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["degraded_at_end"] == []
    assert summary["frames_processed"] >= 10


def test_a_covered_eyepiece_is_vision_blocked_announced_then_vision_back(tmp_path: Path) -> None:
    """A hand over both lenses from 1.5 to 4.0 s of the walk: the frames see almost nothing
    (the sensor's noise), which silence would pass off as a clear way. The walker hears
    "vision blocked" and feels the vision-offline pattern, no phantom hazard is cued from the
    noise, and "vision back" follows once the eyepiece has seen again for a second. (The walk
    starts before the daemon is ready, about a second on a quiet machine, more on a busy one:
    the hand stays long enough to be seen for a second whatever the start.)"""
    records, out = _walk(tmp_path, "sim:\n  noise:\n    covered_s: [1.5, 4.0]\n",
                         duration_s=6.0)
    blocked = [r for r in records if r["event"] == "vision_blocked"]
    assert len(blocked) == 1 and blocked[0]["fraction"] < 0.15
    offline = next(r for r in records if r["event"] == "vision_offline")
    assert "eyepiece blocked" in offline["reason"]
    assert "hazards.rules.min_sight_fraction 0.2 " in offline["reason"]
    unblocked = next(r for r in records if r["event"] == "vision_unblocked")
    assert unblocked["fraction"] > 0.6
    restored = next(r for r in records if r["event"] == "vision_restored")
    # blocked a second after the hand came, or after the daemon was ready (walk time 2.5 s at
    # the earliest), back a second after it went (5.0 s): at most 2.5 s apart, at least the
    # second of seeing again
    assert 1.0 <= restored["t_s"] - blocked[0]["t_s"] <= 2.5 + 0.3
    heard = [r for r in _jsonl(out / "cues.jsonl") if r["event"] == "start"]
    keys = [r["key"] for r in heard]
    assert keys[:3] == ["system_ready", "vision_blocked", "vision_restored"]
    # nothing from the noise: the only hazard heard is the step, after vision is back
    assert all(k.startswith("step_up") for k in keys[3:]) and len(keys) > 3
    belt = _jsonl(out / "belt.jsonl")
    pattern = [e for e in belt if all(m == 128 for m in e["motors"])]
    assert pattern and all(blocked[0]["t_s"] - 0.05 <= e["t"] <= restored["t_s"] + 0.05
                           for e in pattern)  # fmt: skip
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["degraded_at_end"] == []
    assert "obstacle" not in summary["hazards_met"]
    assert summary["announcements"]["vision_blocked"] == 1


def test_a_frozen_camera_is_vision_offline_announced_then_vision_back(tmp_path: Path) -> None:
    """The camera hands over the same image from 1.5 to 4.0 s of the walk (a stale buffer,
    fresh timestamps): a repeated image is not processed, a second of them is "vision
    offline", and the first new image is "vision back". (Long enough to be seen for a second
    however late the daemon is ready.)"""
    records, out = _walk(tmp_path, "sim:\n  noise:\n    frozen_s: [1.5, 4.0]\n",
                         duration_s=6.0)
    frozen = [r for r in records if r["event"] == "camera_frozen"]
    assert len(frozen) == 1
    offline = next(r for r in records if r["event"] == "vision_offline")
    assert offline["reason"].startswith("camera frozen") and "frozen_after_s" in offline["reason"]
    unfrozen = next(r for r in records if r["event"] == "camera_unfrozen")
    restored = next(r for r in records if r["event"] == "vision_restored")
    assert frozen[0]["t_s"] < unfrozen["t_s"] <= restored["t_s"]
    # frozen for 2.5 s of walk: announced a second into what the daemon saw of it, back with
    # the first frame after it (at most 1.5 s later, a few frames' slack)
    assert 0.0 < unfrozen["t_s"] - frozen[0]["t_s"] <= 1.5 + 0.3
    heard = [r["key"] for r in _jsonl(out / "cues.jsonl") if r["event"] == "start"]
    assert heard[:3] == ["system_ready", "vision_offline", "vision_restored"]
    assert all(k.startswith("step_up") for k in heard[3:])
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["frames_repeated"] >= 10  # at 15 fps, less what the loop dropped as stale
    assert summary["degraded_at_end"] == []
    assert summary["announcements"]["vision_offline"] == 1
