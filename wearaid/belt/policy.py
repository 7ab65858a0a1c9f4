"""Hazards to belt: which motors pulse, how strongly, how fast, and how often.

A pure function of the hazards, the time, the configuration and an explicit state object
(:class:`BeltPolicyState`, returned anew by every call). Rules, mirroring the audio cues:

- only hazards at least ``belt.policy.min_confidence`` sure and within ``far_m`` are candidates;
  they are ranked by :data:`HAZARD_PRIORITY` (falls first), then nearest first, and at most
  ``max_hazards`` are signalled, each on motors no better-ranked hazard already uses;
- the bearing picks the motor under it, or the two nearest motors sharing it by the energy
  model of the phantom tactile sensation (Israr & Poupyrev, "Tactile Brush", CHI 2011:
  amplitudes sqrt(1 - β) and sqrt(β) for a point a fraction β of the way between them);
- intensity and pulse rate grow monotonically as the hazard nears (linear in distance between
  ``near_m`` and ``far_m``); the hazard type picks the burst's rhythm (``belt.patterns``);
- a warning is one burst of pulses, timed by the belt; an unchanged warning is not sent again
  sooner than its type's ``repeat_interval_s`` (nor before its burst ended); a changed one
  (other motors, intensity or period beyond the configured steps) is sent again at once, but
  not more often than ``min_resend_interval_s``;
- while vision is offline the status pattern plays on every motor, repeated at its interval.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from wearaid.belt.base import PulseCommand
from wearaid.belt.config import BeltConfig, BeltPolicyConfig, HazardPatternConfig
from wearaid.hazards.types import HAZARD_PRIORITY, Hazard, HazardType

_FULL_TURN_DEG = 360.0

#: How the policy tells hazards apart across frames: (type, track id), or for an untracked
#: detection (type, -1 - its main motor).
WarningKey = tuple[HazardType, int]


@dataclass(frozen=True)
class SentWarning:
    """The last burst sent for one hazard."""

    t_s: float
    motors: tuple[int, ...]
    intensities: tuple[float, ...]
    period_s: float
    burst_s: float


@dataclass(frozen=True)
class BeltPolicyState:
    """What the policy carries from one call to the next (treat as immutable)."""

    sent: Mapping[WarningKey, SentWarning] = field(default_factory=dict)
    status_sent_s: float | None = None


@dataclass(frozen=True)
class BeltWarning:
    """A hazard signalled this call, and how."""

    hazard: Hazard
    key: WarningKey
    motors: tuple[int, ...]
    intensities: tuple[float, ...]
    period_s: float
    sent: bool


@dataclass(frozen=True)
class BeltPlan:
    """One call's decisions: the commands to send now, what is signalled, the next state."""

    commands: tuple[PulseCommand, ...]
    warnings: tuple[BeltWarning, ...]
    state: BeltPolicyState


def motor_bearing_deg(motor: int, motor_count: int) -> float:
    """The bearing a motor points to, in (-180, 180] (motor 0 ahead, clockwise = right)."""
    deg = (motor * _FULL_TURN_DEG / motor_count) % _FULL_TURN_DEG
    return deg - _FULL_TURN_DEG if deg > _FULL_TURN_DEG / 2 else deg


def bearing_to_motors(
    bearing_deg: float, motor_count: int, policy: BeltPolicyConfig
) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """The motor(s) that point to ``bearing_deg`` and their amplitude weights.

    Returns
    -------
    motors : one or two indices
    weights : in (0, 1], same length; squares sum to 1 (energy of one motor at full weight)
    """
    spacing = _FULL_TURN_DEG / motor_count
    position = (bearing_deg % _FULL_TURN_DEG) / spacing
    below = math.floor(position)
    beta = position - below
    lower, upper = below % motor_count, (below + 1) % motor_count
    if not policy.blend_two_motors or min(beta, 1.0 - beta) < policy.blend_min_share:
        return ((upper,), (1.0,)) if beta >= 0.5 else ((lower,), (1.0,))
    return (lower, upper), (math.sqrt(1.0 - beta), math.sqrt(beta))


def _nearness(distance_m: float, policy: BeltPolicyConfig) -> float:
    """0 at far_m (and beyond), 1 at near_m (and nearer)."""
    span = policy.far_m - policy.near_m
    return min(1.0, max(0.0, (policy.far_m - distance_m) / span))


def distance_to_intensity(distance_m: float, policy: BeltPolicyConfig) -> float:
    """Intensity (fraction of full) at ``distance_m``; non-increasing with distance."""
    k = _nearness(distance_m, policy)
    return policy.min_intensity + k * (policy.max_intensity - policy.min_intensity)


def distance_to_period_s(distance_m: float, policy: BeltPolicyConfig) -> float:
    """Pulse period (on + off) at ``distance_m``; non-decreasing with distance."""
    k = _nearness(distance_m, policy)
    return policy.far_period_s - k * (policy.far_period_s - policy.near_period_s)


