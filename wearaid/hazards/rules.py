"""Rules from one frame's planar model to the hazards in it (the seed's future work).

Everything is measured in the body frame *relative to the camera* (gravity up, z ahead), so a
wrong camera-height estimate cannot shift a step's height: a step's rise is the difference of
two measured levels. The walking corridor is the strip ``|x| <= corridor_half_width_m``.

- Ground: the walkable level (a horizontal segment tilted no more than a ramp) that holds most
  points just beyond the nearest walkable point ahead: the surface the next step lands on.
- Steps and stairs: the other walkable levels in the corridor, ordered by distance, chained
  from the ground while each rises (or falls) by a riser; one link is a step, two or more
  regular links a flight of stairs. A first fall beyond ``step_max_m`` is a drop-off; so is an
  edge beyond which nothing at all is seen where the ground would have to show.
- Obstacles: points standing above the ground in the corridor, not on a walkable level nor on
  a step's riser, gathered on a grid; wide and tall ones are walls. Head obstacles: points in
  the head band with free space under them, which a cane passes beneath.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from wearaid.hazards.config import GroundConfig, HazardsConfig, RuleConfig
from wearaid.hazards.types import HazardType
from wearaid.planes.detector import HORIZONTAL, VERTICAL, PlanarModel


@dataclass(frozen=True)
class GroundState:
    """The tracked ground: the camera's height above it, and whether it has been seen."""

    camera_height_m: float
    seen: bool = False


@dataclass(frozen=True)
class Observation:
    """A hazard found in one frame, before tracking (body frame, nearest point x/z)."""

    type: HazardType
    x_m: float
    z_m: float
    height_m: float
    extent_m: float
    confidence: float
    steps: int | None = None
    riser_m: float | None = None
    tread_m: float | None = None
    count_complete: bool = True  # a flight seen from far enough to be counted whole

    @property
    def distance_m(self) -> float:
        """Horizontal distance from the body origin."""
        return float(np.hypot(self.x_m, self.z_m))


@dataclass(frozen=True)
class _Level:
    seg: int
    rise_m: float  # median height relative to the ground near the walker
    z_near: float
    z_far: float
    count: int
    edge_rise_m: float  # height at its near edge over the ground extended to there


def _nearest_on_edge(
    x: NDArray[np.float64], z: NDArray[np.float64], far: bool, cfg: RuleConfig
) -> tuple[float, float, float]:
    """Trace an edge across the corridor from a level's points: per lateral bin the nearest
    (or, ``far``, the farthest) point; fit a line; return its point nearest the walker and the
    width traced."""
    bins = np.floor((x + cfg.corridor_half_width_m) / cfg.edge_bin_m).astype(np.int64)
    xs, zs = [], []
    for b in np.unique(bins):
        sel = bins == b
        if sel.sum() < 5:
            continue
        xs.append(float(np.median(x[sel])))
        zs.append(float(np.percentile(z[sel], 98 if far else 2)))
    if not xs:
        zq = float(np.percentile(z, 98 if far else 2))
        return 0.0, zq, 0.0
    bx, bz = np.array(xs), np.array(zs)
    if len(bx) >= 3 and np.ptp(bx) > 0.2:
        slope, intercept = np.polyfit(bx, bz, 1)
        # A robust second pass without the worst bins (occlusions, noise).
        resid = np.abs(bz - (slope * bx + intercept))
        keep = resid <= max(np.median(resid) * 3, 0.05)
        if keep.sum() >= 3:
            slope, intercept = np.polyfit(bx[keep], bz[keep], 1)
        lo, hi = bx.min(), bx.max()
        # Nearest point of the segment z = slope x + intercept, x in [lo, hi], to the origin.
        x0 = float(np.clip(-slope * intercept / (1 + slope * slope), lo, hi))
        return x0, float(slope * x0 + intercept), float(hi - lo)
    i = int(np.argmin(np.hypot(bx, bz)))
    return float(bx[i]), float(bz[i]), float(np.ptp(bx)) if len(bx) > 1 else 0.0


