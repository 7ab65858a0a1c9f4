"""Scenarios: a street described in YAML, as DESIGN.md ("Data formats") defines it.

A scenario is the scene's primitives with their textures, the walker's path and head motion,
and the hazards a correct system must report. :func:`parse_scenario` validates a parsed mapping
into frozen dataclasses and reports *every* problem, each naming its full key path
(``objects[2].riser_m: expected a number > 0 m, got 'high'``), so that an instructor who
describes a street they know sees all of their mistakes at once.

Extensions to the DESIGN format (all optional): ``walk.stop_after_m`` (the walker halts after
this distance and keeps scanning), ``walk.head.step_hz``, ``lighting`` (sun, ambient and
shadow casters out of view), ``side_texture`` of levels and stairs (e.g. a painted curb face),
``landing_m`` of stairs, and ``to`` of an expected hazard (its edge as a segment).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from wearaid.errors import ConfigError
from wearaid.hazards.types import HazardType
from wearaid.schema import build, param, read_yaml

#: The surface materials the renderer knows.
Texture = Literal[
    "asphalt", "concrete", "brick", "grass", "wood", "tiles", "metal", "plaster", "paint"
]
TEXTURES: tuple[str, ...] = (
    "asphalt",
    "concrete",
    "brick",
    "grass",
    "wood",
    "tiles",
    "metal",
    "plaster",
    "paint",
)
HazardName = Literal[
    "step_up", "step_down", "stairs_up", "stairs_down", "drop_off", "obstacle",
    "head_obstacle", "wall",
]  # fmt: skip
_NAME_RE = re.compile(r"[a-z0-9_]+")

Point2 = tuple[float, float]
Point3 = tuple[float, float, float]


def _check_span(key: str, span: Point2) -> None:
    if not span[1] > span[0]:
        raise ValueError(f"{key}: expected [low, high] with low < high, got {list(span)!r}")


def _check_box(minimum: Point3, maximum: Point3) -> None:
    if not all(hi > lo for lo, hi in zip(minimum, maximum, strict=True)):
        raise ValueError(
            f"max: expected every coordinate above min {list(minimum)!r}, got {list(maximum)!r}"
        )


@dataclass(frozen=True)
class CameraMount:
    """The eyepiece's mounting on this walker (None: the config's sim defaults)."""

    height_m: float | None = param(
        None, help="eyepiece height above the walkable surface", unit="m", min=0.3, max=2.5
    )
    pitch_deg: float | None = param(
        None, help="downward pitch of the eyepiece", unit="deg", min=0.0, max=80.0
    )


@dataclass(frozen=True)
class Turn:
    """A change of the walking direction at a moment of the walk."""

    at_s: float = param(help="walk time the turn starts", unit="s", min=0.0)
    heading_deg: float = param(
        help="new heading, 0 = +z, positive right", unit="deg", min=-360.0, max=360.0
    )


@dataclass(frozen=True)
class HeadMotion:
    """Amplitudes of the head's motion while walking (yaw scanning continues when halted)."""

    bob_m: float = param(
        0.02, help="vertical bob at the step frequency", unit="m", min=0.0, max=0.2
    )
    pitch_deg: float = param(3.0, help="nodding amplitude", unit="deg", min=0.0, max=30.0)
    roll_deg: float = param(2.0, help="side-to-side tilt amplitude", unit="deg", min=0.0, max=30.0)
    yaw_deg: float = param(8.0, help="scanning amplitude", unit="deg", min=0.0, max=60.0)
    step_hz: float | None = param(
        None, help="step frequency (None: sim.walker.step_hz)", unit="Hz", min=0.2, max=4.0
    )


@dataclass(frozen=True)
class Walk:
    """The walker's path: straight lines at constant speed, with heading changes."""

    speed_mps: float = param(1.0, help="walking speed", unit="m/s", min=0.0, max=3.0)
    duration_s: float = param(
        8.0, help="length of the walk", unit="s", min=0.0, max=600.0, min_exclusive=True
    )
    start: Point2 = param((0.0, 0.0), help="[x, z] of the start on the ground", unit="m")
    heading_deg: float = param(
        0.0, help="initial heading, 0 = +z, positive right", unit="deg", min=-360.0, max=360.0
    )
    turns: tuple[Turn, ...] = param((), help="heading changes")
    head: HeadMotion = param(factory=HeadMotion, help="head motion amplitudes")
    stop_after_m: float | None = param(
        None, help="the walker halts after this distance", unit="m", min=0.0
    )

    def __post_init__(self) -> None:
        times = [turn.at_s for turn in self.turns]
        if times != sorted(times):
            raise ValueError(f"turns: expected increasing at_s, got {times!r}")


