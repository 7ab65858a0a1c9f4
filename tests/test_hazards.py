"""The hazard layer: rules on exact geometry, the tracker, simulated walks and real stairs."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from scenes import ramp_cloud, stepped_cloud

from wearaid.config import CONFIG_DIR, load_config
from wearaid.hazards.config import HazardsConfig, TrackingConfig
from wearaid.hazards.rules import GroundState, Observation, detect_hazards
from wearaid.hazards.tracking import TrackerState, update_tracks
from wearaid.hazards.types import Hazard, HazardType
from wearaid.planes.detector import detect_planes

CONFIG = load_config(CONFIG_DIR / "sim.yaml")


def _hazards(
    points: NDArray[np.float32], up: NDArray[np.float64], K: NDArray[np.float64]
) -> list[Observation]:
    model = detect_planes(points, CONFIG.planes, up, K=K, expected_camera_height_m=1.6)
    found, ground = detect_hazards(model, points, GroundState(1.6), CONFIG.hazards, K)
    assert ground.seen
    assert ground.camera_height_m == pytest.approx(1.6, abs=0.03)
    return found


def _only(found: list[Observation], kind: HazardType) -> Observation:
    assert [o.type for o in found] == [kind], found
    return found[0]


def test_step_up_edge_height_and_bearing() -> None:
    points, _, up, K = stepped_cloud([3.0], [0.15], noise_at_1m=0.003, seed=1)
    step = _only(_hazards(points, up, K), HazardType.STEP_UP)
    assert step.distance_m == pytest.approx(3.0, abs=0.1)
    assert step.height_m == pytest.approx(0.15, abs=0.02)
    assert abs(math.degrees(math.atan2(step.x_m, step.z_m))) < 10.0


def test_step_down_edge_and_fall() -> None:
    points, _, up, K = stepped_cloud([2.5], [-0.15], noise_at_1m=0.003, seed=2)
    step = _only(_hazards(points, up, K), HazardType.STEP_DOWN)
    assert step.distance_m == pytest.approx(2.5, abs=0.1)
    assert step.height_m == pytest.approx(-0.15, abs=0.02)


def test_stairs_up_count_riser_and_tread() -> None:
    edges = [2.0, 2.3, 2.6, 2.9]
    points, _, up, K = stepped_cloud(edges, [0.17, 0.34, 0.51, 0.68], noise_at_1m=0.0015, seed=3)
    flight = _only(_hazards(points, up, K), HazardType.STAIRS_UP)
    assert flight.steps == 4
    assert flight.riser_m == pytest.approx(0.17, abs=0.02)
    assert flight.tread_m == pytest.approx(0.30, abs=0.03)
    assert flight.distance_m == pytest.approx(2.0, abs=0.1)


def test_one_odd_tread_in_four_keeps_a_flight_regular() -> None:
    from wearaid.hazards.rules import _regular_flight

    rules = CONFIG.hazards.rules
    rises = np.array([0.13, 0.14, 0.16, 0.15, 0.14, 0.11])  # stairs_up_6 at 1.85 m, measured
    treads = np.array([0.36, 0.33, 0.31, 0.15, 1.06])
    assert not _regular_flight(rises, treads, rules)  # two odd treads in five links
    assert _regular_flight(rises, np.array([0.36, 0.33, 0.31, 0.15, 0.30]), rules)
    # A short flight gets no slack: three levels, one tread too short, is no flight.
    assert not _regular_flight(rises[:3], np.array([0.30, 0.10]), rules)
    assert _regular_flight(rises[:3], np.array([0.30, 0.28]), rules)
    # Risers must be alike (within the tolerance of their median) and no taller than a riser.
    assert not _regular_flight(np.array([0.15, 0.15, 0.30, 0.15]), treads[:3] * 0 + 0.3, rules)
    assert not _regular_flight(np.array([0.15, 0.15, 0.27, 0.27, 0.15]), treads[:4] * 0 + 0.3,
                               rules)


def test_a_misplaced_edge_is_one_odd_tread_not_two() -> None:
    from wearaid.hazards.rules import _regular_flight

    rules = CONFIG.hazards.rules
    rises = np.array([0.13, 0.15, 0.16, 0.14, 0.17, 0.14])  # stairs_up_6 at 1.53 m, measured
    # The fifth level's edge traced 25 cm early: its tread reads short, the next one long.
    assert _regular_flight(rises, np.array([0.33, 0.39, 0.26, 0.10, 0.62]), rules)
    # Two odd treads apart are two odd links: too many for six levels.
    assert not _regular_flight(rises, np.array([0.33, 0.10, 0.33, 0.62, 0.33]), rules)


def _level(rise_m: float, z_near: float) -> Any:
    from wearaid.hazards.rules import _Level

    return _Level(seg=0, rise_m=rise_m, z_near=z_near, z_far=z_near + 0.25, count=500,
                  edge_rise_m=rise_m)


def test_a_link_of_two_risers_counts_the_tread_that_went_unseen() -> None:
    from wearaid.hazards.rules import _chain

    rules = CONFIG.hazards.rules
    # Six 15 cm risers; the fourth tread smeared into the fifth, the top one reads low.
    levels = [_level(0.15, 2.0), _level(0.31, 2.33), _level(0.44, 2.66), _level(0.74, 3.32),
              _level(0.86, 3.65)]
    chain, risers = _chain(levels, True, rules)
    assert [lv.rise_m for lv in chain] == [0.15, 0.31, 0.44, 0.74, 0.86]
    assert risers == [1, 1, 1, 2, 1]
    # A link that is no whole number of risers ends the flight.
    chain, risers = _chain([*levels[:3], _level(0.81, 3.32)], True, rules)
    assert risers == [1, 1, 1]
    # The same holds downwards, from the first fall.
    down = [_level(-0.19, 2.0), _level(-0.57, 2.56)]
    chain, risers = _chain(down, False, rules)
    assert risers == [1, 2]


def test_a_level_nearer_than_the_ground_is_no_step() -> None:
    from wearaid.hazards.rules import _chain

    rules = CONFIG.hazards.rules
    # Right before a step up the ground tracking may take the upper level for the ground (it
    # holds most near points): the strip of road still seen in front of it is no step down.
    road = _level(-0.15, 1.2)
    assert _chain([road], False, rules, ground_near_z=1.57) == ([], [])
    # Beyond the ground's near edge it is one.
    chain, risers = _chain([road], False, rules, ground_near_z=0.9)
    assert chain == [road] and risers == [1]


def test_the_ground_is_the_level_around_the_feet_not_the_first_step() -> None:
    # A camera 1 m up looking steeply down (75 deg) at the foot of a flight: the floor shows
    # all round the feet, under and behind the body origin; the first step starts 0.15 m ahead
    # and fills more of the view ahead. The walker stands on the floor.
    points, _, up, K = stepped_cloud([0.15, 0.43], [0.09, 0.18], camera_height_m=1.0,
                                     pitch_deg=75.0, noise_at_1m=0.002, seed=4)
    model = detect_planes(points, CONFIG.planes, up, K=K, expected_camera_height_m=1.65)
    found, ground = detect_hazards(model, points, GroundState(1.65), CONFIG.hazards, K)
    assert ground.camera_height_m == pytest.approx(1.0, abs=0.02)
    flight = _only(found, HazardType.STAIRS_UP)
    assert flight.steps == 2
    assert flight.riser_m == pytest.approx(0.09, abs=0.01)
    assert flight.z_m == pytest.approx(0.15, abs=0.05)


def test_a_far_flight_cast_upright_is_stairs_and_a_wall_is_a_wall() -> None:
    from wearaid.hazards.rules import _obstacles
    from wearaid.planes.detector import VERTICAL

    rules = CONFIG.hazards.rules
    rng = np.random.default_rng(7)
    n = 20000
    x = rng.uniform(-0.6, 0.6, n)
    none = np.full(n, -1, dtype=np.int32)
    upright = np.full(n, VERTICAL, dtype=np.uint8)
    corridor = np.ones(n, dtype=bool)
    # Stairs 3.5-5.5 m ahead climbing 30 deg to 1.3 m, too far for levels: the planes' model
    # cast their risers, so most of their points are labelled upright (stairs_up_6, seed 0, at
    # 3.3 s: a wall false alarm 3.5 m ahead before this rule).
    z = rng.uniform(3.5, 5.5, n)
    rise = 0.15 + (z - 3.5) * math.tan(math.radians(30.0)) + rng.normal(0.0, 0.03, n)
    off_flight = np.zeros(n, dtype=bool)
    found = _obstacles(x, rise, z, none, upright, off_flight, corridor, np.zeros(0, bool), [],
                       rules)
    assert [o.type for o in found] == [HazardType.STAIRS_UP]
    # A wall 4 m ahead, 1.5 m tall: upright, one distance.
    z = 4.0 + rng.normal(0.0, 0.03, n)
    rise = rng.uniform(0.1, 1.5, n)
    found = _obstacles(x, rise, z, none, upright, off_flight, corridor, np.zeros(0, bool), [],
                       rules)
    assert [o.type for o in found] == [HazardType.WALL]


def test_an_obstacle_inside_a_far_flight_read_from_the_image_is_that_flight() -> None:
    from wearaid.hazards.rules import _obstacles
    from wearaid.planes.detector import VERTICAL

    rules = CONFIG.hazards.rules
    rng = np.random.default_rng(11)
    n = 6000
    # The upper part of a flight 4.6-5.6 m ahead, 0.5 m of the corridor wide (too narrow and,
    # as stereo smears it there, too steep for an unresolved flight: stairs_up_6, seed 1, four
    # obstacle false alarms 4.9-5.5 m away), its risers labelled upright by the image's bands.
    x = rng.uniform(-0.25, 0.25, n)
    z = rng.uniform(4.6, 5.6, n)
    rise = 0.3 + (z - 4.6) * math.tan(math.radians(60.0)) + rng.normal(0.0, 0.03, n)
    # and its first steps, too low to be an obstacle there, from 4.4 m
    z[:500] = rng.uniform(4.4, 4.6, 500)
    rise[:500] = rng.uniform(0.0, 0.2, 500)
    none = np.full(n, -1, dtype=np.int32)
    upright = np.full(n, VERTICAL, dtype=np.uint8)
    corridor = np.ones(n, dtype=bool)

    def found(in_flight: NDArray[np.bool_]) -> list[Observation]:
        return _obstacles(x, rise, z, none, upright, in_flight, corridor, np.zeros(0, bool),
                          [], rules)

    def kinds(in_flight: NDArray[np.bool_]) -> list[HazardType]:
        return [o.type for o in found(in_flight)]

    assert kinds(np.zeros(n, dtype=bool)) == [HazardType.OBSTACLE]
    (flight,) = found(np.ones(n, dtype=bool))
    assert flight.type == HazardType.STAIRS_UP
    # placed where the bands begin in the corridor (one track with the flight's own), not at
    # the obstacle-high part's nearest point
    assert 4.4 <= flight.z_m < 4.45
    # beyond a step up already seen (the flight's first steps, resolved), the rest of it
    assert _obstacles(x, rise, z, none, upright, np.ones(n, dtype=bool), corridor,
                      np.zeros(0, bool), [(3.6, 4.2, 0.45)], rules) == []
    # a thing of which the bands cover less than the share stays an obstacle
    assert kinds(rng.uniform(size=n) < rules.far_flight_min_share - 0.2) == [HazardType.OBSTACLE]


def _raised_patch(half_width_m: float) -> list[Observation]:
    """Flat ground with a patch 0.2 m high, 2.0-2.4 m ahead, ``half_width_m`` each side."""
    points, _, up, K = stepped_cloud([], [], noise_at_1m=0.002, seed=5)
    forward = np.array([0.0, 0.0, 1.0]) - up[2] * up
    ahead = points @ (forward / np.linalg.norm(forward))
    patch = (np.abs(points[..., 0]) < half_width_m) & (ahead > 2.0) & (ahead < 2.4)
    points[patch] += (0.2 * up).astype(np.float32)
    return _hazards(points, up, K)


def test_a_level_too_narrow_for_a_tread_is_no_step() -> None:
    assert CONFIG.hazards.rules.level_min_width_m == 0.25
    wide = _only(_raised_patch(0.3), HazardType.STEP_UP)
    assert wide.height_m == pytest.approx(0.2, abs=0.02)
    # 0.2 m across (a shoe on the floor, a box's top): no step; a thing standing on the ground
    # is the obstacle map's, from its sides, which this patch has none of.
    assert not [o for o in _raised_patch(0.1) if o.type == HazardType.STEP_UP]


def test_only_a_long_ground_has_a_slope_extended_ahead() -> None:
    from wearaid.hazards.rules import _ground_profile

    gcfg = CONFIG.hazards.ground
    rng = np.random.default_rng(3)
    # The road 0.6 m deep before a curb, its far edge smeared up 3 cm by the riser's foot:
    # extended 3 m on, that slope would put a level 0.15 m lower than it is.
    z = rng.uniform(1.0, 1.6, 4000)
    y = -1.65 + np.where(z > 1.45, (z - 1.45) * 0.2, 0.0) + rng.normal(0, 0.005, z.size)
    slope, offset = _ground_profile(z, y, -1.65, gcfg)
    assert slope == 0.0 and offset == -1.65
    # A 1:12 ramp seen over 3 m keeps its slope.
    z = rng.uniform(1.0, 4.0, 4000)
    y = -1.65 + (z - 1.0) / 12 + rng.normal(0, 0.01, z.size)
    slope, offset = _ground_profile(z, y, -1.65, gcfg)
    assert abs(slope - 1 / 12) < 0.005 and abs(offset - (-1.65 - 1 / 12)) < 0.01


def test_a_head_obstacle_needs_the_space_under_it_seen() -> None:
    from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
    from wearaid.hazards.rules import _obstacles

    rules = CONFIG.hazards.rules
    rng = np.random.default_rng(5)
    # A sign 0.6 m wide at 1.6-1.8 m, 2.5 m ahead, seen face on.
    n = 600
    sign = (rng.uniform(-0.3, 0.3, n), rng.uniform(1.6, 1.8, n), rng.uniform(2.48, 2.52, n))
    # The ground around and under it, seen (the walker is far enough for it to be in view).
    g = 3000
    ground = (rng.uniform(-0.6, 0.6, g), rng.normal(0.0, 0.005, g), rng.uniform(1.5, 3.5, g))

    def run(parts: list[tuple[NDArray[np.float64], ...]]) -> list[str]:
        x, rise, z = (np.concatenate([p[i] for p in parts]) for i in range(3))
        label = np.where(rise > 0.1, LABEL_VERTICAL, LABEL_HORIZONTAL).astype(np.uint8)
        seg = np.where(rise > 0.1, -1, 0).astype(np.int32)
        corridor = np.abs(x) <= rules.corridor_half_width_m
        obs = _obstacles(x, rise, z, seg, label, np.zeros(x.size, dtype=bool), corridor,
                         np.array([True]), [], rules)
        return [o.type.value for o in obs]

    assert run([sign, ground]) == ["head_obstacle"]
    # The same points with the ground there out of view (nearer than the lowest ray): nothing
    # under it was seen, so it is not called a head obstacle.
    near = tuple(a[ground[2] > 3.0] for a in ground)
    assert run([sign, near]) == []


def test_a_stair_flight_with_a_tread_unseen_is_counted_whole() -> None:
    from wearaid.hazards.rules import _chain, _count_complete, _regular_flight

    rules = CONFIG.hazards.rules
    levels = [_level(0.15, 2.0), _level(0.31, 2.33), _level(0.44, 2.66), _level(0.74, 3.32),
              _level(0.86, 3.65)]
    chain, risers = _chain(levels, True, rules)
    k = np.array(risers, float)
    rises = np.diff([0.0] + [lv.rise_m for lv in chain]) / k
    treads = np.diff([lv.z_near for lv in chain]) / k[1:]
    assert _regular_flight(rises, treads, rules)
    assert int(k.sum()) == 6
    # A flight down is counted while the ground is seen before its edge, at any distance.
    ground_z = np.linspace(1.0, 1.4, 200)  # 40 cm of ground before the edge
    assert _count_complete(False, 0.0, 1.4, ground_z, rules)
    assert not _count_complete(False, 0.0, 1.4, ground_z[-20:], rules)
    assert not _count_complete(True, 0.0, 1.4, ground_z, rules)  # up: too near
    assert _count_complete(True, 0.0, 2.0, ground_z, rules)


def test_an_edge_with_nothing_beyond_is_a_drop_off() -> None:
    # The level 2 m below first shows beyond 6 m: within range, nothing is seen past the edge.
    points, _, up, K = stepped_cloud([3.0], [-2.0], noise_at_1m=0.003, seed=4)
    drop = _only(_hazards(points, up, K), HazardType.DROP_OFF)
    assert drop.distance_m == pytest.approx(3.0, abs=0.15)
    assert drop.height_m < -0.4


def test_a_walkable_ramp_is_not_a_hazard() -> None:
    points, up, K = ramp_cloud(2.5, 5.5, 0.25)  # 1:12
    assert _hazards(points, up, K) == []


def test_a_steep_rise_is_not_called_walkable() -> None:
    points, _, up, K = stepped_cloud([2.5], [0.6], noise_at_1m=0.003, seed=5)
    found = _hazards(points, up, K)
    assert HazardType.STEP_UP not in [o.type for o in found]


def _obs(kind: HazardType, z: float, x: float = 0.0) -> Observation:
    return Observation(kind, x, z, 0.15, 1.0, 0.8)


def test_tracker_confirms_then_holds_then_drops() -> None:
    cfg = TrackingConfig()
    state = TrackerState()
    reports = []
    t = 0.0
    for i in range(6):  # approaching at 1 m/s, 15 fps
        t = i / 15
        state, out = update_tracks(state, [_obs(HazardType.STEP_UP, 4.0 - t)], t, cfg)
        reports.append(out)
    assert [len(r) for r in reports] == [0, 0, 1, 1, 1, 1]
    ids = {r[0].track_id for r in reports if r}
    assert len(ids) == 1
    # Unseen: still reported (coasting toward the walker) until hold_s has passed.
    last = reports[-1][0]
    state, out = update_tracks(state, [], t + 0.5, cfg)
    assert [h.track_id for h in out] == [last.track_id]
    assert out[0].distance_m < last.distance_m
    state, out = update_tracks(state, [], t + cfg.hold_s + 0.1, cfg)
    assert out == []


def test_a_flights_count_is_the_best_supported_and_not_a_partial_one() -> None:
    """Walking up to a 4-step flight: a far undercount (2) and one split level (5) do not stick,
    and the counts seen once the flight is nearer than count_min_distance_m (its first steps
    leaving the view, so the rules mark them incomplete) are no counts."""
    cfg = TrackingConfig()
    near = HazardsConfig().rules.count_min_distance_m
    state = TrackerState()
    out: list[Hazard] = []
    for i in range(46):  # 1 m/s at 15 fps, from 4 m to 1.0 m
        z = 4.0 - i / 15
        n = 2 if i < 3 else 5 if i == 10 else 4 if z >= near else 2
        ob = Observation(HazardType.STAIRS_UP, 0.0, z, 0.68, 2.0, 0.8, steps=n,
                         count_complete=z >= near)
        state, out = update_tracks(state, [ob], i / 15, cfg)
        if i >= 5:
            assert [h.steps for h in out] == [4], (i, z)


def test_a_counted_flight_reports_its_count_of_risers_as_its_height() -> None:
    """Five 13 cm steps down, seen in turn as the whole flight (its riser measured 11 or 15 cm)
    and as its first step alone (the rest unresolved): the flight's riser is tracked, and its
    height is its risers', not the mix of its sightings' heights."""
    cfg = TrackingConfig()
    state = TrackerState()
    out: list[Hazard] = []
    for i in range(20):  # 1 m/s at 15 fps, from 3 m
        z = 3.0 - i / 15
        if i % 2:
            ob = Observation(HazardType.STEP_DOWN, 0.0, z, -0.13, 2.0, 0.8)
        else:
            riser = 0.15 if i % 4 else 0.11
            ob = Observation(HazardType.STAIRS_DOWN, 0.0, z, -0.65 + 0.1 * (i % 4 == 0), 2.0,
                             0.8, steps=5, riser_m=riser, tread_m=0.35, count_complete=True)
        state, out = update_tracks(state, [ob], i / 15, cfg)
    assert [h.type for h in out] == [HazardType.STAIRS_DOWN]
    assert out[0].steps == 5
    assert out[0].riser_m == pytest.approx(0.13, abs=0.012)
    assert out[0].height_m == pytest.approx(-5 * out[0].riser_m)
    # A step is reported at its own height.
    state = TrackerState()
    for i in range(4):
        ob = Observation(HazardType.STEP_DOWN, 0.0, 2.0 - i / 15, -0.13, 2.0, 0.8)
        state, out = update_tracks(state, [ob], i / 15, cfg)
    assert [h.type for h in out] == [HazardType.STEP_DOWN]
    assert out[0].height_m == pytest.approx(-0.13)


def test_a_jump_to_the_next_tread_moves_a_track_not_its_velocity() -> None:
    """Walking up to a flight at 1 m/s, its nearest edge seen twice one tread (0.3 m) further in
    one frame: faster than anything moves, so the track keeps approaching when it coasts
    (before, the jumps turned its velocity around and it drifted away from the flight)."""
    cfg = TrackingConfig()
    state = TrackerState()
    t = 0.0
    for i in range(10):
        t = i / 15
        state, out = update_tracks(state, [_obs(HazardType.STAIRS_UP, 3.0 - t)], t, cfg)
    for k in (1, 2):
        t += 1 / 15
        state, out = update_tracks(state, [_obs(HazardType.STAIRS_UP, 3.0 - t + 0.3 * k)], t,
                                   cfg)
    before = out[0].distance_m
    state, out = update_tracks(state, [], t + 0.5, cfg)
    assert len(out) == 1
    assert before - out[0].distance_m > 0.3  # still closing at about 1 m/s


def _flight_walk(steps: int = 4, tread: float = 0.3, speed: float = 0.8) -> list[
        tuple[Hazard, float]]:
    """A walk at ``speed`` up to and onto a counted flight up. From 1.5 m its first steps
    leave the view: the nearest edge seen is one or two risers farther, with a partial count
    and the height over a tread (as the rules see it); once on the flight, the next riser
    ahead is the nearest edge. Each frame's reported hazard with the true nearest riser ahead
    (one track throughout)."""
    cfg = TrackingConfig()
    state = TrackerState()
    reports = []
    ids = set()
    for i in range(int(4.5 / speed * 15)):
        t = i / 15
        first = 3.5 - speed * t  # the first riser, body frame
        ahead = [first + k * tread for k in range(steps) if first + k * tread > 0.0]
        if not ahead:
            break
        seen = 0 if first >= 1.5 or len(ahead) < 3 else 1 + i % 2  # risers out of view
        left = len(ahead) - seen  # risers from the one seen to the top
        ob = Observation(HazardType.STAIRS_UP, 0.0, ahead[seen], 0.17 * left, 2.0, 0.8,
                         steps=left, riser_m=0.17, tread_m=tread,
                         count_complete=ahead[seen] >= 1.5)
        state, out = update_tracks(state, [ob], t, cfg)
        if out:
            ids |= {h.track_id for h in out}
            reports.append((out[0], ahead[0]))
    assert len(ids) == 1
    return reports


def test_a_flight_ups_farther_risers_still_place_its_nearest_one() -> None:
    """Before the fix, the track followed the farther edges: 1.2 m reported with the first
    riser 0.5 m away. Now it keeps the first riser, the flight's count and its height."""
    approach = [(h, truth) for h, truth in _flight_walk() if truth > 0.3]
    assert len(approach) > 40
    errors = [abs(h.distance_m - truth) for h, truth in approach]
    assert max(errors) < 0.1, max(errors)
    assert {h.steps for h, _ in approach} == {4}
    assert min(h.height_m for h, _ in approach) > 0.6