def _chain(
    levels: list[_Level], upward: bool, cfg: RuleConfig, ground_near_z: float = -np.inf,
) -> tuple[list[_Level], list[int]]:
    """Levels reached from the ground one riser at a time, nearest first, and how many risers
    each link climbs.

    The first link is judged by the level's rise at its own edge (so a ramp's landing is no
    step), the next ones by the difference of the levels' heights. A flight's risers are alike
    (building codes allow about a centimetre between them): a link about ``k`` times the risers
    so far is ``k`` risers whose treads went unseen (smeared into one level, or hidden behind a
    nosing), up to ``unseen_risers_max`` more than one, not the end of the flight. A level that
    begins nearer than the ground (``ground_near_z``) is no step ahead: it is the one the walker
    stands on, seen while the ground tracking has already moved on to the next.
    """
    sign = 1.0 if upward else -1.0
    cands = sorted((lv for lv in levels if sign * lv.edge_rise_m >= cfg.step_min_m
                    and lv.z_near > ground_near_z), key=lambda lv: lv.z_near)
    chain: list[_Level] = []
    risers: list[int] = []
    per_riser: list[float] = []
    current_rise, current_z = 0.0, -np.inf
    for lv in cands:
        step = sign * (lv.rise_m - current_rise) if chain else sign * lv.edge_rise_m
        limit = cfg.riser_max_m if chain else cfg.step_max_m
        if lv.z_near < current_z - 0.05:
            continue
        k = _risers_in(step, float(np.median(per_riser)), cfg) if chain else 0
        if k == 0 and cfg.step_min_m <= step <= limit:
            k = 1
        if k:
            chain.append(lv)
            risers.append(k)
            per_riser.append(step / k)
            current_rise, current_z = lv.rise_m, lv.z_near
        elif not chain and step > cfg.step_max_m:
            chain.append(lv)  # a fall (or rise) beyond a step: reported as such
            risers.append(1)
            break
    return chain, risers


def _risers_in(step: float, riser: float, cfg: RuleConfig) -> int:
    """How many risers of height ``riser`` a link of ``step`` climbs when that is two or more
    (within the flight's tolerance); 0 otherwise."""
    if riser < cfg.step_min_m:
        return 0
    k = round(step / riser)
    if 2 <= k <= 1 + cfg.unseen_risers_max and abs(step - k * riser) <= cfg.riser_tolerance_m:
        return k
    return 0


def _regular_flight(
    rises: NDArray[np.float64], treads: NDArray[np.float64], cfg: RuleConfig
) -> bool:
    """Risers alike and treads of a stair's depth, one odd link in four allowed (per riser: a
    link over unseen treads is divided by its risers before it is judged).

    A level's near edge is traced from its nearest points, which block matching smears by a
    few centimetres and more: one short or long tread must not turn a flight of six into "a
    step". One misplaced edge makes the tread before it short and the one after it long (or the
    other way round): such a pair, whose mean is a tread, is one odd edge, not two odd links.
    """
    if not np.all(np.abs(rises) <= cfg.riser_max_m):
        return False
    alike = np.abs(np.abs(rises) - np.median(np.abs(rises))) <= cfg.riser_tolerance_m
    deep = (treads >= cfg.tread_min_m) & (treads <= cfg.tread_max_m)
    odd_treads, i = 0, 0
    while i < len(treads):
        if not deep[i]:
            odd_treads += 1
            if (i + 1 < len(treads) and not deep[i + 1]
                    and cfg.tread_min_m <= (treads[i] + treads[i + 1]) / 2 <= cfg.tread_max_m):
                i += 1  # one misplaced edge between two treads
        i += 1
    allowed = len(rises) // 4  # odd links tolerated: none in a flight of up to three
    return bool((~alike).sum() <= allowed and odd_treads <= allowed
                and cfg.tread_min_m <= float(np.median(treads)) <= cfg.tread_max_m)