@dataclass(frozen=True)
class Ground:
    """The ground everywhere no object says otherwise."""

    height_m: float = param(0.0, help="height of the ground", unit="m", min=-10.0, max=10.0)
    texture: Texture = param("asphalt", help="surface material")


@dataclass(frozen=True)
class Level:
    """A rectangle of walkable ground at another height (a sidewalk, a road, a platform).

    Above the ground it is a raised block; below it, a pit whose side faces are curbs.
    """

    type: Literal["level"] = param(help="object type")
    x: Point2 = param(help="[left, right] in the object's frame", unit="m")
    z: Point2 = param(help="[near, far] in the object's frame", unit="m")
    height_m: float = param(help="height of its surface", unit="m", min=-10.0, max=10.0)
    yaw_deg: float = param(
        0.0,
        help="rotation about the middle of its near edge, positive right",
        unit="deg",
        min=-180,
        max=180,
    )
    texture: Texture = param("concrete", help="material of its surface")
    side_texture: Texture | None = param(None, help="material of its sides (None: texture)")
    edge_paint_m: float = param(
        0.0,
        help="width of a painted strip along its near edge (on its top when raised, on the "
        "ground before it when sunken); 0 for none",
        unit="m",
        min=0.0,
        max=1.0,
    )

    def __post_init__(self) -> None:
        _check_span("x", self.x)
        _check_span("z", self.z)
        if self.edge_paint_m >= self.z[1] - self.z[0]:
            raise ValueError(
                f"edge_paint_m: expected less than the level's depth, got {self.edge_paint_m!r}"
            )


@dataclass(frozen=True)
class Stairs:
    """A flight of regular steps, up or down from its foot at ``z_start``."""

    type: Literal["stairs"] = param(help="object type")
    x: Point2 = param(help="[left, right] of the flight", unit="m")
    z_start: float = param(help="z of the first step's edge", unit="m")
    steps: int = param(help="number of risers", min=1, max=50)
    riser_m: float = param(help="riser height", unit="m", min=0.0, max=0.5, min_exclusive=True)
    tread_m: float = param(help="tread depth", unit="m", min=0.05, max=2.0)
    direction: Literal["up", "down"] = param(help="'up' or 'down' as walked toward +z")
    base_m: float | None = param(
        None, help="height of the first step's foot (None: the ground's)", unit="m"
    )
    yaw_deg: float = param(
        0.0, help="rotation about the middle of its first edge", unit="deg", min=-180, max=180
    )
    landing_m: float = param(
        4.0, help="depth of the level landing after the last step", unit="m", min=0.0, max=100.0
    )
    texture: Texture = param("concrete", help="material of the treads")
    side_texture: Texture | None = param(None, help="material of risers and sides")
    nosing_m: float = param(
        0.0,
        help="depth of a contrasting painted strip at each step's edge; 0 for none",
        unit="m",
        min=0.0,
        max=0.2,
    )

    def __post_init__(self) -> None:
        _check_span("x", self.x)
        if self.nosing_m >= self.tread_m:
            raise ValueError(
                f"nosing_m: expected less than tread_m ({self.tread_m!r}), got {self.nosing_m!r}"
            )


@dataclass(frozen=True)
class Box:
    """A solid block standing anywhere (a bin, a bench, a parked scooter)."""

    type: Literal["box"] = param(help="object type")
    min: Point3 = param(help="[x, y, z] of its lowest corner before yaw", unit="m")
    max: Point3 = param(help="[x, y, z] of its highest corner before yaw", unit="m")
    yaw_deg: float = param(0.0, help="rotation about its centre's vertical", unit="deg")
    texture: Texture = param("wood", help="material")

    def __post_init__(self) -> None:
        _check_box(self.min, self.max)


