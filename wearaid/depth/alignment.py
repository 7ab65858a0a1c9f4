"""The pair's residual row misalignment: measured on corner features and undone.

Semi-global matching searches along rows only, so it needs the two rectified images' rows to
agree to a fraction of a pixel. A calibration leaves a residual, and a head-worn rig is knocked
and flexes after it: the right camera then looks slightly up or down (a pitch about its x axis)
or is turned about its optical axis (a roll). A pitch of 0.2 degrees (0.86 px of vertical
disparity at the eyepiece's 246 px focal length) raises the planes' misclassification by half,
0.4 degrees more than triples it (docs/notes/session15.md).

Both are observable in every textured pair, whatever the scene's depth: the baseline is along
x, so a point's vertical position is the same in both images up to the misalignment, and for a
right camera turned by a pitch ``p`` and a roll ``r`` (small) a point at normalised image
coordinates (X, Y) moves down by ``f * (p * (1 + Y**2) - r * X)`` pixels. Corners of the left
image are followed into the right one by pyramidal Lucas-Kanade (and back, to keep only matches
that return to their start), and (p, r) fitted to their vertical offsets by iteratively
reweighted least squares. The right image is then resampled through the rotation that undoes
them before matching. A turn about the y axis (yaw) only adds a constant to every disparity:
it is invisible in rows and not measured here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.depth.config import DepthConfig

#: Lucas-Kanade window (px) and pyramid levels: level 3 follows disparities up to ~100 px.
_LK_WINDOW_PX = 15
_LK_LEVELS = 3
#: A match kept only if following it back lands within this of its start (px).
_LK_RETURN_PX = 0.3
#: Corners at least this far apart (px), of at least this fraction of the best one's quality.
_CORNER_SPACING_PX = 6
_CORNER_QUALITY = 0.01
#: Iterations of the reweighting, and its Huber threshold in robust standard deviations.
_IRLS_ITERATIONS = 5
_HUBER_SIGMAS = 2.5


@dataclass(frozen=True)
class RowAlignment:
    """The right camera's turn that the calibration does not know, as measured.

    Attributes
    ----------
    pitch_deg : about the camera's x axis; positive moves the right image's content down
    roll_deg : about the optical axis; positive moves its right half up
    matches : corners the fit used
    residual_px : robust standard deviation of their vertical offsets about the fit
    """

    pitch_deg: float
    roll_deg: float
    matches: int
    residual_px: float

    def worst_offset_px(self, K: NDArray[np.float64], size: tuple[int, int]) -> float:
        """The largest vertical offset this leaves anywhere in an image of ``size`` (W, H)."""
        f, cx, cy = float(K[0, 0]), float(K[0, 2]), float(K[1, 2])
        p, r = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        offsets = [f * (p * (1.0 + ((y - cy) / f) ** 2) - r * (x - cx) / f)
                   for x in (0.0, size[0] - 1.0) for y in (0.0, size[1] - 1.0)]
        return max(abs(o) for o in offsets)


def measure_row_alignment(
    left: NDArray[np.uint8], right: NDArray[np.uint8], K: NDArray[np.float64],
    config: DepthConfig,
) -> RowAlignment | None:
    """The rectified pair's row misalignment, or None where too few corners match.

    Parameters
    ----------
    left, right : (H, W) uint8, the rectified pair
    K : (3, 3) float64, their intrinsics
    config : ``align_features`` corners are sought, ``align_min_matches`` needed
    """
    corners = cv2.goodFeaturesToTrack(left, config.align_features, _CORNER_QUALITY,
                                      _CORNER_SPACING_PX, blockSize=7)
    if corners is None or len(corners) < config.align_min_matches:
        return None
    window = (_LK_WINDOW_PX, _LK_WINDOW_PX)
    ahead, ok_a, _ = cv2.calcOpticalFlowPyrLK(left, right, corners, None, winSize=window,
                                              maxLevel=_LK_LEVELS)
    back, ok_b, _ = cv2.calcOpticalFlowPyrLK(right, left, ahead, None, winSize=window,
                                             maxLevel=_LK_LEVELS)
    start, end = corners[:, 0].astype(np.float64), ahead[:, 0].astype(np.float64)
    returned = np.linalg.norm(back[:, 0] - corners[:, 0], axis=1) < _LK_RETURN_PX
    # a right-image point lies left of its left-image point (a disparity of at least 0)
    keep = (ok_a[:, 0] == 1) & (ok_b[:, 0] == 1) & returned & (start[:, 0] - end[:, 0] > -0.5)
    if int(keep.sum()) < config.align_min_matches:
        return None
    start, end = start[keep], end[keep]
    f, cx, cy = float(K[0, 0]), float(K[0, 2]), float(K[1, 2])
    x, y = (start[:, 0] - cx) / f, (start[:, 1] - cy) / f
    design = np.stack([f * (1.0 + y**2), -f * x], axis=1)
    offset = end[:, 1] - start[:, 1]
    weight = np.ones(len(offset))
    solution = np.zeros(2)
    spread = 0.0
    for _ in range(_IRLS_ITERATIONS):
        solution = np.linalg.lstsq(design * weight[:, None], offset * weight, rcond=None)[0]
        residual = offset - design @ solution
        spread = 1.4826 * float(np.median(np.abs(residual))) + 1e-3
        weight = 1.0 / np.maximum(1.0, np.abs(residual) / (_HUBER_SIGMAS * spread))
    return RowAlignment(math.degrees(solution[0]), math.degrees(solution[1]), len(offset),
                        spread)


def camera_turn(pitch_deg: float, roll_deg: float, yaw_deg: float = 0.0) -> NDArray[np.float64]:
    """The rotation of a camera turned about its own x (``pitch``), y (``yaw``) and optical
    (``roll``) axes, in that order: its axes' directions in the frame it was turned from."""
    cp, sp = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    cy, sy = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    cr, sr = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    about_x = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    about_y = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    about_z = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(about_z @ about_y @ about_x, dtype=np.float64)


