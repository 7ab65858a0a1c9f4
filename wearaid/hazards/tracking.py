"""Hazards associated across frames into tracks with stable ids, confirmed and held.

A detection joins the nearest live track of the same family (a step may become a flight of
stairs as more treads come into view; a step down may turn out to be a drop-off) within a gate
that grows with distance. A track is reported once it has been detected ``confirm_hits`` times
within ``confirm_window`` frames, and keeps being reported, its position predicted from its
velocity in the body frame, until it has gone unseen for ``hold_s``: a step right in front of
the walker has left the camera's view but is still there. A flight up is followed by its
nearest riser: a farther one, seen once the first steps have left the view, places it a whole
number of treads back, and on the flight the next riser becomes the nearest. The state is an
explicit object.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, replace

from wearaid.hazards.config import TrackingConfig
from wearaid.hazards.rules import Observation
from wearaid.hazards.types import Hazard, HazardType
from wearaid.planes.geometry import bearing_deg

#: Hazard types that may turn into one another as a walker approaches.
FAMILY: dict[HazardType, str] = {
    HazardType.STEP_UP: "up",
    HazardType.STAIRS_UP: "up",
    HazardType.STEP_DOWN: "down",
    HazardType.STAIRS_DOWN: "down",
    HazardType.DROP_OFF: "down",
    HazardType.OBSTACLE: "obstacle",
    HazardType.WALL: "obstacle",
    HazardType.HEAD_OBSTACLE: "head",
}


@dataclass(frozen=True)
class Track:
    """One hazard followed over time (body frame)."""

    id: int
    family: str
    x_m: float
    z_m: float
    vx_mps: float
    vz_mps: float
    height_m: float
    extent_m: float
    confidence: float
    first_seen_s: float
    last_seen_s: float
    last_update_s: float
    hit_frames: tuple[int, ...]
    types: tuple[HazardType, ...]
    riser_m: float | None = None
    tread_m: float | None = None
    confirmed: bool = False
    step_counts: tuple[int, ...] = ()  # the last complete step counts seen (count_window)
    risers_passed: int = 0  # a flight up's risers the walker has climbed (its position is the next)
    peak_height_m: float = 0.0  # the highest it has been seen (a far flight's views are partial)

    @property
    def steps(self) -> int | None:
        """The flight's step count: the best supported of ``step_counts``; None without one (a
        partial count, the first steps leaving the view, is no count)."""
        return _commonest(self.step_counts)

    @property
    def type(self) -> HazardType:
        """The type seen most often lately (the more severe one on a tie).

        A track seen as a flight of stairs twice stays stairs: a flight's nearest step alone
        (the others out of view or unresolved) is still part of it.
        """
        for flight in (HazardType.STAIRS_UP, HazardType.STAIRS_DOWN):
            if self.types.count(flight) >= 2 and self.family == FAMILY[flight]:
                return flight
        counts = Counter(self.types[-5:])
        best = max(counts.values())
        tied = [t for t in counts if counts[t] == best]
        severity = [HazardType.DROP_OFF, HazardType.STAIRS_DOWN, HazardType.STEP_DOWN,
                    HazardType.STAIRS_UP, HazardType.STEP_UP, HazardType.HEAD_OBSTACLE,
                    HazardType.WALL, HazardType.OBSTACLE]
        return min(tied, key=severity.index)


@dataclass(frozen=True)
class TrackerState:
    """All live tracks, the frame counter and the next track id."""

    tracks: tuple[Track, ...] = ()
    frame: int = 0
    next_id: int = 1
    last_t_s: float | None = field(default=None)


def _gap(ax: float, az: float, a_width: float, bx: float, bz: float, b_width: float) -> float:
    """How far apart two hazards are: in depth, and across where their widths do not overlap.

    A step's edge spans the corridor and its position is the edge's nearest point, which jumps
    from one side to the other as the head turns: two such points a metre apart across are one
    edge, not two.
    """
    across = max(0.0, abs(ax - bx) - (a_width + b_width) / 2)
    return math.hypot(across, az - bz)


def _predict(track: Track, t_s: float) -> Track:
    dt = max(0.0, t_s - track.last_update_s)
    return replace(track, x_m=track.x_m + track.vx_mps * dt, z_m=track.z_m + track.vz_mps * dt,
                   last_update_s=t_s)


def update_tracks(
    state: TrackerState, observations: list[Observation], t_s: float, config: TrackingConfig
) -> tuple[TrackerState, list[Hazard]]:
    """Advance the tracker by one frame at source time ``t_s``.

    Returns the new state and the confirmed hazards to report, nearest first.
    """
    frame = state.frame + 1
    tracks = [_climbed(_predict(tr, t_s)) for tr in state.tracks]
    predicted = list(tracks)
    used: set[int] = set()
    next_id = state.next_id
    # Greedy association, nearest pairs first.
    pairs = []
    for oi, ob in enumerate(observations):
        for ti, tr in enumerate(tracks):
            if FAMILY[ob.type] != tr.family:
                continue
            seen = _nearest_riser(tr, ob, config)
            d = _gap(seen.x_m, seen.z_m, seen.extent_m, tr.x_m, tr.z_m, tr.extent_m)
            if d <= config.gate_m + config.gate_per_m * seen.distance_m:
                pairs.append((d, oi, ti, seen))
    pairs.sort(key=lambda p: p[:3])
    matched_obs: set[int] = set()
    for _, oi, ti, seen in pairs:
        if oi in matched_obs or ti in used:
            continue
        matched_obs.add(oi)
        used.add(ti)
        tracks[ti] = _absorb(tracks[ti], seen, t_s, frame, config)
    # A flight up seen twice in one frame (its nearest riser, and a farther one as a flight of
    # its own) is one flight: the second sighting, within the flight's gate once taken back to
    # its nearest riser and not nearer than the flight, starts no track (as one, merged in, it
    # would move the flight to the farther riser). A sighting nearer than the flight by half a
    # tread or more is its nearest riser: as before, it starts a track that the merge joins.
    flights_seen: dict[int, int] = {}
    for _, oi, ti, _ in pairs:
        if (oi not in matched_obs and oi not in flights_seen and ti in used
                and _flight_up(predicted[ti]) and observations[oi].z_m > predicted[ti].z_m
                - 0.5 * (predicted[ti].tread_m or _TREAD_M)):
            flights_seen[oi] = ti
    for oi, ti in flights_seen.items():  # still a sighting of the flight: its type counts
        tracks[ti] = replace(tracks[ti], types=(*tracks[ti].types[-19:], observations[oi].type))
    for oi, ob in enumerate(observations):
        if oi in matched_obs or oi in flights_seen:
            continue
        tracks.append(Track(
            id=next_id, family=FAMILY[ob.type], x_m=ob.x_m, z_m=ob.z_m, vx_mps=0.0,
            vz_mps=0.0, height_m=ob.height_m, extent_m=ob.extent_m, confidence=ob.confidence,
            first_seen_s=t_s, last_seen_s=t_s, last_update_s=t_s, hit_frames=(frame,),
            types=(ob.type,), riser_m=ob.riser_m, tread_m=ob.tread_m,
            step_counts=(ob.steps,) if ob.steps and ob.count_complete else (),
            confirmed=_hits_needed(FAMILY[ob.type], ob.height_m, ob.distance_m, config) <= 1,
            peak_height_m=ob.height_m,
        ))
        next_id += 1
    tracks = _obstacles_into_flights(_merge_duplicates(tracks, config), config)
    alive = []
    for tr in tracks:
        unseen = t_s - tr.last_seen_s
        if unseen > config.hold_s or tr.z_m < -0.5:
            continue
        if not tr.confirmed and frame - tr.hit_frames[0] >= config.confirm_window:
            continue  # never confirmed in time: noise
        # A coasting track keeps its confidence: a crate right in front of the walker has left
        # the camera's view, not the street; hold_s decides when it is forgotten.
        alive.append(tr)
    hazards = [_report(tr) for tr in alive if tr.confirmed]
    hazards.sort(key=lambda h: h.distance_m)
    return TrackerState(tuple(alive), frame, next_id, t_s), hazards


def _merge_duplicates(tracks: list[Track], config: TrackingConfig) -> list[Track]:
    """Two tracks of one family that have come together are one hazard: keep the older."""
    tracks = sorted(tracks, key=lambda t: t.id)
    kept: list[Track] = []
    for tr in tracks:
        twin = next((k for k, o in enumerate(kept) if o.family == tr.family and _gap(
            o.x_m, o.z_m, o.extent_m, tr.x_m, tr.z_m, tr.extent_m) <= config.merge_m), None)
        if twin is None:
            kept.append(tr)
            continue
        o = kept[twin]
        newer = tr if tr.last_seen_s >= o.last_seen_s else o
        kept[twin] = replace(
            o, x_m=newer.x_m, z_m=newer.z_m, vx_mps=newer.vx_mps, vz_mps=newer.vz_mps,
            last_seen_s=max(o.last_seen_s, tr.last_seen_s), confirmed=o.confirmed or tr.confirmed,
            hit_frames=tuple(sorted(set(o.hit_frames) | set(tr.hit_frames))),
            types=(*o.types, *tr.types)[-20:],
            step_counts=(*o.step_counts, *tr.step_counts)[-config.count_window:],
            confidence=max(o.confidence, tr.confidence), height_m=newer.height_m,
            peak_height_m=max(o.peak_height_m, tr.peak_height_m),
        )
    return kept


#: A flight's tread and riser before the track has measured them (a common stair's).
_TREAD_M, _RISER_M = 0.3, 0.17
#: How far before its first riser and beyond its top tread a flight's footprint reaches.
_FOOTPRINT_MARGIN_M = 0.4


def _on_flight(obstacle: Track, flight: Track, cfg: TrackingConfig) -> bool:
    """Whether an obstacle's track stands on a flight up's footprint, no taller than it."""
    top = max(flight.height_m, flight.peak_height_m)
    treads = flight.steps or max(1, round(top / (flight.riser_m or _RISER_M)))
    z_far = flight.z_m + treads * (flight.tread_m or _TREAD_M) + _FOOTPRINT_MARGIN_M
    across = abs(obstacle.x_m - flight.x_m) - (obstacle.extent_m + flight.extent_m) / 2
    return (flight.z_m - _FOOTPRINT_MARGIN_M <= obstacle.z_m <= z_far
            and across <= _FOOTPRINT_MARGIN_M
            and obstacle.height_m <= top + cfg.flight_obstacle_rise_m)


def _obstacles_into_flights(tracks: list[Track], cfg: TrackingConfig) -> list[Track]:
    """An obstacle standing on a flight of stairs up, no taller than the flight, is the flight.

    Four or five metres away a flight's treads do not resolve and its face reads as an obstacle
    rising 0.5-1 m; once the treads resolve, that track joins the flight's, under the older id
    (what was reported first as an obstacle is the same hazard, now known to be stairs). An
    obstacle reaching higher than the flight's top (a person on the stairs) stays an obstacle.
    """
    is_flight = [t.family == "up" and t.type == HazardType.STAIRS_UP for t in tracks]
    if not any(is_flight):
        return tracks
    flights = [t for t, f in zip(tracks, is_flight, strict=True) if f]
    out = [t for t, f in zip(tracks, is_flight, strict=True) if not f]
    for flight in flights:
        joined = [t for t in out if t.family == "obstacle" and t.type == HazardType.OBSTACLE
                  and _on_flight(t, flight, cfg)]
        out = [t for t in out if t not in joined]
        out.append(replace(
            flight, id=min([flight.id, *(t.id for t in joined)]),
            first_seen_s=min([flight.first_seen_s, *(t.first_seen_s for t in joined)]),
            confirmed=flight.confirmed or any(t.confirmed for t in joined),
        ))
    return sorted(out, key=lambda t: t.id)


def _absorb(track: Track, ob: Observation, t_s: float, frame: int, cfg: TrackingConfig) -> Track:
    dt = t_s - track.last_seen_s
    g = cfg.position_gain
    x = track.x_m + g * (ob.x_m - track.x_m)
    z = track.z_m + g * (ob.z_m - track.z_m)
    vx, vz = track.vx_mps, track.vz_mps
    if dt > 1e-3:
        # Velocity from the raw detection against the track's position at its last sighting.
        raw_vx = (ob.x_m - (track.x_m - track.vx_mps * (t_s - track.last_seen_s))) / dt
        raw_vz = (ob.z_m - (track.z_m - track.vz_mps * (t_s - track.last_seen_s))) / dt
        # A jump faster than anything can move is another edge of the hazard (a flight's next
        # tread) or noise, not motion: it moves the position, not the velocity.
        if math.hypot(raw_vx, raw_vz) <= cfg.max_speed_mps:
            vx += cfg.velocity_gain * (raw_vx - vx)
            vz += cfg.velocity_gain * (raw_vz - vz)
        speed = math.hypot(vx, vz)
        if speed > cfg.max_speed_mps:
            vx, vz = vx * cfg.max_speed_mps / speed, vz * cfg.max_speed_mps / speed
    hits = (*(f for f in track.hit_frames if frame - f < cfg.confirm_window), frame)
    needed = _hits_needed(track.family, track.height_m, math.hypot(x, z), cfg)
    confirmed = track.confirmed or len(hits) >= needed
    counts = track.step_counts
    if ob.steps and ob.count_complete:
        counts = (*counts, ob.steps)[-cfg.count_window:]
    return replace(
        track, x_m=x, z_m=z, vx_mps=vx, vz_mps=vz,
        height_m=track.height_m + g * (ob.height_m - track.height_m),
        extent_m=max(track.extent_m * 0.9, ob.extent_m),
        confidence=min(1.0, track.confidence + 0.3 * ob.confidence),
        last_seen_s=t_s, hit_frames=hits, types=(*track.types[-19:], ob.type),
        riser_m=_smoothed(track.riser_m, ob.riser_m, g),
        tread_m=ob.tread_m if ob.tread_m is not None else track.tread_m, confirmed=confirmed,
        step_counts=counts, peak_height_m=max(track.peak_height_m, ob.height_m),
    )


def _smoothed(old: float | None, new: float | None, gain: float) -> float | None:
    """A tracked measure moved toward a new sighting by ``gain`` (the sighting when the track
    had none; the track's when the sighting has none)."""
    if new is None:
        return old
    return new if old is None else old + gain * (new - old)


def _flight_up(track: Track) -> bool:
    return track.confirmed and track.family == "up" and track.type is HazardType.STAIRS_UP


def _climbed(track: Track) -> Track:
    """A counted flight up whose nearest riser has reached the walker's feet: the walker is
    climbing it, and its next riser, one tread on, is now the nearest (until the last)."""
    if not (_flight_up(track) and track.tread_m and track.steps and track.z_m <= 0.0
            and track.risers_passed + 1 < track.steps):
        return track
    return replace(track, z_m=track.z_m + track.tread_m, risers_passed=track.risers_passed + 1)


def _nearest_riser(track: Track, ob: Observation, cfg: TrackingConfig) -> Observation:
    """``ob`` as a sighting of ``track``'s nearest riser.

    In the last metre and a half before a flight up its first steps leave the eyepiece's view
    (and the ground tracking may take a tread for the ground): the nearest edge seen is then
    a farther riser of the same flight, a whole number of treads beyond the nearest, with a
    partial count and a height over a tread. Taken back by that many treads, it still tells
    where the nearest riser is; its count and height tell nothing. Any other detection is
    returned as it is.
    """
    if not (_flight_up(track) and track.tread_m and track.z_m > 0.0):
        return ob
    treads = (ob.z_m - track.z_m) / track.tread_m
    k = round(treads)
    ahead = track.steps - 1 - track.risers_passed if track.steps else None
    if treads < cfg.farther_edge_min or (ahead is not None and k > ahead):
        return ob
    return replace(ob, z_m=ob.z_m - max(k, 1) * track.tread_m, height_m=track.height_m,
                   steps=None, riser_m=None, tread_m=None, count_complete=False)


def _hits_needed(family: str, height_m: float, distance_m: float, cfg: TrackingConfig) -> int:
    """Detections that confirm a track: fewer for a fall of ``fall_fast_min_m`` or more, more
    for a head obstacle nearer than ``head_near_m``."""
    if family == "down" and abs(height_m) >= cfg.fall_fast_min_m:
        return cfg.confirm_hits_fall
    if family == "head" and distance_m < cfg.head_near_m:
        return cfg.confirm_hits_head_near
    return cfg.confirm_hits


def _commonest(counts: tuple[int, ...]) -> int | None:
    """The best-supported step count: each count is weighted by the levels that make it (a
    chain broken by one smeared tread undercounts a flight as often as a split level adds
    one); the larger on a tie; None when there is none."""
    if not counts:
        return None
    tally = Counter(counts)
    return max(tally, key=lambda n: (tally[n] * n, n))


def _report(track: Track) -> Hazard:
    kind = track.type
    stairs = kind in (HazardType.STAIRS_UP, HazardType.STAIRS_DOWN)
    height = track.height_m
    if stairs and track.steps and track.riser_m:
        # A counted flight rises (or falls) by its count of risers. Its sightings' heights mix
        # the flight's first step seen alone (a step's sighting of the same track) and chains
        # broken at a smeared tread: stairs_down_5 (5 x 13 cm) was reported at -0.27 m.
        sign = -1.0 if kind is HazardType.STAIRS_DOWN else 1.0
        height = sign * track.steps * track.riser_m
    return Hazard(
        type=kind,
        distance_m=math.hypot(track.x_m, track.z_m),
        bearing_deg=float(bearing_deg(track.x_m, track.z_m)),
        height_m=height,
        extent_m=track.extent_m,
        confidence=track.confidence,
        track_id=track.id,
        first_seen_s=track.first_seen_s,
        last_seen_s=track.last_seen_s,
        steps=track.steps if stairs else None,
        riser_m=track.riser_m if stairs else None,
        tread_m=track.tread_m if stairs else None,
    )
