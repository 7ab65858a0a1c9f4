"""Settings of the haptic belt link and of hazards-to-vibration mapping.

``belt.port`` is a pyserial URL or device path, or ``emulator``: in simulated mode the daemon
starts the belt emulator on a pty and connects to it (an explicit choice, never a fallback).
Intensities are fractions of the motor's full drive (0..1); the link sends them as 0..255.
"""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param

#: ``belt.port`` value that starts the belt emulator instead of opening a device.
EMULATOR_PORT = "emulator"


@dataclass(frozen=True)
class BeltLinkConfig:
    """Timing of the serial link (firmware_bridge/PROTOCOL.md, "Timing")."""

    baudrate: int = param(
        115200,
        help="UART speed (ignored by USB CDC and ptys)",
        unit="baud",
        min=9600,
        max=4_000_000,
    )
    heartbeat_period_s: float = param(
        0.1,
        help="a heartbeat is sent after this long without another frame (belt fail-safe: 0.5 s)",
        unit="s",
        min=0.02,
        max=0.3,
    )
    ack_timeout_s: float = param(
        0.1,
        help="wait this long for the belt's answer to one transmission",
        unit="s",
        min=0.005,
        max=1.0,
    )
    retries: int = param(2, help="retransmissions before the link is declared lost", min=0, max=10)
    connect_timeout_s: float = param(
        3.0,
        help="opening the belt gives up after this long without a HELLO answer",
        unit="s",
        min=0.1,
        max=60.0,
    )
    reconnect_initial_s: float = param(
        0.05,
        help="first wait before reopening a lost link (then doubling)",
        unit="s",
        min=0.01,
        max=5.0,
    )
    reconnect_max_s: float = param(
        0.8, help="longest wait between reopening attempts", unit="s", min=0.01, max=30.0
    )

    def __post_init__(self) -> None:
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ValueError(
                f"reconnect_max_s: expected at least reconnect_initial_s "
                f"{self.reconnect_initial_s!r}, got {self.reconnect_max_s!r}"
            )


@dataclass(frozen=True)
class HazardPatternConfig:
    """The rhythm of one hazard type's warning burst."""

    pulses: int = param(3, help="pulses in one warning burst", min=1, max=20)
    duty: float = param(0.5, help="fraction of each pulse period the motor is on", min=0.1, max=0.9)
    period_scale: float = param(
        1.0,
        help="multiplies the distance-dependent pulse period (< 1: faster)",
        min=0.25,
        max=4.0,
    )
    intensity_scale: float = param(
        1.0, help="multiplies the distance-dependent intensity", min=0.1, max=1.0
    )
    repeat_interval_s: float = param(
        2.0,
        help="an unchanged warning is not sent again sooner than this (nor before its burst ends)",
        unit="s",
        min=0.2,
        max=60.0,
    )


def _pattern(
    pulses: int, duty: float, period_scale: float, intensity_scale: float, repeat_s: float
) -> HazardPatternConfig:
    return HazardPatternConfig(pulses, duty, period_scale, intensity_scale, repeat_s)


@dataclass(frozen=True)
class BeltPatternsConfig:
    """One rhythm per hazard type: falls are long and insistent, obstacles short and crisp."""

    drop_off: HazardPatternConfig = param(
        factory=lambda: _pattern(4, 0.7, 0.75, 1.0, 1.5), help="a fall of more than 40 cm"
    )
    step_down: HazardPatternConfig = param(
        factory=lambda: _pattern(3, 0.6, 0.9, 1.0, 2.0), help="one step or curb down"
    )
    stairs_down: HazardPatternConfig = param(
        factory=lambda: _pattern(5, 0.6, 0.6, 1.0, 2.0), help="stairs going down"
    )
    step_up: HazardPatternConfig = param(
        factory=lambda: _pattern(2, 0.4, 1.0, 0.8, 2.0), help="one step or curb up"
    )
    stairs_up: HazardPatternConfig = param(
        factory=lambda: _pattern(4, 0.4, 0.6, 0.8, 2.0), help="stairs going up"
    )
    obstacle: HazardPatternConfig = param(
        factory=lambda: _pattern(3, 0.3, 1.0, 0.9, 2.0), help="something standing in the way"
    )
    head_obstacle: HazardPatternConfig = param(
        factory=lambda: _pattern(4, 0.3, 0.6, 1.0, 2.0), help="something at head height"
    )
    wall: HazardPatternConfig = param(
        factory=lambda: _pattern(1, 0.8, 1.5, 0.6, 3.0), help="a wall across the way"
    )


