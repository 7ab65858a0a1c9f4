"""The cue policy: which hazards sound, when, and which cues stop.

A pure function of the hazards, the time, the configuration and an explicit state object
(:class:`PolicyState`, returned anew by every call), so it can be tested frame by frame with
no audio at all. Rules (issue 5):

- only hazards ahead (``|bearing| <= cues.spatial.max_bearing_deg``), within the profile's
  outermost urgency distance and at least ``cues.min_confidence`` are candidates;
- they are ranked by :data:`HAZARD_PRIORITY` (falls first), then nearest first; only the first
  ``cues.max_concurrent`` may sound, so at most that many cues sound at once;
- a sounding cue whose hazard dropped out of that set (outranked, or gone) is stopped at once;
  so is one whose hazard became more urgent, and the more urgent burst starts in its place;
- a hazard's first burst is followed by its spoken phrase (once per track);
- an unchanged warning is not started again sooner than ``repeat_interval_s`` after its last
  start; a changed one (more urgent, or moved by ``recue_bearing_deg``) is, as soon as the
  previous burst has ended;
- with nothing ahead, nothing sounds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

from wearaid.cues.bank import hazard_cue_key, phrase_key
from wearaid.cues.config import CuesConfig
from wearaid.cues.earcon import nearest_bin_deg
from wearaid.hazards.types import HAZARD_PRIORITY, Hazard

StopReason = Literal["superseded", "gone", "more_urgent"]


@dataclass(frozen=True)
class CueTarget:
    """A hazard that qualifies for a cue this frame.

    Attributes
    ----------
    identity : ``<type>#<track id>`` for a tracked hazard, ``<type>@<bin>`` for an untracked one
    hazard : the hazard itself
    level : urgency level (0 least urgent)
    bin_deg : the bearing bin it is rendered at
    """

    identity: str
    hazard: Hazard
    level: int
    bin_deg: float


@dataclass(frozen=True)
class Sounding:
    """A cue the policy believes is playing (until ``end_s``)."""

    identity: str
    key: str
    target: CueTarget
    start_s: float
    end_s: float
    is_phrase: bool


@dataclass(frozen=True)
class TrackMemory:
    """What the policy remembers of a hazard it has cued."""

    level: int
    bearing_deg: float
    last_start_s: float
    last_seen_s: float
    spoken: bool


@dataclass(frozen=True)
class PolicyState:
    """Everything the policy carries from one frame to the next (treat as immutable)."""

    sounding: tuple[Sounding, ...] = ()
    memory: Mapping[str, TrackMemory] = field(default_factory=dict)


@dataclass(frozen=True)
class CueStart:
    """Start ``key`` for ``target`` now; it will last ``duration_s``."""

    key: str
    target: CueTarget
    duration_s: float
    is_phrase: bool


@dataclass(frozen=True)
class CueStop:
    """Stop the cue ``sounding`` now, for ``reason``."""

    sounding: Sounding
    reason: StopReason
    superseded_by: CueTarget | None = None


@dataclass(frozen=True)
class CuePlan:
    """One frame's decisions: stop these, then start those; and the next state."""

    stops: tuple[CueStop, ...]
    starts: tuple[CueStart, ...]
    state: PolicyState


def identity_of(hazard: Hazard, bin_deg: float) -> str:
    """How the policy tells one hazard from another across frames."""
    if hazard.track_id != 0:
        # With the type: a track that changes kind (step seen as stairs) is a new warning.
        return f"{hazard.type.value}#{hazard.track_id}"
    return f"{hazard.type.value}@{bin_deg:+g}"