def detect_hazards(
    model: PlanarModel, points: NDArray[np.float32], ground: GroundState,
    config: HazardsConfig, K: NDArray[np.float64],
) -> tuple[list[Observation], GroundState]:
    """The hazards of one frame.

    Parameters
    ----------
    model : the frame's planar model
    points : (H, W, 3) float32, the cloud the model was built from (camera frame)
    ground : the ground as tracked so far
    config : the hazard settings
    K : (3, 3) intrinsics of the cloud (to tell a void from an edge of the image)

    Returns
    -------
    observations : the frame's hazards
    ground : the updated ground state
    """
    cfg = config.rules
    gcfg = config.ground
    full_shape = points.shape
    # The rules are metric: a cloud strided down to about the reference width serves them, and
    # their point counts then mean the same at any resolution.
    stride = max(1, round(points.shape[1] / cfg.reference_width_px))
    plane_ids, labels = model.plane_ids, model.labels
    far_flight = (model.far_flight if model.far_flight is not None
                  else np.zeros(labels.shape, dtype=bool))
    if stride > 1:
        points = points[::stride, ::stride]
        plane_ids, labels = plane_ids[::stride, ::stride], labels[::stride, ::stride]
        far_flight = far_flight[::stride, ::stride]
    # The depth stage leaves x, y and z all NaN where a point is unknown.
    valid = np.isfinite(points[..., 2])
    # Body axes relative to the camera (y up), channel by channel over the image: no gather of
    # an (N, 3) copy, no BLAS call (whose threads took up to 88 ms on a busy 2-core machine).
    px, py, pz = points[..., 0][valid], points[..., 1][valid], points[..., 2][valid]
    R = model.body_rotation
    x = (R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz).astype(np.float64)
    y = (R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz).astype(np.float64)
    z = (R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz).astype(np.float64)
    seg = plane_ids[valid]
    label = labels[valid]
    in_flight = far_flight[valid]
    corridor = (np.abs(x) <= cfg.corridor_half_width_m) & (z > 0) & (z <= cfg.max_range_m)
    planes = model.planes
    # Levels: horizontal segments; the ground must be walkable (a ramp at most), a step's tread
    # may look tilted (stereo smears a tread into its riser).
    level_ok = np.array(
        [p.cls == HORIZONTAL and p.tilt_deg <= gcfg.level_tilt_deg for p in planes], bool
    )
    walkable = np.array(
        [p.cls == HORIZONTAL and p.tilt_deg <= gcfg.walkable_tilt_deg for p in planes], bool
    )

    levels_raw: list[tuple[int, NDArray[np.bool_]]] = []
    c_seg = np.where(corridor, seg, -1)
    if len(planes):
        counts = np.bincount(c_seg[c_seg >= 0], minlength=len(planes))
        for sid in np.flatnonzero(level_ok & (counts >= gcfg.min_points)).tolist():
            levels_raw.append((int(sid), c_seg == sid))
    ground_cands = [(sid, m) for sid, m in levels_raw if walkable[sid]]
    if ground.seen:
        # The walker cannot have climbed onto something higher than a step since last frame.
        ground_cands = [(sid, m) for sid, m in ground_cands
                        if abs(-float(np.median(y[m])) - ground.camera_height_m)
                        <= cfg.step_max_m + 0.05]
    if not ground_cands:
        return _obstacles_only(x, y, z, seg, label, in_flight, corridor, level_ok, ground, cfg)
    # The walker stands on the walkable level with most points near the feet. A camera that
    # looks steeply down (or a wide one) sees the ground under and just behind the body origin
    # too: those points count (a foot on a stair's first step while the other is on the floor
    # sees the floor all round the feet, the step only ahead of them).
    feet = (np.abs(x) <= cfg.corridor_half_width_m) & (z > -gcfg.near_band_m)
    near_masks = [feet & (seg == sid) for sid, _ in ground_cands]
    z_nearest = min(float(np.percentile(z[m], 2)) for m in near_masks)
    near_counts = [int((m & (z <= z_nearest + gcfg.near_band_m)).sum()) for m in near_masks]
    g_pick = int(np.argmax(near_counts))
    g_seg, g_mask = ground_cands[g_pick]
    g_near = g_mask & (z <= z_nearest + gcfg.near_band_m + 0.5)
    ground_y = float(np.median(y[g_near])) if g_near.any() else float(np.median(y[g_mask]))
    g_slope, g_offset = _ground_profile(z[g_mask], y[g_mask], ground_y, gcfg)
    measured = -ground_y
    if ground.seen and abs(measured - ground.camera_height_m) < cfg.step_min_m:
        cam_h = ground.camera_height_m + gcfg.smoothing * (measured - ground.camera_height_m)
    else:
        cam_h = measured
    new_ground = GroundState(cam_h, True)

    levels: list[_Level] = []
    for sid, m in levels_raw:
        if sid == g_seg:
            continue
        zs = z[m]
        xs = np.percentile(x[m], [2, 98])
        if xs[1] - xs[0] < cfg.level_min_width_m:
            continue  # too narrow for a tread: left to the obstacle map
        z_near = float(np.percentile(zs, 5))
        near_edge = m & (z <= z_near + 0.15)
        y_near = float(np.median(y[near_edge])) if near_edge.any() else float(np.median(y[m]))
        # Rise at the level's near edge over the ground extended there: a ramp's landing
        # continues the ground (no rise); a step's tread does not.
        edge_rise = y_near - (g_slope * z_near + g_offset)
        levels.append(_Level(sid, float(np.median(y[m])) - ground_y, z_near,
                             float(np.percentile(zs, 95)), int(m.sum()), edge_rise))
    # Merge levels split in two (side by side) at the same height.
    merged: list[_Level] = []
    for lv in sorted(levels, key=lambda lv: lv.z_near):
        same = [i for i, o in enumerate(merged) if abs(o.rise_m - lv.rise_m) < cfg.step_min_m / 2]
        if same:
            o = merged[same[0]]
            w = o.count + lv.count
            merged[same[0]] = _Level(o.seg, (o.rise_m * o.count + lv.rise_m * lv.count) / w,
                                     min(o.z_near, lv.z_near), max(o.z_far, lv.z_far), w,
                                     o.edge_rise_m if o.z_near <= lv.z_near else lv.edge_rise_m)
        else:
            merged.append(lv)
    others = merged
    g_far = float(np.percentile(z[g_mask], 99))

    observations: list[Observation] = []
    step_zones: list[tuple[float, float, float]] = []  # (z from, z to, top) of steps up

    # ---- steps and stairs, up then down
    g_start = float(np.percentile(z[near_masks[g_pick]], 5))
    for upward in (True, False):
        chain, risers = _chain(others, upward, cfg, g_start)
        if not chain:
            continue
        first = chain[0]
        if abs(first.edge_rise_m) < cfg.small_step_m and not _small_step_evidence(
            first, upward, x, y, z, label, corridor, g_far, ground_y, cam_h, cfg
        ):
            continue  # a few centimetres with no riser or occlusion behind it: a kink, noise
        if upward:
            m = np.isin(c_seg, [first.seg])
            ex, ez, width = _nearest_on_edge(x[m], z[m], far=False, cfg=cfg)
        else:
            ex, ez, width = _nearest_on_edge(x[g_mask], z[g_mask], far=True, cfg=cfg)
        k = np.array(risers, np.float64)
        rises = np.diff([0.0] + [lv.rise_m for lv in chain])
        rises[0] = first.edge_rise_m
        rises /= k
        treads = np.diff([lv.z_near for lv in chain]) / k[1:]
        conf = float(np.clip(first.count / 1500.0, 0.2, 1.0))
        steps = int(k.sum())
        regular = len(chain) >= 2 and _regular_flight(rises, treads, cfg)
        if abs(first.edge_rise_m) > cfg.step_max_m:
            if not upward:
                observations.append(Observation(HazardType.DROP_OFF, ex, ez, first.edge_rise_m,
                                                width, conf))
            continue  # a rise beyond a step is left to the obstacle map
        if regular:
            kind = HazardType.STAIRS_UP if upward else HazardType.STAIRS_DOWN
            observations.append(Observation(
                kind, ex, ez, float(chain[-1].rise_m), width, conf, steps=steps,
                # Medians: one link (the first, where the ground meets it) may be off.
                riser_m=float(np.median(np.abs(rises))), tread_m=float(np.median(treads)),
                count_complete=_count_complete(upward, ex, ez, z[g_mask], cfg),
            ))
        else:
            kind = HazardType.STEP_UP if upward else HazardType.STEP_DOWN
            observations.append(Observation(kind, ex, ez, first.edge_rise_m, width, conf))
        if upward:
            # The flight's risers and smeared treads belong to it, not to an obstacle.
            last = chain if regular else chain[:1]
            step_zones.append((first.z_near - 0.2, last[-1].z_far + 0.1,
                               max(lv.rise_m for lv in last)))

    # ---- a void beyond the ground's edge: nothing seen where the ground would show
    if not any(o.type in (HazardType.STEP_DOWN, HazardType.STAIRS_DOWN, HazardType.DROP_OFF)
               for o in observations):
        void = _void_drop_off(model, full_shape, K, cam_h, g_far, x, y, z, g_mask,
                              corridor, ground_y, cfg)
        if void is not None:
            observations.append(void)

    # ---- obstacles and head obstacles on a grid over the corridor
    observations += _obstacles(x, y - ground_y, z, seg, label, in_flight, corridor, level_ok,
                               step_zones, cfg)
    return observations, new_ground


