"""The hazards wearaid reports (DESIGN.md, "Hazards")."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class HazardType(enum.StrEnum):
    """What kind of danger lies ahead."""

    STEP_UP = "step_up"
    STEP_DOWN = "step_down"
    STAIRS_UP = "stairs_up"
    STAIRS_DOWN = "stairs_down"
    DROP_OFF = "drop_off"
    OBSTACLE = "obstacle"
    HEAD_OBSTACLE = "head_obstacle"
    WALL = "wall"


#: Falls first, then head-level obstacles, then the rest (issue: the cue policy).
HAZARD_PRIORITY: dict[HazardType, int] = {
    HazardType.DROP_OFF: 0,
    HazardType.STEP_DOWN: 1,
    HazardType.STAIRS_DOWN: 1,
    HazardType.HEAD_OBSTACLE: 2,
    HazardType.OBSTACLE: 3,
    HazardType.STEP_UP: 3,
    HazardType.STAIRS_UP: 3,
    HazardType.WALL: 4,
}


@dataclass(frozen=True)
class Hazard:
    """One hazard in the body frame (gravity-aligned, origin on the ground under the camera).

    Attributes
    ----------
    type : the kind of hazard
    distance_m : horizontal distance from the body origin to its nearest point (a step: its edge)
    bearing_deg : 0 straight ahead, positive to the right, in (-180, 180]
    height_m : signed rise or fall for steps, stairs and drop-offs; top height for obstacles;
        bottom height for head obstacles
    extent_m : lateral width across the walking direction
    confidence : in [0, 1]
    track_id : stable across frames (0 for an untracked, single-frame detection)
    first_seen_s, last_seen_s : source times of the first and the latest detection
    steps : number of steps (stairs only)
    riser_m, tread_m : mean riser height and tread depth (stairs only)
    """

    type: HazardType
    distance_m: float
    bearing_deg: float
    height_m: float
    extent_m: float
    confidence: float
    track_id: int = 0
    first_seen_s: float = 0.0
    last_seen_s: float = 0.0
    steps: int | None = None
    riser_m: float | None = None
    tread_m: float | None = None
