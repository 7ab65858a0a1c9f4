"""Settings of the hazard-interpretation layer: ground tracking, rules, temporal tracking."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class GroundConfig:
    """Which level the walker stands on."""

    expected_camera_height_m: float = param(1.65, help="eyepiece height above the ground before "
                                            "any is seen", unit="m", min=0.3, max=2.5)
    walkable_tilt_deg: float = param(8.0, help="a level plane tilted up to this is walkable (a "
                                     "1:12 ramp is 4.8 deg)", unit="deg", min=1.0, max=20.0)
    level_tilt_deg: float = param(25.0, help="a step's tread may look tilted this much (stereo "
                                  "smears it into its riser)", unit="deg", min=1.0, max=45.0)
    near_band_m: float = param(0.6, help="the ground is the walkable plane with most points "
                               "within this of the nearest walkable point ahead", unit="m",
                               min=0.1, max=3.0)
    min_points: int = param(150, help="points a plane needs in the corridor to be the ground "
                            "or a level", min=10, max=100000)
    smoothing: float = param(0.3, help="weight of a new measurement of the camera height "
                             "(exponential smoothing)", min=0.01, max=1.0)
    slope_min_span_m: float = param(1.0, help="the ground's slope along the corridor (a ramp) "
                                    "is fitted only when the ground reaches this far in depth "
                                    "(2nd to 98th percentile); a shorter one, the strip before "
                                    "a curb, is tilted by its smeared far edge and, extended "
                                    "metres on, made far levels look like falls", unit="m",
                                    min=0.1, max=10.0)


@dataclass(frozen=True)
class RuleConfig:
    """Geometric rules from the planar model to hazards of one frame."""

    reference_width_px: int = param(320, help="the rules look at the cloud strided down to "
                                    "about this width (point counts below are at this width)",
                                    unit="px", min=64, max=4096)
    corridor_half_width_m: float = param(0.6, help="half width of the walking corridor",
                                         unit="m", min=0.1, max=3.0)
    max_range_m: float = param(6.0, help="hazards farther than this are not reported", unit="m",
                               min=1.0, max=20.0)
    min_sight_fraction: float = param(
        0.2, help="a frame whose cloud has a point on fewer than this share of its lower "
        "half's pixels (where the ground ahead is) is not looked at for hazards: a covered or "
        "blinded eyepiece's sensor noise matches on 2-12% of them, at random depths that make "
        "phantom obstacles (measured); the simulated walks' frames have 29-76% (29-34% passing "
        "a pole within the 0.47 m the matcher reaches), a real street 74%", min=0.0, max=1.0,
    )  # fmt: skip
    step_min_m: float = param(0.04, help="smallest change of walkable height that is a step",
                              unit="m", min=0.01, max=0.2)
    small_step_m: float = param(0.08, help="a rise or fall under this must show a riser (up) or "
                                "the strip it hides (down) to be a step", unit="m", min=0.0,
                                max=0.4)
    min_riser_points: int = param(30, help="upright points that make a small step's riser",
                                  min=1, max=100000)
    step_max_m: float = param(0.40, help="largest step; a bigger fall is a drop-off, a bigger "
                              "rise an obstacle", unit="m", min=0.1, max=1.0)
    riser_max_m: float = param(0.25, help="largest riser within a flight of stairs", unit="m",
                               min=0.05, max=0.5)
    riser_tolerance_m: float = param(0.04, help="risers of one flight differ by at most this",
                                     unit="m", min=0.005, max=0.2)
    unseen_risers_max: int = param(2, help="a link between two levels of a flight may climb "
                                   "this many risers more than one, whose treads went unseen "
                                   "(it must be that many risers high, within the tolerance)",
                                   min=0, max=5)
    level_min_width_m: float = param(0.25, help="narrowest level across the corridor that can be "
                                     "a step's tread (a shoe on a step, a box top: obstacles)",
                                     unit="m", min=0.0, max=2.0)
    tread_min_m: float = param(0.18, help="shortest tread of a flight", unit="m", min=0.05,
                               max=1.0)
    tread_max_m: float = param(0.60, help="longest tread of a flight (a longer one ends it)",
                               unit="m", min=0.1, max=3.0)
    stairs_min_width_m: float = param(0.8, help="an unresolved flight spans this much of the "
                                      "corridor", unit="m", min=0.1, max=5.0)
    stairs_slope_deg: tuple[float, float] = param(
        (20.0, 50.0), help="slope of an unresolved flight (a stair's pitch is about 30-40 deg)",
        unit="deg", min=1.0, max=80.0,
    )
    count_min_distance_m: float = param(
        1.5, help="a flight's step count is trusted only while its first riser is at least "
        "this far (nearer, its first steps leave the eyepiece's view and the ground tracking "
        "may take a tread for the ground: the count is partial)", unit="m", min=0.0, max=10.0)
    count_ground_m: float = param(
        0.3, help="a flight down is counted only while the ground is seen this far before its "
        "edge (its first tread, just beyond, is then in view)", unit="m", min=0.0, max=5.0)
    stairs_min_correlation: float = param(
        0.6, help="an unresolved flight's height climbs with distance at least this steadily "
        "(correlation of height with distance)", min=0.0, max=1.0,
    )
    far_flight_min_share: float = param(
        0.5, help="an obstacle whose points lie at least this much in a far flight that the "
        "planes stage read from the image's bands (planes.flight_bands) is that flight: "
        "stairs up, uncounted (1: never)", min=0.0, max=1.0,
    )
    edge_bin_m: float = param(0.1, help="lateral bins in which a step's edge is traced",
                              unit="m", min=0.02, max=0.5)
    obstacle_min_height_m: float = param(0.15, help="points at least this above the ground "
                                         "can be an obstacle", unit="m", min=0.03, max=1.0)
    obstacle_noise_m: float = param(0.012, help="the obstacle threshold is at least this times "
                                    "the squared depth (stereo noise)", unit="m/m^2", min=0.0,
                                    max=0.2)
    obstacle_min_extent_m: float = param(0.12, help="an obstacle's points span at least this "
                                         "much height", unit="m", min=0.0, max=2.0)
    obstacle_min_vertical_share: float = param(
        0.3, help="share of an obstacle's points on upright surfaces (a far, noisy level is "
        "mostly level)", min=0.0, max=1.0,
    )
    obstacle_min_size_m: float = param(0.1, help="an obstacle is at least this wide (a head "
                                       "obstacle: wide or tall); smaller blobs are stereo "
                                       "mismatches", unit="m", min=0.0, max=2.0)
    obstacle_max_height_m: float = param(1.2, help="top of the obstacle band (a cane's reach)",
                                         unit="m", min=0.5, max=2.0)
    head_max_height_m: float = param(2.1, help="top of the head-level band", unit="m", min=1.5,
                                     max=3.0)
    head_clearance_m: float = param(0.4, help="a head obstacle needs free space from this height "
                                    "up to the head band", unit="m", min=0.1, max=1.2)
    cell_m: float = param(0.1, help="grid cell of the obstacle map", unit="m", min=0.02,
                          max=0.5)
    min_cell_points: int = param(4, help="points that make an obstacle map cell occupied",
                                 min=1, max=1000)
    min_obstacle_points: int = param(40, help="points an obstacle needs", min=1, max=100000)
    wall_min_width_m: float = param(1.0, help="an obstacle this wide across the corridor and "
                                    "tall is a wall", unit="m", min=0.3, max=10.0)
    wall_min_height_m: float = param(1.0, help="height of a wall", unit="m", min=0.3, max=5.0)
    void_max_edge_m: float = param(4.0, help="an edge nearer than this with nothing seen "
                                   "beyond is a drop-off", unit="m", min=0.5, max=10.0)
    void_depth_m: float = param(0.8, help="how far beyond an edge nothing must be seen",
                                unit="m", min=0.2, max=5.0)
    void_max_points: int = param(30, help="points allowed in the void beyond an edge", min=0,
                                 max=100000)


@dataclass(frozen=True)
class TrackingConfig:
    """Hazards associated across frames into confirmed, steady tracks."""

    gate_m: float = param(0.6, help="a detection joins a track within this distance (plus "
                          "gate_per_m per metre of range)", unit="m", min=0.05, max=5.0)
    gate_per_m: float = param(0.12, help="growth of the gate with distance", min=0.0, max=1.0)
    merge_m: float = param(0.6, help="tracks of one family closer than this are merged",
                           unit="m", min=0.0, max=5.0)
    confirm_hits: int = param(3, help="detections that confirm a track", min=1, max=100)
    confirm_hits_fall: int = param(2, help="detections that confirm a step down, stairs down "
                                   "or drop-off (a missed one is a fall: confirmed sooner)",
                                   min=1, max=100)
    fall_fast_min_m: float = param(0.08, help="a fall confirmed sooner (confirm_hits_fall) "
                                   "is at least this deep; a shallower one, which stereo noise "
                                   "fakes more easily (a ramp's top seen 3 m away), is "
                                   "confirmed like any hazard", unit="m", min=0.0, max=5.0)
    confirm_hits_head_near: int = param(
        4, help="detections that confirm a head obstacle nearer than head_near_m: there a real "
        "one is hundreds of points in every frame, while the sky near the view's top edge, "
        "matched on its noise, makes blobs at head height a metre or two ahead three frames in "
        "six now and then (farther, a real one at the view's top edge is seen that sparsely too)",
        min=1, max=100)
    head_near_m: float = param(3.0, help="see confirm_hits_head_near", unit="m", min=0.0,
                               max=20.0)
    confirm_window: int = param(6, help="frames within which those detections must fall",
                                min=1, max=200)
    count_window: int = param(9, help="a flight's reported step count is the best supported of its "
                              "last this many counts (the larger on a tie): far views split or "
                              "merge levels now and then", min=1, max=1000)
    hold_s: float = param(1.2, help="a track unseen this long is dropped (it coasts until then)",
                          unit="s", min=0.0, max=30.0)
    position_gain: float = param(0.5, help="weight of a new detection's position (and of its "
                                 "height and a flight's riser)", min=0.01, max=1.0)
    velocity_gain: float = param(0.2, help="weight of a new velocity estimate", min=0.0,
                                 max=1.0)
    max_speed_mps: float = param(2.5, help="fastest a hazard may seem to move (walker's pace "
                                 "plus head motion)", unit="m/s", min=0.1, max=20.0)
    flight_obstacle_rise_m: float = param(
        0.25, help="an obstacle on a flight up's footprint (its first riser to its top tread) "
        "reaching no more than this above the flight's top is the flight, seen from too far for "
        "its treads to resolve: its track joins the flight's", unit="m", min=0.0, max=2.0,
    )
    farther_edge_min: float = param(
        0.5, help="a detection of a confirmed flight up more than this many treads beyond the "
        "track is one of the flight's farther risers (its first steps have left the view): "
        "it is taken a whole number of treads nearer, to the nearest riser, and its partial count "
        "and height are ignored", min=0.1, max=5.0)


@dataclass(frozen=True)
class HazardsConfig:
    """The hazard layer."""

    ground: GroundConfig = param(factory=GroundConfig, help="ground tracking")
    rules: RuleConfig = param(factory=RuleConfig, help="per-frame rules")
    tracking: TrackingConfig = param(factory=TrackingConfig, help="temporal tracking")
