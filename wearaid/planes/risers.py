"""Risers rendered between adjacent levels: the planar model's own answer where stereo blurs.

A riser 15 cm tall spans 6-9 image rows at 3-5 m on a 320x240 eyepiece, less than a voxel cell
and about the matcher's window, so its points come out smeared between the two treads and the
plane fits hand them to one tread or the other. The treads themselves are measured well (many
points each). Where a level B lies a step above a level A and B's lowest pixels in a column sit
just above A's highest (nothing level between), the face joining them is upright and stands
where the two meet: its position along the ground is the median distance of the pixels between
them, fitted as one straight line across the columns that see it. Each pixel's ray is then
intersected with that face: between A's and B's heights it is the riser (vertical), above or
below it the tread (horizontal). Only the classes of pixels of A, B or of no plane are changed,
and only in those columns; an upright plane that the voting did find is left as it is.

The ray of a pixel is the direction of its own point (depth errors lie along the ray), so the
label no longer depends on where along the ray stereo put the point.

Three or more levels at a regular flight's heights are taken as its treads (a flight's rises
are equal): the levels of one step are merged, each takes its step's height, and the faces
between adjacent steps are fitted as one model, parallel and evenly spaced, which also renders
the two faces across a step that no level took. One face fitted on its own is off by several
centimetres three metres away, a row or two of every riser; the flight pools them all. Then
every ray within the flight's width is cast against the whole flight: far up it, where a tread
and its riser are smeared into one slope and no level of their own, the points still lie on the
flight, which says which rows are tread and which riser.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
from wearaid.planes import _kernels
from wearaid.planes.arrays import gather, median, percentiles
from wearaid.planes.config import RiserConfig

if TYPE_CHECKING:
    from wearaid.planes.detector import Plane


def render_risers(
    points: NDArray[np.float32], seg_img: NDArray[np.int32], planes: list[Plane],
    seg_plane: NDArray[np.int64], labels: NDArray[np.uint8], rotation: NDArray[np.float64],
    camera_height_m: float, cfg: RiserConfig,
) -> NDArray[np.uint8]:
    """The labels with the risers between adjacent levels rendered in.

    A level is a horizontal plane of the clustering with all its segments (``seg_plane`` maps
    each segment of ``seg_img`` to its plane): one tread cut in two by a smeared riser or an
    obstacle is still one level.
    """
    if not cfg.enabled or not np.isfinite(camera_height_m):
        return labels
    height, width = seg_img.shape
    scale = width / 320.0
    is_level = np.array([p.cls == LABEL_HORIZONTAL for p in planes], dtype=bool)
    if not is_level.any():
        return labels
    # Each level segment's plane, renumbered 0..G-1; the image of level groups (-1 elsewhere).
    level_planes = np.unique(seg_plane[is_level])
    seg_group = np.where(is_level, np.searchsorted(level_planes, seg_plane), -1)
    group_img, sizes = _kernels.group_image(seg_img, seg_group.astype(np.int64),
                                            len(level_planes))
    levels = np.flatnonzero(sizes >= cfg.min_level_points)
    if len(levels) < 2:
        return labels
    rot = rotation.astype(np.float32)
    # A level's height is the median of its points' (a centroid or a least-squares fit is
    # pulled toward the other level by the smeared riser points the level took). A segment's
    # points are all finite: only those are assigned to planes.
    in_group = group_img >= 0
    group_of, heights = group_img[in_group], gather(points, in_group) @ rot[1]
    by_group = np.argsort(group_of, kind="stable")
    starts = np.searchsorted(group_of[by_group], np.arange(len(level_planes) + 1))
    level_h = np.array([median(heights[by_group[starts[g]:starts[g + 1]]])
                        + camera_height_m for g in levels])
    step_of: dict[int, int] = {}  # each level of a regular flight: its step
    flight_h = np.zeros(0)  # and each step's height
    if cfg.flight_enabled:
        in_levels = np.isin(group_of, levels)
        merged = _flight_levels(level_h, heights[in_levels] + camera_height_m, cfg)
        if merged is not None:
            # Each level of the flight joins the first level of its step; all take its height.
            step, step_h = merged
            flight_h = step_h
            table = np.arange(len(level_planes) + 1, dtype=np.int32)
            table[-1] = -1
            keep = np.ones(len(levels), dtype=bool)
            for k in np.unique(step[step >= 0]):
                members = np.flatnonzero(step == k)
                table[levels[members]] = levels[members[0]]
                level_h[members] = step_h[k]
                keep[members[1:]] = False
                step_of[int(levels[members[0]])] = int(k)
            group_img = table[group_img]
            levels, level_h = levels[keep], level_h[keep]
    top, bottom = _kernels.column_extents(group_img, len(level_planes), cfg.min_run_px)
    max_gap = cfg.max_gap_px * scale
    margin = round(cfg.margin_px * scale)
    min_cols = round(cfg.min_columns * scale)
    steps = set(step_of.values())
    faces: list[_Face] = []
    for ia, a in enumerate(levels):
        for ib, b in enumerate(levels):
            h_a, h_b = float(level_h[ia]), float(level_h[ib])
            k_a, k_b = step_of.get(int(a)), step_of.get(int(b))
            # A flight's step that no level took: its two faces meet across it.
            across = k_a is not None and k_b == k_a + 2 and (k_a + 1) not in steps
            if not (cfg.min_rise_m <= h_b - h_a <= cfg.max_rise_m or across):
                continue
            # Columns where B's lowest pixel is just above A's highest.
            gap = top[a] - bottom[b]
            cols = np.flatnonzero((bottom[b] >= 0) & (top[a] < height) & (gap > 0)
                                  & (gap <= max_gap))
            if len(cols) < min_cols:
                continue
            lo_row, hi_row = bottom[b, cols], top[a, cols]
            # Nothing level between them in those columns.
            others = levels[(levels != a) & (levels != b) & (level_h > h_a - 0.02)
                            & (level_h < h_b + 0.02)]
            if len(others):
                o_top = top[others][:, cols]
                between = np.any((o_top > lo_row) & (o_top < hi_row), axis=0)
                cols, lo_row, hi_row = cols[~between], lo_row[~between], hi_row[~between]
                if len(cols) < min_cols:
                    continue
            # Work on the rows around the gaps only: the window the rendering may relabel,
            # in body-frame coordinates (NaN where unknown).
            r_lo = max(int(lo_row.min()) - margin, 0)
            r_hi = min(int(hi_row.max()) + margin, height - 1) + 1
            rows = np.arange(r_lo, r_hi)[:, None]
            window = points[r_lo:r_hi, cols]
            dx, dz = window @ rot[0], window @ rot[2]
            band = (rows >= lo_row[None, :]) & (rows <= hi_row[None, :])
            known = band & np.isfinite(dz)
            if int(known.any(axis=0).sum()) < min_cols:
                continue
            fit = _robust_line(dx[known], dz[known])
            if fit is None:
                continue
            n_steps = k_b - k_a if k_a is not None and k_b is not None else 0
            faces.append(_Face(int(a), int(b), h_a, h_b, k_a, n_steps, across, cols, lo_row,
                               hi_row, r_lo, r_hi, fit, dx[known], dz[known]))
    model = _flight_faces(faces, cfg) if step_of else None
    out = labels.copy()
    for f in faces:
        if f.across and model is None:
            continue
        rows = np.arange(f.r_lo, f.r_hi)[:, None]
        sub = (slice(f.r_lo, f.r_hi), f.cols)
        window = points[sub]
        dx, dy, dz = window @ rot[0], window @ rot[1], window @ rot[2]
        # The faces to render: the flight's where it has them, else the pair's own fit.
        if model is not None and f.k_a is not None and f.n_steps in (1, 2):
            z0, run, slope = model
            h_step = (f.h_b - f.h_a) / f.n_steps
            shapes = [(z0 + run * (f.k_a + j + 1), slope, f.h_a + j * h_step,
                       f.h_a + (j + 1) * h_step) for j in range(f.n_steps)]
        else:
            shapes = [(f.fit[0], f.fit[1], f.h_a, f.h_b)]
        # Render: each ray against the face z = offset + slope x, in a band around the gap.
        win = ((rows >= (f.lo_row - margin)[None, :]) & (rows <= (f.hi_row + margin)[None, :]))
        g_c = group_img[sub]
        free = win & ((g_c == f.a) | (g_c == f.b) | (seg_img[sub] < 0))
        riser = np.zeros(free.shape, dtype=bool)
        ok = np.zeros(free.shape, dtype=bool)
        for offset, slope, h_lo, h_hi in shapes:
            with np.errstate(invalid="ignore", divide="ignore"):
                t = offset / (dz - slope * dx)
                y_hit = camera_height_m + t * dy  # the ray leaves the camera at cam_h
            hit = free & np.isfinite(y_hit) & (t > 0)
            ok |= hit
            riser |= hit & (y_hit > h_lo) & (y_hit < h_hi)
        tread = ok & ~riser
        block = out[sub]
        block[riser] = LABEL_VERTICAL
        block[tread & (block != 0)] = LABEL_HORIZONTAL
        out[sub] = block
    if model is not None and cfg.flight_extend_steps >= 0:
        faces_x = np.concatenate([f.dx for f in faces if f.k_a is not None])
        x_lo, x_hi = (float(v) for v in percentiles(faces_x, [2.0, 98.0]))
        out = _render_flight(points, out, seg_img, planes, rot, camera_height_m, model,
                             flight_h, (x_lo, x_hi), cfg)
    return out


def _render_flight(
    points: NDArray[np.float32], labels: NDArray[np.uint8], seg_img: NDArray[np.int32],
    planes: list[Plane], rot: NDArray[np.float32], camera_height_m: float,
    model: tuple[float, float, float], step_h: NDArray[np.float64],
    x_range: tuple[float, float], cfg: RiserConfig,
) -> NDArray[np.uint8]:
    """Every ray within the flight's width cast against the whole flight, treads and risers,
    its top tread a landing; where the point lies where the ray meets the flight (within
    ``flight_depth_tolerance_at_1m_m`` times its squared depth in metres, at most
    ``flight_depth_tolerance_m``: stereo's error grows with the squared depth), its label is
    the surface it meets there. Far up a flight a tread and its riser take a few rows each and
    stereo smears them into one slope: their points still lie on the flight, and the flight
    says which rows are which. The flight goes on a step at a time beyond its highest level (up
    to ``flight_extend_steps``) while more points lie on it that way than with a landing. A
    pixel of an upright plane that the voting found (a riser, a nosing's face) keeps it unless
    its point lies nearer the flight than that plane."""
    flat = points.reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        x = flat @ rot[0]
        cand = np.flatnonzero(np.isfinite(x) & (x >= x_range[0]) & (x <= x_range[1]))
    p = flat[cand].astype(np.float64)
    r = rot.astype(np.float64)
    body = (p @ r[0], p @ r[1], p @ r[2], np.ascontiguousarray(p[:, 2]))
    # A pixel of an upright plane found by the voting keeps it unless the flight is nearer.
    seg = seg_img.reshape(-1)[cand]
    upright = (labels.reshape(-1)[cand] == LABEL_VERTICAL) & (seg >= 0)
    kept = np.full(len(cand), np.inf)
    if upright.any():
        normals = np.array([pl.normal for pl in planes])[seg[upright]]
        offsets = np.array([pl.offset for pl in planes])[seg[upright]]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = -offsets / np.einsum("ij,ij->i", normals, p[upright])
        kept[upright] = np.abs(t - 1.0) * p[upright, 2]
    rise = float(np.mean(np.diff(step_h)))
    on, cls, res = _cast_flight(body, camera_height_m, model, step_h, cfg)
    for extra in range(1, cfg.flight_extend_steps + 1):
        heights = np.append(step_h, step_h[-1] + rise * np.arange(1, extra + 1))
        on_x, cls_x, res_x = _cast_flight(body, camera_height_m, model, heights, cfg)
        if on_x.sum() <= on.sum():
            break
        on, cls, res = on_x, cls_x, res_x
    on &= res < kept
    out = labels.copy()
    out.reshape(-1)[cand[on]] = cls[on]
    return out


def _cast_flight(
    body: tuple[NDArray[np.float64], ...], camera_height_m: float,
    model: tuple[float, float, float], heights: NDArray[np.float64], cfg: RiserConfig,
) -> tuple[NDArray[np.bool_], NDArray[np.uint8], NDArray[np.float64]]:
    """The rays of points (``body``: their x, y, z in the body frame and their camera depth)
    cast against the flight of treads at ``heights`` (the last a landing): which points lie
    where their ray meets it, the class of the surface met and how far the point is from it
    along the ray (inf: the ray misses)."""
    z0, run, slope = model
    dx, dy, dz, depth = body
    return _kernels.cast_flight(
        dx, dy, dz, depth, camera_height_m, z0, run, slope,
        np.ascontiguousarray(heights, dtype=np.float64), cfg.flight_depth_tolerance_at_1m_m,
        cfg.flight_depth_tolerance_m, LABEL_HORIZONTAL, LABEL_VERTICAL,
    )


@dataclass(frozen=True)
class _Face:
    """Where two levels meet in the image: the riser between them, fitted from the pixels of
    the gap (``fit``: z = offset + slope x in the body frame), and where to render it."""

    a: int
    b: int
    h_a: float
    h_b: float
    k_a: int | None  # A's step in a regular flight
    n_steps: int  # steps from A to B in the flight (0: not both of it)
    across: bool  # B two steps above A, the step between of no level (rendered by the model)
    cols: NDArray[np.int64]
    lo_row: NDArray[np.int64]
    hi_row: NDArray[np.int64]
    r_lo: int
    r_hi: int
    fit: tuple[float, float]
    dx: NDArray[np.float32]
    dz: NDArray[np.float32]


def _flight_faces(faces: list[_Face], cfg: RiserConfig) -> tuple[float, float, float] | None:
    """The risers of a regular flight as one model, ``z = z0 + run * k + slope * x`` for the
    face under step k: parallel and evenly spaced, fitted to the gap pixels of every pair of
    adjacent steps (refitted without those beyond 2.5 MADs, at least 1 cm).

    Every face's own fit must lie within ``flight_face_tolerance_m`` of the model's, but one:
    one face was 16-22 cm off on half the simulated flights (one fitted between two true
    faces), and then the model is fitted again without it. None where fewer than
    ``flight_min_faces`` faces agree (two always do; three steps 0.6 and 1.0 m apart at equal
    rises are no flight: their middle face is 14 cm off the model of all three) or the run
    does not climb away from the walker."""
    single = [f for f in faces if f.n_steps == 1 and f.k_a is not None]
    model = _faces_model(single)
    if model is None:
        return None
    off = _faces_off(single, model)  # (a model has two faces or more)
    worst = int(np.argmax(off))
    if off[worst] > cfg.flight_face_tolerance_m:
        single = single[:worst] + single[worst + 1:]
        model = _faces_model(single)
        if model is None or np.any(_faces_off(single, model) > cfg.flight_face_tolerance_m):
            return None
    if len({f.k_a for f in single}) < cfg.flight_min_faces:
        return None
    return model


def _faces_model(single: list[_Face]) -> tuple[float, float, float] | None:
    """The least-squares flight of faces (at least two steps), or None if it does not climb."""
    if len({f.k_a for f in single}) < 2:
        return None
    k = np.concatenate([np.full(len(f.dx), (f.k_a or 0) + 1.0) for f in single])
    x = np.concatenate([f.dx for f in single]).astype(np.float64)
    z = np.concatenate([f.dz for f in single]).astype(np.float64)
    coef = _robust_lstsq(np.stack([np.ones_like(x), k, x], axis=1), z)
    z0, run, slope = float(coef[0]), float(coef[1]), float(coef[2])
    return (z0, run, slope) if run > 0.05 else None


def _faces_off(single: list[_Face], model: tuple[float, float, float]) -> NDArray[np.float64]:
    """How far each face's own fit lies from where the model puts it, at its median x."""
    z0, run, slope = model
    off = []
    for f in single:
        x_mid = median(f.dx)
        own = f.fit[0] + f.fit[1] * x_mid
        off.append(abs(own - (z0 + run * ((f.k_a or 0) + 1) + slope * x_mid)))
    return np.array(off)


def _flight_levels(
    level_h: NDArray[np.float64], heights: NDArray[np.float32], cfg: RiserConfig,
) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
    """The levels as the treads of one regular flight, or None where they are not one.

    A flight's rises are equal (building codes allow a few millimetres between them), so its
    treads' heights are ``h0 + k * rise``. Three metres away a tread takes points of the risers
    above and below it and can come out as two levels 5-9 cm apart (which would meet as a false
    riser across the tread), two far treads can come out as one, and every level's height is
    off by a few centimetres, which moves every rendered riser row. The levels' points tell the
    rise better than their medians: it is the period in which the heights of all of them
    (ground included) cohere best, and h0 its phase. The levels within 0.4 of a rise of a
    step are that step's; they are a flight when ``flight_min_steps`` steps, with never two
    missing in a row, have a level within ``flight_tolerance_m`` of their height.

    Returns each level's step (-1: not of the flight) and each step's height, indexed by step.
    """
    if len(level_h) < cfg.flight_min_steps:
        return None
    rises = np.arange(cfg.flight_rise_m[0], cfg.flight_rise_m[1] + 1e-9, 0.002)
    h = heights[np.isfinite(heights)].astype(np.float64)
    if len(h) == 0:
        return None
    # (over a 2 mm histogram of the heights: tens of thousands of points, a few hundred bins)
    lo = float(h.min())
    counts = np.bincount(((h - lo) / 0.002).astype(np.int64))
    centres = lo + 0.002 * (np.arange(len(counts)) + 0.5)
    phasor = np.exp(2j * np.pi * centres[None, :] / rises[:, None]) @ counts / len(h)
    best = int(np.argmax(np.abs(phasor)))
    rise = float(rises[best])
    h0 = float(np.angle(phasor[best])) / (2 * np.pi) * rise
    k = np.round((level_h - h0) / rise).astype(np.int64)
    d = np.abs(level_h - h0 - k * rise)
    fitted = d <= cfg.flight_tolerance_m
    # The longest run of fitted steps with no two missing in a row.
    ks = np.unique(k[fitted])
    runs = np.split(ks, np.flatnonzero(np.diff(ks) > 2) + 1)
    run = max(runs, key=len)
    if len(run) < cfg.flight_min_steps:
        return None
    k_lo, k_hi = int(run[0]), int(run[-1])
    near = d <= 0.4 * rise
    # The flight goes on through levels near a step beyond the fitted ones (one step may be
    # missing: its faces are rendered across it).
    near_k = set(k[near].tolist())
    while (k_hi + 1) in near_k or (k_hi + 2) in near_k:
        k_hi += 1 if (k_hi + 1) in near_k else 2
    while (k_lo - 1) in near_k or (k_lo - 2) in near_k:
        k_lo -= 1 if (k_lo - 1) in near_k else 2
    step = np.where(near & (k >= k_lo) & (k <= k_hi), k - k_lo, -1).astype(np.int64)
    step_h = (h0 + rise * np.arange(k_lo, k_hi + 1)).astype(np.float64)
    return step, step_h


def _robust_lstsq(design: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least squares of ``design @ coef = z``, refitted without the rows beyond 2.5 MADs of the
    first fit (at least 1 cm) where at least three rows and some spread in the last column
    remain."""
    coef = np.linalg.lstsq(design, z, rcond=None)[0]
    res = z - design @ coef
    mad = 1.4826 * median(np.abs(res - median(res)))
    keep = np.abs(res) <= max(2.5 * mad, 0.01)
    if keep.sum() >= 3 and not keep.all() and np.ptp(design[keep, -1]) >= 1e-3:
        coef = np.linalg.lstsq(design[keep], z[keep], rcond=None)[0]
    return np.asarray(coef, dtype=np.float64)


def _robust_line(x: NDArray[np.floating], z: NDArray[np.floating]) -> tuple[float, float] | None:
    """``z = a + b x`` by :func:`_robust_lstsq`; None for fewer than three points or no spread
    in x."""
    ok = np.isfinite(x) & np.isfinite(z)
    xs = np.asarray(x[ok], dtype=np.float64)
    zs = np.asarray(z[ok], dtype=np.float64)
    if len(xs) < 3 or np.ptp(xs) < 1e-3:
        return None
    a, b = _robust_lstsq(np.stack([np.ones_like(xs), xs], axis=1), zs)
    return float(a), float(b)


def plateau_risers(
    points: NDArray[np.float32], seg_img: NDArray[np.int32], planes: list[Plane],
    labels: NDArray[np.uint8], rotation: NDArray[np.float64], fy: float, cfg: RiserConfig,
) -> NDArray[np.uint8]:
    """The labels with risers found inside levels fitted tilted.

    Three metres away or more a tread and the riser above it fall into the same cells and are
    fitted as one plane 15-45° from level, which the clustering still calls a level (or, fitted
    45-60° from level, an upright): no two levels meet there for :func:`render_risers`. The
    points keep the shape, though: down a column, inverse depth climbs steadily along a tread
    and stays nearly constant on a face facing the walker (each slope is exact: see
    ``_kernels.plateau_risers``). Inside such a plane only, runs of rows with a riser's slope,
    between a step's rise, become riser, and the rest of such an upright plane tread; level
    ground, whose planes are level, and walls, whose planes are upright, are never searched.
    """
    if not cfg.enabled or not cfg.plateau_enabled or not planes:
        return labels
    # (tables one longer: pixels of no segment, -1, read the last entry, False)
    tilted = np.array([p.cls == LABEL_HORIZONTAL and p.tilt_deg >= cfg.plateau_min_tilt_deg
                       for p in planes] + [False])
    slumped = np.array([p.cls == LABEL_VERTICAL and p.tilt_deg <= cfg.plateau_upright_max_deg
                        for p in planes] + [False])
    out = labels.copy()
    # An upright plane fitted far from upright is searched as a level where the search
    # reaches (plateau_min_below_camera_m below the camera, nearer than plateau_max_depth_m):
    # its riser rows are found again below, the rest is tread.
    idx = np.flatnonzero(slumped[seg_img] & (labels == LABEL_VERTICAL))
    if len(idx):
        p = gather(points, idx)  # only those pixels: the whole cloud is 77k points
        with np.errstate(invalid="ignore"):
            reached = ((p[:, 2] <= cfg.plateau_max_depth_m)
                       & (p @ rotation[1].astype(np.float32) < -cfg.plateau_min_below_camera_m))
        out.reshape(-1)[idx[reached]] = LABEL_HORIZONTAL
    suspicious = (tilted | slumped)[seg_img] & (out == LABEL_HORIZONTAL)
    if not suspicious.any():
        return out
    scale = seg_img.shape[1] / 320.0
    _kernels.plateau_risers(
        points, suspicious, out, np.ascontiguousarray(rotation[1], dtype=np.float64),
        np.ascontiguousarray(rotation[2], dtype=np.float64), float(fy),
        max(1, round(cfg.plateau_half_window_px * scale)), cfg.plateau_tolerance,
        max(1, round(cfg.plateau_min_rows * scale)), max(1, round(cfg.plateau_context_px * scale)),
        cfg.min_rise_m, cfg.max_rise_m, LABEL_VERTICAL, cfg.plateau_max_depth_m,
        cfg.plateau_min_below_camera_m,
    )
    return out
