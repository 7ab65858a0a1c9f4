"""``wearaid run``: the composition root, from the eyepiece to the walker's ears and waist.

One main thread runs the loop: take the newest frame, run the vision stages, drive the cue
player and the belt, and look after the devices, signals and systemd. Around it:

- the capture thread (:class:`~wearaid.daemon.grabber.FrameGrabber`), newest frame only;
- the belt link's own thread (firmware_bridge), which reconnects a lost belt by itself;
- short-lived workers: a configuration reload (cue bank built off the loop), opening a belt
  that was missing at start, plugging the simulated belt back in, writing annotated frames.

Device failures degrade, are announced to the walker, and are retried; they never stop the
daemon. A bad frame is logged and skipped. SIGTERM switches the motors off first and exits.
"""

from __future__ import annotations

import contextlib
import enum
import math
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, MutableMapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from firmware_bridge.link import LinkState
from wearaid.audio.base import AudioSink
from wearaid.audio.null_sink import NullSink
from wearaid.audio.registry import open_audio_sink
from wearaid.belt.base import HapticBelt, PulseCommand
from wearaid.belt.config import EMULATOR_PORT
from wearaid.belt.policy import BeltPolicyState, plan_belt
from wearaid.belt.serial_belt import SerialBelt, open_belt
from wearaid.capture.base import Imu, StereoCamera, StereoFrame
from wearaid.capture.registry import open_camera, open_imu
from wearaid.config import Config, load_config
from wearaid.cues.bank import CueBank, build_bank
from wearaid.cues.player import CueEvent, CuePlayer
from wearaid.daemon.grabber import CameraEvent, CameraState, FrameGrabber
from wearaid.daemon.logs import JsonLines, Log
from wearaid.daemon.notify import Notifier
from wearaid.depth.alignment import AlignmentState
from wearaid.depth.calibration import StereoCalibration
from wearaid.depth.offset import OffsetState
from wearaid.errors import ConfigError, DataError, DeviceError
from wearaid.hazards.types import Hazard
from wearaid.pipeline import STAGES, FrameResult, Pipeline
from wearaid.planes.warmup import warm_up_kernels
from wearaid.schema import to_plain

#: Sections whose change needs the devices reopened: a reload logs them and keeps the old.
RESTART_KEYS = ("camera", "imu", "sim", "audio", "belt.port", "belt.motors", "belt.link")


class _Terminated(Exception):  # noqa: N818 - a control-flow signal, not a failure
    """SIGTERM during start-up: raised at a checkpoint, or inside the cue bank's rendering."""


@dataclass
class RunOptions:
    """What the command line adds to the config file.

    Attributes
    ----------
    config_path : the file (re-read on SIGHUP)
    scenario : sim camera: a built-in scenario name or a .yaml path (default sim.scenario)
    duration_s : sim camera: walk time to run (default: the scenario's)
    out_dir : write events.jsonl, the audio, the belt log, frames/ and summary.json here
    """

    config_path: Path
    scenario: str | None = None
    duration_s: float | None = None
    out_dir: Path | None = None


@dataclass
class RunStats:
    """Counts and figures that end up in summary.json."""

    frames_processed: int = 0
    warm_up_frames: int = 0
    frames_discarded: int = 0  # captured before a loss was announced
    frames_repeated: int = 0  # the very same image as the last (not processed)
    bad_frames: int = 0
    hazard_reports: int = 0
    tracks: dict[str, set[int]] = field(default_factory=dict)
    cues: Counter[str] = field(default_factory=Counter)
    status_cues: Counter[str] = field(default_factory=Counter)
    belt_commands: int = 0
    belt_errors: int = 0
    latency_ms: list[float] = field(default_factory=list)
    belt_drive_ms: list[float] = field(default_factory=list)
    hazard_latency_ms: list[float] = field(default_factory=list)
    timings_ms: dict[str, list[float]] = field(default_factory=dict)
    reloads_applied: int = 0
    reloads_rejected: int = 0
    annotated: int = 0
    annotate_skipped: int = 0


class _Health(enum.Enum):
    OK = "ok"
    OFFLINE = "offline"


def check_frame(frame: StereoFrame, calibration: StereoCalibration) -> None:
    """Raise DataError unless ``frame`` is a pair the calibrated stages can take.

    A camera backend that hands over a truncated or mis-sized buffer must cost one frame,
    not the daemon.
    """
    width, height = calibration.image_size
    for eye, image in (("left", frame.left), ("right", frame.right)):
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise DataError(f"frame {frame.index}: {eye}: expected a uint8 image, got "
                            f"{getattr(image, 'dtype', type(image).__name__)!r}")  # fmt: skip
        if image.shape != (height, width):
            raise DataError(f"frame {frame.index}: {eye}: expected shape {(height, width)} (the "
                            f"calibration's), got {image.shape}")  # fmt: skip
    if not math.isfinite(frame.t_s):
        raise DataError(f"frame {frame.index}: t_s: expected a finite time, got {frame.t_s!r}")


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


@dataclass
class ImuHealth:
    """When to tell the walker about the IMU: offline at its first failing read, back only
    once its reads have been good for ``restored_after_s`` (a flapping IMU is announced
    offline once, not at every flap)."""

    restored_after_s: float
    told_failing: bool = False
    good_since: float | None = None

    def update(self, failing: bool, now: float) -> str | None:
        """The status cue due now ("imu_offline", "imu_restored"), or None."""
        if failing:
            self.good_since = None
            if self.told_failing:
                return None
            self.told_failing = True
            return "imu_offline"
        if not self.told_failing:
            return None
        if self.good_since is None:
            self.good_since = now
        if now - self.good_since < self.restored_after_s:
            return None
        self.told_failing, self.good_since = False, None
        return "imu_restored"


@dataclass
class SightMonitor:
    """Whether the eyepiece sees: blocked once its frames' sight (``FrameResult.sight``) has
    stayed under ``min_fraction`` for ``lost_after_s``, seeing again once it has stayed at
    ``restored_fraction`` or more for ``restored_after_s`` (one dark frame, or one bright
    one while covered, changes nothing)."""

    min_fraction: float
    lost_after_s: float
    restored_fraction: float
    restored_after_s: float
    blocked: bool = False
    since: float | None = None  # when the run of frames that may change the state began

    def update(self, fraction: float, now: float) -> str | None:
        """``"blocked"`` or ``"clear"`` when the state changes with this frame, else None."""
        leaving = (fraction >= self.restored_fraction if self.blocked
                   else fraction < self.min_fraction)  # fmt: skip
        if not leaving:
            self.since = None
            return None
        if self.since is None:
            self.since = now
        if now - self.since < (self.restored_after_s if self.blocked else self.lost_after_s):
            return None
        self.blocked, self.since = not self.blocked, None
        return "blocked" if self.blocked else "clear"


