"""Scenario files: the DESIGN.md example parses, built-ins load, every mistake names its key."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from wearaid.errors import ConfigError
from wearaid.sim.scenario import (
    Level,
    Stairs,
    Wall,
    builtin_scenario_names,
    load_scenario,
    parse_scenario,
)

#: The example of DESIGN.md ("Data formats"), verbatim: a contract with scenario authors.
DESIGN_EXAMPLE = """
name: curb_down_oblique
description: a 15 cm curb down to the road, crossed at 20 degrees
camera: {height_m: 1.65, pitch_deg: 25}
walk:
  speed_mps: 1.0
  duration_s: 8
  start: [0.0, 0.0]
  heading_deg: 0
  turns: [{at_s: 3.0, heading_deg: 20}]
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 6}
ground: {height_m: 0.0, texture: asphalt}
objects:
  - {type: level, x: [-3, 3], z: [4, 30], height_m: -0.15, yaw_deg: 20, texture: asphalt}
  - {type: stairs, x: [-1.0, 1.0], z_start: 5.0, steps: 4, riser_m: 0.17, tread_m: 0.30,
     direction: down, base_m: 0.0, yaw_deg: 0, texture: concrete}
  - {type: box, min: [0.5, 0.0, 3.0], max: [1.0, 0.8, 3.4], yaw_deg: 0, texture: wood}
  - {type: pole, at: [0.4, 6.0], radius_m: 0.05, height_m: 2.5}
  - {type: overhang, min: [-0.6, 1.5, 4.0], max: [0.6, 1.8, 4.3]}
  - {type: wall, from: [-3, 9], to: [3, 9], height_m: 3.0, texture: brick}
  - {type: ramp, x: [-1, 1], z: [3, 6], rise_m: 0.25}
expect:
  - {type: step_down, at: [0.0, 4.0], height_m: -0.15}
  - {type: stairs_down, at: [0.0, 5.0], steps: 4, riser_m: 0.17}
  - {type: obstacle, at: [0.75, 3.0]}
  - {type: head_obstacle, at: [0.0, 4.0]}