def undo_row_alignment(
    right: NDArray[np.uint8], alignment: RowAlignment, K: NDArray[np.float64]
) -> NDArray[np.uint8]:
    """The right image as a right camera without ``alignment``'s turn would have seen it."""
    turn = camera_turn(alignment.pitch_deg, alignment.roll_deg)
    # an ideal pixel u sees direction K^-1 u; the turned camera sees it at K turn^T K^-1 u
    ideal_to_actual = K @ turn.T @ np.linalg.inv(K)
    height, width = right.shape
    return np.asarray(cv2.warpPerspective(right, ideal_to_actual, (width, height),
                                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                          borderMode=cv2.BORDER_REPLICATE), dtype=np.uint8)


@dataclass(frozen=True)
class AlignmentState:
    """What a stream knows of its pair's alignment: the latest measurements, oldest first,
    their median (``estimate``), and the correction it gives (None until one is measured,
    while it is too small to matter, or when ``misaligned``: beyond ``align_max_deg``, not
    corrected, and the depth not to be trusted)."""

    measured: tuple[RowAlignment, ...] = ()
    estimate: RowAlignment | None = None
    correction: RowAlignment | None = None
    misaligned: bool = False


def update_alignment(
    state: AlignmentState, measured: RowAlignment | None, K: NDArray[np.float64],
    size: tuple[int, int], config: DepthConfig,
) -> AlignmentState:
    """The stream's alignment after one more measurement (None: none could be made)."""
    if measured is None:
        return state
    history = (*state.measured, measured)[-config.align_history:]
    median = RowAlignment(
        float(np.median([m.pitch_deg for m in history])),
        float(np.median([m.roll_deg for m in history])),
        int(np.median([m.matches for m in history])),
        float(np.median([m.residual_px for m in history])),
    )
    misaligned = max(abs(median.pitch_deg), abs(median.roll_deg)) > config.align_max_deg
    small = median.worst_offset_px(K, size) < config.align_min_correction_px
    correction = None if misaligned or small else median
    return AlignmentState(history, median, correction, misaligned)