@dataclass
class FrozenMonitor:
    """Whether the camera is frozen: it has handed over the very same pair, bit for bit, for
    ``after_s`` (a live sensor's noise never repeats a frame; a driver returning a stale
    buffer does)."""

    after_s: float
    frozen: bool = False
    _last: tuple[NDArray[np.uint8], NDArray[np.uint8], float] | None = None
    _since: float | None = None  # when the image now repeated was first seen

    def update(self, left: NDArray[np.uint8], right: NDArray[np.uint8], t_s: float) -> tuple[
        bool, str | None
    ]:
        """Whether this pair repeats the last one, and ``"frozen"`` or ``"moving"`` when the
        state changes with it (else None)."""
        last = self._last
        repeat = (last is not None and np.array_equal(left, last[0])
                  and np.array_equal(right, last[1]))  # fmt: skip
        if not repeat:
            self._last, self._since = (left, right, t_s), None
            if self.frozen:
                self.frozen = False
                return False, "moving"
            return False, None
        if self._since is None:
            self._since = last[2] if last is not None else t_s
        if not self.frozen and t_s - self._since >= self.after_s:
            self.frozen = True
            return True, "frozen"
        return True, None


def _changed_keys(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Dotted key paths whose values differ between two plain mappings."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for key in sorted(set(old) | set(new)):
            path = f"{prefix}.{key}" if prefix else str(key)
            out.extend(_changed_keys(old.get(key), new.get(key), path))
        return out
    return [] if old == new else [prefix]


def _hazard_record(h: Hazard) -> dict[str, Any]:
    record: dict[str, Any] = {
        "type": h.type.value, "track_id": h.track_id, "distance_m": round(h.distance_m, 3),
        "bearing_deg": round(h.bearing_deg, 1), "height_m": round(h.height_m, 3),
        "extent_m": round(h.extent_m, 3), "confidence": round(h.confidence, 3),
        "first_seen_s": h.first_seen_s, "last_seen_s": h.last_seen_s,
    }  # fmt: skip
    if h.steps is not None:
        record.update(steps=h.steps, riser_m=h.riser_m, tread_m=h.tread_m)
    return record


def _cue_record(ev: CueEvent) -> dict[str, Any]:
    return {
        "kind": ev.kind, "key": ev.key, "name": ev.name, "track_id": ev.track_id,
        "bearing_deg": round(ev.bearing_deg, 1), "distance_m": round(ev.distance_m, 3),
        "level": ev.level, "reason": ev.reason, "cue_t_s": ev.t_s,
    }  # fmt: skip


def _command_record(c: PulseCommand) -> dict[str, Any]:
    return {"motor": c.motor, "intensity": round(c.intensity, 3), "on_s": round(c.on_s, 3),
            "off_s": round(c.off_s, 3), "pulses": c.pulses}  # fmt: skip


class _AnnotationWriter:
    """Writes annotated frames on a thread; a full queue skips frames instead of waiting."""

    def __init__(self, folder: Path, capacity: int) -> None:
        from wearaid.annotate import WalkOverlay

        self.overlay = WalkOverlay(folder)
        self._queue: queue.Queue[FrameResult | None] = queue.Queue(capacity)
        self.written = 0
        self.skipped = 0
        self.failed = 0
        self._thread = threading.Thread(target=self._run, name="wearaid-annotate", daemon=True)
        self._thread.start()

    def add(self, result: FrameResult) -> None:
        try:
            self._queue.put_nowait(result)
        except queue.Full:
            self.skipped += 1

    def _run(self) -> None:
        while True:
            result = self._queue.get()
            if result is None:
                return
            try:
                self.overlay.add(result)
                self.written += 1
            except Exception:  # a picture must never take the daemon down
                self.failed += 1

    def close(self, *, drain: bool, join_s: float) -> None:
        if not drain:
            with contextlib.suppress(queue.Empty):
                while True:
                    self._queue.get_nowait()
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=join_s)
        self._thread.join(join_s if not drain else None)