def _ground_profile(
    gz: NDArray[np.float64], gy: NDArray[np.float64], ground_y: float, gcfg: GroundConfig
) -> tuple[float, float]:
    """The ground's height along the corridor, ``y = slope z + offset`` (a ramp rises); level
    at ``ground_y`` unless the ground reaches ``slope_min_span_m`` in depth."""
    if len(gz) < 2 or float(np.subtract(*np.percentile(gz, [98, 2]))) < gcfg.slope_min_span_m:
        return 0.0, ground_y
    dz = gz - gz.mean()
    slope = float(np.dot(dz, gy - gy.mean()) / np.dot(dz, dz))
    return slope, float(gy.mean() - slope * gz.mean())


def _count_complete(
    upward: bool, ex: float, ez: float, ground_z: NDArray[np.float64], cfg: RuleConfig
) -> bool:
    """Whether a flight is seen whole enough to be counted.

    Up, its first steps leave the eyepiece's view as the walker nears them (and the ground
    tracking may take a tread for the ground): trusted from ``count_min_distance_m``. Down, the
    treads show over each nosing more fully the nearer the walker is, and the first one, just
    beyond the ground's edge, is in view while the ground is seen for ``count_ground_m``
    before that edge.
    """
    if upward:
        return float(np.hypot(ex, ez)) >= cfg.count_min_distance_m
    return bool(len(ground_z)) and float(np.percentile(ground_z, 2)) <= ez - cfg.count_ground_m