def test_a_flight_being_climbed_reports_its_next_riser() -> None:
    """Once the walker's feet reach a riser, the next one (a tread on) is the nearest: the
    track moves to it, riser by riser, and never past the last."""
    reports = _flight_walk()
    climbing = [(h, truth) for h, truth in reports if truth <= 0.3]
    assert len(climbing) > 10
    assert max(abs(h.distance_m - truth) for h, truth in climbing) < 0.15
    assert max(h.distance_m for h, _ in climbing) < 0.45


def test_a_flight_up_seen_twice_in_a_frame_stays_at_its_nearest_riser() -> None:
    """In the last 1.5 m the rules may see a flight's nearest riser as a step and a farther
    riser as a flight of its own in the same frame. The second sighting had started a track,
    merged into the flight's the next frame at its position: the flight was reported 0.3-0.8 m
    too far (stairs_up_6, seed 1, 1.3 m before it). Now it is the same flight."""
    cfg = TrackingConfig()
    state = TrackerState()
    tread = 0.33
    worst = 0.0
    for i in range(40):
        t = i / 15
        first = 3.0 - 0.8 * t
        if first > 1.4:
            obs = [Observation(HazardType.STAIRS_UP, 0.0, first, 0.9, 2.0, 0.9, steps=6,
                               riser_m=0.15, tread_m=tread)]
        else:  # the nearest riser as a step, and the second as a (partial) flight
            obs = [Observation(HazardType.STEP_UP, 0.0, first, 0.15, 2.0, 0.8),
                   Observation(HazardType.STAIRS_UP, 0.0, first + tread, 0.75, 2.0, 0.8,
                               steps=5, riser_m=0.15, tread_m=tread)]
        state, out = update_tracks(state, obs, t, cfg)
        flights = [h for h in out if h.type == HazardType.STAIRS_UP]
        assert len(flights) == (1 if i >= cfg.confirm_hits - 1 else 0)
        if first <= 1.4:
            worst = max(worst, abs(flights[0].distance_m - first))
            assert flights[0].steps == 6
    assert worst < 0.1, worst