class Daemon:
    """One run of wearaid: open the devices, loop over frames, shut down cleanly.

    Parameters
    ----------
    config : the validated configuration
    options : the command line's additions
    log_out : where the JSON log lines go (stdout under systemd)
    environ : the process environment (``NOTIFY_SOCKET``, ``WATCHDOG_USEC``)
    progress : a stream for a human progress line now and then (None: quiet)
    camera_opener : opens the camera from the config (default: the registry's
        ``camera.backend``, with the run's --scenario and --duration for ``sim``)
    """

    def __init__(
        self,
        config: Config,
        options: RunOptions,
        *,
        log_out: JsonLines,
        environ: MutableMapping[str, str] | None = None,
        progress: IO[str] | None = None,
        camera_opener: Callable[[Config], StereoCamera] | None = None,
    ) -> None:
        self.config = config
        self.options = options
        self.log = Log(log_out)
        self.notifier = Notifier(environ)
        self.progress = progress
        self._camera_opener = camera_opener
        self.stats = RunStats()
        self._stop_requested = False
        self._closing = threading.Event()  # set when shutting down: wakes the workers
        self._reload_requested = False
        self._starting = True
        self._interruptible = False  # SIGTERM raises _Terminated (only around pure rendering)
        self._events: JsonLines | None = None
        self._sink: AudioSink | None = None
        self._player: CuePlayer | None = None
        self._audio = _Health.OFFLINE
        self._audio_attempts = 0
        self._audio_retry_at = math.inf
        self._audio_signal_due_s = math.inf  # when the belt next says "no sound"
        self._belt_quiet_until_s = -math.inf  # a status pattern is playing on the belt
        self._belt: HapticBelt | None = None
        self._belt_state = BeltPolicyState()
        self._belt_link_state: LinkState | None = None
        self._imu_health = ImuHealth(self.config.daemon.imu_restored_after_s)
        self._sight = self._new_sight_monitor()
        self._frozen = FrozenMonitor(self.config.daemon.frozen_after_s)
        self._belt_queue: queue.SimpleQueue[LinkState | HapticBelt | DeviceError] = (
            queue.SimpleQueue()
        )
        self._belt_opener: threading.Thread | None = None
        self._replug: threading.Thread | None = None
        self._emulator_dead_since: float | None = None
        self._camera_queue: queue.SimpleQueue[CameraEvent] = queue.SimpleQueue()
        self._grabber: FrameGrabber | None = None
        self._pipeline: Pipeline | None = None
        self._vision = _Health.OFFLINE
        self._vision_announced = False
        self._alignment: AlignmentState | None = None  # the stream's pair's rows, latest
        self._offset = OffsetState()  # the stream's disparity offset, latest
        self._camera_ended = False
        self._last_frame_s: float | None = None
        self._stream_started_s = -math.inf
        self._offline_since_s = -math.inf
        self._last_watchdog_s = -math.inf
        self._last_status_s = -math.inf
        self._reload_thread: threading.Thread | None = None
        self._reload_queue: queue.SimpleQueue[tuple[Config, CueBank] | ConfigError] = (
            queue.SimpleQueue()
        )
        self._writer: _AnnotationWriter | None = None
        self._started_s = self._ready_s = time.monotonic()
        self._stop_signal_s: float | None = None
        self.final_summary: dict[str, Any] | None = None

    # -- the run ----------------------------------------------------------------------------

    @property
    def stopped_by_signal(self) -> bool:
        """Whether SIGTERM or SIGINT stopped the run (not the end of a finite source)."""
        return self._stop_signal_s is not None

    def run(self) -> int:
        """Run until SIGTERM/SIGINT (or the end of a finite source); return the exit status."""
        previous = self._install_signals()
        try:
            try:
                self._start()
            except _Terminated:
                self._stop_requested = True
            self._starting = False
            if not self._stop_requested:
                self._loop()
        finally:
            self._shutdown()
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        return 0

    def _install_signals(self) -> dict[int, Any]:
        def on_stop(signum: int, _frame: FrameType | None) -> None:
            self._stop_requested = True
            if self._stop_signal_s is None:
                self._stop_signal_s = time.monotonic()
            if self._interruptible:
                raise _Terminated(signal.Signals(signum).name)

        def on_hup(_signum: int, _frame: FrameType | None) -> None:
            self._reload_requested = True

        previous: dict[int, Any] = {}
        for signum, handler in (
            (signal.SIGTERM, on_stop), (signal.SIGINT, on_stop), (signal.SIGHUP, on_hup),
        ):  # fmt: skip
            previous[signum] = signal.signal(signum, handler)
        return previous

    # -- start-up -----------------------------------------------------------------------------

    def _start(self) -> None:
        cfg = self.config
        out = self.options.out_dir
        self.log.info("starting", config=str(self.options.config_path),
                      camera=cfg.camera.backend, imu=cfg.imu.backend, audio=cfg.audio.backend,
                      belt=cfg.belt.port,
                      out=str(out) if out else None, notify=self.notifier.enabled,
                      watchdog_s=self.notifier.watchdog_s)  # fmt: skip
        self.notifier.status("starting: opening the sound, the belt and the eyepiece")
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            self._events = JsonLines.to_file(out / "events.jsonl")
            if cfg.daemon.annotate_every_frames > 0:
                self._writer = _AnnotationWriter(out / "frames", cfg.daemon.annotate_queue_frames)
        self._open_audio(first=True)
        self._checkpoint()
        self._open_belt_or_retry()
        self._checkpoint()
        self._grabber = FrameGrabber(
            self._open_camera_and_imu,
            retry_initial_s=cfg.daemon.camera_retry_initial_s,
            retry_max_s=cfg.daemon.camera_retry_max_s,
            on_event=self._camera_queue.put,
        )
        self._grabber.start()
        # READY only once the camera has either streamed or failed (then announced).
        deadline = time.monotonic() + cfg.daemon.camera_open_timeout_s
        first: CameraEvent | None = None
        while first is None and time.monotonic() < deadline:
            self._checkpoint()
            with contextlib.suppress(queue.Empty):
                first = self._camera_queue.get(timeout=cfg.daemon.frame_wait_s)
        now = time.monotonic()
        if first is not None:
            self._on_camera_event(first, now)
        if first is not None and first.state is CameraState.STREAMING:
            self._warm_up()
            now = time.monotonic()
        if self._vision is not _Health.OK:
            self._set_vision_offline(now, first.error if first else "no frame at start")
        self._drain_belt_queue(now)
        problems = self._degraded()
        if not problems:
            self._announce("system_ready", now)
        status = "running" if not problems else f"degraded: {', '.join(problems)}"
        self.log.info("ready", status=status)
        self.notifier.ready(status)
        self._last_status_s = self._ready_s = now

    def _warm_up(self) -> None:
        """Run the first frame through the stages once, then forget it, before READY.

        numba loads its compiled kernels on their first call (about 0.5 s here): that frame
        would otherwise be a stale outlier in the latency and a late first warning. Before it,
        every kernel is loaded on rendered frames that reach them all
        (``planes.warmup``): a kernel first needed mid-walk (the first flight up) would stall
        that frame, by 0.8 s where the cache was cold.
        """
        if self._grabber is None:
            return
        try:
            took = warm_up_kernels()
        except Exception as exc:  # the frames will compile what it did not
            self.log.error("kernels_warm_up_failed", error=f"{type(exc).__name__}: {exc}")
        else:
            self.log.info("kernels_ready", took_s=round(took, 3))
        frame = self._grabber.take(self.config.daemon.camera_open_timeout_s)
        calibration = self._grabber.calibration
        if frame is None or calibration is None:
            return
        self._pipeline = Pipeline(calibration, self.config)
        t0 = time.monotonic()
        try:
            check_frame(frame, calibration)
            # a rig misaligned beyond repair is announced in place of "ready"
            self._check_alignment(self._pipeline.process(frame), time.monotonic())
        except DataError as exc:
            self.log.warning("bad_frame", index=frame.index, error=str(exc), warm_up=True)
        self._pipeline.reset()
        self.stats.warm_up_frames += 1
        self.log.info("warmed_up", frame=frame.index, took_s=round(time.monotonic() - t0, 3))

    def _checkpoint(self) -> None:
        if self._stop_requested:
            raise _Terminated("stop requested during start-up")

    def _new_player(self, sink: AudioSink) -> CuePlayer:
        # Rendering the bank takes a second or more and holds no device or child process
        # (espeak-ng is killed by subprocess.run if interrupted): SIGTERM may cut it short.
        self._interruptible = True
        try:
            self._checkpoint()
            return CuePlayer(self.config.cues, sink)
        finally:
            self._interruptible = False

    def _open_camera_and_imu(self) -> tuple[StereoCamera, Imu | None]:
        cfg = self.config
        if self._camera_opener is not None:
            camera = self._camera_opener(cfg)
        else:
            options: dict[str, Any] = {}
            if cfg.camera.backend == "sim":
                options = {"scenario": self.options.scenario,
                           "duration_s": self.options.duration_s}  # fmt: skip
            camera = open_camera(cfg, **options)
        try:
            imu = open_imu(cfg, camera=camera)
        except (DeviceError, ConfigError):
            camera.close()
            raise
        return camera, imu

    def _open_audio(self, *, first: bool) -> bool:
        cfg = self.config
        out = self.options.out_dir
        if out is not None and not first:
            out = out / f"audio-reopened-{self._audio_attempts}"
        try:
            sink = open_audio_sink(cfg, out_dir=out)
        except DeviceError as exc:
            self._audio_attempts += 1
            delay = min(cfg.daemon.audio_retry_initial_s * 2 ** (self._audio_attempts - 1),
                        cfg.daemon.audio_retry_max_s)  # fmt: skip
            self._audio_retry_at = time.monotonic() + delay
            self.log.error("audio_offline", error=str(exc), retry_in_s=delay,
                           note="the belt carries every warning")  # fmt: skip
            if first:
                # The bank is built now so the player is ready the moment a device answers.
                self._player = self._new_player(NullSink(cfg.audio.sample_rate_hz))
                self._audio_went_offline(time.monotonic())
            self._audio = _Health.OFFLINE
            return False
        if self._player is None:
            try:
                self._player = self._new_player(sink)
            except BaseException:
                sink.close()
                raise
            report = self._player.report
            self.log.info("cue_bank", buffers=report.buffers, megabytes=report.bytes / 1e6,
                          build_s=report.build_s)  # fmt: skip
        else:
            self._player.use_sink(sink)
        if self._sink is not None:
            self._sink.close()
        self._sink = sink
        self._audio = _Health.OK
        self._audio_attempts = 0
        self._audio_retry_at = math.inf
        self._audio_signal_due_s = math.inf
        self.log.info("audio_open", backend=cfg.audio.backend, sample_rate_hz=sink.sample_rate_hz)
        return True

    def _open_belt_or_retry(self) -> None:
        cfg = self.config
        log_path = None
        if self.options.out_dir is not None and cfg.belt.port == EMULATOR_PORT:
            log_path = self.options.out_dir / "belt.jsonl"
        try:
            belt = open_belt(cfg.belt, emulator_log=log_path, on_state_change=self._belt_queue.put)
        except DeviceError as exc:
            self.log.error("belt_offline", error=str(exc), note="audio carries every warning")
            self._belt_link_state = LinkState.LOST
            self._announce("belt_offline", time.monotonic())
            self._belt_opener = threading.Thread(
                target=self._retry_belt, args=(log_path,), name="wearaid-belt-open", daemon=True
            )
            self._belt_opener.start()
            return
        self._belt = belt
        self._belt_link_state = belt.state
        self.log.info("belt_open", port=cfg.belt.port, motors=belt.motor_count)

    def _retry_belt(self, log_path: Path | None) -> None:
        cfg = self.config.daemon
        delay = cfg.belt_retry_initial_s
        while not self._closing.wait(delay):
            try:
                belt = open_belt(self.config.belt, emulator_log=log_path,
                                 on_state_change=self._belt_queue.put)  # fmt: skip
            except DeviceError as exc:
                self._belt_queue.put(exc)
                delay = min(2 * delay, cfg.belt_retry_max_s)
                continue
            self._belt_queue.put(belt)
            return

    # -- the loop -----------------------------------------------------------------------------

    def _loop(self) -> None:
        if self._grabber is None:
            raise RuntimeError("the loop started before the camera")
        while not self._stop_requested:
            frame = self._grabber.take(self.config.daemon.frame_wait_s)
            now = time.monotonic()
            while True:
                try:
                    self._on_camera_event(self._camera_queue.get_nowait(), now)
                except queue.Empty:
                    break
            if frame is not None:
                self._process(frame)
                now = time.monotonic()
            elif self._camera_ended:
                self.log.info("source_ended", note="the simulated walk is over")
                break
            self._housekeeping(now)

    def _process(self, frame: StereoFrame) -> None:
        calibration = self._grabber.calibration if self._grabber is not None else None
        if calibration is not None and (
            self._pipeline is None or self._pipeline.depth_stage.calibration is not calibration
        ):
            # a camera (re)opened: its own calibration, and a fresh stream
            self._pipeline = Pipeline(calibration, self.config)
        if self._pipeline is None:
            return
        if self._vision is not _Health.OK and frame.t_s <= self._offline_since_s:
            # captured before the walker was told vision is off: its warnings would follow
            # that announcement and contradict it
            self.stats.frames_discarded += 1
            return
        try:
            check_frame(frame, self._pipeline.depth_stage.calibration)
            if self._check_frozen(frame):
                # the very same image again: nothing new in it, but a frame did come (it is
                # the frozen check's to say so, not the no-frame timeout's)
                self._last_frame_s = time.monotonic()
                return
            result = self._pipeline.process(frame)
        except DataError as exc:
            self.stats.bad_frames += 1
            self.log.warning("bad_frame", index=frame.index, error=str(exc))
            return
        done_s = time.monotonic()
        self._last_frame_s = done_s
        self._check_alignment(result, done_s)
        self._check_offset(result)
        self._check_sight(result, frame.t_s, done_s)
        if (
            self._vision is not _Health.OK
            and not self._misaligned
            and not self._sight.blocked
            and not self._frozen.frozen
            and self._grabber is not None
            and (self._grabber.state is CameraState.STREAMING)
        ):
            self._set_vision_online(done_s)  # frames resumed after a stall
        stats = self.stats
        stats.frames_processed += 1
        stats.hazard_latency_ms.append((done_s - frame.t_s) * 1e3)
        for stage, ms in result.timings_ms.items():
            stats.timings_ms.setdefault(stage, []).append(ms)
        if stats.frames_processed % self.config.daemon.timings_every_frames == 1:
            self.log.debug("frame", index=frame.index, source_t_s=frame.source_t_s,
                           frame_to_result_ms=round((done_s - frame.t_s) * 1e3, 1),
                           timings_ms={k: round(v, 1) for k, v in result.timings_ms.items()},
                           hazards=len(result.hazards), up=result.up_source)  # fmt: skip
        if self._misaligned or self._sight.blocked:
            return  # the walker was told vision is off: nothing from this depth is cued
        hazards = result.hazards
        if hazards:
            stats.hazard_reports += 1
            for h in hazards:
                stats.tracks.setdefault(h.type.value, set()).add(h.track_id)
            self._event("hazards", frame=frame.index, frame_t_s=frame.t_s,
                        source_t_s=frame.source_t_s,
                        hazards=[_hazard_record(h) for h in hazards])  # fmt: skip
        self._cue(hazards, frame)
        self._drive_belt(hazards, time.monotonic(), frame=frame)
        if self._writer is not None and frame.index % self.config.daemon.annotate_every_frames == 0:
            self._writer.add(result)

    @property
    def _misaligned(self) -> bool:
        """The pair's rows are beyond repair: its depth is not used."""
        return self._alignment is not None and self._alignment.misaligned

    def _check_alignment(self, result: FrameResult, now: float) -> None:
        """Vision goes offline while the pair's rows are misaligned beyond correction (its
        matches, and so every hazard or its absence, are not to be trusted), and comes back
        once a measurement finds them within reach again."""
        alignment = result.depth.alignment
        if alignment is None:
            return
        was_corrected = self._alignment is not None and self._alignment.correction is not None
        was_misaligned = self._misaligned
        self._alignment = alignment
        turn = alignment.estimate
        if turn is not None and (alignment.correction is not None) != was_corrected:
            self.log.info("camera_alignment", corrected=not was_corrected,
                          pitch_deg=round(turn.pitch_deg, 3), roll_deg=round(turn.roll_deg, 3))
        if alignment.misaligned == was_misaligned:
            return
        if turn is not None and alignment.misaligned:
            reason = (f"camera misaligned: the right camera is turned {turn.pitch_deg:+.2f} deg "
                      f"(pitch) and {turn.roll_deg:+.2f} deg (roll) from its calibration, "
                      f"beyond depth.align_max_deg {self.config.depth.align_max_deg}; "
                      "recalibrate the eyepiece")
            self.log.error("camera_misaligned", pitch_deg=round(turn.pitch_deg, 3),
                           roll_deg=round(turn.roll_deg, 3))
            self._set_vision_offline(now, reason, note="walker told; the alignment is measured "
                                     "again every depth.align_every_frames frames")
        else:
            self.log.info("camera_realigned")

    def _check_frozen(self, frame: StereoFrame) -> bool:
        """Whether ``frame`` repeats the last pair bit for bit (then it is not processed);
        vision goes offline once the camera has done so for ``daemon.frozen_after_s``, and
        comes back with the first new image."""
        repeat, change = self._frozen.update(frame.left, frame.right, frame.t_s)
        if repeat:
            self.stats.frames_repeated += 1
        if change == "frozen":
            after = self._frozen.after_s
            self.log.error("camera_frozen", index=frame.index,
                           frames_repeated=self.stats.frames_repeated)
            self._set_vision_offline(
                time.monotonic(), f"camera frozen: the very same image for {after:g} s "
                f"(daemon.frozen_after_s), a stale buffer", note="walker told; every frame is "
                "compared with the last")
        elif change == "moving":
            self.log.info("camera_unfrozen", index=frame.index)
        return repeat

    def _new_sight_monitor(self) -> SightMonitor:
        cfg = self.config.daemon
        low = self.config.hazards.rules.min_sight_fraction
        return SightMonitor(low, cfg.sight_lost_after_s, max(cfg.sight_restored_fraction, low),
                            cfg.sight_restored_after_s)

    def _check_sight(self, result: FrameResult, t_s: float, now: float) -> None:
        """Vision goes offline ("vision blocked") while the eyepiece sees too little depth
        where the ground should be (a hand over it, darkness, glare): no hazard found there
        would otherwise sound like a clear way. It comes back when the depth does."""
        fraction = result.sight
        change = self._sight.update(fraction, t_s)
        if change == "blocked":
            reason = (f"eyepiece blocked: {fraction:.0%} of the lower half's pixels have a "
                      f"depth, under hazards.rules.min_sight_fraction {self._sight.min_fraction:g}"
                      f" for {self._sight.lost_after_s:g} s (covered, dark, glare or fogged?)")
            self.log.error("vision_blocked", fraction=round(fraction, 3))
            self._set_vision_offline(now, reason, cue="vision_blocked",
                                     note="walker told; every frame is looked at")
        elif change == "clear":
            self.log.info("vision_unblocked", fraction=round(fraction, 3))

    def _check_offset(self, result: FrameResult) -> None:
        """Log when the disparity offset read off the ground goes beyond
        ``depth.offset_max_px`` or back within it. Only logged: a long slope reads as an offset
        too, and the depth is neither corrected nor distrusted for it."""
        before, offset = self._offset, result.offset
        self._offset = offset
        if offset.estimate is None or offset.drifted == before.drifted:
            return
        if offset.drifted:
            self.log.warning("disparity_offset", offset_px=round(offset.estimate, 3),
                             frames=len(offset.measured),
                             note="the ground disagrees with the IMU's gravity as a right "
                             "camera yawed since calibration would make it (or a long "
                             "slope): depth farther out is biased; recalibrate the eyepiece "
                             "if it persists")
        else:
            self.log.info("disparity_offset_within", offset_px=round(offset.estimate, 3))

    def _cue(self, hazards: list[Hazard], frame: StereoFrame) -> None:
        if self._player is None or self._audio is not _Health.OK:
            return
        # The sink stamps each cue with this time: frame-to-cue latency is measured from the
        # frame's capture to the moment the sound is handed to the device.
        cue_s = time.monotonic()
        try:
            events = self._player.update(hazards, cue_s)
        except DeviceError as exc:
            self._audio_lost(cue_s, exc)
            return
        for ev in events:
            latency_ms = (ev.t_s - frame.t_s) * 1e3
            if ev.kind == "start":
                self.stats.cues[ev.name] += 1
                if ev.reason == "cue":
                    self.stats.latency_ms.append(latency_ms)
            self._event("cue", frame=frame.index, frame_t_s=frame.t_s,
                        latency_ms=round(latency_ms, 2), **_cue_record(ev))  # fmt: skip

    def _drive_belt(self, hazards: list[Hazard], now: float, *, frame: StereoFrame | None) -> None:
        belt = self._belt
        if now < self._belt_quiet_until_s:
            return  # a status pattern is playing; what is due is sent right after it
        plan = plan_belt(hazards, now, self._belt_state, self.config.belt,
                         vision_offline=self._vision is not _Health.OK)  # fmt: skip
        if not plan.commands:
            self._belt_state = plan.state
            return
        if belt is None or belt.state is LinkState.LOST:
            return  # keep the old policy state: what was not sent is sent when it is back
        t0 = time.monotonic()
        try:
            belt.drive(plan.commands)
        except DeviceError as exc:
            self.stats.belt_errors += 1
            self.log.warning("belt_command_failed", error=str(exc))
            return
        # drive() waits for the belt's ACKs on this thread: its time delays the next frame
        drive_ms = (time.monotonic() - t0) * 1e3
        self.stats.belt_drive_ms.append(drive_ms)
        self._belt_state = plan.state
        self.stats.belt_commands += len(plan.commands)
        self._event("belt", frame=frame.index if frame is not None else None,
                    frame_t_s=frame.t_s if frame is not None else None, sent_t_s=now,
                    drive_ms=round(drive_ms, 2),
                    vision_offline=self._vision is not _Health.OK,
                    commands=[_command_record(c) for c in plan.commands])  # fmt: skip

    def _housekeeping(self, now: float) -> None:
        cfg = self.config.daemon
        self._drain_belt_queue(now)
        last = max(self._last_frame_s or -math.inf, self._stream_started_s)
        if self._vision is _Health.OK and now - last > cfg.vision_timeout_s:
            self._set_vision_offline(now, f"no frame for {now - last:.1f} s")
        if self._vision is not _Health.OK:
            self._drive_belt([], now, frame=None)  # the vision-offline pattern, rate-limited
        if self._audio is not _Health.OK:
            self._signal_audio_offline(now)
        audio_due = self._audio is not _Health.OK and now >= self._audio_retry_at
        if audio_due and self._open_audio(first=False):
            self._announce("audio_restored", now)
        self._supervise_emulator(now)
        self._check_imu(now)
        if self._reload_requested and self._reload_thread is None:
            self._reload_requested = False
            self._begin_reload()
        with contextlib.suppress(queue.Empty):
            while True:
                self._apply_reload(self._reload_queue.get_nowait(), now)
        self._watchdog(now)
        if now - self._last_status_s >= cfg.status_interval_s:
            self._last_status_s = now
            self._report_status(now)

    # -- devices --------------------------------------------------------------------------

    def _on_camera_event(self, ev: CameraEvent, now: float) -> None:
        if ev.state is CameraState.STREAMING:
            self.log.info("camera_streaming", backend=self.config.camera.backend)
            self._stream_started_s = now
            self._sight = self._new_sight_monitor()  # a new stream: looked at afresh
            self._frozen = FrozenMonitor(self.config.daemon.frozen_after_s)
            self._set_vision_online(now)
        elif ev.state is CameraState.LOST:
            self.log.error("camera_lost", error=ev.error, attempt=ev.attempt)
            self._set_vision_offline(now, ev.error)
        elif ev.state is CameraState.ENDED:
            self.log.info("camera_ended", detail=ev.error)
            self._camera_ended = True

    def _set_vision_offline(self, now: float, reason: str,
                            note: str = "walker told; retrying the camera",
                            cue: str = "vision_offline") -> None:
        self._vision = _Health.OFFLINE
        if self._vision_announced:
            return
        self._vision_announced = True
        self._offline_since_s = now
        self.log.error("vision_offline", reason=reason, note=note)
        if self._player is not None and self._audio is _Health.OK:
            with contextlib.suppress(DeviceError):
                for ev in self._player.silence(now):
                    self._event("cue", **_cue_record(ev))
        self._announce(cue, now)
        self._belt_state = BeltPolicyState()
        self._drive_belt([], now, frame=None)
        self.notifier.status(f"degraded: vision offline ({reason})")

    def _set_vision_online(self, now: float) -> None:
        self._vision = _Health.OK
        if self._vision_announced:
            self._vision_announced = False
            self.log.info("vision_restored")
            self._announce("vision_restored", now)
            self._belt_state = BeltPolicyState()
            if self._belt is not None and self._belt.state is not LinkState.LOST:
                with contextlib.suppress(DeviceError):
                    self._belt.stop_all()
            if self._pipeline is not None:
                self._pipeline.reset()  # a new stream: the old ground and tracks are stale
            self.notifier.status(self._status_line(now))

    def _audio_went_offline(self, now: float) -> None:
        self._audio_signal_due_s = now  # tell the walker through the belt, now
        self._announce("audio_offline", now)

    def _signal_audio_offline(self, now: float) -> None:
        """Play the "no sound" belt pattern when due (every motor, short pulses)."""
        belt = self._belt
        if now < self._audio_signal_due_s or belt is None or belt.state is LinkState.LOST:
            return
        cfg = self.config.daemon
        commands = [
            PulseCommand(m, cfg.audio_offline_intensity, cfg.audio_offline_on_s,
                         cfg.audio_offline_off_s, cfg.audio_offline_pulses)
            for m in range(belt.motor_count)
        ]  # fmt: skip
        try:
            belt.drive(commands)
        except DeviceError as exc:
            self.log.warning("belt_command_failed", error=str(exc))
            return
        self._audio_signal_due_s = now + cfg.audio_offline_repeat_s
        self._belt_quiet_until_s = now + commands[0].duration_s
        self.stats.belt_commands += len(commands)
        self._event("belt", status="audio_offline", sent_t_s=now,
                    commands=[_command_record(c) for c in commands])  # fmt: skip

    def _audio_lost(self, now: float, exc: DeviceError) -> None:
        self.log.error("audio_offline", error=str(exc), note="the belt carries every warning")
        self._audio = _Health.OFFLINE  # first: the announcement below must not use the sink
        self._audio_went_offline(now)
        self._audio_attempts = 1
        self._audio_retry_at = now + self.config.daemon.audio_retry_initial_s
        self.notifier.status(f"degraded: audio offline ({exc})")

    def _announce(self, status: str, now: float) -> None:
        self.stats.status_cues[status] += 1
        self._event("status", status=status, t_s=now, audio=self._audio.value)
        if self._player is None or self._audio is not _Health.OK:
            return
        try:
            ev = self._player.announce(status, now)
        except DeviceError as exc:
            self._audio_lost(now, exc)
            return
        self._event("cue", **_cue_record(ev))

    def _drain_belt_queue(self, now: float) -> None:
        while True:
            try:
                item = self._belt_queue.get_nowait()
            except queue.Empty:
                return
            if isinstance(item, DeviceError):
                self.log.warning("belt_open_failed", error=str(item))
            elif isinstance(item, HapticBelt):
                self._belt = item
                self._belt_opener = None
                self.log.info("belt_open", port=self.config.belt.port, motors=item.motor_count)
                self._on_belt_state(item.state, now)
            else:
                self._on_belt_state(item, now)

    def _on_belt_state(self, state: LinkState, now: float) -> None:
        previous = self._belt_link_state
        self._belt_link_state = state
        if state == previous:
            return
        self.log.info(
            "belt_state", state=state.value, previous=previous.value if previous else None
        )
        if state is LinkState.LOST:
            self.log.error("belt_offline", note="audio carries every warning; reconnecting")
            self._announce("belt_offline", now)
        elif previous is LinkState.LOST:
            self._belt_state = BeltPolicyState()  # resend what is due, the belt forgot it
            self._announce("belt_restored", now)

    def _check_imu(self, now: float) -> None:
        """Tell the walker when the IMU's reads start failing (the up then comes from each
        cloud, less sure on a flight's approach), and when they have been back a while."""
        self._imu_health.restored_after_s = self.config.daemon.imu_restored_after_s
        failing = self._grabber is not None and self._grabber.imu_failing
        change = self._imu_health.update(failing, now)
        if change == "imu_offline":
            self.log.error("imu_offline", note="up estimated from each cloud; walker told")
        elif change == "imu_restored":
            self.log.info("imu_restored")
        if change is not None:
            self._announce(change, now)

    def _supervise_emulator(self, now: float) -> None:
        """Simulated belt only: plug a dead emulator back in, as a walker would the cable."""
        belt = self._belt
        replug_s = self.config.daemon.emulator_replug_s
        if not isinstance(belt, SerialBelt) or belt.emulator is None or replug_s <= 0:
            return
        if self._replug is not None:
            if self._replug.is_alive():
                return
            self._replug.join()
            self._replug = None
        if belt.emulator.running:
            self._emulator_dead_since = None
            return
        if self._emulator_dead_since is None:
            self._emulator_dead_since = now
            self.log.warning("belt_emulator_died", replug_in_s=replug_s)
            return
        if now - self._emulator_dead_since < replug_s:
            return
        self._emulator_dead_since = None
        emulator = belt.emulator

        def replug() -> None:
            try:
                emulator.kill()  # reap the dead process, close its files, drop its stale link
                emulator.start()
            except Exception as exc:  # EmulatorError or OSError; retried later
                self._belt_queue.put(DeviceError(f"belt emulator restart failed: {exc}"))

        self.log.info("belt_emulator_replug")
        self._replug = threading.Thread(target=replug, name="wearaid-belt-replug", daemon=True)
        self._replug.start()

    # -- reload -----------------------------------------------------------------------------

    def _begin_reload(self) -> None:
        self.notifier.reloading()
        self.log.info("reload_requested", config=str(self.options.config_path))
        sample_rate = self._player.sample_rate_hz if self._player is not None else 0
        phrases = self._player.phrase_cache if self._player is not None else None
        current = self._player.bank if self._player is not None else None

        def work() -> None:
            try:
                config = load_config(self.options.config_path)
                if current is not None and current.config == config.cues:
                    bank = current  # the cues did not change: nothing to render
                else:
                    bank = build_bank(config.cues, sample_rate, phrase_cache=phrases)
            except ConfigError as exc:
                self._reload_queue.put(exc)
                return
            except Exception as exc:  # e.g. an unreadable file: keep running
                self._reload_queue.put(ConfigError(f"{self.options.config_path}: {exc}"))
                return
            self._reload_queue.put((config, bank))

        self._reload_thread = threading.Thread(target=work, name="wearaid-reload", daemon=True)
        self._reload_thread.start()

    def _apply_reload(self, result: tuple[Config, CueBank] | ConfigError, now: float) -> None:
        if self._reload_thread is not None:
            self._reload_thread.join()
            self._reload_thread = None
        if isinstance(result, ConfigError):
            self.stats.reloads_rejected += 1
            self.log.error("reload_rejected", problems=result.problems,
                           note="the previous configuration stays in force")  # fmt: skip
            self.notifier.ready(f"reload rejected ({result.problems[0]}); {self._status_line(now)}")
            return
        new, bank = result
        old_plain, new_plain = to_plain(self.config), to_plain(new)
        changed = _changed_keys(old_plain, new_plain)
        needs_restart = [k for k in changed if any(k == r or k.startswith(r + ".")
                                                   for r in RESTART_KEYS)]  # fmt: skip
        if self._pipeline is not None:
            self._pipeline.reconfigure(new)
        if self._player is not None and bank is not self._player.bank:
            self._player.reload(new.cues, bank=bank)
        self.config = new
        # The monitors keep what they know (blocked or not, since when), with the new bounds.
        self._imu_health.restored_after_s = new.daemon.imu_restored_after_s
        self._sight = replace(self._new_sight_monitor(), blocked=self._sight.blocked,
                              since=self._sight.since)
        self._frozen.after_s = new.daemon.frozen_after_s
        self.stats.reloads_applied += 1
        self.log.info("reload_applied", changed=changed, cue_buffers=bank.report.buffers)
        if needs_restart:
            self.log.warning(
                "reload_needs_restart",
                keys=needs_restart,
                note="devices keep their settings until the service restarts",
            )
        self.notifier.ready(self._status_line(now))

    # -- systemd ----------------------------------------------------------------------------

    def _watchdog(self, now: float) -> None:
        cfg = self.config.daemon
        interval = cfg.watchdog_interval_s
        if self.notifier.watchdog_s is not None:
            interval = min(interval, self.notifier.watchdog_s / 2)
        if now - self._last_watchdog_s < interval:
            return
        flowing = self._last_frame_s is not None and now - self._last_frame_s <= (
            cfg.watchdog_max_frame_gap_s
        )
        retrying = (
            cfg.watchdog_during_camera_retry
            and self._vision is not _Health.OK
            and self._vision_announced
            and self._grabber is not None
            and self._grabber.alive
            and self._grabber.last_attempt_s is not None
            # the retry loop is alive: its latest attempt is no older than its longest wait
            and now - self._grabber.last_attempt_s
            <= cfg.camera_retry_max_s + cfg.watchdog_max_frame_gap_s
        )
        if flowing or retrying:
            self._last_watchdog_s = now
            self.notifier.watchdog()

    def _degraded(self) -> list[str]:
        problems = []
        if self._vision is not _Health.OK:
            problems.append("vision offline")
        if self._misaligned:
            problems.append("camera misaligned (recalibrate)")
        if self._sight.blocked:
            problems.append("eyepiece blocked")
        if self._frozen.frozen:
            problems.append("camera frozen")
        if self._audio is not _Health.OK:
            problems.append("audio offline")
        if self._belt is None or self._belt_link_state is LinkState.LOST:
            problems.append("belt offline")
        if self._grabber is not None and self._grabber.imu_failing:
            problems.append("imu offline (up from the cloud)")
        return problems

    def _status_line(self, now: float) -> str:
        problems = self._degraded()
        head = "running" if not problems else f"degraded: {', '.join(problems)}"
        fps = 0.0
        if self.stats.frames_processed:
            fps = self.stats.frames_processed / max(now - self._ready_s, 1e-3)
        dropped = self._grabber.frames_dropped if self._grabber else 0
        lat = _percentile(self.stats.latency_ms, 50)
        lat_text = f", cue latency p50 {lat:.0f} ms" if lat is not None else ""
        return (f"{head}; {self.stats.frames_processed} frames ({fps:.1f}/s), {dropped} dropped"
                f"{lat_text}")  # fmt: skip

    def _report_status(self, now: float) -> None:
        line = self._status_line(now)
        self.notifier.status(line)
        grabber = self._grabber
        self.log.info("stats", frames=self.stats.frames_processed,
                      dropped=grabber.frames_dropped if grabber else 0,
                      skipped_by_source=grabber.frames_skipped if grabber else 0,
                      cues=sum(self.stats.cues.values()), belt_commands=self.stats.belt_commands,
                      degraded=self._degraded())  # fmt: skip
        if self.progress is not None:
            print(f"wearaid run: {line}", file=self.progress, flush=True)

    # -- events and shutdown ----------------------------------------------------------------

    def _event(self, name: str, /, **fields: Any) -> None:
        if self._events is not None:
            record = {"event": name, **fields}
            record.setdefault("t_s", time.monotonic())
            self._events.write(record)

    def _shutdown(self) -> None:
        stopping_s = time.monotonic()
        self._stop_requested = True
        self._closing.set()
        self.notifier.stopping()
        self.log.info(
            "stopping",
            since_signal_s=(
                stopping_s - self._stop_signal_s if self._stop_signal_s is not None else None
            ),
        )
        # Motors off first: it is what the walker feels, and what must not be left running.
        if self._belt is not None:
            try:
                self._belt.stop_all()
            except DeviceError as exc:
                self.log.warning("belt_stop_failed", error=str(exc))
        if self._player is not None:
            self._player.close(time.monotonic() if self._sink is not None else None)
        join_s = self.config.daemon.stop_join_s
        if self._grabber is not None and not self._grabber.stop(join_s):
            self.log.warning("capture_thread_busy", note="exiting without waiting for it")
        for thread in (self._belt_opener, self._replug, self._reload_thread):
            if thread is not None:
                thread.join(join_s)
        with contextlib.suppress(queue.Empty):
            while True:  # a belt opened while we were stopping: close it too
                late = self._belt_queue.get_nowait()
                if isinstance(late, HapticBelt) and late is not self._belt:
                    late.close()
        if self._sink is not None:
            self._sink.close()
        if self._belt is not None:
            self._belt.close()
        if self._writer is not None:
            self._writer.close(drain=self._stop_signal_s is None, join_s=join_s)
            self.stats.annotated = self._writer.written
            self.stats.annotate_skipped = self._writer.skipped
        summary = self.final_summary = self.summary()
        if self._events is not None:
            self._event("summary", **summary)
            self._events.close()
        if self.options.out_dir is not None:
            import json

            (self.options.out_dir / "summary.json").write_text(
                json.dumps(summary, indent=2) + "\n", encoding="utf-8"
            )
        self.log.info("stopped", summary=summary,
                      shutdown_s=round(time.monotonic() - stopping_s, 3))  # fmt: skip
        self.notifier.close()

    def summary(self) -> dict[str, Any]:
        """The run in figures (summary.json)."""
        s = self.stats
        g = self._grabber

        def pct(values: list[float]) -> dict[str, float | None]:
            return {"p50": _percentile(values, 50), "p99": _percentile(values, 99),
                    "max": max(values) if values else None, "n": len(values)}  # fmt: skip

        return {
            "scenario": self.options.scenario or (
                self.config.sim.scenario if self.config.camera.backend == "sim" else None),
            "wall_s": round(time.monotonic() - self._started_s, 3),
            "frames_read": g.frames_read if g else 0,
            "frames_processed": s.frames_processed,
            "frames_warm_up": s.warm_up_frames,
            "frames_discarded": s.frames_discarded,
            "frames_repeated": s.frames_repeated,
            "frames_dropped": g.frames_dropped if g else 0,
            "frames_skipped_by_source": g.frames_skipped if g else 0,
            "bad_frames": s.bad_frames + (g.bad_frames if g else 0),
            "hazard_reports": s.hazard_reports,
            "hazards_met": {k: len(v) for k, v in sorted(s.tracks.items())},
            "cues_given": dict(sorted(s.cues.items())),
            "announcements": dict(sorted(s.status_cues.items())),
            "belt_commands": s.belt_commands,
            "belt_errors": s.belt_errors,
            "belt_drive_ms": pct(s.belt_drive_ms),
            "frame_to_cue_ms": pct(s.latency_ms),
            "frame_to_hazards_ms": pct(s.hazard_latency_ms),
            "stage_ms": {k: {"p50": _percentile(v, 50), "p90": _percentile(v, 90)}
                         for k, v in s.timings_ms.items() if k in (*STAGES, "total")},
            "reloads": {"applied": s.reloads_applied, "rejected": s.reloads_rejected},
            "annotated_frames": s.annotated,
            "annotate_skipped": s.annotate_skipped,
            "degraded_at_end": self._degraded(),
            "stereo_rows": _alignment_record(self._alignment),
            "disparity_offset": _offset_record(self._offset, self.config.depth.offset_max_px),
        }  # fmt: skip


