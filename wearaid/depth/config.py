"""Settings of the depth stage: rectification, semi-global matching, filtering, range."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class DepthConfig:
    """OpenCV StereoSGBM and the filters around it (see cv2.StereoSGBM_create)."""

    num_disparities: int = param(
        0, help="disparity search range; a multiple of 16, or 0 for the smallest that matches "
        "points as near as nearest_match_m with the camera's own focal length and baseline "
        "(64 px for the simulated 320x240 rig; 128 at 640x480)", unit="px", min=0, max=512
    )
    nearest_match_m: float = param(
        0.47, help="with num_disparities 0: the nearest point the matcher must reach (a point "
        "nearer than its range is not just lost, it is matched wrongly: a false far point)",
        unit="m", min=0.1, max=10.0,
    )
    min_disparity: int = param(0, help="smallest disparity searched", unit="px", min=0, max=256)
    block_size: int = param(9, help="matching window side; odd", unit="px", min=1, max=31)
    p1_per_channel: int = param(
        16, help="SGBM P1 = this * block_size^2 (small changes)", min=0, max=1000
    )
    p2_per_channel: int = param(
        32, help="SGBM P2 = this * block_size^2 (large jumps)", min=0, max=4000
    )
    uniqueness_ratio: int = param(
        10, help="margin by which the best match must win", unit="%", min=0, max=100
    )
    disp12_max_diff: int = param(
        1, help="left-right consistency tolerance; -1 disables", unit="px", min=-1, max=64
    )
    pre_filter_cap: int = param(31, help="clip of the x-derivative prefilter", min=1, max=63)
    speckle_window_size: int = param(
        100, help="largest blob removed as speckle; 0 disables", unit="px", min=0, max=10000
    )
    speckle_range: int = param(
        2, help="disparity variation inside one speckle blob", unit="px", min=0, max=64
    )
    texture_threshold: float = param(
        0.5, help="pixels whose window has a mean horizontal gradient below this are left "
        "unknown (a saturated sky, blank walls: matching there is a guess); 0 disables. Real "
        "asphalt at the cloud's size is faint (KITTI's road ahead at a quarter size: a mean "
        "1.7, and 1.5 left 43% of it unmatched, which SGBM matches within 1 px)",
        unit="grey levels/px", min=0.0, max=100.0,
    )
    border_margin_px: int = param(
        2, help="rows beyond half the block at the image's top and bottom left unknown",
        unit="px", min=0, max=64,
    )
    dither_px: float = param(
        0.5, help="match twice with the pair shifted to disparity offsets this far apart and "
        "average: SGBM's sub-pixel estimate locks onto whole pixels and the half-pixel offset "
        "cancels that bias; 0 matches once (half the time)", unit="px", min=0.0, max=1.0,
    )
    dither_agreement_px: float = param(
        1.0, help="with dither_px, a pixel is kept only where the two matches agree this well",
        unit="px", min=0.0, max=16.0,
    )
    dither_flip: bool = param(
        False, help="with dither_px, the second match runs on the pair turned upside down: "
        "SGBM's one-pass paths all come from above, so a match lags toward the rows above "
        "(most where texture is faint); the flipped one lags the other way and the mean "
        "cancels it",
    )
    fattening_reach_px: int = param(
        6, help="a pixel within this distance of a depth edge, separated from the nearer "
        "surface by an intensity edge and joined to the farther one without one, carries the "
        "nearer one's disparity borrowed by the matching window and is left unknown "
        "(wearaid/depth/_kernels.py); about half the window; 0 keeps every match",
        unit="px", min=0, max=64,
    )
    fattening_jump_px: float = param(
        1.0, help="a depth edge, for fattening_reach_px, is a drop in disparity of at least "
        "this", unit="px", min=0.0, max=64.0,
    )
    fattening_jump_share: float = param(
        0.15, help="... and of at least this share of the nearer pixel's disparity",
        min=0.0, max=1.0,
    )
    fattening_min_edge: float = param(
        10.0, help="the change in (lightly smoothed) intensity between two neighbouring pixels "
        "that counts as an object's outline", unit="grey levels", min=0.0, max=255.0,
    )
    fattening_hole_px: int = param(
        8, help="an unknown run at least this long beside a match counts as the farther "
        "surface (the band occluded in the right image, before a background too plain to "
        "match); a shorter run counts as that only where the first match beyond it, at most "
        "64 px on, is farther", unit="px", min=1, max=4096,
    )
    mode: str = param("sgbm_3way", help="'sgbm', 'hh' or 'sgbm_3way' (faster, 3 directions)")
    process_width_px: int = param(
        320, help="clouds are made about this wide: a wider camera's rectified pair is matched "
        "at 1/k of its size (k the whole ratio of the widths, at least 1), and fine_rows of it "
        "again at twice that size; 0 matches every camera at its own size", unit="px", min=0,
        max=4096,
    )
    fine_rows: tuple[float, float] = param(
        (0.45, 1.0), help="with process_width_px reducing the pair: the rows (fractions of the "
        "image height, from the top) matched again at twice the cloud's size (a 640x480 "
        "camera's own; a wider one is reduced to that) and folded into the cloud (the median "
        "of each 2 x 2 block). A head-worn camera sees the next 1-3 m there, where the treads "
        "of a flight down are strips a few rows tall that the reduced match blends into one "
        "slope; [0, 0] none", min=0.0, max=1.0,
    )
    fine_nearest_m: float = param(
        1.0, help="the nearest point the match of fine_rows reaches (its search range "
        "follows; where the reduced match found a nearer point, that point stays)",
        unit="m", min=0.1, max=10.0,
    )
    align_rows: bool = param(
        True, help="measure the rectified pair's residual row misalignment (the right camera "
        "turned about its x axis or its optical axis since calibration) on corner features, "
        "and resample the right image to undo it before matching"
    )
    align_every_frames: int = param(
        15, help="a stream measures the alignment on every this many frames (it changes only "
        "when the rig is knocked or flexes)", unit="frames", min=1, max=100000,
    )
    align_history: int = param(
        5, help="the correction is the median of this many latest measurements (a rig "
        "knocked mid-walk is corrected, or reported, from the third measurement after)",
        min=1, max=1000,
    )
    align_features: int = param(
        300, help="corners sought in the left image for a measurement", min=10, max=5000
    )
    align_min_matches: int = param(
        40, help="a measurement needs this many corners followed into the right image and "
        "back", min=3, max=5000,
    )
    align_min_correction_px: float = param(
        0.25, help="a correction whose largest vertical offset in the image is smaller than "
        "this is not applied (one frame's measurement of an aligned simulated pair: median "
        "0.04 px, at most 0.24; and so small an offset costs the matcher little)", unit="px",
        min=0.0, max=10.0,
    )
    align_max_deg: float = param(
        1.0, help="a misalignment beyond this (pitch or roll) is not corrected: the rig is "
        "reported misaligned and its depth is not trusted", unit="deg", min=0.0, max=10.0,
    )
    offset_check: bool = param(
        True, help="a stream reads the pair's disparity offset (a right camera yawed since "
        "calibration, which rows cannot show) off its ground against the IMU's gravity, and "
        "reports it (wearaid/depth/offset.py); it is not undone"
    )
    offset_history: int = param(
        90, help="the reported offset is the median of this many latest frames' readings (a "
        "frame's reading spreads by half a pixel or more)", unit="frames", min=1, max=100000,
    )
    offset_min_frames: int = param(
        30, help="no offset is reported before this many frames have given a reading",
        unit="frames", min=1, max=100000,
    )
    offset_min_ground_points: int = param(
        3000, help="a frame gives a reading when its ground plane has this many points",
        min=10, max=10000000,
    )
    offset_max_px: float = param(
        1.0, help="an offset beyond this is logged as a drift to recalibrate (0.23 deg of yaw "
        "at 320 px; the simulated walks, unturned, end at -0.2 to +0.5 px, the ramp at +0.9: "
        "a slope reads as an offset too)",
        unit="px", min=0.0, max=100.0,
    )
    min_range_m: float = param(
        0.3, help="points nearer than this are dropped", unit="m", min=0.0, max=10.0
    )
    max_range_m: float = param(
        6.0, help="points farther than this are dropped", unit="m", min=0.5, max=100.0
    )

    def __post_init__(self) -> None:
        if self.num_disparities % 16:
            raise ValueError(
                f"num_disparities: expected a multiple of 16, got {self.num_disparities!r}"
            )
        if self.block_size % 2 == 0:
            raise ValueError(f"block_size: expected an odd number, got {self.block_size!r}")
        if self.mode not in ("sgbm", "hh", "sgbm_3way"):
            raise ValueError(f"mode: expected 'sgbm', 'hh' or 'sgbm_3way', got {self.mode!r}")
        if self.fine_rows[1] < self.fine_rows[0]:
            raise ValueError(
                "fine_rows: expected [top, bottom] with top <= bottom, got "
                f"{list(self.fine_rows)!r}"
            )
        if self.max_range_m <= self.min_range_m:
            raise ValueError(
                f"max_range_m: expected more than min_range_m ({self.min_range_m!r}), "
                f"got {self.max_range_m!r}"
            )