def test_a_nearer_sighting_of_a_flight_up_brings_it_nearer() -> None:
    """A flight held too far (its first frames saw a farther riser) and then seen at its true
    first riser beside a farther one: the nearer sighting is the nearest riser and the flight
    follows it; dropping it as a second sighting had held stairs_up 0.2-0.45 m too far."""
    cfg = TrackingConfig()
    state = TrackerState()
    tread = 0.3
    errors = []
    for i in range(40):
        t = i / 15
        first = 4.5 - 0.8 * t
        if i < 6:  # the first frames see only the second riser
            obs = [Observation(HazardType.STAIRS_UP, 0.0, first + tread, 0.51, 2.0, 0.9, steps=3,
                               riser_m=0.17, tread_m=tread)]
        else:
            obs = [Observation(HazardType.STEP_UP, 0.0, first, 0.17, 2.0, 0.8),
                   Observation(HazardType.STAIRS_UP, 0.0, first + tread, 0.51, 2.0, 0.8,
                               steps=3, riser_m=0.17, tread_m=tread)]
        state, out = update_tracks(state, obs, t, cfg)
        flights = [h for h in out if h.type == HazardType.STAIRS_UP]
        if i >= 20:
            assert len(flights) == 1
            errors.append(abs(flights[0].distance_m - first))
    assert max(errors) < 0.1, max(errors)


