"""Analytic organized clouds for the planes tests: a camera over a stepped height field.

The scene is a profile along the body's forward axis: ground at height 0 until ``edges[0]``,
then a tread at ``heights[0]`` until ``edges[1]``, and so on, with vertical risers between.
Rays are intersected exactly; stereo-like noise (growing with depth squared) is added along
each ray. The truth labels come from the surface each ray hit.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL


def stepped_cloud(
    edges_m: list[float],
    heights_m: list[float],
    *,
    camera_height_m: float = 1.6,
    pitch_deg: float = 30.0,
    width: int = 320,
    height: int = 240,
    hfov_deg: float = 66.0,
    noise_at_1m: float = 0.004,
    max_range_m: float = 6.0,
    seed: int = 0,
) -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.float64], NDArray[np.float64]]:
    """Render the stepped scene.

    Returns
    -------
    points : (H, W, 3) float32 camera frame, NaN beyond range
    labels : (H, W) uint8 truth (1 horizontal, 2 vertical)
    up : (3,) float64 true up in the camera frame
    K : (3, 3) intrinsics
    """
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays_cam = np.stack([(u - K[0, 2]) / f, (v - K[1, 2]) / f, np.ones_like(u, dtype=float)], -1)
    p = math.radians(pitch_deg)
    # world (x right, y up, z forward) from camera (x right, y down, z forward), pitched down.
    # Camera axes in the world: z (forward) points down by p; y (down) tilts forward.
    cam_z = np.array([0.0, -math.sin(p), math.cos(p)])
    cam_y = np.array([0.0, -math.cos(p), -math.sin(p)])
    cam_x = np.array([1.0, 0.0, 0.0])
    R = np.stack([cam_x, cam_y, cam_z], axis=1)  # columns: camera axes in world
    d = rays_cam @ R.T
    origin = np.array([0.0, camera_height_m, 0.0])
    bounds = [-np.inf, *edges_m, np.inf]
    levels = [0.0, *heights_m]
    t_best = np.full(d.shape[:2], np.inf)
    label = np.zeros(d.shape[:2], dtype=np.uint8)
    for i, level in enumerate(levels):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (level - origin[1]) / d[..., 1]
        z = origin[2] + t * d[..., 2]
        hit = (t > 0) & (z >= bounds[i]) & (z < bounds[i + 1]) & (t < t_best)
        t_best[hit] = t[hit]
        label[hit] = LABEL_HORIZONTAL
    for i, edge in enumerate(edges_m):
        lo, hi = sorted((levels[i], levels[i + 1]))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (edge - origin[2]) / d[..., 2]
        y = origin[1] + t * d[..., 1]
        hit = (t > 0) & (y >= lo) & (y <= hi) & (t < t_best)
        t_best[hit] = t[hit]
        label[hit] = LABEL_VERTICAL
    pts = rays_cam * t_best[..., None]
    rng = np.random.default_rng(seed)
    z = pts[..., 2]
    noise = rng.normal(0.0, 1.0, z.shape) * noise_at_1m * z**2
    pts = pts * (1.0 + noise / np.maximum(z, 1e-6))[..., None]
    pts[(~np.isfinite(z)) | (z > max_range_m)] = np.nan
    label[~np.isfinite(pts[..., 2])] = 0
    up = R.T @ np.array([0.0, 1.0, 0.0])
    return pts.astype(np.float32), label, up, K


def ramp_cloud(
    z_start_m: float,
    z_end_m: float,
    rise_m: float,
    *,
    camera_height_m: float = 1.6,
    pitch_deg: float = 30.0,
    width: int = 320,
    height: int = 240,
    hfov_deg: float = 66.0,
    max_range_m: float = 6.0,
) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.float64]]:
    """A level ground that ramps up by ``rise_m`` between two distances, then stays level.

    Returns the (H, W, 3) float32 cloud, the true up vector and K (rays marched, then bisected).
    """
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([(u - K[0, 2]) / f, (v - K[1, 2]) / f, np.ones_like(u, dtype=float)], -1)
    p = math.radians(pitch_deg)
    R = np.stack(
        [
            np.array([1.0, 0.0, 0.0]),
            np.array([0.0, -math.cos(p), -math.sin(p)]),
            np.array([0.0, -math.sin(p), math.cos(p)]),
        ],
        axis=1,
    )
    d = rays @ R.T

    def surface(zw: NDArray[np.float64]) -> NDArray[np.float64]:
        frac = np.clip((zw - z_start_m) / (z_end_m - z_start_m), 0.0, 1.0)
        return frac * rise_m

    def above(t: NDArray[np.float64]) -> NDArray[np.bool_]:
        yw = camera_height_m + t * d[..., 1]
        return np.asarray(yw > surface(t * d[..., 2]))

    lo = np.zeros(d.shape[:2])
    hi = np.full(d.shape[:2], 40.0)
    hit = ~above(hi)
    for _ in range(50):
        mid = (lo + hi) / 2
        up_ = above(mid)
        lo = np.where(up_, mid, lo)
        hi = np.where(up_, hi, mid)
    pts = rays * hi[..., None]
    pts[~hit | (pts[..., 2] > max_range_m)] = np.nan
    return pts.astype(np.float32), R.T @ np.array([0.0, 1.0, 0.0]), K