def _obstacles_only(
    x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64],
    seg: NDArray[np.int32], label: NDArray[np.uint8], in_flight: NDArray[np.bool_],
    corridor: NDArray[np.bool_], walkable: NDArray[np.bool_], ground: GroundState,
    cfg: RuleConfig,
) -> tuple[list[Observation], GroundState]:
    """No level the walker could be standing on is seen: obstacles from the tracked ground."""
    rise = y + ground.camera_height_m
    found = _obstacles(x, rise, z, seg, label, in_flight, corridor, walkable, [], cfg)
    return found, GroundState(ground.camera_height_m, False)


def _small_step_evidence(
    level: _Level, upward: bool, x: NDArray[np.float64], y: NDArray[np.float64],
    z: NDArray[np.float64], label: NDArray[np.uint8], corridor: NDArray[np.bool_],
    g_far: float, ground_y: float, cam_h: float, cfg: RuleConfig,
) -> bool:
    """A small rise needs a riser facing the walker; a small fall, the strip it hides.

    A ramp's foot or top changes slope without either: its level continues the ground.
    """
    if upward:
        riser = (corridor & (label == VERTICAL) & (np.abs(z - level.z_near) < 0.1)
                 & (y - ground_y > 0.01) & (y - ground_y < level.edge_rise_m + 0.03))
        return int(riser.sum()) >= cfg.min_riser_points
    hidden = abs(level.edge_rise_m) * level.z_near / max(cam_h, 0.5)
    return level.z_near - g_far >= 0.5 * hidden