def _far_flight_walk(other_height_m: float) -> tuple[list[list[Hazard]], set[int]]:
    """A flight 5 m ahead seen first as an obstacle rising 0.8 m, with something of
    ``other_height_m`` standing on its second tread all along; from the tenth frame on the
    flight resolves into stairs up (five 0.17 m risers, 0.3 m treads)."""
    cfg = TrackingConfig()
    state = TrackerState()
    reports = []
    for i in range(30):
        t = i / 15
        first = 5.0 - 0.8 * t
        obs = [Observation(HazardType.OBSTACLE, 0.6, first + 0.35, other_height_m, 0.3, 0.8)]
        if i < 10:
            obs.append(Observation(HazardType.OBSTACLE, 0.0, first + 0.05, 0.8, 1.5, 0.8))
        else:
            obs.append(Observation(HazardType.STAIRS_UP, 0.0, first, 0.85, 2.0, 0.9, steps=5,
                                   riser_m=0.17, tread_m=0.3))
        state, out = update_tracks(state, obs, t, cfg)
        reports.append(out)
    ever = {h.track_id for r in reports for h in r}
    return reports, ever


def test_an_obstacle_that_turns_out_to_be_a_flight_up_is_the_flight() -> None:
    reports, ever = _far_flight_walk(other_height_m=0.5)
    early = [h for h in reports[6] if h.type == HazardType.OBSTACLE and abs(h.bearing_deg) < 3]
    assert len(early) == 1  # reported as an obstacle while the treads do not resolve
    last = reports[-1]
    assert [h.type for h in last] == [HazardType.STAIRS_UP]
    # the same hazard, under the id it was first reported with; the 0.5 m thing on the
    # second tread is no taller than the flight: part of it
    assert last[0].track_id == early[0].track_id
    assert ever == {early[0].track_id}


