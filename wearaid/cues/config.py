"""Settings of the cue policy, the spatializer and the earcon profiles.

Every sound the walker hears is described here, so an orientation and mobility instructor can
tune it in YAML (``cues.profiles.<name>``) and hear the result with ``wearaid cues preview``.
A profile exists for every hazard type (:class:`wearaid.hazards.types.HazardType`) and for
every status the daemon announces (:data:`STATUS_CUES`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

from wearaid.hazards.types import HazardType
from wearaid.schema import param

#: Status cues the daemon announces, in addition to one cue per hazard type.
STATUS_CUES: tuple[str, ...] = (
    "system_ready",
    "vision_offline",
    "vision_blocked",
    "vision_restored",
    "belt_offline",
    "belt_restored",
    "audio_restored",
    "imu_offline",
    "imu_restored",
)

#: Every profile name a complete configuration has.
PROFILE_NAMES: tuple[str, ...] = (*(t.value for t in HazardType), *STATUS_CUES)

Waveform = Literal["sine", "square", "triangle", "noise"]


def _non_decreasing(values: tuple[float, ...]) -> bool:
    return all(b >= a for a, b in itertools.pairwise(values))


@dataclass(frozen=True)
class EarconConfig:
    """One earcon: a short group of pulses of one waveform.

    ``pattern_ms`` alternates sounding and silent durations, starting and ending with a pulse
    (``[60, 40, 60]`` is two 60 ms beeps 40 ms apart).
    """

    waveform: Waveform = param("sine", help="sine, square, triangle or noise (low-passed)")
    base_frequency_hz: float = param(
        660.0,
        help="pitch at the least urgent level (noise: its low-pass cutoff)",
        unit="Hz",
        min=50.0,
        max=8000.0,
    )
    pattern_ms: tuple[float, ...] = param(
        (60.0, 40.0, 60.0),
        help="pulse, gap, pulse, ... durations of one group; odd count",
        unit="ms",
        min=1.0,
        max=2000.0,
    )
    attack_ms: float = param(5.0, help="rise time of each pulse", unit="ms", min=0.0, max=500.0)
    release_ms: float = param(15.0, help="fall time of each pulse", unit="ms", min=0.0, max=500.0)
    gain_db: float = param(-12.0, help="level of the earcon re full scale", unit="dB", max=0.0)

    def __post_init__(self) -> None:
        if len(self.pattern_ms) % 2 != 1:
            raise ValueError(
                f"pattern_ms: expected an odd number of durations (pulse, gap, ..., pulse), "
                f"got {list(self.pattern_ms)!r}"
            )
        shortest = min(self.pattern_ms[::2])
        if self.attack_ms + self.release_ms > shortest:
            raise ValueError(
                f"attack_ms: expected attack_ms + release_ms <= the shortest pulse "
                f"{shortest!r} ms of pattern_ms, got {self.attack_ms!r} + {self.release_ms!r}"
            )

    @property
    def group_ms(self) -> float:
        """Duration of one group of pulses."""
        return float(sum(self.pattern_ms))


@dataclass(frozen=True)
class UrgencyConfig:
    """Distance-to-urgency mapping: level ``i`` applies within ``distances_m[i]``.

    A hazard farther than ``distances_m[0]`` is not cued. The lists are parallel; as distance
    shrinks the level rises, and rate, pitch and level never fall.
    """

    distances_m: tuple[float, ...] = param(
        (4.0, 2.5, 1.5, 0.8),
        help="outer distance of each urgency level, strictly decreasing",
        unit="m",
        min=0.0,
        max=50.0,
        min_exclusive=True,
    )
    rate_hz: tuple[float, ...] = param(
        (2.0, 3.0, 4.0, 6.0),
        help="repetitions of the earcon per second at each level, non-decreasing",
        unit="Hz",
        min=0.2,
        max=20.0,
    )
    pitch_factor: tuple[float, ...] = param(
        (1.0, 1.12, 1.26, 1.5),
        help="multiplier of base_frequency_hz at each level, non-decreasing",
        min=0.25,
        max=2.0,
    )
    level_db: tuple[float, ...] = param(
        (-9.0, -6.0, -3.0, 0.0),
        help="level added to earcon.gain_db at each level, non-decreasing",
        unit="dB",
        min=-40.0,
        max=0.0,
    )

    def __post_init__(self) -> None:
        n = len(self.distances_m)
        if n == 0:
            raise ValueError("distances_m: expected at least one distance, got []")
        for name in ("rate_hz", "pitch_factor", "level_db"):
            values = getattr(self, name)
            if len(values) != n:
                raise ValueError(
                    f"{name}: expected {n} values (one per distances_m entry), got {list(values)!r}"
                )
        if any(b >= a for a, b in itertools.pairwise(self.distances_m)):
            raise ValueError(
                f"distances_m: expected strictly decreasing distances, "
                f"got {list(self.distances_m)!r}"
            )
        for name in ("rate_hz", "pitch_factor", "level_db"):
            values = getattr(self, name)
            if not _non_decreasing(values):
                raise ValueError(
                    f"{name}: expected non-decreasing values (urgency must not fall as the "
                    f"hazard gets nearer), got {list(values)!r}"
                )

    def level_for(self, distance_m: float) -> int | None:
        """The urgency level at ``distance_m`` (0 least urgent), or None beyond range."""
        level: int | None = None
        for i, outer_m in enumerate(self.distances_m):
            if distance_m <= outer_m:
                level = i
        return level


@dataclass(frozen=True)
class CueProfile:
    """How one hazard type (or one status) sounds."""

    earcon: EarconConfig = param(factory=EarconConfig, help="the sound itself")
    urgency: UrgencyConfig = param(factory=UrgencyConfig, help="distance to urgency")
    burst_s: float = param(
        0.6,
        help="length of one cue: earcon groups repeat at the level's rate within it",
        unit="s",
        min=0.02,
        max=5.0,
    )
    repeat_interval_s: float = param(
        2.0,
        help="an unchanged warning is not started again sooner than this after its last start",
        unit="s",
        min=0.0,
        max=60.0,
    )
    elevation_pitch_factor: float = param(
        1.0,
        help="extra pitch multiplier hinting at height (head-level obstacles)",
        min=0.5,
        max=2.0,
    )
    phrase: str = param("", help="spoken once when a hazard is first cued ('' for none)")

    def __post_init__(self) -> None:
        period_ms = 1000.0 / max(self.urgency.rate_hz)
        if self.earcon.group_ms > period_ms:
            raise ValueError(
                f"urgency.rate_hz: the fastest rate {max(self.urgency.rate_hz)!r} Hz leaves "
                f"{period_ms:.1f} ms per repetition, shorter than the earcon group of "
                f"{self.earcon.group_ms!r} ms (earcon.pattern_ms)"
            )
        if self.earcon.group_ms > self.burst_s * 1000.0:
            raise ValueError(
                f"burst_s: expected at least the earcon group of {self.earcon.group_ms!r} ms, "
                f"got {self.burst_s!r}"
            )


@dataclass(frozen=True)
class SpatialConfig:
    """The spherical-head model that places each cue at its bearing."""

    head_radius_m: float = param(
        0.0875,
        help="radius of the spherical head (Woodworth, Brown-Duda)",
        unit="m",
        min=0.05,
        max=0.15,
    )
    speed_of_sound_mps: float = param(
        343.0, help="speed of sound in air", unit="m/s", min=300.0, max=360.0
    )
    bearing_bin_deg: float = param(
        15.0,
        help="the bank renders one buffer per bin of this width (bins centred on 0)",
        unit="deg",
        min=1.0,
        max=90.0,
    )
    max_bearing_deg: float = param(
        90.0,
        help="hazards beyond this bearing either side are not ahead and are not cued",
        unit="deg",
        min=10.0,
        max=90.0,
    )
    shadow_alpha_min: float = param(
        0.1,
        help="Brown-Duda head-shadow zero factor at the most shadowed angle",
        min=0.01,
        max=1.0,
    )
    shadow_theta_min_deg: float = param(
        150.0,
        help="Brown-Duda angle from the ear of the deepest shadow",
        unit="deg",
        min=90.0,
        max=180.0,
    )
    pad_ms: float = param(
        2.0,
        help="silence before and after each rendered buffer (room for the delay)",
        unit="ms",
        min=1.0,
        max=50.0,
    )

    def __post_init__(self) -> None:
        if not math.isclose(
            self.max_bearing_deg / self.bearing_bin_deg,
            round(self.max_bearing_deg / self.bearing_bin_deg),
        ):
            raise ValueError(
                f"bearing_bin_deg: expected a divisor of max_bearing_deg "
                f"{self.max_bearing_deg!r}, got {self.bearing_bin_deg!r}"
            )


@dataclass(frozen=True)
class SpeechConfig:
    """Spoken phrases, rendered once with espeak-ng when it is installed."""

    enabled: bool = param(True, help="render the profiles' phrases")
    command: str = param("espeak-ng", help="the espeak-ng executable (name on PATH or path)")
    voice: str = param("en", help="espeak-ng voice (-v)")
    words_per_minute: int = param(175, help="speaking rate (-s)", unit="wpm", min=80, max=450)
    gain_db: float = param(-9.0, help="level of the speech re full scale", unit="dB", max=0.0)
    timeout_s: float = param(
        10.0, help="give up on one phrase after this long", unit="s", min=0.5, max=60.0
    )
    trim_below_db: float = param(
        -45.0,
        help="leading and trailing speech quieter than this re its peak is cut",
        unit="dB",
        min=-90.0,
        max=-10.0,
    )


def _earcon(
    waveform: Waveform, hz: float, pattern: tuple[float, ...], gain_db: float = -12.0
) -> EarconConfig:
    return EarconConfig(
        waveform=waveform,
        base_frequency_hz=hz,
        pattern_ms=pattern,
        attack_ms=5.0,
        release_ms=15.0,
        gain_db=gain_db,
    )


def default_profiles() -> dict[str, CueProfile]:
    """The shipped profiles (kept equal to ``config/default.yaml`` by a test).

    Falls are low and insistent, rises are rising-pitch-free mid tones, head-level obstacles
    are high (the elevation hint), a wall is a soft noise; status cues are single soft tones
    with a phrase, heard centred.
    """
    near = UrgencyConfig()
    far_reaching = UrgencyConfig(
        distances_m=(5.0, 3.0, 1.8, 1.0),
        rate_hz=(2.0, 3.0, 4.0, 6.0),
        pitch_factor=(1.0, 1.12, 1.26, 1.5),
        level_db=(-9.0, -6.0, -3.0, 0.0),
    )
    status = UrgencyConfig(distances_m=(1.0,), rate_hz=(1.0,), pitch_factor=(1.0,), level_db=(0.0,))

    def hazard(
        earcon: EarconConfig,
        phrase: str,
        urgency: UrgencyConfig = near,
        interval_s: float = 2.0,
        elevation: float = 1.0,
    ) -> CueProfile:
        return CueProfile(
            earcon=earcon,
            urgency=urgency,
            burst_s=0.6,
            repeat_interval_s=interval_s,
            elevation_pitch_factor=elevation,
            phrase=phrase,
        )

    def announce(hz: float, phrase: str) -> CueProfile:
        return CueProfile(
            earcon=_earcon("sine", hz, (120.0,), -15.0),
            urgency=status,
            burst_s=0.2,
            repeat_interval_s=0.0,
            phrase=phrase,
        )

    return {
        "step_up": hazard(_earcon("triangle", 520.0, (50.0, 30.0, 70.0)), "step up"),
        "step_down": hazard(_earcon("square", 330.0, (70.0, 30.0, 50.0)), "step down"),
        "stairs_up": hazard(
            _earcon("triangle", 520.0, (30.0, 20.0, 30.0, 20.0, 30.0)), "stairs up"
        ),
        "stairs_down": hazard(
            _earcon("square", 330.0, (30.0, 20.0, 30.0, 20.0, 30.0)), "stairs down", far_reaching
        ),
        "drop_off": hazard(
            _earcon("square", 220.0, (100.0,), -10.0), "drop off", far_reaching, 1.5
        ),
        "obstacle": hazard(_earcon("sine", 440.0, (50.0, 40.0, 50.0)), "obstacle"),
        "head_obstacle": hazard(
            _earcon("sine", 700.0, (40.0, 30.0, 40.0)), "head high", elevation=1.3
        ),
        "wall": hazard(_earcon("noise", 2500.0, (120.0,), -15.0), "wall", interval_s=3.0),
        "system_ready": announce(660.0, "ready"),
        "vision_offline": announce(300.0, "vision offline"),
        "vision_blocked": announce(300.0, "vision blocked"),
        "vision_restored": announce(660.0, "vision back"),
        "belt_offline": announce(300.0, "belt offline"),
        "belt_restored": announce(660.0, "belt back"),
        "audio_restored": announce(660.0, "sound back"),
        "imu_offline": announce(300.0, "tilt sensor offline"),
        "imu_restored": announce(660.0, "tilt sensor back"),
    }


@dataclass(frozen=True)
class CuesConfig:
    """How hazards become sounds."""

    max_concurrent: int = param(2, help="cues sounding at once at the most", min=1, max=4)
    min_confidence: float = param(
        0.5, help="hazards less certain than this are not cued", min=0.0, max=1.0
    )
    recue_bearing_deg: float = param(
        30.0,
        help="a hazard that moved this far in bearing since its last cue is cued again at once",
        unit="deg",
        min=1.0,
        max=180.0,
    )
    forget_after_s: float = param(
        5.0,
        help="a hazard unseen this long is forgotten (cued afresh, phrase and all, if it returns)",
        unit="s",
        min=0.0,
        max=600.0,
    )
    spatial: SpatialConfig = param(factory=SpatialConfig, help="the spherical-head spatializer")
    speech: SpeechConfig = param(factory=SpeechConfig, help="spoken phrases (espeak-ng)")
    profiles: dict[str, CueProfile] = param(
        factory=default_profiles,
        help="one profile per hazard type and per status cue, keyed by name",
    )

    def __post_init__(self) -> None:
        unknown = sorted(set(self.profiles) - set(PROFILE_NAMES))
        if unknown:
            raise ValueError(
                f"profiles: unknown profile name(s) {unknown!r}; expected hazard types and "
                f"statuses: {', '.join(PROFILE_NAMES)}"
            )
        missing = [n for n in PROFILE_NAMES if n not in self.profiles]
        if missing:
            raise ValueError(
                f"profiles: missing profile(s) {missing!r}; every hazard type and status needs "
                f"one (see config/default.yaml)"
            )