"""


def _example() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DESIGN_EXAMPLE)
    return data


def _problems(data: Any) -> str:
    with pytest.raises(ConfigError) as err:
        parse_scenario(data, "test")
    return str(err.value)


def test_design_example_parses_into_typed_objects() -> None:
    scenario = parse_scenario(_example(), "design")
    assert scenario.name == "curb_down_oblique"
    assert scenario.camera.pitch_deg == 25.0
    assert scenario.walk.turns[0].heading_deg == 20.0
    assert [type(o).__name__ for o in scenario.objects] == [
        "Level", "Stairs", "Box", "Pole", "Overhang", "Wall", "Ramp",
    ]  # fmt: skip
    wall = scenario.objects[5]
    assert isinstance(wall, Wall)
    assert wall.start == (-3.0, 9.0) and wall.to == (3.0, 9.0)
    stairs = scenario.objects[1]
    assert isinstance(stairs, Stairs) and stairs.steps == 4 and stairs.direction == "down"
    assert [h.type for h in scenario.expect] == [
        "step_down", "stairs_down", "obstacle", "head_obstacle",
    ]  # fmt: skip


def test_builtins_cover_the_issue_list() -> None:
    names = builtin_scenario_names()
    required = {
        "flat_sidewalk", "curb_up", "curb_down", "curb_down_oblique", "step_up", "step_down",
        "ledge_drop_off", "ramp", "pole", "box_obstacle", "overhang", "wall_ahead",
        "textured_plaza", "cluttered_street",
    }  # fmt: skip
    assert required <= set(names)
    assert len([n for n in names if n.startswith("stairs_up")]) >= 2
    assert len([n for n in names if n.startswith("stairs_down")]) >= 2


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_every_builtin_loads_with_a_description(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.description
    assert 6.0 <= scenario.walk.duration_s <= 12.0  # stairs_up_6 walks on to its terrace's end
    hazard_free = {"flat_sidewalk", "ramp", "textured_plaza", "crosswalk"}
    assert (len(scenario.expect) == 0) == (name in hazard_free)


def test_stairs_builtins_vary_counts_risers_and_treads() -> None:
    flights = [
        o
        for n in builtin_scenario_names()
        if n.startswith("stairs")
        for o in load_scenario(n).objects
        if isinstance(o, Stairs)
    ]
    for direction in ("up", "down"):
        mine = [f for f in flights if f.direction == direction]
        assert len({f.steps for f in mine}) >= 2
    assert all(3 <= f.steps <= 6 for f in flights)
    assert all(0.13 <= f.riser_m <= 0.19 and 0.26 <= f.tread_m <= 0.35 for f in flights)
    assert len({f.riser_m for f in flights}) >= 3


def test_wrong_type_names_the_full_path_and_value() -> None:
    data = _example()
    data["objects"][1]["riser_m"] = "high"
    text = _problems(data)
    assert "objects[1].riser_m: expected a number" in text
    assert "'high'" in text


def test_every_problem_is_reported_at_once() -> None:
    data = _example()
    data["walk"]["speed_mps"] = -1
    data["objects"][0]["texture"] = "lava"
    data["objects"][3]["radius_m"] = 0
    data["name"] = "Curb Down"
    text = _problems(data)
    assert "walk.speed_mps: expected a number in 0.0..3.0 m/s, got -1" in text
    assert "objects[0].texture:" in text and "'lava'" in text
    assert "objects[3].radius_m:" in text
    assert "name: expected a name of [a-z0-9_]+, got 'Curb Down'" in text


def test_unknown_keys_and_types_are_named() -> None:
    data = _example()
    data["objects"][2]["colour"] = "red"
    data["objects"].append({"type": "tree", "at": [0, 1]})
    data["weather"] = "rain"
    text = _problems(data)
    assert "objects[2].colour: unknown key" in text
    assert "objects[7].type: expected one of box, level, overhang, pole, ramp, stairs, wall" in text
    assert "'tree'" in text
    assert "weather: unknown key" in text


def test_expect_types_are_the_design_hazards() -> None:
    data = _example()
    data["expect"][0]["type"] = "pothole"
    assert "expect[0].type:" in _problems(data) and "'pothole'" in _problems(data)
    data = _example()
    data["expect"][0]["height_m"] = 0.15  # a step down must fall
    assert "expect[0].height_m: expected a number < 0 m for step_down, got 0.15" in _problems(data)


def test_bad_ranges_and_spans_are_named() -> None:
    data = _example()
    data["objects"][0]["x"] = [3, -3]
    data["objects"][2]["max"] = [0.4, 0.8, 3.4]
    data["walk"]["turns"] = [{"at_s": 3.0, "heading_deg": 20}, {"at_s": 1.0, "heading_deg": 0}]
    del data["objects"][5]["from"]
    text = _problems(data)
    assert "objects[0].x: expected [low, high] with low < high, got [3.0, -3.0]" in text
    assert "objects[2].max: expected every coordinate above min" in text
    assert "walk.turns: expected increasing at_s, got [3.0, 1.0]" in text
    assert "objects[5].from: required key is missing" in text


def test_file_errors_carry_the_path(tmp_path: Path) -> None:
    data = _example()
    data["ground"]["height_m"] = "low"
    path = tmp_path / "street.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_scenario(str(path))
    assert f"{path}: ground.height_m: expected a number" in str(err.value)
    with pytest.raises(ConfigError, match="expected a built-in name"):
        load_scenario("no_such_street")


def test_a_file_written_by_someone_else_loads(tmp_path: Path) -> None:
    path = tmp_path / "my_street.yaml"
    path.write_text(DESIGN_EXAMPLE, encoding="utf-8")
    scenario = load_scenario(str(path))
    assert scenario.source == str(path)
    assert isinstance(scenario.objects[0], Level)


#: Numeric keys of the example, as paths into the mapping.
_NUMERIC_PATHS: list[tuple[Any, ...]] = [
    ("walk", "speed_mps"),
    ("walk", "duration_s"),
    ("walk", "head", "bob_m"),
    ("camera", "pitch_deg"),
    ("ground", "height_m"),
    ("objects", 0, "height_m"),
    ("objects", 1, "riser_m"),
    ("objects", 1, "steps"),
    ("objects", 3, "radius_m"),
    ("objects", 5, "height_m"),
    ("objects", 6, "rise_m"),
    ("expect", 1, "riser_m"),
]


def _path_text(path: tuple[Any, ...]) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


@settings(max_examples=40, deadline=None)
@given(
    path=st.sampled_from(_NUMERIC_PATHS),
    value=st.one_of(
        st.text(min_size=1, max_size=8),
        st.booleans(),
        st.lists(st.integers(), max_size=2),
        st.just(None),
    ),
)
def test_any_non_number_is_rejected_naming_key_and_value(path: tuple[Any, ...], value: Any) -> None:
    data = copy.deepcopy(_example())
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    # these keys are optional: null means "the default"
    assume(not (value is None and path[-1] in ("pitch_deg", "riser_m")))
    text = _problems(data)
    assert f"{_path_text(path)}: expected" in text
    assert repr(value) in text


_CHANGES_OF_LEVEL = {"step_up", "step_down", "stairs_up", "stairs_down", "drop_off"}


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_expected_edges_lie_on_the_geometry(name: str) -> None:
    """Each expected step's edge really changes the walkable height by what it says."""
    from wearaid.sim.config import SimConfig
    from wearaid.sim.walker import scene_of

    scenario = load_scenario(name)
    scene = scene_of(scenario, SimConfig())
    start = np.array(scenario.walk.start)
    for hazard in scenario.expect:
        if hazard.type not in _CHANGES_OF_LEVEL:
            continue
        ends = [np.array(hazard.at)] + ([np.array(hazard.to)] if hazard.to is not None else [])
        for point in [*ends, sum(ends) / len(ends)]:
            ahead = (point - start) / np.linalg.norm(point - start)
            before = scene.surface_height(*(point - 0.05 * ahead))
            after = scene.surface_height(*(point + 0.05 * ahead))
            if hazard.type.startswith("stairs"):
                sign = 1.0 if hazard.type == "stairs_up" else -1.0
                assert hazard.riser_m is not None
                assert after - before == pytest.approx(sign * hazard.riser_m, abs=0.005)
            else:
                assert hazard.height_m is not None
                assert after - before == pytest.approx(hazard.height_m, abs=0.005)