def test_someone_standing_on_a_flight_up_stays_an_obstacle() -> None:
    reports, _ever = _far_flight_walk(other_height_m=1.7)
    last = reports[-1]
    assert sorted(h.type.value for h in last) == ["obstacle", "stairs_up"]
    person = next(h for h in last if h.type == HazardType.OBSTACLE)
    assert person.height_m > 1.5


def test_an_edge_seen_at_either_end_is_one_track() -> None:
    # A step's edge across the corridor, its nearest point at one side, then the other (the
    # head turns): 1.1 m apart across, the same edge.
    cfg = TrackingConfig()
    state = TrackerState()
    ids = set()
    for i in range(8):
        x = 0.55 if i % 2 else -0.55
        ob = Observation(HazardType.STEP_UP, x, 3.5 - i / 15, 0.15, 1.1, 0.8)
        state, out = update_tracks(state, [ob], i / 15, cfg)
        ids |= {h.track_id for h in out}
    assert len(state.tracks) == 1 and len(ids) == 1
    # Two narrow things 1.1 m apart across stay two.
    state = TrackerState()
    for i in range(8):
        obs = [Observation(HazardType.OBSTACLE, x, 3.5 - i / 15, 0.5, 0.1, 0.8)
               for x in (-0.55, 0.55)]
        state, out = update_tracks(state, obs, i / 15, cfg)
    assert len(out) == 2


