"""The planar step detector: an organized cloud in, a piecewise planar model out.

1. RANSAC + SVD plane fits in cells of the organized cloud, up to two per cell
   (:mod:`wearaid.planes.voxels`).
2. Tensor voting among the voxel centroids (:mod:`wearaid.planes.tensor_voting`); skipped by
   the ``ransac`` method, the seed's baseline.
3. The up vector: the IMU's, or estimated from the data (the dominant horizontal plane), then
   refined by mean shift over the nearly-level voxel normals (which also removes IMU noise).
4. Hough voting on the angle to up (horizontal / vertical / other), then on offset within each
   orientation (height for horizontal voxels; azimuth, then offset along the horizontal normal
   for vertical ones), each voxel voting with a Gaussian as wide as its depth-dependent noise.
5. Every point of the cloud joins the nearest plane among those of its cell and the eight
   around it, within a depth-dependent distance; the planes are refitted from their points
   and split into connected image segments. This per-point step is what the seed lacked: a
   voxel straddling a step's edge no longer drags all its points to one class.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_NONE, LABEL_OTHER, LABEL_VERTICAL
from wearaid.errors import DataError
from wearaid.planes import _kernels
from wearaid.planes.arrays import gather, median, percentiles
from wearaid.planes.config import ClusterConfig, PlanesConfig
from wearaid.planes.flight_bands import label_far_flight_bands
from wearaid.planes.geometry import body_rotation, to_body, unit, up_from_pitch, valid_points
from wearaid.planes.risers import plateau_risers, render_risers
from wearaid.planes.tensor_voting import tensor_vote
from wearaid.planes.voxels import (
    VoxelFits,
    cell_size_px,
    fit_voxels,
    plane_from_abc,
    solve_sums,
    solve_sums_upright,
)

#: Plane classes, the same codes as the per-pixel labels.
HORIZONTAL, VERTICAL, OTHER = LABEL_HORIZONTAL, LABEL_VERTICAL, LABEL_OTHER


@dataclass(frozen=True)
class Plane:
    """One connected planar segment.

    Attributes
    ----------
    id : index of this plane in ``PlanarModel.planes`` and value in ``PlanarModel.plane_ids``
    normal : (3,) float64, unit normal in the camera frame, facing the camera
    offset : d of the plane ``normal · x + d = 0`` (camera frame, metres)
    cls : HORIZONTAL, VERTICAL or OTHER
    n_points : points assigned to it
    centroid_body : (3,) float64, mean point in the body frame
    extent_min_body, extent_max_body : (3,) float64, bounding box of its points in the body frame
    area_m2 : surface area covered by its points
    height_m : height of its centroid above the ground plane (body y)
    tilt_deg : angle between its normal and up
    """

    id: int
    normal: NDArray[np.float64]
    offset: float
    cls: int
    n_points: int
    centroid_body: NDArray[np.float64]
    extent_min_body: NDArray[np.float64]
    extent_max_body: NDArray[np.float64]
    area_m2: float
    height_m: float
    tilt_deg: float


@dataclass(frozen=True)
class PlanarModel:
    """The piecewise planar model of one frame.

    Attributes
    ----------
    planes : the connected planar segments
    plane_ids : (H, W) int32, plane of each pixel, -1 where none
    labels : (H, W) uint8, class of each pixel (LABEL_* of wearaid.capture.base)
    up : (3,) float64, the up vector used, camera frame
    up_source : "imu" or "estimated"
    camera_height_m : height of the camera above the ground plane (nan if none was found)
    ground_id : id of the ground plane, or -1
    body_rotation : (3, 3) float64, rows = body axes in the camera frame
    timings_ms : normals, tensor_voting, clustering
    far_flight : (H, W) bool, the pixels whose classes a far flight's bands in the image gave
        (``planes.flight_bands``); None where no image was given
    """

    planes: list[Plane]
    plane_ids: NDArray[np.int32]
    labels: NDArray[np.uint8]
    up: NDArray[np.float64]
    up_source: str
    camera_height_m: float
    ground_id: int
    body_rotation: NDArray[np.float64]
    timings_ms: dict[str, float] = field(default_factory=dict)
    far_flight: NDArray[np.bool_] | None = None

    def mask(self, plane_id: int) -> NDArray[np.bool_]:
        """(H, W) bool inlier mask of one plane."""
        return np.asarray(self.plane_ids == plane_id, dtype=bool)


# ----------------------------------------------------------------------------- up vector


def _mean_shift_up(
    up: NDArray[np.float64], normals: NDArray[np.float64], weights: NDArray[np.float64],
    radii_deg: tuple[float, ...],
) -> NDArray[np.float64]:
    """Move ``up`` to the weighted mean of the normals within each radius in turn."""
    for radius in radii_deg:
        for _ in range(3):
            cosang = normals @ up
            near = np.abs(cosang) >= np.cos(np.radians(radius))
            if not np.any(near):
                break
            signed = normals[near] * np.sign(cosang[near])[:, None]
            mean = (signed * weights[near, None]).sum(axis=0)
            norm = np.linalg.norm(mean)
            if norm < 1e-9:
                break
            up = mean / norm
    return up


def estimate_up(
    normals: NDArray[np.float64], weights: NDArray[np.float64], prior: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The normal of the dominant roughly-level surface, from a prior within about 35 degrees."""
    return _mean_shift_up(prior, normals, weights, (35.0, 20.0, 10.0))


# ----------------------------------------------------------------------------- Hough on offset


def _offset_peaks(
    values: NDArray[np.float64], sigmas: NDArray[np.float64], weights: NDArray[np.float64],
    cfg: ClusterConfig, min_weight: float, separation_m: float | None = None,
) -> NDArray[np.float64]:
    """Modes of the Gaussian-kernel vote density of ``values`` (Hough on offset), at least
    ``separation_m`` apart (default ``cfg.min_plane_separation_m``)."""
    sep = cfg.min_plane_separation_m if separation_m is None else separation_m
    if len(values) == 0:
        return np.zeros(0)
    lo, hi = values.min() - 3 * sigmas.max(), values.max() + 3 * sigmas.max()
    grid = np.arange(lo, hi + cfg.offset_bin_m, cfg.offset_bin_m)
    if len(grid) > 4000:  # a pathological spread: coarsen rather than blow up
        grid = np.linspace(lo, hi, 4000)
    # Normalised kernels: a precise voxel votes a sharp, tall peak; a noisy far one a low bump
    # (binned per class of similar width, each class blurred with its kernel: compiled).
    step = grid[1] - grid[0] if len(grid) > 1 else cfg.offset_bin_m
    density = _kernels.offset_density(values, sigmas, weights, float(grid[0]), float(step),
                                      len(grid))
    # Local maxima, strongest first, suppressed within the minimum plane separation; a peak
    # must collect enough votes within one separation (or 2.5 sigma) of it.
    is_max = np.r_[False, (density[1:-1] >= density[:-2]) & (density[1:-1] > density[2:]), False]
    cand = np.flatnonzero(is_max)
    cand = cand[np.argsort(-density[cand])][: cfg.max_offset_peaks]
    peaks: NDArray[np.float64] = _kernels.offset_peaks_from_density(
        grid, density, cand.astype(np.int64), values, sigmas, weights, sep, min_weight)
    return peaks


