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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
from wearaid.planes import _kernels
from wearaid.planes.config import RiserConfig

if TYPE_CHECKING:
    from wearaid.planes.detector import Plane


@dataclass(frozen=True)
class Riser:
    """One rendered riser: ``z = offset_m + slope * x`` in the body frame, between heights."""

    lower_id: int
    upper_id: int
    offset_m: float
    slope: float
    bottom_m: float
    top_m: float
    columns: int
    pixels: int


def render_risers(
    points: NDArray[np.float32], seg_img: NDArray[np.int32], planes: list[Plane],
    labels: NDArray[np.uint8], rotation: NDArray[np.float64], camera_height_m: float,
    cfg: RiserConfig,
) -> tuple[NDArray[np.uint8], list[Riser]]:
    """The labels with the risers between adjacent levels rendered in, and those risers."""
    if not cfg.enabled or not np.isfinite(camera_height_m):
        return labels, []
    height, width = seg_img.shape
    scale = width / 320.0
    level = [p for p in planes if p.cls == LABEL_HORIZONTAL and p.n_points >= cfg.min_level_points]
    if len(level) < 2:
        return labels, []
    top, bottom = _kernels.column_extents(np.ascontiguousarray(seg_img, dtype=np.int32),
                                          len(planes))
    # Body-frame coordinates of every pixel's point (NaN where unknown).
    rot = rotation.astype(np.float32)
    bx = points @ rot[0]
    by = points @ rot[1]
    bz = points @ rot[2]
    max_gap = cfg.max_gap_px * scale
    margin = round(cfg.margin_px * scale)
    min_cols = round(cfg.min_columns * scale)
    # A level's height is the median of its points' (a centroid or a least-squares fit is
    # pulled toward the other level by the smeared riser points the level took).
    level_height = {lv.id: float(np.nanmedian(by[seg_img == lv.id])) + camera_height_m
                    for lv in level}
    level_ids = np.array([lv.id for lv in level])
    level_h = np.array([level_height[lv.id] for lv in level])
    out = labels.copy()
    risers: list[Riser] = []
    for a in level:
        for b in level:
            rise = level_height[b.id] - level_height[a.id]
            if not (cfg.min_rise_m <= rise <= cfg.max_rise_m):
                continue
            # Columns where B's lowest pixel is just above A's highest.
            gap = top[a.id] - bottom[b.id]
            cols = np.flatnonzero((bottom[b.id] >= 0) & (top[a.id] < height) & (gap > 0)
                                  & (gap <= max_gap))
            if len(cols) < min_cols:
                continue
            lo_row, hi_row = bottom[b.id, cols], top[a.id, cols]
            # Nothing level between them in those columns.
            others = np.flatnonzero((level_ids != a.id) & (level_ids != b.id)
                                    & (level_h > level_height[a.id] - 0.02)
                                    & (level_h < level_height[b.id] + 0.02))
            if len(others):
                o_top = top[level_ids[others]][:, cols]
                between = np.any((o_top > lo_row) & (o_top < hi_row), axis=0)
                cols, lo_row, hi_row = cols[~between], lo_row[~between], hi_row[~between]
                if len(cols) < min_cols:
                    continue
            # Work on the rows around the gaps only: the window the rendering may relabel.
            r_lo = max(int(lo_row.min()) - margin, 0)
            r_hi = min(int(hi_row.max()) + margin, height - 1) + 1
            rows = np.arange(r_lo, r_hi)[:, None]
            sub = (slice(r_lo, r_hi), cols)
            dx, dy, dz = bx[sub], by[sub], bz[sub]
            band = (rows >= lo_row[None, :]) & (rows <= hi_row[None, :])
            known = band & np.isfinite(dz)
            if int(known.any(axis=0).sum()) < min_cols:
                continue
            fit = _robust_line(dx[known], dz[known])
            if fit is None:
                continue
            offset, slope = fit
            h_a, h_b = level_height[a.id], level_height[b.id]
            # Render: each ray against the face z = offset + slope x, in a band around the gap.
            win = (rows >= (lo_row - margin)[None, :]) & (rows <= (hi_row + margin)[None, :])
            with np.errstate(invalid="ignore", divide="ignore"):
                t = offset / (dz - slope * dx)
                y_hit = camera_height_m + t * dy  # the ray leaves the camera at cam_h
            seg_c = seg_img[sub]
            free = (seg_c == a.id) | (seg_c == b.id) | (seg_c < 0)
            ok = win & free & np.isfinite(y_hit) & (t > 0)
            riser = ok & (y_hit > h_a) & (y_hit < h_b)
            tread = ok & ~riser
            block = out[sub]
            block[riser] = LABEL_VERTICAL
            block[tread & (block != 0)] = LABEL_HORIZONTAL
            out[sub] = block
            risers.append(Riser(a.id, b.id, float(offset), float(slope), h_a, h_b,
                                len(cols), int(riser.sum())))
    return out, risers


def _robust_line(x: NDArray[np.floating], z: NDArray[np.floating]) -> tuple[float, float] | None:
    """``z = a + b x`` by least squares, refitted without the points beyond 2.5 MADs of the
    first fit (at least 1 cm); None for fewer than three points or no spread in x."""
    ok = np.isfinite(x) & np.isfinite(z)
    xs = np.asarray(x[ok], dtype=np.float64)
    zs = np.asarray(z[ok], dtype=np.float64)
    if len(xs) < 3 or np.ptp(xs) < 1e-3:
        return None
    a, b = _line(xs, zs)
    res = zs - (a + b * xs)
    mad = 1.4826 * float(np.median(np.abs(res - np.median(res))))
    keep = np.abs(res) <= max(2.5 * mad, 0.01)
    if keep.sum() >= 3 and not keep.all() and np.ptp(xs[keep]) >= 1e-3:
        a, b = _line(xs[keep], zs[keep])
    return a, b


def _line(x: NDArray[np.float64], z: NDArray[np.float64]) -> tuple[float, float]:
    design = np.stack([np.ones_like(x), x], axis=1)
    coef = np.linalg.lstsq(design, z, rcond=None)[0]
    return float(coef[0]), float(coef[1])