def _alignment_record(state: AlignmentState | None) -> dict[str, Any] | None:
    """The stream's row alignment for summary.json (None: never measured)."""
    if state is None or state.estimate is None:
        return None
    return {"pitch_deg": round(state.estimate.pitch_deg, 3),
            "roll_deg": round(state.estimate.roll_deg, 3), "measurements": len(state.measured),
            "corrected": state.correction is not None, "misaligned": state.misaligned}


def _offset_record(state: OffsetState, max_px: float) -> dict[str, Any] | None:
    """The stream's disparity offset for summary.json (None: not read, or not yet)."""
    if state.estimate is None:
        return None
    return {"offset_px": round(state.estimate, 3), "frames": len(state.measured),
            "drifted": state.drifted, "max_px": max_px}


def _offset_text(record: dict[str, Any] | None) -> str:
    if record is None:
        return "not read (no IMU, or too few frames)"
    verdict = (f"beyond {record['max_px']:g} px: recalibrate if it persists"
               if record["drifted"] else "within bounds")
    return (f"offset {record['offset_px']:+.2f} px read off the ground over "
            f"{record['frames']} frames, {verdict}")


def _alignment_text(record: dict[str, Any] | None) -> str:
    if record is None:
        return "not measured"
    what = ("beyond repair" if record["misaligned"] else
            "corrected" if record["corrected"] else "aligned")
    return (f"{what} (right camera pitch {record['pitch_deg']:+.2f}, roll "
            f"{record['roll_deg']:+.2f} deg)")