def _assign_to_peaks(
    values: NDArray[np.float64], sigmas: NDArray[np.float64], peaks: NDArray[np.float64]
) -> NDArray[np.int64]:
    """Index of the nearest peak within 2.5 sigma for each value, -1 where none."""
    if len(peaks) == 0:
        return np.full(len(values), -1, dtype=np.int64)
    dist = np.abs(values[:, None] - peaks[None, :])
    best = np.argmin(dist, axis=1)
    ok = dist[np.arange(len(values)), best] <= 2.5 * sigmas
    return np.where(ok, best, -1).astype(np.int64)


def _azimuth_peaks(
    azimuth_deg: NDArray[np.float64], weights: NDArray[np.float64], cfg: ClusterConfig,
    min_weight: float,
) -> NDArray[np.float64]:
    """Peaks of the circular (period 180 deg) histogram of vertical normals' azimuths."""
    n_bins = max(1, round(180.0 / cfg.azimuth_bin_deg))
    hist = np.bincount(
        (azimuth_deg / 180.0 * n_bins).astype(np.int64) % n_bins, weights=weights,
        minlength=n_bins,
    )
    kernel = np.array([0.25, 0.5, 1.0, 0.5, 0.25])
    padded = np.concatenate([hist[-2:], hist, hist[:2]])
    smooth = np.convolve(padded, kernel, mode="same")[2:-2]
    # Circular local maxima, strongest first.
    is_max = (smooth > 0) & (smooth >= np.roll(smooth, 1)) & (smooth >= np.roll(smooth, -1))
    order = np.flatnonzero(is_max)
    order = order[np.argsort(-smooth[order])][: cfg.max_offset_peaks]
    peaks: list[float] = []
    for idx in order:
        pos = (idx + 0.5) * 180.0 / n_bins
        if all(_axis_diff(pos, p) >= cfg.azimuth_window_deg for p in peaks):
            near = _axis_diff(azimuth_deg, pos) <= cfg.azimuth_window_deg
            if weights[near].sum() >= min_weight:
                peaks.append(pos)
    return np.array(peaks)


def _axis_diff(a: NDArray[np.float64] | float, b: float) -> NDArray[np.float64]:
    d = np.abs(np.asarray(a, dtype=np.float64) - b) % 180.0
    out: NDArray[np.float64] = np.minimum(d, 180.0 - d)
    return out


# ----------------------------------------------------------------------------- clustering


@dataclass(frozen=True)
class _VoxelClusters:
    cls: NDArray[np.int64]  # (V,) class per voxel (LABEL_*; LABEL_NONE for unknown)
    plane: NDArray[np.int64]  # (V,) plane cluster per voxel, -1 none
    n_planes: int
    angle_peaks: NDArray[np.float64]  # the orientation clusters, degrees from level
    n_level: int = 0  # planes 0..n_level-1 are the level ones, the rest upright


