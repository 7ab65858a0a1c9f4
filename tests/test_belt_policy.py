"""Hazards to belt: motor choice, intensity and rate, priorities, rate limits, status."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wearaid.belt.base import PulseCommand
from wearaid.belt.config import BeltConfig, BeltPolicyConfig
from wearaid.belt.policy import (
    BeltPolicyState,
    bearing_to_motors,
    distance_to_intensity,
    distance_to_period_s,
    motor_bearing_deg,
    plan_belt,
    vision_offline_commands,
)
from wearaid.config import config_from_mapping
from wearaid.errors import ConfigError
from wearaid.hazards.types import Hazard, HazardType

CONFIG = BeltConfig()
POLICY = CONFIG.policy


def hazard(
    kind: HazardType = HazardType.OBSTACLE,
    distance_m: float = 2.0,
    bearing_deg: float = 0.0,
    track_id: int = 1,
    confidence: float = 0.9,
) -> Hazard:
    return Hazard(kind, distance_m, bearing_deg, 0.5, 0.4, confidence, track_id)


def test_motor_numbering_follows_the_design_convention() -> None:
    # Motor 0 front centre, increasing clockwise seen from above = toward the right.
    assert [motor_bearing_deg(m, 8) for m in range(8)] == [0, 45, 90, 135, 180, -135, -90, -45]
    single = replace(POLICY, blend_two_motors=False)
    assert bearing_to_motors(0.0, 8, single) == ((0,), (1.0,))
    assert bearing_to_motors(90.0, 8, single) == ((2,), (1.0,))
    assert bearing_to_motors(-90.0, 8, single) == ((6,), (1.0,))
    assert bearing_to_motors(180.0, 8, single) == ((4,), (1.0,))
    assert bearing_to_motors(-20.0, 8, single) == ((0,), (1.0,))
    assert bearing_to_motors(-30.0, 8, single) == ((7,), (1.0,))


def test_a_bearing_between_two_motors_is_shared_with_constant_energy() -> None:
    motors, weights = bearing_to_motors(22.5, 8, POLICY)
    assert motors == (0, 1)
    assert weights == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))
    motors, weights = bearing_to_motors(-15.0, 8, POLICY)  # a third of the way 0 -> 7
    assert motors == (7, 0)
    assert weights[1] > weights[0]
    assert sum(w * w for w in weights) == pytest.approx(1.0)
    # Close to one motor (share below blend_min_share): that motor alone.
    assert bearing_to_motors(3.0, 8, POLICY) == ((0,), (1.0,))


@settings(max_examples=200, deadline=None)
@given(st.floats(-180.0, 180.0), st.integers(4, 32))
def test_the_chosen_motors_are_the_nearest_to_the_bearing(bearing: float, n: int) -> None:
    motors, weights = bearing_to_motors(bearing, n, POLICY)
    spacing = 360.0 / n

    def gap(m: int) -> float:
        return abs((motor_bearing_deg(m, n) - bearing + 180.0) % 360.0 - 180.0)

    assert all(gap(m) <= spacing + 1e-9 for m in motors)
    assert min(gap(m) for m in motors) <= spacing / 2 + 1e-9
    assert sum(w * w for w in weights) == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(0.0, 10.0))
def test_closer_is_stronger_and_faster(a: float, b: float) -> None:
    near, far = min(a, b), max(a, b)
    assert distance_to_intensity(near, POLICY) >= distance_to_intensity(far, POLICY)
    assert distance_to_period_s(near, POLICY) <= distance_to_period_s(far, POLICY)


def test_intensity_and_period_span_the_configured_range() -> None:
    assert distance_to_intensity(0.2, POLICY) == POLICY.max_intensity
    assert distance_to_intensity(POLICY.far_m, POLICY) == pytest.approx(POLICY.min_intensity)
    assert distance_to_period_s(0.2, POLICY) == pytest.approx(POLICY.near_period_s)
    assert distance_to_period_s(POLICY.far_m, POLICY) == pytest.approx(POLICY.far_period_s)


def test_a_hazard_becomes_one_burst_in_its_type_rhythm() -> None:
    plan = plan_belt([hazard(HazardType.DROP_OFF, 1.0, 90.0)], 0.0, BeltPolicyState(), CONFIG)
    pattern = CONFIG.patterns.drop_off
    (cmd,) = plan.commands
    assert cmd.motor == 2
    assert cmd.pulses == pattern.pulses
    period = distance_to_period_s(1.0, POLICY) * pattern.period_scale
    assert cmd.on_s + cmd.off_s == pytest.approx(period)
    assert cmd.on_s == pytest.approx(pattern.duty * period)
    assert cmd.intensity == pytest.approx(distance_to_intensity(1.0, POLICY))


def test_types_have_distinct_rhythms() -> None:
    rhythms = set()
    for kind in HazardType:
        (cmd,) = plan_belt([hazard(kind)], 0.0, BeltPolicyState(), CONFIG).commands
        rhythms.add((cmd.pulses, round(cmd.on_s, 4), round(cmd.off_s, 4)))
    assert len(rhythms) == len(HazardType)


def test_falls_come_first_and_at_most_max_hazards_are_signalled() -> None:
    hazards = [
        hazard(HazardType.WALL, 0.8, -90.0, 1),
        hazard(HazardType.OBSTACLE, 1.0, 45.0, 2),
        hazard(HazardType.DROP_OFF, 3.5, 180.0, 3),
        hazard(HazardType.HEAD_OBSTACLE, 2.0, 90.0, 4),
    ]
    plan = plan_belt(hazards, 0.0, BeltPolicyState(), CONFIG)
    assert [w.hazard.track_id for w in plan.warnings] == [3, 4]
    assert len(plan.warnings) == POLICY.max_hazards
    assert {c.motor for c in plan.commands} == {4, 2}


def test_unsure_and_far_hazards_are_not_signalled() -> None:
    hazards = [hazard(confidence=0.3), hazard(distance_m=POLICY.far_m + 0.1, track_id=2)]
    plan = plan_belt(hazards, 0.0, BeltPolicyState(), CONFIG)
    assert plan.commands == () and plan.warnings == ()


def test_an_unchanged_warning_is_not_resent_before_its_interval() -> None:
    h = hazard(HazardType.OBSTACLE, 2.0, 0.0)
    interval = CONFIG.patterns.obstacle.repeat_interval_s
    state = BeltPolicyState()
    sent_at = []
    t = 0.0
    while t < 3 * interval:
        plan = plan_belt([h], t, state, CONFIG)
        state = plan.state
        if plan.commands:
            sent_at.append(round(t, 3))
        t += 0.05  # 20 frames a second
    assert len(sent_at) == 3
    assert sent_at[0] == 0.0
    assert all(b - a >= interval - 1e-9 for a, b in itertools.pairwise(sent_at))


def test_a_changed_warning_is_resent_soon_but_not_faster_than_the_minimum() -> None:
    state = plan_belt([hazard(distance_m=3.5)], 0.0, BeltPolicyState(), CONFIG).state
    early = plan_belt([hazard(distance_m=1.0)], 0.1, state, CONFIG)
    assert early.commands == ()
    later = plan_belt([hazard(distance_m=1.0)], POLICY.min_resend_interval_s, state, CONFIG)
    assert later.commands
    assert later.commands[0].intensity > distance_to_intensity(3.5, POLICY)


def test_a_moved_warning_releases_the_motors_it_left() -> None:
    state = plan_belt([hazard(bearing_deg=0.0)], 0.0, BeltPolicyState(), CONFIG).state
    plan = plan_belt([hazard(bearing_deg=90.0)], 1.0, state, CONFIG)
    assert PulseCommand.off(0) in plan.commands
    assert [c.motor for c in plan.commands if c.intensity > 0] == [2]


def test_a_flickering_hazard_stays_rate_limited() -> None:
    h = hazard()
    state = plan_belt([h], 0.0, BeltPolicyState(), CONFIG).state
    state = plan_belt([], 0.1, state, CONFIG).state
    assert plan_belt([h], 0.2, state, CONFIG).commands == ()


def test_vision_offline_pattern_on_every_motor_at_its_interval() -> None:
    status = CONFIG.vision_offline
    commands = vision_offline_commands(CONFIG)
    assert sorted(c.motor for c in commands) == list(range(CONFIG.motors))
    assert all(c.pulses == status.pulses and c.on_s == status.on_s for c in commands)
    state = BeltPolicyState()
    starts = []
    for k in range(int(2.5 * status.repeat_interval_s / 0.1)):
        t = k * 0.1
        plan = plan_belt([hazard()], t, state, CONFIG, vision_offline=True)
        state = plan.state
        if plan.commands:
            assert plan.commands == commands
            starts.append(round(t, 3))
    assert starts == [0.0, status.repeat_interval_s, 2 * status.repeat_interval_s]
    back = plan_belt([hazard()], 20.0, state, CONFIG)
    assert back.commands and back.state.status_sent_s is None


def test_config_errors_name_the_key_and_value() -> None:
    with pytest.raises(ConfigError, match=r"belt\.policy\.far_m: expected more than near_m"):
        config_from_mapping({"belt": {"policy": {"near_m": 2.0, "far_m": 1.0}}})
    with pytest.raises(ConfigError, match=r"belt\.motors: expected an integer in 4\.\.32"):
        config_from_mapping({"belt": {"motors": 40}})
    with pytest.raises(ConfigError, match=r"belt\.patterns\.stairs: unknown key"):
        config_from_mapping({"belt": {"patterns": {"stairs": {}}}})
    assert isinstance(BeltPolicyConfig(), BeltPolicyConfig)


def test_shipped_yaml_matches_the_dataclass_defaults() -> None:
    # Only the belt section: the other sections belong to other stages.
    from wearaid.config import CONFIG_DIR, read_config_mapping
    from wearaid.schema import build

    def belt_section(name: str) -> BeltConfig:
        return build(BeltConfig, read_config_mapping(CONFIG_DIR / name)["belt"], "belt")

    assert belt_section("default.yaml") == BeltConfig()
    assert belt_section("sim.yaml") == replace(BeltConfig(), port="emulator")