@dataclass(frozen=True)
class Pole:
    """A vertical cylinder (a lamp post, a sign post, a bollard)."""

    type: Literal["pole"] = param(help="object type")
    at: Point2 = param(help="[x, z] of its axis", unit="m")
    radius_m: float = param(0.05, help="radius", unit="m", min=0.005, max=2.0)
    height_m: float = param(2.5, help="height above its base", unit="m", min=0.05, max=50.0)
    base_m: float | None = param(None, help="height of its foot (None: the ground's)", unit="m")
    texture: Texture = param("metal", help="material")


@dataclass(frozen=True)
class Overhang:
    """A block with nothing under it (a branch, a sign, a scaffold bar)."""

    type: Literal["overhang"] = param(help="object type")
    min: Point3 = param(help="[x, y, z] of its lowest corner", unit="m")
    max: Point3 = param(help="[x, y, z] of its highest corner", unit="m")
    yaw_deg: float = param(0.0, help="rotation about its centre's vertical", unit="deg")
    texture: Texture = param("wood", help="material")

    def __post_init__(self) -> None:
        _check_box(self.min, self.max)


@dataclass(frozen=True)
class Wall:
    """A vertical slab standing on the ground along a line."""

    type: Literal["wall"] = param(help="object type")
    to: Point2 = param(help="[x, z] of its other end", unit="m")
    height_m: float = param(3.0, help="height", unit="m", min=0.05, max=100.0)
    thickness_m: float = param(0.2, help="thickness, behind the line", unit="m", min=0.01, max=10)
    base_m: float | None = param(None, help="height of its foot (None: the ground's)", unit="m")
    texture: Texture = param("brick", help="material")
    # ``from`` is a Python keyword; parse_scenario maps the YAML key onto this field.
    start: Point2 = param((0.0, 0.0), help="[x, z] of one end (YAML key 'from')", unit="m")

    def __post_init__(self) -> None:
        if math.dist(self.start, self.to) < 1e-3:
            raise ValueError(f"to: expected a point apart from 'from', got {list(self.to)!r}")


@dataclass(frozen=True)
class Ramp:
    """A walkable slope rising toward +z, from the ground's height at ``z[0]``."""

    type: Literal["ramp"] = param(help="object type")
    x: Point2 = param(help="[left, right]", unit="m")
    z: Point2 = param(help="[foot, top]", unit="m")
    rise_m: float = param(help="height gained over the ramp", unit="m", min=-5.0, max=5.0)
    base_m: float | None = param(None, help="height of its foot (None: the ground's)", unit="m")
    yaw_deg: float = param(
        0.0, help="rotation about the middle of its foot", unit="deg", min=-180, max=180
    )
    texture: Texture = param("concrete", help="material")

    def __post_init__(self) -> None:
        _check_span("x", self.x)
        _check_span("z", self.z)


SceneObject = Level | Stairs | Box | Pole | Overhang | Wall | Ramp
OBJECT_TYPES: dict[str, type[Any]] = {
    "level": Level,
    "stairs": Stairs,
    "box": Box,
    "pole": Pole,
    "overhang": Overhang,
    "wall": Wall,
    "ramp": Ramp,
}


@dataclass(frozen=True)
class ExpectedHazard:
    """A hazard a correct system must report, fixed in the world."""

    type: HazardName = param(help="hazard type (DESIGN.md, Hazards)")
    at: Point2 = param(help="[x, z] of its nearest edge or point", unit="m")
    to: Point2 | None = param(None, help="[x, z] of the edge's other end (a segment)", unit="m")
    height_m: float | None = param(
        None, help="signed rise or fall, or top/bottom height of an obstacle", unit="m"
    )
    steps: int | None = param(None, help="number of steps (stairs)", min=2, max=50)
    riser_m: float | None = param(None, help="riser height (stairs)", unit="m", min=0.0)
    tread_m: float | None = param(None, help="tread depth (stairs)", unit="m", min=0.0)