def format_summary(summary: dict[str, Any]) -> str:
    """The short human summary printed at the end of a run."""

    def ms(d: dict[str, Any]) -> str:
        if not d.get("n"):
            return "none"
        return f"p50 {d['p50']:.0f} / p99 {d['p99']:.0f} / max {d['max']:.0f} ms (n={d['n']})"

    def counts(d: dict[str, int]) -> str:
        return ", ".join(f"{k} {v}" for k, v in d.items()) or "none"

    rows = [
        ("scenario", str(summary.get("scenario") or "-")),
        ("hazards met (tracks)", counts(summary["hazards_met"])),
        ("cues given", counts(summary["cues_given"])),
        ("announcements", counts(summary["announcements"])),
        ("belt commands", str(summary["belt_commands"])),
        ("frame-to-cue latency", ms(summary["frame_to_cue_ms"])),
        ("frame-to-hazards", ms(summary["frame_to_hazards_ms"])),
        ("frames processed", str(summary["frames_processed"])),
        ("frames dropped (stale)", str(summary["frames_dropped"])),
        ("frames skipped by source", str(summary["frames_skipped_by_source"])),
        ("bad frames", str(summary["bad_frames"])),
        ("degraded at end", ", ".join(summary["degraded_at_end"]) or "no"),
        ("stereo rows", _alignment_text(summary.get("stereo_rows"))),
        ("stereo disparity", _offset_text(summary.get("disparity_offset"))),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


@contextlib.contextmanager
def _library_logs(log: Log) -> Iterator[None]:
    import logging

    from wearaid.daemon.logs import LogHandler

    root = logging.getLogger("wearaid")
    bridge = logging.getLogger("firmware_bridge")
    handler = LogHandler(log)
    for lg in (root, bridge):
        lg.addHandler(handler)
        lg.setLevel(logging.INFO)
    try:
        yield
    finally:
        for lg in (root, bridge):
            lg.removeHandler(handler)


def run_daemon(options: RunOptions, *, log_path: Path | None = None,
               summary_out: IO[str] | None = None,
               on_config: Callable[[Config], None] | None = None,
               exit_on_signal: bool = False) -> int:  # fmt: skip
    """Load the config, run the daemon, print the summary; the exit status.

    Parameters
    ----------
    exit_on_signal : after a stop by SIGTERM/SIGINT, end the process at once with
        ``os._exit`` once everything is closed and flushed. The interpreter's own teardown of
        numpy, OpenCV and numba took 0.3-0.5 s here, half of the one second systemd is
        promised; nothing is left for it to do. For the command line only.

    Raises
    ------
    ConfigError
        The config file or an option is invalid (nothing was opened).
    """
    config = load_config(options.config_path)
    if config.camera.backend != "sim" and (
        options.scenario is not None or options.duration_s is not None
    ):
        raise ConfigError(
            f"--scenario/--duration: only for the simulated eyepiece (camera.backend: sim), "
            f"got camera.backend {config.camera.backend!r}"
        )
    if options.duration_s is not None and not (
        math.isfinite(options.duration_s) and options.duration_s > 0
    ):
        raise ConfigError(f"--duration: expected seconds > 0, got {options.duration_s!r}")
    if on_config is not None:
        on_config(config)
    out = JsonLines.to_file(log_path) if log_path is not None else JsonLines(sys.stdout)
    daemon = Daemon(config, options, log_out=out,
                    progress=sys.stderr if options.out_dir is not None else None)  # fmt: skip
    try:
        with _library_logs(daemon.log):
            status = daemon.run()
    finally:
        out.close()
    if summary_out is not None:
        print(format_summary(daemon.final_summary or daemon.summary()), file=summary_out,
              flush=True)  # fmt: skip
    if exit_on_signal and daemon.stopped_by_signal:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(status)
    return status