def _void_drop_off(
    model: PlanarModel, shape: tuple[int, ...], K: NDArray[np.float64], cam_h: float,
    edge_z: float, x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64],
    g_mask: NDArray[np.bool_], corridor: NDArray[np.bool_], ground_y: float, cfg: RuleConfig,
) -> Observation | None:
    if edge_z >= cfg.void_max_edge_m:
        return None
    beyond = corridor & ~g_mask & (z > edge_z + 0.1) & (z < edge_z + cfg.void_depth_m)
    if int(beyond.sum()) > cfg.void_max_points:
        return None
    # Something standing at the edge (a wall, a box) hides the ground: not a void.
    standing = corridor & (np.abs(z - edge_z) < 0.4) & (y - ground_y > 0.15)
    if int(standing.sum()) > cfg.void_max_points:
        return None
    # The ground beyond the edge must fall inside the image to be missed.
    height, width = shape[:2]
    probe = np.array([0.0, ground_y, edge_z + cfg.void_depth_m / 2])
    cam = model.body_rotation.T @ probe
    if cam[2] <= 0:
        return None
    u = K[0, 0] * cam[0] / cam[2] + K[0, 2]
    v = K[1, 1] * cam[1] / cam[2] + K[1, 2]
    if not (0 <= u < width and 0 <= v < height * 0.95):
        return None
    ex, ez, span = _nearest_on_edge(x[g_mask], z[g_mask], far=True, cfg=cfg)
    return Observation(HazardType.DROP_OFF, ex, ez, -cam_h, span, 0.5)


def _rises_like_stairs(
    x: NDArray[np.float64], rise: NDArray[np.float64], z: NDArray[np.float64], cfg: RuleConfig
) -> bool:
    """A cluster that spans the corridor and whose height climbs steadily with distance."""
    if np.ptp(x) < cfg.stairs_min_width_m or np.ptp(z) < 0.3:
        return False
    slope, _ = np.polyfit(z, rise, 1)
    corr = float(np.corrcoef(z, rise)[0, 1])
    low, high = np.tan(np.radians(cfg.stairs_slope_deg[0])), np.tan(np.radians(
        cfg.stairs_slope_deg[1]))
    return bool(low <= slope <= high and corr >= cfg.stairs_min_correlation)


