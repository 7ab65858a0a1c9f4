"""A far flight's treads and risers, told apart by the image where stereo cannot.

Beyond about 4.5 m a 320x240 eyepiece with a 12 cm baseline sees a flight's steps a third of a
pixel of disparity apart, under the matcher's own error there: its nine-pixel window smears
the treads (2-6 rows tall) and risers (6-9 rows) into one slope, and the voxels' normals, then
the voting, read that slope as a continuation of the ground (stairs_up_6 at 0.6 s: 0.115 of the
frame wrong, almost all of it the flight's risers read level). The image still shows every
step: the nosing and the inner corner of each step are long edges across the flight, a riser
and the tread above it lit from different angles.

So where the cloud says "a surface climbing at a flight's pitch, far away" and the image, in
the same columns, shows horizontal bands that alternate thin and thick, the bands are the
flight's treads and risers. Which are which follows from perspective, not from the lighting:
a camera at height H looking at a flight up at distance z sees a tread of going g over a
height of about f g (H - h) / z^2 rows and a riser of rise r over about f r / z, so the tread
is the thinner band whenever z > (g / r)(H - h), i.e. beyond 2.2 x 1.65 = 3.6 m for the
flattest common flights (33 cm treads on 15 cm rises) seen from head height. The rule asks for
``min_distance_m`` (4.5 m) and a band ``thin_ratio`` (1.4) times thinner than both neighbours,
so a flight whose treads are no thinner is left alone rather than inverted. A run found there
goes on nearer, down to ``extend_to_m`` (3.5 m), for as long as its bands keep alternating: the
ratio of a tread's rows to its riser's, g (H - h) / (r z), grows steadily as the flight nears, so
before a tread could become the thicker band the two are alike for a step or more, and the run
stops there (45 cm garden treads on 15 cm risers: alike at about 4 m, inverted only nearer than
2.6 m).

What it must not take for a flight: a brick wall's courses (bands, but the model labels the
wall upright and its points do not climb away from the walker: ``max_upright_share``,
``slope_deg``), a zebra crossing or tiles (bands on a surface that does not rise: the rise and
correlation tests), a ramp (rises too gently: ``slope_deg``). Nearer flights are left to the
planar model and the rendered risers, which measure them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
from wearaid.errors import DataError
from wearaid.planes import _kernels
from wearaid.planes.config import FlightBandsConfig


def label_far_flight_bands(
    points: NDArray[np.float32], labels: NDArray[np.uint8], image: NDArray[np.uint8],
    up: NDArray[np.float64], camera_height_m: float, cfg: FlightBandsConfig,
) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """The labels with a far flight's treads (horizontal) and risers (vertical) taken from the
    image's bands (see the module's account; ``_kernels.far_flight_bands`` does the work), and
    where that flight is.

    Parameters
    ----------
    points : (H, W, 3) float32, camera frame, metres, NaN where unknown
    labels : (H, W) uint8, the model's per-point classes
    image : (H, W) uint8, the grey image the cloud indexes
    up : (3,) float64, unit up vector in the camera frame
    camera_height_m : the camera's height above the ground (NaN: nothing is changed)
    cfg : the rule's settings

    Returns
    -------
    labels : (H, W) uint8, a new array (the ``labels`` given are not changed)
    flight : (H, W) bool, the pixels of the bands taken as a far flight's steps
    """
    if not isinstance(image, np.ndarray) or image.shape != labels.shape:
        raise DataError(f"image: expected an (H, W) image of the cloud's size {labels.shape}, "
                        f"got shape {getattr(image, 'shape', None)}")
    out = labels.copy()
    flight = np.zeros(labels.shape, dtype=bool)
    if not cfg.enabled or not np.isfinite(camera_height_m):
        return out, flight
    scale = labels.shape[1] / 320.0
    # The horizon, up · K^-1 (u, v, 1) = 0, runs at dv/du = -up_x / up_y in the image (square
    # pixels): a flight's edges, level lines across the walker's way, run along it.
    row_slope = float(-up[0] / up[1]) if abs(up[1]) > 0.2 else 0.0
    strip = max(2, round(cfg.strip_px * scale))
    step = max(1, strip // 2)
    _kernels.far_flight_bands(
        np.ascontiguousarray(points, dtype=np.float32), np.asarray(up, dtype=np.float64),
        float(camera_height_m), np.ascontiguousarray(image, dtype=np.float32),
        np.ascontiguousarray(labels), out, flight, strip, step,
        max(1, round(cfg.margin_px * scale)), cfg.min_distance_m,
        min(cfg.extend_to_m, cfg.min_distance_m), cfg.min_height_m,
        max(2, round(cfg.min_rows_px * scale)), cfg.min_rise_m, cfg.max_correlation,
        cfg.min_edge, cfg.edge_share, cfg.thin_ratio, cfg.regular_ratio, cfg.min_bands,
        cfg.slope_deg[0], cfg.slope_deg[1], cfg.max_upright_share,
        max(1, math.ceil(cfg.min_width_px * scale / step)), row_slope, LABEL_HORIZONTAL,
        LABEL_VERTICAL)
    return out, flight
