"""From a stereo pair to an organized metric point cloud.

Rectification maps and the matcher are built once from the calibration (:class:`DepthStage`);
each frame is then remapped, matched with OpenCV's semi-global block matching (twice, half a
pixel apart, and averaged, to undo its sub-pixel locking; its own
left-right consistency check and speckle filter on; matches that carry a nearer surface's
disparity across its outline trimmed, see ``fattened``), and reprojected through the rectified
pinhole model into an (H, W, 3) float32 cloud in the left camera's frame, NaN where unknown.
A pair wider than ``depth.process_width_px`` is matched at 1/k of its size, and its
``depth.fine_rows`` (the near field) once more at twice that (at most its own size), folded
into the cloud.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.depth._kernels import mark_fattened_rows
from wearaid.depth.alignment import (
    AlignmentState,
    RowAlignment,
    measure_row_alignment,
    undo_row_alignment,
    update_alignment,
)
from wearaid.depth.calibration import StereoCalibration
from wearaid.depth.config import DepthConfig
from wearaid.errors import DataError

_SGBM_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
}


def _shift(image: NDArray[np.uint8], dx: float) -> NDArray[np.uint8]:
    """``image`` moved right by ``dx`` pixels (bilinear; edge columns repeated)."""
    m = np.array([[1.0, 0.0, dx], [0.0, 1.0, 0.0]], dtype=np.float32)
    return np.asarray(cv2.warpAffine(image, m, (image.shape[1], image.shape[0]),
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
                      dtype=np.uint8)


#: How far past a hole beside a match the fattening trim looks for the surface beyond it.
FATTENING_LOOK_THROUGH_PX = 64


def fattened(disparity: NDArray[np.float32], image: NDArray[np.uint8],
             config: DepthConfig) -> NDArray[np.bool_]:
    """(H, W) bool: the matches that carry a nearer surface's disparity across its outline
    (see ``wearaid/depth/_kernels.py``), sought along rows and along columns.

    ``disparity``: (H, W) float32 pixels, NaN unknown; ``image``: the left image it indexes.
    """
    if config.fattening_reach_px <= 0:
        return np.zeros(disparity.shape, dtype=np.bool_)
    grey = image.astype(np.float32)
    along_rows = _fattened_along_rows(disparity, grey, config)
    return along_rows | _fattened_along_rows(disparity.T, grey.T, config).T


def _fattened_along_rows(disparity: NDArray[np.float32], grey: NDArray[np.float32],
                         config: DepthConfig) -> NDArray[np.bool_]:
    """:func:`fattened` searched along the rows only. The intensity change between
    neighbours is taken after a 3-tap blur across the rows, so sensor noise on a single pixel
    does not make an outline."""
    across = np.asarray(cv2.GaussianBlur(np.ascontiguousarray(grey), (1, 3), 0),
                        dtype=np.float32)
    edges = np.zeros_like(across)
    edges[:, 1:] = np.abs(np.diff(across, axis=1))
    out = np.zeros(disparity.shape, dtype=np.bool_)
    mark_fattened_rows(np.ascontiguousarray(disparity), edges, config.fattening_reach_px,
                       config.fattening_jump_px, config.fattening_jump_share,
                       config.fattening_min_edge, FATTENING_LOOK_THROUGH_PX,
                       config.fattening_hole_px, out)
    return out


#: The widest disparity search the automatic range takes (SGBM's memory and time grow with it).
MAX_AUTO_DISPARITIES = 256


def resolve_num_disparities(config: DepthConfig, fb_px_m: float) -> int:
    """The disparity search range for a camera whose focal length times baseline is
    ``fb_px_m``: ``config.num_disparities`` when set, else the smallest multiple of 16 that
    reaches ``nearest_match_m`` (at most MAX_AUTO_DISPARITIES)."""
    if config.num_disparities:
        return config.num_disparities
    if not np.isfinite(fb_px_m) or fb_px_m <= 0:
        raise DataError(f"calibration: focal length x baseline must be positive, got {fb_px_m!r}")
    needed = fb_px_m / config.nearest_match_m - config.min_disparity
    return int(min(MAX_AUTO_DISPARITIES, 16 * max(1, int(np.ceil(needed / 16 - 1e-9)))))


def reduction_factor(width_px: int, process_width_px: int) -> int:
    """k: a pair ``width_px`` wide is matched at 1/k of its size to make a cloud about
    ``process_width_px`` wide (1 when that is 0, or the pair is no wider)."""
    return max(1, round(width_px / process_width_px)) if process_width_px else 1


def _block_median(
    image: NDArray[np.float32], k: int
) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
    """The median of the known values of each k x k block, and how many there are (NaN where
    none). A sort per block: NaN sorts last, so the known values lead."""
    rows, cols = image.shape[0] // k, image.shape[1] // k
    blocks = image.reshape(rows, k, cols, k).transpose(0, 2, 1, 3).reshape(rows, cols, k * k)
    ordered = np.sort(blocks, axis=2)
    count = np.isfinite(blocks).sum(axis=2)
    lo = np.maximum(count - 1, 0) // 2
    hi = np.maximum(count, 1) // 2
    low = np.take_along_axis(ordered, lo[..., None], 2)[..., 0]
    high = np.take_along_axis(ordered, hi[..., None], 2)[..., 0]
    median = 0.5 * (low + high)
    median[count == 0] = np.nan
    return median.astype(np.float32), count


def _sgbm(config: DepthConfig, num_disparities: int) -> Any:
    bs = config.block_size
    return cv2.StereoSGBM.create(
        minDisparity=config.min_disparity,
        numDisparities=num_disparities,
        blockSize=bs,
        P1=config.p1_per_channel * bs * bs,
        P2=config.p2_per_channel * bs * bs,
        disp12MaxDiff=config.disp12_max_diff,
        preFilterCap=config.pre_filter_cap,
        uniquenessRatio=config.uniqueness_ratio,
        speckleWindowSize=config.speckle_window_size,
        speckleRange=config.speckle_range,
        mode=_SGBM_MODES[config.mode],
    )


@dataclass(frozen=True)
class DepthResult:
    """The depth stage's output for one frame.

    Attributes
    ----------
    points : (H, W, 3) float32, camera frame (x right, y down, z forward), metres, NaN unknown;
        H x W is the camera's size, or 1/k of it (``depth.process_width_px``)
    disparity : (H, W) float32, pixels, NaN where invalid
    K : (3, 3) float64, intrinsics of the rectified left image the points index
    baseline_m : the rectified baseline
    left : (H, W) uint8, the rectified left image at the cloud's size
    timings_ms : stage name to milliseconds (rectify, align, disparity, cloud)
    alignment : the stream's row alignment after this frame (its ``correction`` was undone
        before matching); None where none was asked for
    alignment_measured : the pair's row misalignment measured on this frame, if it was
    """

    points: NDArray[np.float32]
    disparity: NDArray[np.float32]
    K: NDArray[np.float64]
    baseline_m: float
    left: NDArray[np.uint8]
    timings_ms: dict[str, float] = field(default_factory=dict)
    alignment: AlignmentState | None = None
    alignment_measured: RowAlignment | None = None


def _check_image(name: str, image: NDArray[np.uint8], size: tuple[int, int]) -> None:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 2:
        raise DataError(
            f"{name}: expected an (H, W) uint8 grey image, got "
            f"{getattr(image, 'dtype', type(image).__name__)} of shape "
            f"{getattr(image, 'shape', None)}"
        )
    if (image.shape[1], image.shape[0]) != size:
        raise DataError(
            f"{name}: expected {size[0]}x{size[1]} as calibrated, got "
            f"{image.shape[1]}x{image.shape[0]}"
        )


class DepthStage:
    """Rectify, match and reproject stereo pairs of one calibrated camera."""

    def __init__(self, calibration: StereoCalibration, config: DepthConfig) -> None:
        self.calibration = calibration
        self.config = config
        width, height = calibration.image_size
        self._maps: tuple[NDArray[Any], ...] | None = None
        if calibration.rectified:
            K = calibration.K1.copy()
            baseline = calibration.baseline_m
        else:
            R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
                calibration.K1,
                calibration.D1,
                calibration.K2,
                calibration.D2,
                (width, height),
                calibration.R,
                calibration.T.reshape(3, 1),
                flags=cv2.CALIB_ZERO_DISPARITY,
                alpha=0,
            )
            m1x, m1y = cv2.initUndistortRectifyMap(
                calibration.K1, calibration.D1, R1, P1, (width, height), cv2.CV_16SC2
            )
            m2x, m2y = cv2.initUndistortRectifyMap(
                calibration.K2, calibration.D2, R2, P2, (width, height), cv2.CV_16SC2
            )
            self._maps = (np.asarray(m1x), np.asarray(m1y), np.asarray(m2x), np.asarray(m2y))
            K = np.asarray(P1[:3, :3], dtype=np.float64)
            baseline = float(-P2[0, 3] / P2[0, 0])
        # A pair wider than the process width is matched at 1/factor of its size; the cloud,
        # its intrinsics and its disparities are then those of the reduced image.
        self.factor = reduction_factor(width, config.process_width_px)
        k = self.factor
        self.size = (width // k, height // k)
        self.K_native = K
        if k > 1:
            K = K.copy()
            K[0, 0] /= k
            K[1, 1] /= k
            K[0, 2] = (K[0, 2] + 0.5) / k - 0.5  # pixel centres: block k x k's centre
            K[1, 2] = (K[1, 2] + 0.5) / k - 0.5
        self.K = K
        self.baseline_m = baseline
        self.num_disparities = resolve_num_disparities(config, float(K[0, 0]) * baseline)
        self._matcher = _sgbm(config, self.num_disparities)
        # The rows matched again at twice the cloud's size (the camera's own for k = 2; a
        # wider camera is reduced to that first, which bounds their cost), in rows of that
        # size (whole 2 x 2 blocks), and their search range.
        top, bottom = (round(f * self.size[1]) * 2 for f in config.fine_rows)
        self.fine_rows = (top, bottom) if k > 1 and bottom > top else None
        self.fine_num_disparities = resolve_num_disparities(
            replace(config, num_disparities=0, nearest_match_m=config.fine_nearest_m),
            float(self.K_native[0, 0]) * 2.0 / k * baseline,
        )
        self._fine_matcher = (_sgbm(config, self.fine_num_disparities)
                              if self.fine_rows else None)
        width, height = self.size
        u = (np.arange(width, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
        v = (np.arange(height, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1])
        self._ray_x = np.broadcast_to(u[None, :], (height, width))
        self._ray_y = np.broadcast_to(v[:, None], (height, width))
        self._fb = np.float32(K[0, 0] * baseline)

    def rectify(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8]
    ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """Undistort and rectify a raw pair (identity for an already rectified camera)."""
        _check_image("left", left, self.calibration.image_size)
        _check_image("right", right, self.calibration.image_size)
        if self._maps is None:
            return left, right
        m1x, m1y, m2x, m2y = self._maps
        return (
            np.asarray(cv2.remap(left, m1x, m1y, cv2.INTER_LINEAR), dtype=np.uint8),
            np.asarray(cv2.remap(right, m2x, m2y, cv2.INTER_LINEAR), dtype=np.uint8),
        )

    def _match(self, left: NDArray[np.uint8], right: NDArray[np.uint8],
               matcher: Any = None) -> NDArray[np.float32]:
        """One SGBM match in pixels, NaN where it failed."""
        raw = np.asarray((matcher or self._matcher).compute(left, right))
        disp = raw.astype(np.float32) * np.float32(1.0 / 16.0)
        disp[raw <= self.config.min_disparity * 16] = np.nan
        return disp

    def _dithered_match(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], matcher: Any = None
    ) -> NDArray[np.float32]:
        """The mean of two matches whose disparities are offset by ``dither_px``.

        SGBM's sub-pixel step (a parabola through aggregated costs) pulls estimates toward
        whole pixels: on a slanted ground the disparity becomes a staircase of plateaus, which
        the plane fits read as small fronto-parallel faces. Shifting the left and right images
        by a quarter of the offset each way (both runs resampled alike) moves the locking
        points by half a pixel between the runs, and the mean cancels the bias's main part.
        Where the runs disagree by more than ``dither_agreement_px`` the pixel is unknown.

        With ``dither_flip`` the second run matches the pair upside down. OpenCV's one-pass
        modes aggregate costs only along paths that come from above (and from the sides), so
        each estimate lags toward the rows above it: by about 0.4-0.8 rows on a textured
        ramp, by a row or more on faint texture (a shaded riser takes the tread above's
        depth). Upside down the paths come from below and the lag reverses; the mean cancels
        it, and a pixel the two path orders disagree on is dropped.
        """
        q = self.config.dither_px / 4.0
        a = self._match(_shift(left, q), _shift(right, -q), matcher) - np.float32(2 * q)
        b_left, b_right = _shift(left, -q), _shift(right, q)
        if self.config.dither_flip:
            flipped = self._match(np.ascontiguousarray(b_left[::-1]),
                                  np.ascontiguousarray(b_right[::-1]), matcher)
            b = flipped[::-1] + np.float32(2 * q)
        else:
            b = self._match(b_left, b_right, matcher) + np.float32(2 * q)
        with np.errstate(invalid="ignore"):
            agree = np.abs(a - b) <= self.config.dither_agreement_px
        return np.where(agree, 0.5 * (a + b), np.nan).astype(np.float32)

    def disparity(self, left: NDArray[np.uint8], right: NDArray[np.uint8],
                  matcher: Any = None) -> NDArray[np.float32]:
        """Disparity in pixels of a rectified pair at its own size, NaN where matching
        failed (``matcher``: another search range than the cloud's)."""
        if self.config.dither_px > 0:
            disp = self._dithered_match(left, right, matcher)
        else:
            disp = self._match(left, right, matcher)
        # The matching window hangs over the image's top and bottom there: no real match.
        border = self.config.block_size // 2 + self.config.border_margin_px
        disp[:border] = np.nan
        disp[disp.shape[0] - border :] = np.nan
        if self.config.texture_threshold > 0:
            # Where there is no texture to match, SGBM still returns a (smoothed) guess.
            grad = np.abs(np.asarray(cv2.Sobel(left, cv2.CV_32F, 1, 0, ksize=3))) * 0.25
            size = (self.config.block_size, self.config.block_size)
            texture = np.asarray(cv2.boxFilter(grad, -1, size))
            disp[texture < self.config.texture_threshold] = np.nan
        disp[fattened(disp, left, self.config)] = np.nan
        return disp

    def _resized(self, image: NDArray[np.uint8], scale: int) -> NDArray[np.uint8]:
        """A rectified image at ``scale`` times the cloud's size, area-averaged (whole blocks
        of the camera's pixels: its last odd rows and columns are cut)."""
        k = self.factor
        return np.asarray(cv2.resize(image[: self.size[1] * k, : self.size[0] * k],
                                     (scale * self.size[0], scale * self.size[1]),
                                     interpolation=cv2.INTER_AREA), dtype=np.uint8)

    def reduce(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """A rectified image at the cloud's size (area-averaged; itself when not reduced)."""
        return image if self.factor == 1 else self._resized(image, 1)

    def sample(self, image: NDArray[Any]) -> NDArray[Any]:
        """A per-pixel map of the camera's size (truth: labels, plane ids, depth) on the cloud's
        grid: each k x k block's pixel nearest its centre (nothing averaged across an edge)."""
        k = self.factor
        if k == 1:
            return image
        return image[k // 2 :: k, k // 2 :: k][: self.size[1], : self.size[0]]

    def match(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> NDArray[np.float32]:
        """The cloud's disparity (pixels of the cloud's grid) of a rectified pair: matched at
        the cloud's size, with ``fine_rows`` matched again at twice that size and folded in."""
        return self._match_pair(left, right, self.reduce(left))

    def _match_pair(self, left: NDArray[np.uint8], right: NDArray[np.uint8],
                    small_left: NDArray[np.uint8]) -> NDArray[np.float32]:
        """:meth:`match`, given the left image already at the cloud's size."""
        disp = self.disparity(small_left, self.reduce(right))
        if self.fine_rows is None:
            return disp
        if self.factor != 2:  # twice the cloud's size is the camera's own for k = 2
            left, right = self._resized(left, 2), self._resized(right, 2)
        k = 2  # fine pixels per cloud pixel, each way
        top, bottom = self.fine_rows
        margin = self.config.block_size // 2 + self.config.border_margin_px
        a, b = max(0, top - margin), min(left.shape[0], bottom + margin)
        fine = self.disparity(left[a:b], right[a:b], self._fine_matcher)
        # The margin rows give the band's first and last rows a whole window; then they go.
        if a > 0:
            fine = fine[top - a:]
        if b < left.shape[0]:
            fine = fine[: bottom - top]
        rows, cols = (bottom - top) // k, self.size[0]
        folded, count = _block_median(fine[: rows * k, : cols * k], k)
        band = disp[top // k: top // k + rows]
        # Where the reduced match found a point nearer than the full-size search reaches, the
        # full-size one can only be wrong there.
        reach = (self.fine_num_disparities - 1) / k
        with np.errstate(invalid="ignore"):
            use = (count * 2 >= k * k) & ~(band >= reach)
        band[use] = folded[use] / np.float32(k)
        return disp

    def reproject(self, disparity: NDArray[np.float32]) -> NDArray[np.float32]:
        """The organized cloud of a disparity map, range-limited."""
        with np.errstate(divide="ignore", invalid="ignore"):
            z = self._fb / disparity
        z[(z < self.config.min_range_m) | (z > self.config.max_range_m)] = np.nan
        points = np.empty((*disparity.shape, 3), dtype=np.float32)
        np.multiply(self._ray_x, z, out=points[..., 0])
        np.multiply(self._ray_y, z, out=points[..., 1])
        points[..., 2] = z
        return points

    def measure_alignment(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8]
    ) -> RowAlignment | None:
        """The row misalignment of a rectified pair (None: too few corners matched)."""
        return measure_row_alignment(left, right, self.K_native, self.config)

    def update_alignment(
        self, state: AlignmentState, measured: RowAlignment | None
    ) -> AlignmentState:
        """A stream's alignment state after one more measurement of this camera's."""
        return update_alignment(state, measured, self.K_native, self.calibration.image_size,
                                self.config)

    def process(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], *,
        alignment: AlignmentState | None = None, measure: bool = False,
    ) -> DepthResult:
        """Rectify, match and reproject one raw pair, timing each step.

        ``alignment``: the stream's row alignment so far, whose correction is undone before
        matching; with ``measure`` this pair's misalignment is measured first and folded in
        (a frame on its own: ``AlignmentState()`` and ``measure=True``). None, or
        ``depth.align_rows`` off: the pair is matched as rectified.
        """
        t0 = time.perf_counter()
        rl, rr = self.rectify(left, right)
        t1 = time.perf_counter()
        measured = None
        if alignment is not None and self.config.align_rows:
            if measure:
                measured = self.measure_alignment(rl, rr)
                alignment = self.update_alignment(alignment, measured)
            if alignment.correction is not None:
                rr = undo_row_alignment(rr, alignment.correction, self.K_native)
        t_align = time.perf_counter()
        small_left = self.reduce(rl)
        disp = self._match_pair(rl, rr, small_left)
        t2 = time.perf_counter()
        points = self.reproject(disp)
        t3 = time.perf_counter()
        return DepthResult(
            points=points,
            disparity=disp,
            K=self.K,
            baseline_m=self.baseline_m,
            left=small_left,
            timings_ms={
                "rectify": (t1 - t0) * 1e3,
                "align": (t_align - t1) * 1e3,
                "disparity": (t2 - t_align) * 1e3,
                "cloud": (t3 - t2) * 1e3,
            },
            alignment=alignment,
            alignment_measured=measured,
        )