def test_tracker_keeps_one_id_through_a_missed_frame_and_a_type_change() -> None:
    cfg = TrackingConfig()
    state = TrackerState()
    kinds = [HazardType.STEP_UP] * 3 + [HazardType.STAIRS_UP] * 4
    ids = set()
    for i, kind in enumerate(kinds):
        obs = [] if i == 3 else [_obs(kind, 3.5 - i / 15)]
        state, out = update_tracks(state, obs, i / 15, cfg)
        ids |= {h.track_id for h in out}
    assert len(ids) == 1
    assert out[0].type == HazardType.STAIRS_UP


def test_falls_are_confirmed_sooner_and_noise_never() -> None:
    cfg = TrackingConfig()
    state, out = update_tracks(TrackerState(), [_obs(HazardType.STEP_DOWN, 3.0)], 0.0, cfg)
    assert out == []
    state, out = update_tracks(state, [_obs(HazardType.STEP_DOWN, 2.95)], 1 / 15, cfg)
    assert [h.type for h in out] == [HazardType.STEP_DOWN]
    # A one-frame blip of an obstacle is never reported.
    state = TrackerState()
    seen = []
    for i in range(10):
        obs = [_obs(HazardType.OBSTACLE, 2.0)] if i == 0 else []
        state, out = update_tracks(state, obs, i / 15, cfg)
        seen += out
    assert seen == []


def test_a_shallow_fall_is_confirmed_like_any_hazard() -> None:
    cfg = TrackingConfig()
    assert cfg.fall_fast_min_m == 0.08 and cfg.confirm_hits_fall == 2 and cfg.confirm_hits == 3
    # 5 cm down, 3.4 m ahead (a ramp's flat top, seen from its foot, can read so): two
    # detections are not enough, a third confirms it.
    shallow = [Observation(HazardType.STEP_DOWN, 0.0, 3.4 - 0.05 * i, -0.05, 1.0, 0.8)
               for i in range(3)]
    state, out = TrackerState(), []
    for i, ob in enumerate(shallow):
        state, out = update_tracks(state, [ob], i / 15, cfg)
        assert bool(out) == (i == 2), (i, out)


def test_a_near_head_obstacle_needs_four_detections_and_sky_blobs_never_reach_them() -> None:
    cfg = TrackingConfig()
    assert cfg.confirm_hits_head_near == 4 and cfg.head_near_m == 3.0 and cfg.confirm_hits == 3

    def head(z: float) -> Observation:
        return Observation(HazardType.HEAD_OBSTACLE, 0.2, z, 1.6, 0.4, 0.8)

    def first_report(zs: list[float | None]) -> int | None:
        state = TrackerState()
        for i, z in enumerate(zs):
            state, out = update_tracks(state, [head(z)] if z is not None else [], i / 15, cfg)
            if out:
                return i
        return None

    # A sign at head height 2.5 m ahead (stepped into view), seen in every frame: reported from
    # the fourth frame; 4 m ahead, from the third, as any hazard (there a real one at the
    # view's top edge may be seen only every other frame).
    assert first_report([2.5 - 0.08 * i for i in range(8)]) == 3
    assert first_report([4.0 - 0.08 * i for i in range(8)]) == 2
    assert first_report([4.0, None, 3.84, None, 3.68, None, 3.52, None]) == 4
    # The sky matched on its noise, pitched 20° (the ramp walk, seed 0): a blob 1.2-1.6 m ahead
    # in frames 0, 2, 5 of six, then 16, 25 and 39: never a head obstacle (it had been one).
    sky: list[float | None] = [None] * 40
    for i, z in {0: 1.22, 2: 1.40, 5: 1.20, 16: 1.21, 25: 1.55, 39: 1.47}.items():
        sky[i] = z
    assert first_report(sky) is None
    assert first_report(sky[:6] + [None] * 4) is None