@dataclass(frozen=True)
class CanopyShade:
    """A tree crown out of view whose dappled shadow falls on the ground."""

    type: Literal["canopy"] = param(help="shade type")
    at: Point2 = param(help="[x, z] of the crown's centre", unit="m")
    radius_m: float = param(3.0, help="crown radius", unit="m", min=0.1, max=50.0)
    height_m: float = param(5.0, help="height of the crown", unit="m", min=0.5, max=100.0)
    density: float = param(0.7, help="fraction of sunlight the leaves stop", min=0.0, max=1.0)


@dataclass(frozen=True)
class BuildingShade:
    """A building's edge out of view (a vertical plane along a line) casting a shadow."""

    type: Literal["building"] = param(help="shade type")
    to: Point2 = param(help="[x, z] of the other end of its edge", unit="m")
    height_m: float = param(12.0, help="height of its roof edge", unit="m", min=0.5, max=500.0)
    start: Point2 = param((0.0, 0.0), help="[x, z] of one end (YAML key 'from')", unit="m")


Shade = CanopyShade | BuildingShade
SHADE_TYPES: dict[str, type[Any]] = {"canopy": CanopyShade, "building": BuildingShade}


@dataclass(frozen=True)
class Lighting:
    """Overrides of the sun and sky (None: sim.light) and shadow casters out of view."""

    sun_elevation_deg: float | None = param(None, help="sun height", unit="deg", min=5, max=90)
    sun_azimuth_deg: float | None = param(
        None, help="sun direction, 0 = +z, + toward +x", unit="deg", min=-180, max=180
    )
    ambient: float | None = param(None, help="sky light / full sun", min=0.0, max=1.0)
    shadows: tuple[Any, ...] = param((), help="shadow casters: canopy or building")


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring).

    ``source`` is where it came from (a file path or ``builtin:<name>``), for messages.
    """

    name: str
    description: str
    walk: Walk
    ground: Ground
    objects: tuple[SceneObject, ...] = ()
    expect: tuple[ExpectedHazard, ...] = ()
    camera: CameraMount = field(default_factory=CameraMount)
    lighting: Lighting = field(default_factory=Lighting)
    source: str = ""

    @property
    def shadows(self) -> tuple[Shade, ...]:
        """The shadow casters out of view (validated as CanopyShade or BuildingShade)."""
        return tuple(self.lighting.shadows)


_TOP_KEYS = ("name", "description", "camera", "walk", "ground", "objects", "expect", "lighting")


#: YAML keys that are Python keywords, per item type: YAML key -> dataclass field.
_RENAMES: dict[type[Any], dict[str, str]] = {
    Wall: {"from": "start"},
    BuildingShade: {"from": "start"},
}


def _typed_list(
    value: Any, key: str, table: Mapping[str, type[Any]], errors: list[str]
) -> list[Any]:
    """Build a list of mappings, each dispatched on its ``type`` key; collect problems."""
    if value is None:
        return []
    if not isinstance(value, list):
        errors.append(f"{key}: expected a list of mappings, got {value!r}")
        return []
    out: list[Any] = []
    for i, item in enumerate(value):
        path = f"{key}[{i}]"
        if not isinstance(item, Mapping):
            errors.append(f"{path}: expected a mapping with a 'type', got {item!r}")
            continue
        kind = item.get("type")
        cls = table.get(kind) if isinstance(kind, str) else None
        if cls is None:
            errors.append(f"{path}.type: expected one of {', '.join(sorted(table))}, got {kind!r}")
            continue
        data = dict(item)
        renames = _RENAMES.get(cls, {})
        for yaml_key, field_name in renames.items():
            if field_name in data:
                errors.append(f"{path}.{field_name}: unknown key (did you mean {yaml_key!r}?)")
                data.pop(field_name)
            if yaml_key in data:
                data[field_name] = data.pop(yaml_key)
            else:
                errors.append(f"{path}.{yaml_key}: required key is missing ([x, z] of one end)")
        try:
            out.append(build(cls, data, path))
        except ConfigError as exc:
            problems = exc.problems
            for yaml_key, field_name in renames.items():
                problems = [
                    p.replace(f"{path}.{field_name}", f"{path}.{yaml_key}") for p in problems
                ]
            errors.extend(problems)
    return out


def _validate_expect(expect: list[ExpectedHazard], errors: list[str]) -> None:
    for i, hazard in enumerate(expect):
        stairs = hazard.type in ("stairs_up", "stairs_down")
        if not stairs and (hazard.steps is not None or hazard.tread_m is not None):
            errors.append(
                f"expect[{i}]: steps and tread_m belong to stairs, got type {hazard.type!r}"
            )
        if hazard.height_m is not None:
            rising = hazard.type in ("step_up", "stairs_up")
            falling = hazard.type in ("step_down", "stairs_down", "drop_off")
            if (rising and hazard.height_m <= 0) or (falling and hazard.height_m >= 0):
                sign = "> 0" if rising else "< 0"
                errors.append(
                    f"expect[{i}].height_m: expected a number {sign} m for {hazard.type}, "
                    f"got {hazard.height_m!r}"
                )


def parse_scenario(mapping: Any, source: str) -> Scenario:
    """Validate a parsed scenario mapping.

    Parameters
    ----------
    mapping : the parsed YAML
    source : where it came from (prefixes nothing; kept on the Scenario for messages)

    Raises
    ------
    ConfigError
        With every problem, each naming its full key path and the bad value.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {mapping!r}")
    errors: list[str] = []
    for key in mapping:
        if key not in _TOP_KEYS:
            errors.append(f"{key}: unknown key; valid keys: {', '.join(sorted(_TOP_KEYS))}")
    name = mapping.get("name")
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        errors.append(f"name: expected a name of [a-z0-9_]+, got {name!r}")
    description = mapping.get("description", "")
    if not isinstance(description, str):
        errors.append(f"description: expected a string, got {description!r}")

    def section(cls: type[Any], key: str) -> Any:
        try:
            return build(cls, mapping.get(key), key)
        except ConfigError as exc:
            errors.extend(exc.problems)
            return None

    camera = section(CameraMount, "camera")
    walk = section(Walk, "walk")
    ground = section(Ground, "ground")
    lighting_map = mapping.get("lighting")
    shades: list[Any] = []
    if isinstance(lighting_map, Mapping):
        lighting_map = dict(lighting_map)
        shades = _typed_list(
            lighting_map.pop("shadows", None), "lighting.shadows", SHADE_TYPES, errors
        )
    lighting = None
    try:
        lighting = build(Lighting, lighting_map, "lighting")
    except ConfigError as exc:
        errors.extend(exc.problems)
    objects = _typed_list(mapping.get("objects"), "objects", OBJECT_TYPES, errors)
    expect = _typed_list(
        mapping.get("expect"), "expect", {h.value: ExpectedHazard for h in HazardType}, errors
    )
    _validate_expect(expect, errors)
    if errors or lighting is None:
        raise ConfigError(errors)
    return Scenario(
        name=str(name),
        description=str(description),
        walk=walk,
        ground=ground,
        objects=tuple(objects),
        expect=tuple(expect),
        camera=camera,
        lighting=dataclasses.replace(lighting, shadows=tuple(shades)),
        source=source,
    )