@dataclass(frozen=True)
class BeltPolicyConfig:
    """How hazards become vibrations: where, how strong, how fast, how often."""

    max_hazards: int = param(2, help="hazards signalled at once at the most", min=1, max=4)
    min_confidence: float = param(
        0.5, help="hazards less certain than this are not signalled", min=0.0, max=1.0
    )
    near_m: float = param(
        0.5, help="at or nearer than this: strongest and fastest", unit="m", min=0.0, max=10.0
    )
    far_m: float = param(4.0, help="farther than this: not signalled", unit="m", min=0.1, max=50.0)
    max_intensity: float = param(1.0, help="intensity at near_m", min=0.05, max=1.0)
    min_intensity: float = param(0.35, help="intensity at far_m", min=0.05, max=1.0)
    near_period_s: float = param(
        0.15, help="pulse period at near_m (on + off)", unit="s", min=0.04, max=5.0
    )
    far_period_s: float = param(
        0.6, help="pulse period at far_m (on + off)", unit="s", min=0.04, max=5.0
    )
    blend_two_motors: bool = param(
        True, help="share a bearing between the two nearest motors (phantom sensation)"
    )
    blend_min_share: float = param(
        0.2,
        help="a motor taking less than this share of a blended bearing is left off",
        min=0.0,
        max=0.5,
    )
    min_resend_interval_s: float = param(
        0.3, help="a changed warning is sent at most this often", unit="s", min=0.05, max=10.0
    )
    intensity_step: float = param(
        0.1,
        help="intensity changes smaller than this leave a warning unchanged",
        min=0.01,
        max=1.0,
    )
    period_step_s: float = param(
        0.05,
        help="pulse period changes smaller than this leave a warning unchanged",
        unit="s",
        min=0.005,
        max=2.0,
    )

    def __post_init__(self) -> None:
        if self.far_m <= self.near_m:
            raise ValueError(
                f"far_m: expected more than near_m {self.near_m!r}, got {self.far_m!r}"
            )
        if self.min_intensity > self.max_intensity:
            raise ValueError(
                f"min_intensity: expected at most max_intensity {self.max_intensity!r}, "
                f"got {self.min_intensity!r}"
            )
        if self.far_period_s < self.near_period_s:
            raise ValueError(
                f"far_period_s: expected at least near_period_s {self.near_period_s!r} "
                f"(closer must not pulse slower), got {self.far_period_s!r}"
            )


@dataclass(frozen=True)
class StatusPatternConfig:
    """A status signal on every motor at once (e.g. "vision offline")."""

    intensity: float = param(0.5, help="intensity of each pulse", min=0.05, max=1.0)
    on_s: float = param(0.6, help="length of each pulse", unit="s", min=0.01, max=5.0)
    off_s: float = param(0.4, help="gap between pulses", unit="s", min=0.0, max=5.0)
    pulses: int = param(2, help="pulses in one signal", min=1, max=20)
    repeat_interval_s: float = param(
        5.0,
        help="the signal repeats this often while the status lasts",
        unit="s",
        min=0.5,
        max=600.0,
    )


@dataclass(frozen=True)
class BeltConfig:
    """Where the belt is, how many motors it has, and how hazards drive it."""

    port: str = param(
        "/dev/wearaid-belt",
        help="pyserial URL or device path of the belt, or 'emulator' to start the emulator",
    )
    motors: int = param(8, help="vibration motors on the belt", min=4, max=32)
    link: BeltLinkConfig = param(factory=BeltLinkConfig, help="timing of the serial link")
    policy: BeltPolicyConfig = param(factory=BeltPolicyConfig, help="hazards to vibrations")
    patterns: BeltPatternsConfig = param(
        factory=BeltPatternsConfig, help="one burst rhythm per hazard type"
    )
    vision_offline: StatusPatternConfig = param(
        factory=StatusPatternConfig, help="signalled on every motor while the camera has failed"
    )
