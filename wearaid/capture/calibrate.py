"""Stereo calibration from chessboard views: corners, per-camera and stereo fits, a check.

The procedure (what ``wearaid calibrate`` runs):

1. Find the chessboard's inner corners in every image (``cv2.findChessboardCorners``) and
   refine them to sub-pixel accuracy (``cv2.cornerSubPix``). A view is used only when the board
   is found in both images; the others are listed, not fatal.
2. Calibrate each camera on its own (``cv2.calibrateCamera``): the starting intrinsics.
3. ``cv2.stereoCalibrateExtended`` for the pose of the right camera relative to the left. With
   ``refine_intrinsics`` (the default) both cameras' intrinsics and distortion are refined
   jointly with R, T, starting from step 2 (every corner of both images constrains them);
   otherwise step 2's intrinsics are held fixed.
4. Check: rectify (``cv2.stereoRectify``) and undistort the found corners into the rectified
   images; matching corners must lie on the same row. Their RMS vertical offset and the stereo
   RMS reprojection error are compared with the configured bounds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.config import CalibrateConfig
from wearaid.depth.calibration import StereoCalibration
from wearaid.errors import ConfigError, DataError


@dataclass(frozen=True)
class Chessboard:
    """A planar chessboard target.

    Attributes
    ----------
    cols, rows : inner corners along the board's width and height (a board of 10x7 squares
        has 9x6 inner corners)
    square_m : side of one square, metres
    """

    cols: int
    rows: int
    square_m: float

    @classmethod
    def parse(cls, text: str, square_m: float) -> Chessboard:
        """From ``"COLSxROWS"`` (inner corners) and the square size.

        Raises
        ------
        ConfigError
            Naming ``--board`` or ``--square`` and the bad value.
        """
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
        if match is None or min(int(match[1]), int(match[2])) < 2:
            raise ConfigError(
                f"--board: expected inner corners as COLSxROWS with both >= 2 (e.g. '9x6'), "
                f"got {text!r}"
            )
        if not math.isfinite(square_m) or not 0.001 <= square_m <= 1.0:
            raise ConfigError(f"--square: expected a square size of 0.001..1 m, got {square_m!r}")
        return cls(cols=int(match[1]), rows=int(match[2]), square_m=float(square_m))

    @property
    def corners(self) -> int:
        """Number of inner corners."""
        return self.cols * self.rows

    def object_points(self) -> NDArray[np.float32]:
        """(cols*rows, 3) float32 corner positions on the board plane (z = 0), metres.

        Ordered row by row as ``cv2.findChessboardCorners`` reports them.
        """
        grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        points = np.zeros((self.corners, 3), np.float32)
        points[:, :2] = grid * self.square_m
        return points


def find_chessboard(
    image: NDArray[np.uint8], board: Chessboard, settings: CalibrateConfig
) -> NDArray[np.float32] | None:
    """The board's inner corners, refined to sub-pixel, or None when it is not found.

    Parameters
    ----------
    image : (H, W) uint8 grey

    Returns
    -------
    (cols*rows, 2) float32 pixel coordinates, or None
    """
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(image, (board.cols, board.rows), flags=flags)
    if not found or corners is None or len(corners) != board.corners:
        return None
    criteria = (
        cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER,
        settings.subpix_max_iterations,
        settings.subpix_epsilon_px,
    )
    window = (settings.subpix_window_px, settings.subpix_window_px)
    refined = cv2.cornerSubPix(image, corners.astype(np.float32), window, (-1, -1), criteria)
    return np.asarray(refined, dtype=np.float32).reshape(-1, 2)


@dataclass(frozen=True)
class ViewReport:
    """One stereo view in the calibration report.

    Attributes
    ----------
    name : where the view came from (file names, or a video frame number)
    found_left, found_right : the board was found in that image
    error_left_px, error_right_px : RMS reprojection error of the view after the stereo
        fit (NaN when the view was not used)
    """

    name: str
    found_left: bool
    found_right: bool
    error_left_px: float = math.nan
    error_right_px: float = math.nan

    @property
    def used(self) -> bool:
        """True when the board was found in both images."""
        return self.found_left and self.found_right


@dataclass(frozen=True)
class CalibrationResult:
    """A stereo calibration and how well it fits.

    Attributes
    ----------
    calibration : the result (``rms_px`` filled)
    views : one report per input view, in input order
    rms_px : stereo RMS reprojection error over both images of all used views
    left_rms_px, right_rms_px : each camera's own calibration RMS (step 2)
    row_error_rms_px, row_error_max_px : vertical offset of matching corners after
        rectification (0 for a perfect calibration)
    refined_intrinsics : True when the stereo fit refined the intrinsics
    """

    calibration: StereoCalibration
    views: list[ViewReport]
    rms_px: float
    left_rms_px: float
    right_rms_px: float
    row_error_rms_px: float
    row_error_max_px: float
    refined_intrinsics: bool
    problems: list[str] = field(default_factory=list)

    @property
    def used_views(self) -> int:
        """Views with the board found in both images."""
        return sum(v.used for v in self.views)


def _distortion_flags(settings: CalibrateConfig) -> int:
    flags = 0
    if settings.rational_model:
        flags |= cv2.CALIB_RATIONAL_MODEL
    if settings.fix_k3:
        flags |= cv2.CALIB_FIX_K3
    return flags


def calibrate_stereo(
    views: Sequence[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]],
    board: Chessboard,
    settings: CalibrateConfig,
    progress: Callable[[str], None] | None = None,
) -> CalibrationResult:
    """Calibrate a stereo pair from chessboard views.

    Parameters
    ----------
    views : (name, left, right) per view; left and right (H, W) uint8 grey of one size
    board : the chessboard shown
    settings : corner refinement, model and acceptance bounds
    progress : called with one line per view as corners are found

    Returns
    -------
    CalibrationResult; its ``problems`` lists the acceptance bounds that were exceeded (empty
    when the calibration is good)

    Raises
    ------
    DataError
        Images of different sizes, or fewer usable views than ``min_views``.
    """
    if not views:
        raise DataError("calibrate: no views given")
    height, width = views[0][1].shape[:2]
    size = (int(width), int(height))
    reports: list[ViewReport] = []
    image_left: list[NDArray[np.float32]] = []
    image_right: list[NDArray[np.float32]] = []
    used_index: list[int] = []
    for i, (name, left, right) in enumerate(views):
        for eye, image in (("left", left), ("right", right)):
            if image.shape[:2] != (height, width):
                raise DataError(
                    f"{name}: the {eye} image is {image.shape[1]}x{image.shape[0]}, the first "
                    f"view's are {width}x{height}"
                )
        corners_left = find_chessboard(left, board, settings)
        corners_right = find_chessboard(right, board, settings)
        reports.append(ViewReport(name, corners_left is not None, corners_right is not None))
        if corners_left is not None and corners_right is not None:
            image_left.append(corners_left)
            image_right.append(corners_right)
            used_index.append(i)
        if progress is not None:
            progress(
                f"{name}: board {'found' if corners_left is not None else 'NOT found'} left, "
                f"{'found' if corners_right is not None else 'NOT found'} right"
            )
    if len(used_index) < settings.min_views:
        missing = [r.name for r in reports if not r.used]
        raise DataError(
            f"calibrate: the board was found in both images of only {len(used_index)} of "
            f"{len(views)} views, camera.calibrate.min_views = {settings.min_views} are needed "
            f"(not found in: {', '.join(missing) or 'none'})"
        )
    obj = board.object_points()
    object_points = [obj] * len(used_index)
    dist_flags = _distortion_flags(settings)
    left_rms, K1, D1, _, _ = cv2.calibrateCamera(
        object_points, image_left, size, None, None, flags=dist_flags
    )
    right_rms, K2, D2, _, _ = cv2.calibrateCamera(
        object_points, image_right, size, None, None, flags=dist_flags
    )
    stereo_flags = dist_flags | (
        cv2.CALIB_USE_INTRINSIC_GUESS if settings.refine_intrinsics else cv2.CALIB_FIX_INTRINSIC
    )
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-9)
    (rms, K1, D1, K2, D2, R, T, _, _, _, _, per_view) = cv2.stereoCalibrateExtended(
        object_points,
        image_left,
        image_right,
        K1,
        D1,
        K2,
        D2,
        size,
        np.eye(3),
        np.zeros((3, 1)),
        flags=stereo_flags,
        criteria=criteria,
    )
    per_view = np.asarray(per_view, dtype=np.float64).reshape(-1, 2)
    for j, i in enumerate(used_index):
        r = reports[i]
        reports[i] = ViewReport(r.name, True, True, float(per_view[j, 0]), float(per_view[j, 1]))
    calibration = StereoCalibration(
        image_size=size,
        K1=np.asarray(K1, np.float64),
        D1=np.asarray(D1, np.float64).ravel(),
        K2=np.asarray(K2, np.float64),
        D2=np.asarray(D2, np.float64).ravel(),
        R=np.asarray(R, np.float64),
        T=np.asarray(T, np.float64).ravel(),
        rectified=False,
        rms_px=float(rms),
    )
    row_errors = _rectified_row_errors(calibration, image_left, image_right)
    row_rms = float(np.sqrt(np.mean(row_errors**2)))
    problems: list[str] = []
    if rms > settings.max_rms_px:
        problems.append(
            f"stereo RMS reprojection error {rms:.3f} px exceeds camera.calibrate.max_rms_px "
            f"= {settings.max_rms_px}"
        )
    if row_rms > settings.max_row_error_px:
        problems.append(
            f"rectified corners are {row_rms:.3f} px apart vertically (RMS), more than "
            f"camera.calibrate.max_row_error_px = {settings.max_row_error_px}"
        )
    return CalibrationResult(
        calibration=calibration,
        views=reports,
        rms_px=float(rms),
        left_rms_px=float(left_rms),
        right_rms_px=float(right_rms),
        row_error_rms_px=row_rms,
        row_error_max_px=float(np.max(np.abs(row_errors))),
        refined_intrinsics=settings.refine_intrinsics,
        problems=problems,
    )


def _rectified_row_errors(
    calib: StereoCalibration,
    image_left: list[NDArray[np.float32]],
    image_right: list[NDArray[np.float32]],
) -> NDArray[np.float64]:
    """(M,) float64 vertical offsets, pixels, of all matching corners in the rectified pair."""
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
        calib.K1,
        calib.D1,
        calib.K2,
        calib.D2,
        calib.image_size,
        calib.R,
        calib.T.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    left = np.concatenate(image_left).reshape(-1, 1, 2).astype(np.float64)
    right = np.concatenate(image_right).reshape(-1, 1, 2).astype(np.float64)
    rect_left = cv2.undistortPoints(left, calib.K1, calib.D1, R=R1, P=P1).reshape(-1, 2)
    rect_right = cv2.undistortPoints(right, calib.K2, calib.D2, R=R2, P=P2).reshape(-1, 2)
    return np.asarray(rect_left[:, 1] - rect_right[:, 1], dtype=np.float64)