def pattern_for(hazard_type: HazardType, config: BeltConfig) -> HazardPatternConfig:
    """The burst rhythm of a hazard type."""
    pattern: HazardPatternConfig = getattr(config.patterns, hazard_type.value)
    return pattern


def warning_commands(
    hazard: Hazard, config: BeltConfig
) -> tuple[tuple[PulseCommand, ...], float, float]:
    """The burst for one hazard, its pulse period and its duration (s)."""
    policy = config.policy
    pattern = pattern_for(hazard.type, config)
    motors, weights = bearing_to_motors(hazard.bearing_deg, config.motors, policy)
    level = distance_to_intensity(hazard.distance_m, policy) * pattern.intensity_scale
    period = distance_to_period_s(hazard.distance_m, policy) * pattern.period_scale
    on_s = pattern.duty * period
    commands = tuple(
        PulseCommand(m, min(1.0, level * w), on_s, period - on_s, pattern.pulses)
        for m, w in zip(motors, weights, strict=True)
    )
    return commands, period, commands[0].duration_s


def vision_offline_commands(config: BeltConfig) -> tuple[PulseCommand, ...]:
    """The "vision offline" status: the same slow pulses on every motor at once."""
    s = config.vision_offline
    return tuple(
        PulseCommand(m, s.intensity, s.on_s, s.off_s, s.pulses) for m in range(config.motors)
    )


def _key(hazard: Hazard, main_motor: int) -> WarningKey:
    return (hazard.type, hazard.track_id if hazard.track_id != 0 else -1 - main_motor)


def _changed(
    last: SentWarning,
    motors: tuple[int, ...],
    intensities: tuple[float, ...],
    period_s: float,
    policy: BeltPolicyConfig,
) -> bool:
    if motors != last.motors:
        return True
    if any(
        abs(a - b) >= policy.intensity_step
        for a, b in zip(intensities, last.intensities, strict=True)
    ):
        return True
    return abs(period_s - last.period_s) >= policy.period_step_s


def plan_belt(
    hazards: Sequence[Hazard],
    now_s: float,
    state: BeltPolicyState,
    config: BeltConfig,
    *,
    vision_offline: bool = False,
) -> BeltPlan:
    """Decide what the belt does now.

    Parameters
    ----------
    hazards : this frame's hazards (any order); ignored while ``vision_offline``
    now_s : the frame's time in seconds (any monotonic clock, the same on every call)
    state : what the previous call returned (``BeltPolicyState()`` at start)
    config : the ``belt`` section
    vision_offline : the camera has failed: play the status pattern instead
    """
    policy = config.policy
    if vision_offline:
        due = state.status_sent_s is None or (
            now_s - state.status_sent_s >= config.vision_offline.repeat_interval_s
        )
        if not due:
            return BeltPlan((), (), state)
        return BeltPlan(vision_offline_commands(config), (), BeltPolicyState({}, now_s))

    candidates = sorted(
        (
            h
            for h in hazards
            if h.confidence >= policy.min_confidence and h.distance_m <= policy.far_m
        ),
        key=lambda h: (HAZARD_PRIORITY[h.type], h.distance_m, h.track_id),
    )
    # Forget a warning once its repeat interval has passed: a hazard that flickers in and out
    # of detection is still rate-limited, one that comes back later is announced afresh.
    sent = {
        k: w
        for k, w in state.sent.items()
        if now_s - w.t_s < max(pattern_for(k[0], config).repeat_interval_s, w.burst_s)
    }
    taken: set[int] = set()
    commands: list[PulseCommand] = []
    releases: list[int] = []
    warnings: list[BeltWarning] = []
    for hazard in candidates:
        if len(warnings) == policy.max_hazards:
            break
        burst, period_s, burst_s = warning_commands(hazard, config)
        motors = tuple(c.motor for c in burst)
        if taken.intersection(motors):
            continue  # a better-ranked hazard already speaks through these motors
        intensities = tuple(c.intensity for c in burst)
        key = _key(hazard, motors[int(max(range(len(burst)), key=lambda i: intensities[i]))])
        if any(w.key == key for w in warnings):
            continue  # the nearer of two duplicates was kept
        taken.update(motors)
        last = sent.get(key)
        repeat_s = max(pattern_for(hazard.type, config).repeat_interval_s, burst_s)
        if last is None:
            send = True
        elif _changed(last, motors, intensities, period_s, policy):
            send = now_s - last.t_s >= policy.min_resend_interval_s
        else:
            send = now_s - last.t_s >= repeat_s
        if send:
            if last is not None:
                # A warning that moved: the motors it left stop now instead of finishing.
                releases.extend(m for m in last.motors if m not in motors)
            commands.extend(burst)
            sent[key] = SentWarning(now_s, motors, intensities, period_s, burst_s)
        warnings.append(BeltWarning(hazard, key, motors, intensities, period_s, send))
    offs = [PulseCommand.off(m) for m in dict.fromkeys(releases) if m not in taken]
    return BeltPlan((*offs, *commands), tuple(warnings), BeltPolicyState(sent, None))