def _angle_to_up(normals: NDArray[np.float64], up: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle in degrees between each normal's axis and up, in [0, 90]."""
    angle: NDArray[np.float64] = np.degrees(np.arccos(np.clip(np.abs(normals @ up), 0.0, 1.0)))
    return angle


def _angle_histogram(
    angle_deg: NDArray[np.float64], weights: NDArray[np.float64], cfg: ClusterConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The bins' centres and the smoothed, weighted histogram of the angles to up."""
    n_bins = max(1, round(90.0 / cfg.angle_bin_deg))
    hist = np.bincount(np.minimum((angle_deg / 90.0 * n_bins).astype(np.int64), n_bins - 1),
                       weights=weights, minlength=n_bins)
    width = max(1.0, 2.0 / cfg.angle_bin_deg)
    taps = np.arange(-3 * int(width), 3 * int(width) + 1)
    kernel = np.exp(-0.5 * (taps / width) ** 2)
    # Reflect at 0 and 90 degrees: the angle of an axis folds there.
    pad = len(taps) // 2
    padded = np.concatenate([hist[pad:0:-1], hist, hist[-2 : -pad - 2 : -1]])
    smooth = np.asarray(np.convolve(padded, kernel, mode="same")[pad : pad + n_bins],
                        dtype=np.float64)
    centres = np.asarray((np.arange(n_bins) + 0.5) * 90.0 / n_bins, dtype=np.float64)
    return centres, smooth


def _angle_peaks(
    angle_deg: NDArray[np.float64], weights: NDArray[np.float64], cfg: ClusterConfig
) -> NDArray[np.float64]:
    """Hough voting on the angle to up: the orientation clusters' angles, ascending.

    The level and upright peaks are looked for near 0 and 90 degrees; a third, tilted cluster
    (a steep ramp, a sloped roof) is kept only where it gathers a real share of the votes.
    """
    centres, smooth = _angle_histogram(angle_deg, weights, cfg)
    return _histogram_peaks(centres, smooth, angle_deg, weights, cfg)


def _histogram_peaks(
    centres: NDArray[np.float64], smooth: NDArray[np.float64], angle_deg: NDArray[np.float64],
    weights: NDArray[np.float64], cfg: ClusterConfig,
) -> NDArray[np.float64]:
    """:func:`_angle_peaks` of an angle histogram already made (by :func:`_angle_histogram`)."""
    n_bins = len(centres)
    total = float(weights.sum())
    peaks: list[float] = []
    level = centres <= cfg.horizontal_max_deg
    upright = centres >= cfg.vertical_min_deg
    for zone in (level, upright):
        if np.any(zone) and smooth[zone].max() > 0:
            peaks.append(float(centres[zone][np.argmax(smooth[zone])]))
    tilted = ~level & ~upright
    if np.any(tilted):
        idx = int(np.argmax(np.where(tilted, smooth, -1.0)))
        is_local_max = smooth[idx] >= smooth[max(idx - 1, 0)] and smooth[idx] >= smooth[
            min(idx + 1, n_bins - 1)]
        near = np.abs(angle_deg - centres[idx]) <= cfg.azimuth_window_deg
        if is_local_max and total > 0 and weights[near].sum() >= cfg.tilted_min_share * total:
            peaks.append(float(centres[idx]))
    return np.array(sorted(peaks))


def _fitted_tilt_only(
    peaks: NDArray[np.float64], fits: VoxelFits, up: NDArray[np.float64], cfg: ClusterConfig
) -> NDArray[np.float64]:
    """The voted orientation clusters less a tilted one that the voxels' own fits do not have.

    Voting refines orientations; it may not invent one. A flight of stairs 2-3 m away, whose
    cells each straddle a tread and a riser, is voted into one 30 degree slope although its
    fitted normals lie anywhere from level to upright; a real slope is tilted in its own fits.
    """
    def tilted(angle: NDArray[np.float64]) -> NDArray[np.bool_]:
        between: NDArray[np.bool_] = ((angle > cfg.horizontal_max_deg)
                                      & (angle < cfg.vertical_min_deg))
        return between

    if not np.any(tilted(peaks)):
        return peaks
    own = fits.is_stick
    angle, weight = _angle_to_up(fits.normals[own], up), fits.counts[own].astype(np.float64)
    centres, smooth = _angle_histogram(angle, weight, cfg)
    fitted = _histogram_peaks(centres, smooth, angle, weight, cfg)
    # Its own tilted peak must stand clear of the valley between it and the level (and the
    # upright) peak: a flight's straddling cells fall away from level without a second hump.
    at = np.searchsorted(centres, fitted)  # the peaks are bin centres
    others = at[~tilted(fitted)]

    def stands_clear(i: int) -> bool:
        return all(smooth[i] >= cfg.tilted_prominence * smooth[min(i, j):max(i, j) + 1].min()
                   for j in others)

    fitted_tilt = [float(centres[i]) for i in at[tilted(fitted)] if stands_clear(int(i))]
    keep = ~tilted(peaks) | np.array(
        [any(abs(t - p) <= cfg.azimuth_window_deg for t in fitted_tilt) for p in peaks]
    )
    kept: NDArray[np.float64] = peaks[keep]
    return kept


def _fitted_class(
    normals: NDArray[np.float64], rotation: NDArray[np.float64], peaks: NDArray[np.float64],
    cfg: ClusterConfig, below_walker: Callable[[NDArray[np.int64]], NDArray[np.bool_]],
) -> NDArray[np.int64]:
    """The class of fitted planes (or of voxels of the tilted cluster) by their normals, in the
    body frame ``rotation`` (:func:`body_rotation` of the up vector): that
    of the zone the tilt lies in (level within ``horizontal_max_deg``, upright beyond
    ``vertical_min_deg``); between the zones, level where the surface descends away from the
    walker below the walker's level (``below_walker`` of their indices: the centroid a step's
    rise below the expected ground), up to ``downhill_level_max_deg``; else the nearest
    orientation cluster's.

    Looking down a flight with the eyepiece pitched 40° (or carried 1.85 m up), its treads fill
    the view and stereo smears each nosing's drop into them: the voxels vote a tilted cluster
    (21°) and the planes fitted to its points lie 15-18° (or 24°) from level; joining the nearest
    cluster made them all 'other' (stairs_down_5 at 6.5 s, 0.463 / 0.255 of its points wrong).
    From above, a flight down shows only its treads (its risers face away), and no walkway
    slopes down 20° or more: level. A real slope rising ahead keeps the tilted cluster's class,
    and so does a plane fitted across a flight up's treads and risers far ahead (above the
    walker), whose tilt may lean either way (stairs_up_6 5 m ahead: a false obstacle when it
    was taken as level).
    """
    up, ahead = rotation[1], rotation[2]
    tilt = _angle_to_up(normals, up)
    cls = np.where(tilt <= cfg.horizontal_max_deg, HORIZONTAL,
                   np.where(tilt >= cfg.vertical_min_deg, VERTICAL, OTHER))
    between = np.flatnonzero(cls == OTHER)
    if len(between):
        by_peak = _class_by_peaks(tilt[between], peaks, cfg)
        # (normals face the camera; the upward one of a surface descending ahead leans forward)
        n = normals[between]
        upward = n * np.sign(n @ up)[:, None]
        descends = (upward @ ahead > 0) & (tilt[between] <= cfg.downhill_level_max_deg)
        if descends.any():
            descends[descends] = below_walker(between[descends])
        cls[between] = np.where(descends, HORIZONTAL, by_peak)
    return cls


def _class_by_peaks(
    angle_deg: NDArray[np.float64], peaks: NDArray[np.float64], cfg: ClusterConfig
) -> NDArray[np.int64]:
    """Each angle joins its nearest orientation cluster; the cluster's angle gives the class."""
    if len(peaks) == 0:
        return np.where(angle_deg <= cfg.horizontal_max_deg, HORIZONTAL,
                        np.where(angle_deg >= cfg.vertical_min_deg, VERTICAL, OTHER))
    nearest = peaks[np.argmin(np.abs(angle_deg[:, None] - peaks[None, :]), axis=1)]
    # A level or upright plane keeps its class where the voxels voted no peak in its zone.
    if not np.any(peaks >= cfg.vertical_min_deg):
        nearest = np.where(angle_deg >= cfg.vertical_min_deg, 90.0, nearest)
    if not np.any(peaks <= cfg.horizontal_max_deg):
        nearest = np.where(angle_deg <= cfg.horizontal_max_deg, 0.0, nearest)
    return np.where(nearest <= cfg.horizontal_max_deg, HORIZONTAL,
                    np.where(nearest >= cfg.vertical_min_deg, VERTICAL, OTHER))


def _cluster_voxels(
    fits: VoxelFits, normals: NDArray[np.float64], usable: NDArray[np.bool_],
    up: NDArray[np.float64], cfg: ClusterConfig, voted: bool = False,
) -> _VoxelClusters:
    n_vox = len(fits.counts)
    angle = _angle_to_up(normals, up)
    weight = fits.counts.astype(np.float64)
    angle_peaks = _angle_peaks(angle[usable], weight[usable], cfg)
    if voted:
        angle_peaks = _fitted_tilt_only(angle_peaks, fits, up, cfg)
    cls = np.full(n_vox, LABEL_NONE, dtype=np.int64)
    cls[usable] = _class_by_peaks(angle[usable], angle_peaks, cfg)
    horiz = cls == HORIZONTAL
    vert = cls == VERTICAL
    depth = np.maximum(fits.centroids[:, 2], 0.1)
    fit_sigma = fits.residual_m / np.sqrt(np.maximum(fits.counts, 1))
    sigma = np.minimum(np.hypot(fit_sigma, cfg.offset_sigma_m * depth**2), cfg.offset_sigma_max_m)
    min_w = float(cfg.min_plane_points)
    plane = np.full(n_vox, -1, dtype=np.int64)
    n_planes = 0

    h_idx = np.flatnonzero(horiz)
    heights = fits.centroids[h_idx] @ up
    peaks = _offset_peaks(heights, sigma[h_idx], weight[h_idx], cfg, min_w)
    which = _assign_to_peaks(heights, sigma[h_idx], peaks)
    plane[h_idx[which >= 0]] = which[which >= 0]
    n_planes += len(peaks)
    n_level = n_planes

    v_idx = np.flatnonzero(vert)
    if len(v_idx):
        e1 = np.cross(up, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(up, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(up, e1)
        nv = normals[v_idx]
        az = np.degrees(np.arctan2(nv @ e2, nv @ e1)) % 180.0
        az_peaks = _azimuth_peaks(az, weight[v_idx], cfg, min_w)
        for pos in az_peaks:
            members = v_idx[_axis_diff(az, pos) <= cfg.azimuth_window_deg]
            members = members[plane[members] < 0]
            if len(members) == 0:
                continue
            direction = np.cos(np.radians(pos)) * e1 + np.sin(np.radians(pos)) * e2
            offs = fits.centroids[members] @ direction
            o_peaks = _offset_peaks(offs, sigma[members], weight[members], cfg, min_w,
                                    cfg.min_upright_separation_m)
            o_which = _assign_to_peaks(offs, sigma[members], o_peaks)
            plane[members[o_which >= 0]] = n_planes + o_which[o_which >= 0]
            n_planes += len(o_peaks)
    return _VoxelClusters(cls=cls, plane=plane, n_planes=n_planes, angle_peaks=angle_peaks,
                          n_level=n_level)


def _cell_candidates(fits: VoxelFits, vox_plane: NDArray[np.int64], n_cand: int) -> (
    NDArray[np.int64]
):
    """(C, n_cand) distinct plane ids of each cell's voxels and its 8 neighbours', -1 padded.

    The cell's own planes come first, then its neighbours' in a fixed order.
    """
    return _kernels.cell_candidates(np.ascontiguousarray(fits.cell_of, dtype=np.int64),
                                    np.ascontiguousarray(vox_plane, dtype=np.int64),
                                    fits.rows, fits.cols, n_cand)


def _level_as_up(
    abc: NDArray[np.float64], up: NDArray[np.float64], anchor: NDArray[np.float64],
    cfg: ClusterConfig, sample: NDArray[np.floating], pitch: bool = True,
    keep_level: bool = False,
) -> NDArray[np.float64]:
    """The normal of a fitted level (inverse-depth plane ``abc`` through ``sample``, (N, 3)
    of its points or voxel centroids) as the new up, unless it is further than
    ``up_correction_max_deg`` from ``anchor``, the frame's first up (the IMU's or the
    estimated one: bounding each pass's correction alone would let the passes add up).

    A strip (a level reaching less than ``up_min_span_m`` in depth) has little leverage on
    pitch, however many points it has: its risers' smear, or stereo's depth bias at its two
    ends, tilts it by degrees (pitched 20°, the ground before curb_down's edge, 2.4-3.0 m
    ahead, put the up 3.7° off an IMU 1.2° off). Within ``up_strip_correction_max_deg`` of
    ``up``, the up it is given, it may finish a longer level's correction (before a step up,
    1.8-2.1 m ahead, an IMU 2.1° off, corrected to 0.9° by the voxels, goes on to 0.55°).
    Beyond it, or where ``pitch`` is False, only the tilt along the strip's length is taken,
    when it is at least ``up_min_span_m`` long: along, a tread or a kerb's strip is metres of
    leverage (the treads before stairs_up_6's walker, 1.2-1.7 m ahead: level within 0.01° of
    gravity across the view, 1.9° off along it, with an IMU rolled 1.7°); across it, the smear
    at its edges tilts it, and that tilt, about the edge, leaks into a roll where the head is
    turned from the edge (stairs_down at 6.1 s, 6° of yaw: 0.8-1.0° of roll).

    With ``keep_level``, a level long enough to correct the pitch by degrees corrects it only
    if at least as many of its points lie on one height along the new up as along ``up``
    (``_level_consensus``): least squares follow whatever joined the ground, a step's far
    level that the offset vote merged into it (curb_up 2.3 m before the kerb, an IMU 1.1° off:
    fitted 4.7° off, then 5.3°). A strip's correction is bounded already.
    """
    normal, _ = plane_from_abc(abc[None, :])
    fitted = normal[0] * np.sign(normal[0] @ up)
    strip = _span(sample[:, 2]) < cfg.up_min_span_m
    if not pitch or (strip and fitted @ up < np.cos(np.radians(cfg.up_strip_correction_max_deg))):
        rotation = body_rotation(up)
        flat = np.asarray(sample, dtype=np.float64) @ rotation[[0, 2]].T  # (N, 2): body x, z
        along = _long_axis(flat)
        if _span(flat @ along) < cfg.up_min_span_m:
            return up
        body = rotation @ fitted
        tilt = np.array([body[0], body[2]])
        tilt = (tilt @ along) * along  # the tilt across the strip stays the given up's
        body = np.array([tilt[0], body[1], tilt[1]])
        fitted = rotation.T @ (body / np.linalg.norm(body))
    if fitted @ anchor < np.cos(np.radians(cfg.up_correction_max_deg)):
        return up
    if keep_level and pitch and not strip and (
            _level_consensus(sample, fitted, cfg) < _level_consensus(sample, up, cfg)):
        return up
    return np.asarray(fitted, dtype=np.float64)


def _long_axis(flat: NDArray[np.float64]) -> NDArray[np.float64]:
    """(2,) unit direction along which the (N, 2) points spread the most."""
    if len(flat) < 3:
        return np.array([1.0, 0.0])
    centred = flat - flat.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)
    return np.asarray(vectors[:, -1], dtype=np.float64)


def _near_ground_up(
    fits: VoxelFits, normals: NDArray[np.float64], usable: NDArray[np.bool_],
    up: NDArray[np.float64], anchor: NDArray[np.float64], cfg: ClusterConfig,
) -> NDArray[np.float64]:
    """A first correction of ``up`` from the near, nearly level voxels at the commonest height.

    Their least-squares sums add up to one plane fit through all their points, at the cost of a
    few voxels: the clustering then starts from a good level and rarely needs a second pass.
    """
    near = usable & (fits.centroids[:, 2] <= cfg.up_near_range_m) & (
        _angle_to_up(normals, up) <= 2 * cfg.up_correction_max_deg
    )
    if near.sum() < 10:
        return up
    heights = fits.centroids[near] @ up
    bins = np.round(heights / cfg.offset_bin_m).astype(np.int64)
    values, counts = np.unique(bins, return_counts=True)
    mode = values[np.argmax(counts)] * cfg.offset_bin_m
    ground = np.flatnonzero(near)[np.abs(heights - mode) <= 2.5 * cfg.min_plane_separation_m]
    if fits.counts[ground].sum() < cfg.up_min_plane_points:
        return up
    abc, ok = solve_sums(fits.sums[ground].sum(axis=0, keepdims=True))
    # In front of a flight the level may be a tread's strip between two risers. (The refinement
    # after clustering leaves a riser's foot out too; these voxels are not yet in planes.)
    if not ok[0]:
        return up
    return _level_as_up(abc[0], up, anchor, cfg, fits.centroids[ground])


def _span(depth: NDArray[np.floating]) -> float:
    """How far a level reaches in depth: 5th to 95th percentile (0 when empty)."""
    if not len(depth):
        return 0.0
    lo, hi = percentiles(depth, [5.0, 95.0])
    return float(hi - lo)


def _refined_up(
    up: NDArray[np.float64], anchor: NDArray[np.float64], points: NDArray[np.float32],
    point_plane: NDArray[np.int32], plane_normals: NDArray[np.float64],
    plane_counts: NDArray[np.int64], cfg: ClusterConfig,
) -> NDArray[np.float64]:
    """Up from the ground's global fit near the walker (ground-plane refinement).

    A plane fitted through thousands of points spanning metres is a far better level than any
    patch normal or a consumer IMU. Only the near part is fitted, so that a far tread merged
    into the ground by the offset vote (stereo noise grows with distance) cannot tilt it.
    """
    if not len(plane_normals):
        return up
    cos = plane_normals @ up
    level = np.flatnonzero(
        (np.abs(cos) >= np.cos(np.radians(cfg.up_correction_max_deg)))
        & (plane_counts >= cfg.up_min_plane_points)
    )
    if not len(level):
        return up
    near_counts = _kernels.near_plane_counts(points, point_plane, cfg.up_near_range_m,
                                             len(plane_normals))
    ground = level[np.argmax(near_counts[level])]
    mask = _kernels.near_plane_mask(points, point_plane, cfg.up_near_range_m, int(ground))
    if mask.sum() < cfg.up_min_plane_points:
        return up
    trimmed, after_step = _clear_of_risers(points, point_plane, plane_normals, up, ground, mask,
                                           cfg)
    pitch = True
    if after_step and (trimmed.sum() < cfg.up_min_plane_points
                       or _span(points[..., 2][trimmed]) < cfg.up_min_span_m):
        # The far strip of a level a step up: no pitch to refine on (step_up 1.8 m ahead, up
        # 0.4° off: its 27 cm fitted, 4.7° off; fitted untrimmed, 1.9°, the frame's error
        # 0.085; kept, 0.012), only its tilt along it. The nearest level's strip before a step
        # up, below, is the best-measured ground there is (step_up 2 m ahead: 0.9 -> 0.5°).
        pitch = False
    if trimmed.sum() >= cfg.up_min_plane_points:
        mask = trimmed
    elif _span(points[..., 2][mask]) < cfg.up_min_span_m:
        # A strip whose far part is a riser's foot (a tread between two risers): no pitch to
        # refine on (the voxels' first correction, bounded for strips, stands), only its tilt
        # along it.
        pitch = False
    # Some thousands of the near ground's points fix its plane: stride down to about that.
    idx = np.flatnonzero(mask)
    stride = max(1, len(idx) // cfg.up_fit_points)
    a, b, c, ok = _kernels.plane_fit_of_points(points, idx.astype(np.int64), stride)
    if not ok:
        return up
    fitted = gather(points, idx[::stride]).astype(np.float64)
    return _level_as_up(np.array([a, b, c]), up, anchor, cfg, fitted, pitch, keep_level=True)


def _level_consensus(sample: NDArray[np.floating], up: NDArray[np.float64],
                     cfg: ClusterConfig) -> int:
    """How many of a level's (N, 3) points lie on one height along ``up``: within a voxel's
    offset uncertainty (``offset_sigma_m`` at 1 m, growing with depth squared) of the best of
    the five commonest ``offset_bin_m`` heights."""
    height = sample @ up
    tol = cfg.offset_sigma_m * np.maximum(sample[:, 2], 0.5) ** 2
    bins = np.round(height / cfg.offset_bin_m).astype(np.int64)
    values, counts = np.unique(bins, return_counts=True)
    best = 0
    for value in values[np.argsort(-counts)[:5]]:
        best = max(best, int(np.count_nonzero(np.abs(height - value * cfg.offset_bin_m) <= tol)))
    return best


def _clear_of_risers(
    points: NDArray[np.float32], point_plane: NDArray[np.int32],
    plane_normals: NDArray[np.float64], up: NDArray[np.float64], ground: int,
    mask: NDArray[np.bool_], cfg: ClusterConfig,
) -> tuple[NDArray[np.bool_], bool]:
    """The ground's points for the up fit, without those a riser's smear reaches, and whether
    the ground is a level a step up whose near part was left out.

    Where a level a step above the ground begins just beyond the ground's far edge, stereo
    smears the riser's foot into the ground: those points, the farthest, tilt the ground's fit
    by most (0.74° on an analytic 15 cm step 2 m ahead, with a perfect IMU up). Where the
    ground is itself the level a step up (right before a step up, the walker's own level is a
    strip at the bottom of the view, and the upper level has more points), the riser's top
    smears into the ground's near part the same way (step_up 1.8 m ahead: 2 cm low over its
    first 25 cm of depth). A step down has no such foot: its edge, the ground's leverage, is
    kept. ``up_step_band_m`` of depth next to the riser is left out, either side.
    """
    cos = plane_normals @ up
    # the class's bound, not the correction's: a tread 2 m ahead fits 10-20° off a 1° wrong up
    level = np.flatnonzero(np.abs(cos) >= np.cos(np.radians(cfg.horizontal_max_deg)))
    if len(level) < 2:
        return mask, False
    # A few thousand points of each plane are plenty for its medians: stride the image.
    idx = np.flatnonzero(point_plane.reshape(-1) >= 0)
    idx = idx[:: max(1, len(idx) // (4 * cfg.up_fit_points))]
    pid_of = point_plane.reshape(-1)[idx]
    pts = gather(points, idx)
    height = pts @ up.astype(np.float32)
    on_ground = pid_of == ground
    if on_ground.sum() < 10:
        return mask, False
    g_near, g_far = (float(v) for v in percentiles(pts[on_ground, 2], [5.0, 95.0]))
    g_h = median(height[on_ground])
    step_up_at, step_below_to = np.inf, -np.inf
    lo, hi = cfg.step_rise_m
    for pid in level:
        sel = pid_of == pid
        if pid == ground or sel.sum() < 10:
            continue
        rise = median(height[sel]) - g_h
        z = pts[sel, 2]
        if lo <= rise <= hi:
            z_near = float(percentiles(z, [5.0])[0])
            if abs(z_near - g_far) <= 0.5:
                step_up_at = min(step_up_at, z_near)  # a step up beyond the ground
        elif lo <= -rise <= hi:
            # The ground is a step up from this level: where the level's near part ends (the
            # offset vote may have merged far parts into it: curb_up's walkway, 1.9-5.2 m).
            before = z[z <= g_near + 0.1]
            if len(before) >= 10:
                z_far = float(percentiles(before, [95.0])[0])
                if g_near - z_far <= 0.5:
                    step_below_to = max(step_below_to, z_far)
    after_step = bool(np.isfinite(step_below_to))
    if not (np.isfinite(step_up_at) or after_step):
        return mask, False
    depth = points[..., 2]
    with np.errstate(invalid="ignore"):
        keep = (depth <= step_up_at - cfg.up_step_band_m) & (
            depth >= step_below_to + cfg.up_step_band_m)
    return mask & keep, after_step


def _upright(clusters: _VoxelClusters) -> NDArray[np.bool_]:
    """(P,) the planes that may be fitted constrained upright: those of the vertical
    clusters."""
    return np.arange(clusters.n_planes) >= clusters.n_level


def _solve(
    sums: NDArray[np.float64], upright: NDArray[np.bool_], up: NDArray[np.float64],
    cfg: ClusterConfig,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Least-squares planes of sums; the ``upright`` ones whose free fit is within
    ``upright_snap_deg`` of upright are fitted constrained upright (a riser's thin band cannot
    fix its tilt; the built world's upright faces are upright)."""
    abc, ok = solve_sums(sums)
    if np.any(upright):
        free_n, _ = plane_from_abc(abc[upright])
        near = np.abs(free_n @ up) <= np.sin(np.radians(cfg.upright_snap_deg))
        idx = np.flatnonzero(upright)[near]
        if len(idx):
            abc[idx], ok[idx] = solve_sums_upright(sums[idx], up)
    return abc, ok


def _assign(
    points: NDArray[np.float32], fits: VoxelFits, clusters: _VoxelClusters, cfg: ClusterConfig,
    up: NDArray[np.float64],
) -> tuple[NDArray[np.int32], NDArray[np.float64], NDArray[np.int64]]:
    """Every point joins the nearest candidate plane of its cell's neighbourhood.

    Returns the (H, W) plane of each pixel (-1 none), the planes' inverse-depth fits (P, 3)
    refitted from their points, and their point counts (P,).
    """
    height, width = points.shape[:2]
    n_planes = clusters.n_planes
    if not n_planes:
        return (np.full((height, width), -1, dtype=np.int32), np.zeros((0, 3)),
                np.zeros(0, dtype=np.int64))
    plane_sums = _kernels.sum_rows_by_index(clusters.plane.astype(np.int64), fits.sums, n_planes)
    upright = _upright(clusters)
    abc, _ = _solve(plane_sums, upright, up, cfg)
    cand = _cell_candidates(fits, clusters.plane, cfg.candidates)
    point_plane = np.full((height, width), -1, dtype=np.int32)
    sums = plane_sums
    for _ in range(2):  # assign, refit from the assigned points, assign again
        point_plane, sums = _kernels.assign_points(
            points, fits.cell, fits.cols, fits.rows, cand, np.ascontiguousarray(abc),
            cfg.point_inlier_m, cfg.point_inlier_max_m,
        )
        new_abc, ok = _solve(sums, upright, up, cfg)
        abc[ok] = new_abc[ok]
    return point_plane, abc, sums[:, 0].astype(np.int64)


@dataclass(frozen=True)
class _Segments:
    """The connected segments of a point-to-plane assignment and their geometry."""

    seg_img: NDArray[np.int32]  # (H, W) segment of each pixel, -1 none
    seg_plane: NDArray[np.int64]  # (S,) the plane each segment is part of
    planes: list[Plane]
    ground_id: int
    camera_height_m: float


def _segments(
    points: NDArray[np.float32], point_plane: NDArray[np.int32], p_n: NDArray[np.float64],
    abc: NDArray[np.float64], upright: NDArray[np.bool_], up: NDArray[np.float64],
    rotation: NDArray[np.float64], clusters: _VoxelClusters, cfg: ClusterConfig, fx: float,
    deep: float, expected_camera_height_m: float,
) -> _Segments:
    """Split the planes into connected image segments, refit each, class it, and find the
    ground: the horizontal segment nearest the expected camera height, weighting size."""
    seg_img, seg_plane = _kernels.label_segments(point_plane, cfg.min_plane_points)
    n_seg = len(seg_plane)
    planes: list[Plane] = []
    ground_id, cam_height = -1, float("nan")
    if not n_seg:
        return _Segments(seg_img, seg_plane, planes, ground_id, cam_height)
    sums, mins, maxs, area, mean = _kernels.segment_stats(
        points, seg_img, n_seg, rotation, 0.0, fx, np.ascontiguousarray(p_n[seg_plane])
    )
    s_abc, ok = _solve(sums, upright[seg_plane], up, cfg)
    s_abc[~ok] = abc[seg_plane[~ok]]
    s_n, s_d = plane_from_abc(s_abc)
    s_tilt = _angle_to_up(s_n, up)
    below = -(mean @ up)  # depth of each segment's centroid below the camera
    s_cls = _fitted_class(s_n, rotation, clusters.angle_peaks, cfg, lambda ids: below[ids] > deep)
    s_count = sums[:, 0].astype(np.int64)
    horiz = np.flatnonzero(s_cls == HORIZONTAL)
    if len(horiz):
        score = np.abs(below[horiz] - expected_camera_height_m) - 0.05 * np.log(s_count[horiz])
        ground_id = int(horiz[np.argmin(score)])
        cam_height = float(below[ground_id])
    ref_height = cam_height if np.isfinite(cam_height) else expected_camera_height_m
    mins[:, 1] += ref_height
    maxs[:, 1] += ref_height
    centroid_body = to_body(mean, rotation, ref_height)
    for i in range(n_seg):
        planes.append(Plane(
            id=i, normal=s_n[i], offset=float(s_d[i]), cls=int(s_cls[i]),
            n_points=int(s_count[i]), centroid_body=centroid_body[i],
            extent_min_body=mins[i], extent_max_body=maxs[i], area_m2=float(area[i]),
            height_m=float(centroid_body[i, 1]), tilt_deg=float(s_tilt[i]),
        ))
    return _Segments(seg_img, seg_plane, planes, ground_id, cam_height)


def _ground_noise(
    points: NDArray[np.float32], segs: _Segments, up: NDArray[np.float64], cfg: ClusterConfig,
) -> NDArray[np.bool_]:
    """(H, W) the pixels of upright segments that are the ground's own noise.

    A face that rises from the ground lies above the ground's level, a riser down below it; a
    segment reaching ``ground_straddle_m`` both below and above it, with its median height
    within ``ground_straddle_median_m`` of it, is neither: stereo noise on a far, dark ground
    (its depth error along the ray) gathered by an upright plane (pitched 20°, where the far
    ground is most of the view, the commonest error). But so, 4 m away, looks the top of a face
    that falls from the ground's level to a lower one beyond it (a sunken square's far wall
    seen over the flight into it): the noise has the ground on its near side too, in the image
    just below it, where the face has the lower level.
    """
    out = np.zeros(segs.seg_img.shape, dtype=bool)
    if cfg.ground_straddle_m <= 0 or segs.ground_id < 0:
        return out
    # Only upright segments whose lowest and highest points straddle the ground can (their
    # extents are heights above the ground found).
    reach = cfg.ground_straddle_m
    candidates = [p.id for p in segs.planes if p.cls == VERTICAL
                  and p.extent_min_body[1] < -reach and p.extent_max_body[1] > reach]
    if not candidates:
        return out
    sel = np.isin(segs.seg_img, candidates)
    sid = segs.seg_img[sel]
    height = segs.camera_height_m + gather(points, sel) @ up.astype(np.float32)
    order = np.lexsort((height, sid))  # by segment, then height
    ids, starts, counts = np.unique(sid[order], return_index=True, return_counts=True)
    ranked = height[order]
    # level segments: at the ground's own height (the ground, and any piece of it cut off)?
    level = np.array([p.cls == HORIZONTAL for p in segs.planes] + [False])
    on_ground = level & np.array([abs(p.height_m) <= cfg.ground_straddle_median_m
                                  for p in segs.planes] + [False])
    noise = []
    for i, start, n in zip(ids, starts, counts, strict=True):
        lo, mid, hi = _sorted_percentiles(ranked[start : start + n], (5.0, 50.0, 95.0))
        if (lo < -cfg.ground_straddle_m and hi > cfg.ground_straddle_m
                and abs(mid) < cfg.ground_straddle_median_m
                and _ground_below(segs.seg_img, int(i), level, on_ground)):
            noise.append(i)
    if noise:
        out = np.isin(segs.seg_img, noise)
    return out


def _sorted_percentiles(values: NDArray[np.floating], qs: tuple[float, ...]) -> list[float]:
    """Percentiles of sorted ``values``, interpolated linearly (numpy's default method)."""
    n = len(values)
    out = []
    for q in qs:
        pos = q / 100.0 * (n - 1)
        lo = int(pos)
        hi = min(lo + 1, n - 1)
        out.append(float(values[lo] + (pos - lo) * (values[hi] - values[lo])))
    return out


def _ground_below(seg_img: NDArray[np.int32], seg: int, level: NDArray[np.bool_],
                  on_ground: NDArray[np.bool_]) -> bool:
    """Whether, below segment ``seg`` in the image (nearer), the first level segment in most of
    its columns is at the ground's level, looking down a tenth of the image. ``level`` and
    ``on_ground`` are indexed by segment (-1, no segment, reads their last entry: False)."""
    rows, cols = np.nonzero(seg_img == seg)
    height, width = seg_img.shape
    bottom = np.full(width, -1, dtype=np.int64)
    np.maximum.at(bottom, cols, rows)
    cs = np.flatnonzero(bottom >= 0)
    r = bottom[cs][:, None] + np.arange(1, max(4, height // 10) + 1)[None, :]
    window = np.where(r < height, seg_img[np.minimum(r, height - 1), cs[:, None]], -1)
    found = level[window]
    has = found.any(axis=1)
    if not has.any():
        return False
    first = window[np.flatnonzero(has), np.argmax(found[has], axis=1)]
    return bool(np.mean(on_ground[first]) >= 0.5)


def detect_planes(
    points: NDArray[np.float32],
    config: PlanesConfig,
    up: NDArray[np.float64] | None = None,
    *,
    K: NDArray[np.float64] | None = None,
    expected_camera_height_m: float = 1.6,
    image: NDArray[np.uint8] | None = None,
) -> PlanarModel:
    """Build the piecewise planar model of an organized cloud.

    Parameters
    ----------
    points : (H, W, 3) float32, camera frame, metres, NaN where unknown
    config : the planes settings (``config.method`` selects ransac or tensor_voting)
    up : (3,) float64 gravity-up in the camera frame from an IMU, or None to estimate it
    K : (3, 3) intrinsics (None: the focal length is recovered from the points)
    expected_camera_height_m : prior camera height, to recognise the ground plane
    image : (H, W) uint8, the grey image the cloud indexes (the rectified left); with it the
        boundaries between level and upright points move to its edges
        (``clustering.edge_snap_px``)

    Returns
    -------
    PlanarModel
    """
    if not isinstance(points, np.ndarray) or points.ndim != 3 or points.shape[2] != 3:
        raise DataError(
            f"points: expected an (H, W, 3) array, got shape {getattr(points, 'shape', None)}"
        )
    points = np.ascontiguousarray(points, dtype=np.float32)
    height, width = points.shape[:2]
    cfg = config.clustering
    t0 = time.perf_counter()
    labels = np.zeros((height, width), dtype=np.uint8)
    prior_up = unit(up, "up") if up is not None else up_from_pitch(config.prior_pitch_deg)
    cell = cell_size_px(width, config.voxels)
    if height < cell or width < cell:
        raise DataError(f"points: a {width}x{height} cloud is smaller than one {cell} px cell")
    fx = float(K[0, 0]) if K is not None else _focal_from_points(points)
    fits = fit_voxels(points, cell, config.voxels)
    t1 = time.perf_counter()
    empty_timings = {"normals": (t1 - t0) * 1e3, "tensor_voting": 0.0, "clustering": 0.0}
    if len(fits.counts) == 0:
        return PlanarModel([], np.full((height, width), -1, dtype=np.int32), labels, prior_up,
                           "imu" if up is not None else "prior", float("nan"), -1,
                           body_rotation(prior_up), empty_timings)
    if config.method == "tensor_voting":
        tv = config.tensor_voting
        spacing = np.maximum(fits.centroids[:, 2], 0.1) * cell / fx
        sigmas = np.maximum(tv.sigma_cells * spacing, tv.sigma_min_m)
        counts = fits.counts.astype(np.float64)
        # A voxel whose plane fits its points far better than stereo noise keeps its normal.
        noise = tv.confident_residual_m * np.maximum(fits.centroids[:, 2], 0.1) ** 2
        confidence = np.exp(-((fits.residual_m / noise) ** 2))
        self_weights = counts * (tv.self_weight + tv.confident_self_weight * confidence)
        voted = tensor_vote(fits.centroids, fits.normals, counts, fits.is_stick, sigmas, tv,
                            self_weights)
        normals = voted.normals
        usable = ~voted.is_outlier & (fits.counts >= config.voxels.min_points)
    else:
        normals = fits.normals
        usable = fits.is_stick.copy()
    t2 = time.perf_counter()

    if up is None:
        # From the voxels' own fits, not the voted normals: at a flight's foot the voting
        # smooths its treads and risers into one ramp (stairs_up_6 at 4.2 s: no voted normal
        # beyond 55° from up, most 15-35°), whose slope the dominant level then follows.
        own = fits.is_stick & (fits.counts >= config.voxels.min_points)
        up_vec = estimate_up(fits.normals[own], fits.counts[own].astype(np.float64), prior_up)
        source = "estimated"
    else:
        up_vec, source = prior_up, "imu"
    anchor = up_vec
    up_vec = _near_ground_up(fits, normals, usable, up_vec, anchor, cfg)

    # Cluster and assign; when the level planes' global fits correct the up vector by more
    # than a fraction of a degree (a noisy IMU), cluster once more with the corrected one.
    for _pass in range(2):
        clusters = _cluster_voxels(fits, normals, usable, up_vec, cfg,
                                   voted=config.method == "tensor_voting")
        point_plane, abc, p_count = _assign(points, fits, clusters, cfg, up_vec)
        p_n, _ = plane_from_abc(abc)
        new_up = _refined_up(up_vec, anchor, points, point_plane, p_n, p_count, cfg)
        if new_up @ prior_up < 0:
            new_up = -new_up
        moved = float(np.degrees(np.arccos(np.clip(new_up @ up_vec, -1.0, 1.0))))
        up_vec = new_up
        if moved < cfg.up_recluster_deg:
            break
    upright = _upright(clusters)
    # (a surface a step below the expected ground is below the walker's level)
    deep = expected_camera_height_m + cfg.step_rise_m[0]

    def planes_below(ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        on = np.isin(point_plane, ids)
        which = np.searchsorted(ids, point_plane[on])
        depth = np.bincount(which, weights=-(gather(points, on) @ up_vec.astype(np.float32)),
                            minlength=len(ids))
        below: NDArray[np.bool_] = depth > deep * np.maximum(
            np.bincount(which, minlength=len(ids)), 1)
        return below

    rotation = body_rotation(up_vec)
    plane_cls = _fitted_class(p_n, rotation, clusters.angle_peaks, cfg, planes_below)

    # ---- classes: of the assigned plane, else of the pixel's voxel, else of its cell
    # (a voxel of the tilted cluster by its zone, as the planes)
    vox_cls = clusters.cls.astype(np.uint8)
    tilted = np.flatnonzero(clusters.cls == OTHER)
    if len(tilted):
        vox_cls[tilted] = _fitted_class(
            normals[tilted], rotation, clusters.angle_peaks, cfg,
            lambda ids: -(fits.centroids[tilted[ids]] @ up_vec) > deep)
    cell_cls = np.full(fits.rows * fits.cols, LABEL_NONE, dtype=np.uint8)
    order = np.argsort(fits.counts)  # larger voxels written last win
    cell_cls[fits.cell_of[order]] = vox_cls[order]
    labels = _kernels.compose_labels(points, fits.pixel_voxel, vox_cls, cell_cls, cell,
                                     fits.rows, fits.cols, point_plane,
                                     plane_cls.astype(np.uint8), LABEL_NONE)

    # ---- connected segments and their geometry; an upright segment that is the ground's own
    # noise rejoins the ground, and the segments are made again
    segs = _segments(points, point_plane, p_n, abc, upright, up_vec, rotation, clusters, cfg, fx,
                     deep, expected_camera_height_m)
    noise = _ground_noise(points, segs, up_vec, cfg)
    if noise.any():
        point_plane = np.where(noise, np.int32(segs.seg_plane[segs.ground_id]), point_plane)
        labels = np.where(noise, np.uint8(HORIZONTAL), labels)
        segs = _segments(points, point_plane, p_n, abc, upright, up_vec, rotation, clusters, cfg,
                         fx, deep, expected_camera_height_m)
    seg_img, planes = segs.seg_img, segs.planes
    ground_id, cam_height = segs.ground_id, segs.camera_height_m
    if planes:
        ref_height = cam_height if np.isfinite(cam_height) else expected_camera_height_m
        labels = render_risers(points, seg_img, planes, segs.seg_plane, labels, rotation,
                               ref_height, config.risers)
        fy = float(K[1, 1]) if K is not None else fx
        labels = plateau_risers(points, seg_img, planes, labels, rotation, fy, config.risers)
    far_flight = None
    if image is not None and planes:
        labels, far_flight = label_far_flight_bands(points, labels, image, up_vec, cam_height,
                                                    config.flight_bands)
    # ---- a point with no class at all takes its nearest classed neighbour's (the surfaces
    # are piecewise smooth in the image; left unassigned it is wrong whatever it is)
    fill_r = round(cfg.fill_unassigned_px * points.shape[1] / 320.0)
    if fill_r > 0:
        labels = _kernels.fill_unassigned(points, labels, LABEL_NONE, fill_r)
    if image is not None:
        labels = snap_to_image_edges(labels, image, cfg)
    t3 = time.perf_counter()
    return PlanarModel(
        planes=planes,
        plane_ids=seg_img,
        labels=labels,
        up=up_vec,
        up_source=source,
        camera_height_m=cam_height,
        ground_id=ground_id,
        body_rotation=rotation,
        timings_ms={
            "normals": (t1 - t0) * 1e3,
            "tensor_voting": (t2 - t1) * 1e3,
            "clustering": (t3 - t2) * 1e3,
        },
        far_flight=far_flight,
    )


def snap_to_image_edges(labels: NDArray[np.uint8], image: NDArray[np.uint8],
                        cfg: ClusterConfig) -> NDArray[np.uint8]:
    """The labels with each boundary between level and upright moved, along the image's
    columns and then its rows, to the strongest intensity edge within
    ``cfg.edge_snap_px`` of it (see ``_kernels.snap_class_edges``).

    Stereo places a depth edge up to half the matching window off the true one (the window
    straddling it is won by the stronger texture); the image, where the two surfaces meet at
    an edge of shading or texture, places it to the pixel.
    """
    if not isinstance(image, np.ndarray) or image.shape != labels.shape:
        raise DataError(f"image: expected an (H, W) image of the cloud's size {labels.shape}, "
                        f"got shape {getattr(image, 'shape', None)}")
    reach = round(cfg.edge_snap_px * labels.shape[1] / 320.0)
    if reach <= 0:
        return labels
    grey = image.astype(np.float32)
    min_run = max(1, round(cfg.edge_snap_min_run_px * labels.shape[1] / 320.0))

    def along_rows(lab: NDArray[np.uint8], img: NDArray[np.float32]) -> NDArray[np.uint8]:
        # the change between row neighbours, after a blur across the rows (along a boundary
        # that the row crosses)
        blurred = uniform_filter1d(img, cfg.edge_snap_blur_px, axis=0)
        edges = np.zeros_like(blurred)
        edges[:, 1:] = np.abs(np.diff(blurred, axis=1))
        snapped: NDArray[np.uint8] = _kernels.snap_class_edges(
            np.ascontiguousarray(lab), np.ascontiguousarray(edges), LABEL_HORIZONTAL,
            LABEL_VERTICAL, reach, cfg.edge_snap_min_edge, cfg.edge_snap_ratio, min_run)
        return snapped

    # Along columns first (a tread meeting its riser), then along rows.
    return along_rows(np.ascontiguousarray(along_rows(labels.T, grey.T).T), grey)


def _focal_from_points(points: NDArray[np.float32]) -> float:
    """The focal length in pixels implied by an organized cloud (x = (u - cx) z / f)."""
    valid = valid_points(points)
    v, u = np.nonzero(valid)
    if len(u) < 2:
        return 1.0
    x_over_z = points[v, u, 0] / points[v, u, 2]
    slope = np.polyfit(u.astype(np.float64), x_over_z.astype(np.float64), 1)[0]
    return float(1.0 / slope) if slope > 0 else 1.0