def _scenario_dir() -> Any:
    return resources.files("wearaid.sim") / "scenarios"


def builtin_scenario_names() -> list[str]:
    """The names of the scenarios shipped in ``wearaid/sim/scenarios/``, sorted."""
    return sorted(
        entry.name.removesuffix(".yaml")
        for entry in _scenario_dir().iterdir()
        if entry.name.endswith(".yaml")
    )


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a scenario YAML file by path.

    Raises
    ------
    ConfigError
        An unknown name (listing the built-in ones), an unreadable file, or a malformed one
        (every problem prefixed with the file's path).
    """
    if name_or_path.endswith((".yaml", ".yml")) or "/" in name_or_path:
        path = Path(name_or_path)
        source = str(path)
        data = read_yaml(path)
    else:
        names = builtin_scenario_names()
        if name_or_path not in names:
            raise ConfigError(
                f"scenario: expected a built-in name ({', '.join(names)}) or a .yaml path, "
                f"got {name_or_path!r}"
            )
        entry = _scenario_dir() / f"{name_or_path}.yaml"
        source = f"builtin:{name_or_path}"
        with resources.as_file(entry) as path:
            data = read_yaml(path)
    try:
        return parse_scenario(data, source)
    except ConfigError as exc:
        raise ConfigError([f"{source}: {p}" for p in exc.problems]) from None