def cue_targets(hazards: Sequence[Hazard], config: CuesConfig) -> list[CueTarget]:
    """The hazards that qualify for a cue, best first (priority, then nearest, then urgency).

    Returns
    -------
    every qualifying hazard once per identity (the nearest of duplicates), in rank order
    """
    sp = config.spatial
    by_identity: dict[str, CueTarget] = {}
    for hazard in hazards:
        profile = config.profiles[hazard.type.value]
        if hazard.confidence < config.min_confidence:
            continue
        if abs(hazard.bearing_deg) > sp.max_bearing_deg:
            continue
        level = profile.urgency.level_for(hazard.distance_m)
        if level is None:
            continue
        bin_deg = nearest_bin_deg(hazard.bearing_deg, sp.bearing_bin_deg, sp.max_bearing_deg)
        target = CueTarget(identity_of(hazard, bin_deg), hazard, level, bin_deg)
        seen = by_identity.get(target.identity)
        if seen is None or hazard.distance_m < seen.hazard.distance_m:
            by_identity[target.identity] = target
    return sorted(
        by_identity.values(),
        key=lambda t: (HAZARD_PRIORITY[t.hazard.type], t.hazard.distance_m, -t.level),
    )


def plan_cues(
    hazards: Sequence[Hazard],
    now_s: float,
    state: PolicyState,
    config: CuesConfig,
    *,
    duration_s: Callable[[str], float],
    has_key: Callable[[str], bool],
) -> CuePlan:
    """Decide this frame's stops and starts.

    Parameters
    ----------
    hazards : this frame's hazards (any order)
    now_s : the frame's time (the clock the sink is given)
    state : what the previous call returned (``PolicyState()`` at start)
    config : profiles, limits and the bearing bins
    duration_s : playing time of a bank key
    has_key : whether the bank holds a key (a phrase may be missing)
    """
    ranked = cue_targets(hazards, config)
    selected = {t.identity: t for t in ranked[: config.max_concurrent]}
    present = {t.identity: t for t in ranked}
    # A burst that has run its course is no longer sounding.
    sounding = [s for s in state.sounding if s.end_s > now_s]
    stops: list[CueStop] = []
    kept: list[Sounding] = []
    for s in sounding:
        target = selected.get(s.identity)
        if target is None:
            if s.identity in present:
                sounding_ids = {k.identity for k in sounding}
                winner = next(
                    (t for t in selected.values() if t.identity not in sounding_ids), None
                )
                stops.append(CueStop(s, "superseded", winner))
            else:
                stops.append(CueStop(s, "gone"))
        elif not s.is_phrase and target.level > s.target.level:
            stops.append(CueStop(s, "more_urgent", target))
        else:
            kept.append(s)
    memory = dict(state.memory)
    for identity in present:
        if identity in memory:
            memory[identity] = replace(memory[identity], last_seen_s=now_s)
    starts: list[CueStart] = []
    busy = {s.identity for s in kept}
    for target in selected.values():
        if target.identity in busy:
            continue
        name = target.hazard.type.value
        profile = config.profiles[name]
        mem = memory.get(target.identity)
        more_urgent = mem is not None and target.level > mem.level
        spoken_key = phrase_key(name, target.bin_deg)
        if mem is not None and not mem.spoken and not more_urgent and has_key(spoken_key):
            start = CueStart(spoken_key, target, duration_s(spoken_key), True)
            memory[target.identity] = replace(mem, spoken=True)
        else:
            if mem is not None:
                moved = abs(target.hazard.bearing_deg - mem.bearing_deg) >= config.recue_bearing_deg
                due = now_s - mem.last_start_s >= profile.repeat_interval_s
                if not (more_urgent or moved or due):
                    continue
            key = hazard_cue_key(name, target.level, target.bin_deg)
            start = CueStart(key, target, duration_s(key), False)
            memory[target.identity] = TrackMemory(
                level=target.level,
                bearing_deg=target.hazard.bearing_deg,
                last_start_s=now_s,
                last_seen_s=now_s,
                spoken=mem.spoken if mem is not None else not profile.phrase.strip(),
            )
        starts.append(start)
        kept.append(
            Sounding(
                target.identity, start.key, target, now_s, now_s + start.duration_s, start.is_phrase
            )
        )
    # Forget hazards unseen for a while, so a far-off repeat visit is announced afresh.
    memory = {k: m for k, m in memory.items() if now_s - m.last_seen_s <= config.forget_after_s}
    return CuePlan(tuple(stops), tuple(starts), PolicyState(tuple(kept), memory))