@pytest.mark.parametrize("name", ["curb_down", "box_obstacle"])
def test_simulated_walk_warns_early_and_accurately(name: str) -> None:
    from wearaid.evaluate.hazards import evaluate_walk

    measures, _ = evaluate_walk(name, CONFIG)
    assert measures["recall"] == 1.0
    assert measures["first_detection_m"] >= 3.0
    assert measures["distance_error_m"] < 0.15
    assert measures["false_alarms"] <= 1
    # every false alarm is listed as first reported, where and when
    assert len(measures["false_alarm_tracks"]) == measures["false_alarms"]
    for fa in measures["false_alarm_tracks"]:
        assert fa["type"] in measures["false_alarm_types"]
        assert 0.0 <= fa["first_reported_s"] <= 10.0 and fa["distance_m"] > 0.0


def test_a_walk_up_stairs_without_an_imu_estimates_up_and_warns() -> None:
    """Every IMU read failing: the pipeline estimates up from each cloud. Walking stairs_up
    that way had given two false alarms (a step down 1.1 m ahead, a second flight up at
    1.4 m) while the estimate followed the flight's voted ramp."""
    from wearaid.evaluate.hazards import evaluate_walk

    sources: set[str] = set()
    measures, _ = evaluate_walk("stairs_up", CONFIG, no_imu=True,
                                on_frame=lambda result, _: sources.add(result.up_source))
    assert sources == {"estimated"}
    assert measures["recall"] == 1.0
    assert measures["false_alarms"] <= 1
    assert measures["first_detection_m"] >= 3.0
    # the stream's up against the simulator's gravity, every frame (seed 0: p95 2.26 deg)
    up = measures["up_error_deg"]
    assert up["frames"] == measures["frames"] and up["p95"] < 3.0


def test_the_640_eyepiece_counts_a_flight_down() -> None:
    """stairs_down (three 19 cm risers, 28 cm treads) walked with the 640x480 eyepiece
    (config/sim640.yaml: matched at 320x240, its near rows at 640x480): reported early as a
    fall and counted right, 3 steps. At 320x240 it is a drop-off without a count at every seed
    (README): its treads, seen past the nosings, are too few rows."""
    from wearaid.evaluate.hazards import evaluate_walk

    config = load_config(CONFIG_DIR / "sim640.yaml")
    assert (config.sim.rig.width_px, config.depth.process_width_px) == (640, 320)
    measures, _ = evaluate_walk("stairs_down", config, seed=1)
    assert measures["recall"] == 1.0
    assert measures["first_detection_m"] >= 3.0
    assert measures["stair_count_exact"] == 1.0
    assert measures["false_alarms"] == 0


def test_hazard_free_walk_stays_silent_with_two_seeds() -> None:
    from wearaid.evaluate.hazards import evaluate_hazards

    report = evaluate_hazards(["flat_sidewalk"], CONFIG, seeds=[0, 1])
    assert [(s["name"], s["seed"]) for s in report["scenarios"]] == [
        ("flat_sidewalk", 0), ("flat_sidewalk", 1)]
    assert [s["tracks"] for s in report["scenarios"]] == [0, 0]
    assert [p["seed"] for p in report["per_seed"]] == [0, 1]
    assert report["overall"]["hazard_free_false_alarms_per_min"] == 0.0
    # every frame seen well clear of hazards.rules.min_sight_fraction (0.75 measured)
    for walk in report["scenarios"]:
        sight = walk["sight"]
        assert sight["not_looked_at"] == 0
        assert 0.6 < sight["min"] <= sight["p5"] <= sight["median"] <= 1.0
    pooled = report["overall"]["sight"]
    assert pooled["min"] == min(w["sight"]["min"] for w in report["scenarios"])


def _kinect_flight(shared_data: Path, tmp_path: Path, which: str = "0001") -> Observation:
    from wearaid.evaluate.frames import import_kinect_stairs, load_labelled_frame
    from wearaid.evaluate.hazards import hazards_in_frame

    paths = import_kinect_stairs(shared_data / "kinect2_stairs", tmp_path)
    frame = load_labelled_frame(next(p for p in paths if p.stem.endswith(which)))
    flights = [o for o in hazards_in_frame(frame, CONFIG) if o.type == HazardType.STAIRS_UP]
    assert len(flights) == 1
    return flights[0]


# shared/data/README.md: 4 steps, risers 0.110 0.110 0.112 0.104, treads 0.280 0.277 0.270 0.283
# (the authors' own estimate, not a tape measure).
KINECT_RISER_M = float(np.mean([0.110, 0.110, 0.112, 0.104]))
KINECT_TREAD_M = float(np.mean([0.280, 0.277, 0.270, 0.283]))


def test_kinect_stairs_up_count_and_riser(shared_data: Path, tmp_path: Path) -> None:
    flight = _kinect_flight(shared_data, tmp_path)
    assert flight.steps == 4
    assert flight.riser_m == pytest.approx(KINECT_RISER_M, abs=0.02)


def test_kinect_stairs_up_tread(shared_data: Path, tmp_path: Path) -> None:
    flight = _kinect_flight(shared_data, tmp_path)
    assert flight.tread_m == pytest.approx(KINECT_TREAD_M, abs=0.02)


