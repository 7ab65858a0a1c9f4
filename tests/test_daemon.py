"""End to end: ``wearaid run`` as a subprocess on simulated hardware, watched like systemd would.

A real unix datagram socket is the NOTIFY_SOCKET; the belt is the firmware emulator on a pty,
which the test owns so it can pull the cable (SIGKILL) and plug it back in; the sound goes to
the ``wav`` sink. One walk is choreographed once per module and each test checks one promise.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from firmware_bridge.spawn import EmulatorProcess, MotorState, spawn_emulator
from wearaid.audio.wav_sink import read_wav

REPO = Path(__file__).resolve().parent.parent

# A crate 3 m ahead and a slow walker: the obstacle stays in cue and belt range the whole run.
SLOW_CRATE = """\
name: slow_crate
description: a crate 3 m ahead, approached slowly (daemon tests)
walk: {speed_mps: 0.1, duration_s: 40, head: {bob_m: 0.01, pitch_deg: 1, roll_deg: 1, yaw_deg: 2}}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: box, min: [-0.35, 0.0, 3.0], max: [0.35, 0.6, 3.5], yaw_deg: 0, texture: wood}
expect:
  - {type: obstacle, at: [-0.3, 3.0], to: [0.3, 3.0], height_m: 0.6}
"""

WATCHDOG_USEC = 3_000_000


def _config_text(belt_port: str, extra: str = "") -> str:
    return (
        f"extends: {REPO / 'config' / 'sim.yaml'}\n"
        f"belt:\n  port: {belt_port}\n{extra}"
        "daemon:\n  watchdog_interval_s: 0.5\n  status_interval_s: 1.0\n"
        "  annotate_every_frames: 5\n"
    )


@dataclass
class Notify:
    """Datagrams received on the NOTIFY_SOCKET, stamped on arrival by a reader thread.

    The thread keeps reading while the test blocks on the emulator, so the times are those
    the daemon sent them at (give or take the scheduler), as systemd would see them.
    """

    sock: socket.socket
    messages: list[tuple[float, str]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        self.sock.settimeout(0.05)
        self._thread = threading.Thread(target=self._read, name="test-notify", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.messages.append((time.monotonic(), data.decode()))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.sock.close()

    def pump(self, until_s: float, proc: subprocess.Popen[bytes] | None = None) -> None:
        """Wait until ``until_s`` (or the daemon's exit)."""
        while time.monotonic() < until_s and (proc is None or proc.poll() is None):
            time.sleep(min(0.05, max(0.0, until_s - time.monotonic())))

    def wait_for(
        self, field_: str, timeout_s: float, proc: subprocess.Popen[bytes], count: int = 1
    ) -> float:
        """The receive time of the ``count``-th datagram holding ``field_``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None:
            times = self.times(field_)
            if len(times) >= count:
                return times[count - 1]
            self.pump(min(deadline, time.monotonic() + 0.1), proc)
        raise AssertionError(f"no {field_} #{count} within {timeout_s} s: {self.messages[-5:]}")

    def times(self, field_: str) -> list[float]:
        return [t for t, m in self.messages if field_ in m.split("\n")]


def _read_jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def _start_daemon(
    tmp: Path, config: Path, *extra: str
) -> tuple[subprocess.Popen[bytes], Notify, Path]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock_path = tmp / "notify.sock"
    sock.bind(str(sock_path))
    env = dict(os.environ, NOTIFY_SOCKET=str(sock_path), WATCHDOG_USEC=str(WATCHDOG_USEC),
               PYTHONUNBUFFERED="1")  # fmt: skip
    out = tmp / "out"
    log = tmp / "daemon.jsonl"
    stderr = (tmp / "stderr.txt").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "wearaid", "run", "--config", str(config), "--out", str(out),
         "--log", str(log), *extra],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr, env=env,
    )  # fmt: skip
    stderr.close()
    notify = Notify(sock)
    notify.start()
    return proc, notify, out


@dataclass
class Walk:
    """What the choreographed run left behind."""

    returncode: int
    notify: Notify
    out: Path
    log: list[dict[str, Any]]
    events: list[dict[str, Any]]
    belt_log: list[MotorState]
    failsafes_before_term: int
    failsafes_after: int
    motor_on_at_term: bool
    t_ready: float
    t_kill: float
    t_replug: float
    t_bad_hup: float
    t_good_hup: float
    t_term: float
    t_exit: float
    stderr: str


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Walk]:
    tmp = tmp_path_factory.mktemp("daemon")
    scenario = tmp / "slow_crate.yaml"
    scenario.write_text(SLOW_CRATE, encoding="utf-8")
    emulator: EmulatorProcess = spawn_emulator(motors=8, link_path=tmp / "belt")
    config = tmp / "wearaid.yaml"
    config.write_text(_config_text(emulator.port), encoding="utf-8")
    proc, notify, out = _start_daemon(tmp, config, "--scenario", str(scenario))
    try:
        t_ready = notify.wait_for("READY=1", 60.0, proc)
        notify.pump(t_ready + 2.0, proc)
        t_kill = time.monotonic()
        emulator.kill()  # the belt's cable pulled out
        notify.pump(t_kill + 1.0, proc)
        t_replug = time.monotonic()
        emulator.start()  # and plugged back in
        notify.pump(t_replug + 1.5, proc)
        config.write_text(_config_text(emulator.port, "cues:\n  min_confidence: 7.0\n"),
                          encoding="utf-8")  # fmt: skip
        t_bad_hup = time.monotonic()
        proc.send_signal(signal.SIGHUP)
        notify.wait_for("READY=1", 10.0, proc, count=2)  # rejected, READY again
        notify.pump(time.monotonic() + 0.5, proc)
        config.write_text(
            _config_text(
                emulator.port,
                "  policy: {max_intensity: 0.5, min_intensity: 0.2}\n"
                "cues:\n  profiles: {obstacle: {phrase: crate}}\n",
            ),
            encoding="utf-8",
        )
        t_good_hup = time.monotonic()
        proc.send_signal(signal.SIGHUP)
        # the cue bank is rebuilt on a worker (1-3 s here); then READY again
        notify.wait_for("READY=1", 15.0, proc, count=3)
        notify.pump(time.monotonic() + 1.0, proc)
        # SIGTERM while a motor is running, so "all off" is the daemon's doing.
        after = len(emulator.log)
        running = emulator.wait_for(lambda s: any(s.motors), 6.0, after=after)
        failsafes_before = emulator.stderr_text.count("failsafe")
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        t_exit = time.monotonic()
        time.sleep(0.6)  # longer than the belt's fail-safe: it would have tripped by now
        notify.close()
        failsafes_after = emulator.stderr_text.count("failsafe")
        yield Walk(
            returncode=proc.returncode, notify=notify, out=out,
            log=_read_jsonl(tmp / "daemon.jsonl"), events=_read_jsonl(out / "events.jsonl"),
            belt_log=emulator.log, failsafes_before_term=failsafes_before,
            failsafes_after=failsafes_after, motor_on_at_term=running is not None,
            t_ready=t_ready, t_kill=t_kill, t_replug=t_replug,
            t_bad_hup=t_bad_hup, t_good_hup=t_good_hup, t_term=t_term, t_exit=t_exit,
            stderr=(tmp / "stderr.txt").read_text(encoding="utf-8"),
        )  # fmt: skip
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        notify.close()
        emulator.stop()


def _log_events(walk: Walk, name: str) -> list[dict[str, Any]]:
    return [r for r in walk.log if r["event"] == name]


def test_ready_status_and_watchdog_pings(walk: Walk) -> None:
    assert walk.returncode == 0, walk.stderr[-2000:]
    ready = [m for _, m in walk.notify.messages if "READY=1" in m.split("\n")]
    assert ready and "STATUS=running" in ready[0]
    statuses = [m for _, m in walk.notify.messages if m.startswith("STATUS=")]
    assert any("frames" in s for s in statuses)  # a line a person can read
    pings = walk.notify.times("WATCHDOG=1")
    assert pings and min(pings) > walk.t_ready - 0.05  # only from the loop, after READY
    # pinged at least twice per WATCHDOG_USEC all through the run: systemd never fired
    run_s = walk.t_term - walk.t_ready
    assert len(pings) >= run_s / (WATCHDOG_USEC / 1e6)
    gaps = np.diff([walk.t_ready, *pings])
    assert gaps.max() < WATCHDOG_USEC / 1e6
    stopping = walk.notify.times("STOPPING=1")
    assert len(stopping) == 1 and stopping[0] >= walk.t_term - 0.05


def test_hazards_reported_and_cued_into_the_wav(walk: Walk) -> None:
    reports = [e for e in walk.events if e["event"] == "hazards"]
    types = {h["type"] for e in reports for h in e["hazards"]}
    assert "obstacle" in types
    near = [h for e in reports for h in e["hazards"] if h["type"] == "obstacle"]
    # The crate: 3 m ahead, then nearer (the hazard layer is still being tuned, so a stray
    # detection elsewhere does not fail this; most reports must be the crate).
    on_crate = [h for h in near if 0.3 < h["distance_m"] < 3.5 and abs(h["bearing_deg"]) < 20]
    assert len(on_crate) >= 0.8 * len(near)
    cues = [e for e in walk.events if e["event"] == "cue" and e["kind"] == "start"]
    assert any(c["name"] == "obstacle" and c["reason"] == "cue" for c in cues)
    assert any(c["name"] == "system_ready" for c in cues)
    # The sound as heard: non-silent, and the sink's own start times are the cue times.
    samples, rate = read_wav(walk.out / "cues.wav")
    assert rate == 44100 and samples.shape[1] == 2
    assert np.abs(samples).max() > 1000
    starts = [r for r in _read_jsonl(walk.out / "cues.jsonl") if r["event"] == "start"]
    sink_times = {round(r["t_s"], 6) for r in starts}
    assert {round(c["cue_t_s"], 6) for c in cues} <= sink_times
    assert len(starts) == len(cues)


def test_frame_to_cue_latency_is_measured_from_capture(walk: Walk) -> None:
    summary = json.loads((walk.out / "summary.json").read_text(encoding="utf-8"))
    hazard_cues = [e for e in walk.events if e["event"] == "cue" and e.get("reason") == "cue"]
    lat = [(c["cue_t_s"] - c["frame_t_s"]) * 1e3 for c in hazard_cues]
    assert lat and all(v > 0 for v in lat)
    assert summary["frame_to_cue_ms"]["n"] == len(lat)
    assert summary["frame_to_cue_ms"]["max"] == pytest.approx(max(lat), abs=0.05)
    assert summary["frames_processed"] > 20
    # every frame read was processed (the first to warm the stages up) or dropped as stale,
    # but for one left when it stopped
    assert summary["frames_warm_up"] == 1
    # the planar detector's kernels were all loaded before READY (planes.warmup)
    events = [r["event"] for r in walk.log]
    assert "kernels_ready" in events and "kernels_warm_up_failed" not in events
    assert events.index("kernels_ready") < events.index("ready")
    handled = (summary["frames_processed"] + summary["frames_warm_up"]
               + summary["frames_dropped"] + summary["bad_frames"]
               + summary["frames_discarded"])  # fmt: skip
    assert handled <= summary["frames_read"] <= handled + 1
    assert summary["hazards_met"].get("obstacle", 0) >= 1
    assert set(summary["stage_ms"]) >= {"disparity", "clustering", "hazards", "total"}
    frames = sorted((walk.out / "frames").glob("*.png"))
    assert len(frames) >= 3  # every 5th frame, annotated


def test_belt_commands_reach_the_emulator_and_survive_a_replug(walk: Walk) -> None:
    before = [s for s in walk.belt_log if walk.t_ready < s.t < walk.t_kill]
    after = [s for s in walk.belt_log if walk.t_replug < s.t < walk.t_term]
    assert any(any(s.motors) for s in before)
    assert any(any(s.motors) for s in after)  # the daemon drove the belt again after replug
    # motor 0 is the front centre: the crate straight ahead drives it (or its neighbours)
    on = {m for s in before for m, v in enumerate(s.motors) if v}
    assert on <= {7, 0, 1}
    states = [r["state"] for r in _log_events(walk, "belt_state")]
    assert "lost" in states and states[-1] == "connected"
    status = [e["status"] for e in walk.events if e["event"] == "status"]
    assert status.index("belt_offline") < status.index("belt_restored")


def test_sighup_with_an_invalid_config_keeps_the_old_one(walk: Walk) -> None:
    rejected = _log_events(walk, "reload_rejected")
    assert len(rejected) == 1
    assert any("cues.min_confidence" in p and "7.0" in p for p in rejected[0]["problems"])
    # RELOADING=1 carried MONOTONIC_USEC, and READY=1 followed
    reloading = [(t, m) for t, m in walk.notify.messages if "RELOADING=1" in m.split("\n")]
    assert len(reloading) == 2
    assert all("MONOTONIC_USEC=" in m for _, m in reloading)
    ready_after = [t for t in walk.notify.times("READY=1") if t > reloading[0][0]]
    assert len(ready_after) == 2
    # frames kept flowing after the rejection
    later = [e for e in walk.events if e["event"] == "hazards" and e["t_s"] > rejected[0]["t_s"]]
    assert len(later) > 5


def test_sighup_with_a_valid_config_takes_effect_without_stalling(walk: Walk) -> None:
    applied = _log_events(walk, "reload_applied")
    assert len(applied) == 1
    assert {"belt.policy.max_intensity", "cues.profiles.obstacle.phrase"} <= set(
        applied[0]["changed"]
    )
    requested = _log_events(walk, "reload_requested")[-1]["t_s"]
    # the bank was rebuilt off the loop: frames were processed meanwhile
    during = [e for e in walk.events if e["event"] == "hazards"
              and requested < e["t_s"] < applied[0]["t_s"]]  # fmt: skip
    assert len(during) >= 2
    belt = [e for e in walk.events if e["event"] == "belt"]
    old = [c["intensity"] for e in belt if e["t_s"] < requested for c in e["commands"]]
    new = [c["intensity"] for e in belt if e["t_s"] > applied[0]["t_s"] for c in e["commands"]]
    assert old and max(old) > 0.5
    assert new and max(new) <= 0.5  # the new belt.policy.max_intensity


def test_sigterm_stops_the_motors_and_exits_within_a_second(walk: Walk) -> None:
    assert walk.returncode == 0
    assert walk.motor_on_at_term, "no motor was running to be stopped"
    assert walk.t_exit - walk.t_term < 1.0
    assert walk.belt_log, "the emulator logged nothing"
    last = walk.belt_log[-1]
    assert not any(last.motors)
    # (a pulsing pattern may have turned its motor off itself in the instant between the
    # harness seeing it on and sending SIGTERM: 0.3 ms once; then nothing was left to stop)
    assert walk.t_term - 0.05 <= last.t <= walk.t_exit + 0.05
    assert walk.failsafes_after == walk.failsafes_before_term  # off by STOP, not by fail-safe