def _obstacles(
    x: NDArray[np.float64], rise: NDArray[np.float64], z: NDArray[np.float64],
    seg: NDArray[np.int32], label: NDArray[np.uint8], in_flight: NDArray[np.bool_],
    corridor: NDArray[np.bool_], walkable: NDArray[np.bool_],
    step_zones: list[tuple[float, float, float]], cfg: RuleConfig,
) -> list[Observation]:
    """Obstacles (below the cane band's top) and head obstacles (above it, free beneath);
    ``in_flight`` marks the points of a far flight read from the image's bands."""
    on_walkable = (seg >= 0) & walkable[np.maximum(seg, 0)] if len(walkable) else np.zeros(
        len(seg), bool)
    # Stereo noise lifts far points off the ground: the threshold grows with depth squared.
    min_rise = np.maximum(cfg.obstacle_min_height_m, cfg.obstacle_noise_m * z**2)
    candidate = corridor & ~on_walkable & (rise >= min_rise) & (rise <= cfg.head_max_height_m)
    for z_from, z_to, top in step_zones:  # a step's riser is part of the step
        candidate &= ~((z >= z_from) & (z <= z_to) & (rise <= top + 0.08))
    if not candidate.any():
        return []
    n_x = int(np.ceil(2 * cfg.corridor_half_width_m / cfg.cell_m)) + 1
    n_z = int(np.ceil(cfg.max_range_m / cfg.cell_m)) + 1
    ix = np.clip(((x + cfg.corridor_half_width_m) / cfg.cell_m).astype(np.int64), 0, n_x - 1)
    iz = np.clip((z / cfg.cell_m).astype(np.int64), 0, n_z - 1)
    low = candidate & (rise < cfg.obstacle_max_height_m)
    head = candidate & (rise >= cfg.obstacle_max_height_m)
    under = corridor & (rise >= cfg.head_clearance_m) & (rise < cfg.obstacle_max_height_m)
    floor = corridor & (rise < cfg.head_clearance_m)
    cell = iz * n_x + ix

    def grid(sel: NDArray[np.bool_]) -> NDArray[np.int64]:
        """Points of ``sel`` per cell (bincount: np.add.at is ten times slower)."""
        return np.bincount(cell[sel], minlength=n_z * n_x).reshape(n_z, n_x)

    grid_low, grid_head, grid_under, grid_floor = grid(low), grid(head), grid(under), grid(floor)
    out: list[Observation] = []
    eight = np.ones((3, 3), bool)

    occupied = grid_low >= cfg.min_cell_points
    lab, n = ndimage.label(occupied, structure=eight)
    cell_lab = lab[iz, ix]
    for k in range(1, n + 1):
        members = candidate & (cell_lab == k)
        if members.sum() < cfg.min_obstacle_points:
            continue
        vertical = float(np.mean(label[members] == VERTICAL))
        if np.ptp(rise[members]) < cfg.obstacle_min_extent_m or (
            vertical < cfg.obstacle_min_vertical_share
        ) or np.ptp(x[members]) < cfg.obstacle_min_size_m:
            continue  # a blob at one height, or mostly level: noise or a far level, not a thing
        dist = np.hypot(x[members], z[members])
        i = int(np.argmin(dist))
        top = float(np.percentile(rise[members], 98))
        width = float(np.ptp(x[members]))
        conf = float(np.clip(members.sum() / 400.0, 0.2, 1.0))
        kind = (HazardType.WALL if width >= cfg.wall_min_width_m and top >= cfg.wall_min_height_m
                and vertical > 0.5 else HazardType.OBSTACLE)
        at_x, at_z = float(x[members][i]), float(z[members][i])
        if _rises_like_stairs(x[members], rise[members], z[members], cfg):
            # Too far for the treads to be told apart as levels: a surface climbing away
            # across the corridor (upright where the planes' model cast a flight's risers, no
            # wall for that). Stairs (or a steep slope) ahead; the count comes when they resolve.
            kind = HazardType.STAIRS_UP
        elif np.mean(in_flight[members]) >= cfg.far_flight_min_share:
            # The upper part of a flight whose steps the image's bands gave (its lower steps
            # are too low for an obstacle): the flight, where its bands begin in the corridor;
            # beyond a step up already seen, the rest of that flight.
            banded = np.flatnonzero(in_flight & corridor)
            j = banded[np.argmin(np.hypot(x[banded], z[banded]))]
            at_x, at_z = float(x[j]), float(z[j])
            if any(z_from <= at_z for z_from, _, _ in step_zones):
                continue
            kind = HazardType.STAIRS_UP
        out.append(Observation(kind, at_x, at_z, top, width, conf))

    hanging = (grid_head >= cfg.min_cell_points) & (grid_under < cfg.min_cell_points)
    # A hanging cell next to an obstacle's cells is that obstacle's upper part (a pole).
    hanging &= ~ndimage.binary_dilation(occupied, structure=eight)
    # Free space under it is only known where the ground there is seen: nearer than the view's
    # lowest ray (a pole's top 0.4 m ahead, the top rows of a blank sky matched at 1 m) nothing
    # under it was seen, free or not.
    hanging &= ndimage.binary_dilation(grid_floor >= cfg.min_cell_points, structure=eight)
    lab, n = ndimage.label(hanging, structure=eight)
    cell_lab = lab[iz, ix]
    for k in range(1, n + 1):
        members = head & (cell_lab == k)
        if members.sum() < cfg.min_obstacle_points or (
            np.mean(label[members] == VERTICAL) < cfg.obstacle_min_vertical_share
        ) or max(np.ptp(x[members]), np.ptp(rise[members])) < cfg.obstacle_min_size_m:
            continue  # too few, too level, or too small to be a real thing (a mismatch blob)
        dist = np.hypot(x[members], z[members])
        i = int(np.argmin(dist))
        bottom = float(np.percentile(rise[members], 5))
        conf = float(np.clip(members.sum() / 300.0, 0.2, 1.0))
        out.append(Observation(HazardType.HEAD_OBSTACLE, float(x[members][i]),
                               float(z[members][i]), bottom, float(np.ptp(x[members])), conf))
    return out