def test_a_recorded_walk_scores_as_the_live_run(tmp_path: Path) -> None:
    from wearaid.capture.record import record_walk
    from wearaid.capture.recording import RecordingWriter
    from wearaid.evaluate.hazards import evaluate_walk
    from wearaid.sim.camera import open_sim_camera, open_sim_imu

    with open_sim_camera(CONFIG, scenario="step_down", realtime=False) as camera:
        imu = open_sim_imu(CONFIG, camera=camera)
        with RecordingWriter(
            tmp_path / "walk",
            calibration=camera.calibration,
            source={"backend": "sim", "scenario": "step_down"},
            fps=CONFIG.sim.rig.fps,
        ) as writer:
            record_walk(camera, writer, imu=imu)
        imu.close()

    def collector(store: list[tuple[int, list[tuple[str, float, float]]]]) -> Any:
        def on_frame(result: Any, expected: Any) -> None:
            store.append(
                (
                    result.index,
                    [(h.type.value, h.distance_m, h.bearing_deg) for h in result.hazards],
                )
            )

        return on_frame

    live: list[tuple[int, list[tuple[str, float, float]]]] = []
    replay: list[tuple[int, list[tuple[str, float, float]]]] = []
    live_m, _ = evaluate_walk("step_down", CONFIG, on_frame=collector(live))
    replay_m, _ = evaluate_walk(
        "step_down", CONFIG, on_frame=collector(replay), recording=tmp_path / "walk"
    )
    assert len(live) == len(replay) == live_m["frames"]
    assert live == replay
    assert live_m["recall"] == replay_m["recall"] == 1.0


def test_kinect_steep_view_from_the_foot_of_the_flight(shared_data: Path, tmp_path: Path) -> None:
    # 0000 looks steeply down at the first two steps, one foot on the first, one on the floor
    # (the folder's README); no reference figures, but these stairs ascend from the floor.
    flight = _kinect_flight(shared_data, tmp_path, "0000")
    assert flight.steps == 2
    assert 0.07 <= (flight.riser_m or 0.0) <= 0.13
    assert flight.distance_m < 0.5


class _FirstFrameError(Exception):
    """Stops a walk after its first frame (the test needs no more)."""


def _first_left(seed: int | None) -> NDArray[np.uint8]:
    from wearaid.evaluate.hazards import evaluate_walk

    def stop(result: Any, expected: Any) -> None:
        raise _FirstFrameError(result.depth.left)

    with pytest.raises(_FirstFrameError) as got:
        evaluate_walk("curb_down", CONFIG, seed=seed, on_frame=stop)
    return np.asarray(got.value.args[0])


def test_eval_seed_renders_another_walk() -> None:
    assert CONFIG.sim.seed == 0
    default, zero, one = _first_left(None), _first_left(0), _first_left(1)
    assert np.array_equal(default, zero)  # None: the config's seed
    differ = np.mean(zero.astype(int) != one.astype(int))
    assert differ > 0.5  # other textures and noise: most pixels change


def test_eval_seeds_must_be_positive(capsys: pytest.CaptureFixture[str]) -> None:
    from wearaid.cli import main

    assert main(["eval", "hazards", "curb_down", "--seeds", "0"]) == 2
    assert "--seeds" in capsys.readouterr().err


def _covered_walk(min_sight: float) -> list[tuple[float, float, int]]:
    """step_up walked 0.5-2.9 s with a hand over the lens from 1.0 to 2.5 s, through the
    whole pipeline: (walk time, the frame's sight, its observations) per frame."""
    import dataclasses

    from wearaid.capture.base import StereoFrame
    from wearaid.pipeline import Pipeline
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    noise = dataclasses.replace(CONFIG.sim.noise, covered_s=(1.0, 2.5))
    rules = dataclasses.replace(CONFIG.hazards.rules, min_sight_fraction=min_sight)
    config = dataclasses.replace(
        CONFIG, sim=dataclasses.replace(CONFIG.sim, noise=noise),
        hazards=dataclasses.replace(CONFIG.hazards, rules=rules),
    )
    renderer = renderer_for(load_scenario("step_up"), config.sim)
    pipeline = Pipeline(rig_calibration(config.sim), config)
    out = []
    for i, t in enumerate(k / 10 for k in range(5, 30)):
        f = renderer.render(float(t), 0)
        frame = StereoFrame(left=f.left, right=f.right, t_s=float(t), source_t_s=float(t),
                            index=i, up=f.up_imu)
        result = pipeline.process(frame)
        out.append((round(float(t), 1), result.sight, len(result.observations)))
    return out


def test_a_covered_eyepiece_is_not_looked_at_for_hazards() -> None:
    """A hand over the lens leaves the matcher the sensor's noise, which still matches on a
    few percent of the pixels at random depths: with the rule off those made phantom
    obstacles in most covered frames. Under hazards.rules.min_sight_fraction a frame gives
    no observation at all; the walk's own frames see far more than that."""
    assert CONFIG.hazards.rules.min_sight_fraction == 0.2
    walk = _covered_walk(CONFIG.hazards.rules.min_sight_fraction)
    covered = [(t, s, n) for t, s, n in walk if 1.0 <= t < 2.5]
    clear = [(t, s, n) for t, s, n in walk if not 1.0 <= t < 2.5]
    assert len(covered) == 15 and len(clear) == 10
    assert max(s for _, s, _ in covered) < 0.15
    assert min(s for _, s, _ in clear) > 0.6
    assert all(n == 0 for _, _, n in covered)
    assert any(n > 0 for _, _, n in clear)  # the step itself, after the hand is gone
    unguarded = _covered_walk(0.0)
    phantoms = [n for t, _, n in unguarded if 1.0 <= t < 2.5]
    assert sum(1 for n in phantoms if n > 0) >= 8, phantoms
