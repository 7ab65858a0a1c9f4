"""Settings of the daemon: supervision, retries, logging and the simulated run's outputs."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class DaemonConfig:
    """How ``wearaid run`` supervises its devices and reports what it does."""

    frame_wait_s: float = param(
        0.05,
        help="the main loop waits at most this long for a frame before it looks at signals, "
        "devices and timers again",
        unit="s",
        min=0.005,
        max=0.5,
    )
    camera_open_timeout_s: float = param(
        10.0,
        help="at start, wait this long for the camera's first frame (or failure) before "
        "announcing vision offline and READY",
        unit="s",
        min=0.1,
        max=120.0,
    )
    vision_timeout_s: float = param(
        1.0,
        help="no frame for this long while the camera is open: vision is announced offline",
        unit="s",
        min=0.1,
        max=30.0,
    )
    imu_restored_after_s: float = param(
        2.0,
        help="IMU reads must have come back for this long before the walker is told so "
        "(a flapping IMU is announced offline once, not at every flap)",
        unit="s",
        min=0.0,
        max=60.0,
    )
    sight_lost_after_s: float = param(
        1.0, help="the eyepiece is blocked (a hand or a hat's brim over it, darkness, glare, "
        "a fogged lens) once its frames have seen too little (hazards.rules.min_sight_fraction) "
        "for this long: the walker is told \"vision blocked\", since silence would say the way "
        "is clear", unit="s", min=0.0, max=30.0,
    )  # fmt: skip
    sight_restored_fraction: float = param(
        0.4, help="the eyepiece sees again once at least this share of its lower half's pixels "
        "have a depth (and at least hazards.rules.min_sight_fraction)", min=0.0, max=1.0,
    )  # fmt: skip
    sight_restored_after_s: float = param(
        1.0, help="seeing again for this long before \"vision back\"", unit="s", min=0.0,
        max=30.0,
    )  # fmt: skip
    frozen_after_s: float = param(
        1.0, help="the camera has handed over the very same image (both eyes, bit for bit) "
        "for this long: it is frozen (a driver returning a stale buffer; a live sensor's noise "
        "never repeats a frame) and vision is announced offline. A repeated image is never "
        "processed: it holds nothing new", unit="s", min=0.0, max=30.0,
    )  # fmt: skip
    camera_retry_initial_s: float = param(
        0.5, help="first wait before reopening a lost camera (then doubling)", unit="s",
        min=0.01, max=10.0,
    )  # fmt: skip
    camera_retry_max_s: float = param(
        8.0, help="longest wait between camera reopening attempts", unit="s", min=0.01, max=120.0
    )
    audio_retry_initial_s: float = param(
        0.5, help="first wait before reopening a lost audio device (then doubling)", unit="s",
        min=0.01, max=10.0,
    )  # fmt: skip
    audio_retry_max_s: float = param(
        8.0, help="longest wait between audio reopening attempts", unit="s", min=0.01, max=120.0
    )
    audio_offline_intensity: float = param(
        0.4,
        help="belt pattern telling the walker the sound is gone: drive of every motor",
        min=0.05,
        max=1.0,
    )
    audio_offline_on_s: float = param(
        0.12, help="... length of each of its pulses", unit="s", min=0.02, max=2.0
    )
    audio_offline_off_s: float = param(
        0.12, help="... gap between its pulses", unit="s", min=0.02, max=2.0
    )
    audio_offline_pulses: int = param(3, help="... pulses in one announcement", min=1, max=10)
    audio_offline_repeat_s: float = param(
        30.0,
        help="... played again this often while the sound stays away",
        unit="s",
        min=1.0,
        max=3600.0,
    )
    belt_retry_initial_s: float = param(
        0.5,
        help="first wait before opening again a belt that was missing at start (then doubling; "
        "a belt lost later is reconnected by its link)",
        unit="s",
        min=0.01,
        max=10.0,
    )
    belt_retry_max_s: float = param(
        8.0, help="longest wait between belt opening attempts", unit="s", min=0.01, max=120.0
    )
    emulator_replug_s: float = param(
        0.5,
        help="simulated belt only: a belt emulator that died is started again after this long "
        "(0: never)",
        unit="s",
        min=0.0,
        max=60.0,
    )
    watchdog_interval_s: float = param(
        1.0,
        help="WATCHDOG=1 at most this often (and at least twice per WATCHDOG_USEC when systemd "
        "sets it)",
        unit="s",
        min=0.05,
        max=60.0,
    )
    watchdog_max_frame_gap_s: float = param(
        1.0,
        help="frames flow when the newest was processed at most this long ago; only then (or "
        "while an announced lost camera is being retried) is the watchdog pinged",
        unit="s",
        min=0.1,
        max=30.0,
    )
    watchdog_during_camera_retry: bool = param(
        True,
        help="keep pinging the watchdog while a lost camera is retried (vision offline "
        "announced); false lets systemd restart the service instead",
    )
    status_interval_s: float = param(
        5.0, help="a STATUS= line and a stats log record this often", unit="s", min=0.5,
        max=600.0,
    )  # fmt: skip
    timings_every_frames: int = param(
        15, help="log one frame's per-stage timings every this many frames", min=1, max=100000
    )
    stop_join_s: float = param(
        0.4,
        help="on SIGTERM, wait this long for the capture thread (a frame being read) before "
        "exiting without it",
        unit="s",
        min=0.01,
        max=5.0,
    )
    annotate_every_frames: int = param(
        1,
        help="with --out: write every n-th frame, annotated, to frames/ (0: none)",
        min=0,
        max=100000,
    )
    annotate_queue_frames: int = param(
        8,
        help="with --out: annotated frames waiting to be written; more are skipped (counted), "
        "so writing never slows the loop",
        min=1,
        max=1000,
    )

    def __post_init__(self) -> None:
        pairs = (
            ("camera_retry", self.camera_retry_initial_s, self.camera_retry_max_s),
            ("audio_retry", self.audio_retry_initial_s, self.audio_retry_max_s),
            ("belt_retry", self.belt_retry_initial_s, self.belt_retry_max_s),
        )
        for name, initial, longest in pairs:
            if longest < initial:
                # Relative key: the schema prefixes the section's path ("daemon.").
                raise ValueError(
                    f"{name}_max_s: expected at least {name}_initial_s {initial!r}, got {longest!r}"
                )
