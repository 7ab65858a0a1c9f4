"""Settings of the simulated eyepiece: the stereo rig it renders, its noise, and the walker."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class SimRigConfig:
    """The simulated stereo camera (Bumblebee-like by default; config/sim640.yaml: a 640x480
    head, which the depth stage matches at depth.process_width_px with its near rows at full
    size)."""

    width_px: int = param(320, help="image width", unit="px", min=64, max=4096)
    height_px: int = param(240, help="image height", unit="px", min=48, max=4096)
    hfov_deg: float = param(66.0, help="horizontal field of view", unit="deg", min=20.0, max=150.0)
    baseline_m: float = param(
        0.12,
        help="distance between the two optical centres",
        unit="m",
        min=0.0,
        max=1.0,
        min_exclusive=True,
    )
    fps: float = param(
        15.0, help="frames delivered per second of walk", unit="Hz", min=0.5, max=120.0
    )


@dataclass(frozen=True)
class SimNoiseConfig:
    """What makes simulated images as hard as real ones."""

    sensor_sigma: float = param(3.0, help="Gaussian sensor noise, grey levels", min=0.0, max=50.0)
    gain_right: float = param(
        0.93, help="brightness gain of the right camera vs the left", min=0.5, max=1.5
    )
    offset_right: float = param(
        6.0, help="brightness offset of the right camera, grey levels", min=-50.0, max=50.0
    )
    shadows: bool = param(True, help="cast soft shadows of trees and buildings on the ground")
    vignetting: float = param(
        0.25, help="fraction of brightness lost at the image corners", min=0.0, max=0.9
    )
    imu_sigma_deg: float = param(
        1.0, help="noise of the IMU's gravity direction", unit="deg", min=0.0, max=20.0
    )
    imu_mount_error_deg: tuple[float, float] = param(
        (0.0, 0.0), help="a constant error of the IMU's mounting (imu.iio.camera_from_imu set "
        "wrong): its up turned about the camera's x axis (pitch) and z axis (roll)",
        unit="deg", min=-30.0, max=30.0,
    )
    blur_sigma_px: float = param(
        0.6,
        help="optical blur (Gaussian PSF) of both cameras; also softens aliased silhouettes",
        unit="px",
        min=0.0,
        max=5.0,
    )
    right_misalignment_deg: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        help="[pitch, yaw, roll]: the right camera turned this far about its own x, y and z "
        "axes, which the calibration does not know (a rig knocked after calibration, or a "
        "calibration's residual): pitch and roll leave rows misaligned (vertical disparity), "
        "yaw adds a constant to every disparity (a depth bias growing with distance)",
        unit="deg",
        min=-5.0,
        max=5.0,
    )
    right_delay_ms: float = param(
        0.0,
        help="the right camera exposes this long after the left (two cameras not triggered "
        "together; capture pairs them within camera.opencv.max_skew_s, 10 ms): while the head "
        "turns the pair is taken from two poses, which turns the right camera by the head's "
        "rotation in that time and moves it by its travel; 0: synchronised",
        unit="ms",
        min=0.0,
        max=100.0,
    )
    jpeg_quality: int = param(
        0,
        help="both images JPEG-compressed at this quality (1-100) as an MJPEG camera or a "
        "compressed recording delivers them: 8x8 blocks, fine texture lost; 0 leaves them "
        "as rendered",
        min=0,
        max=100,
    )
    covered_s: tuple[float, float] = param(
        (0.0, 0.0),
        help="[start, end] of the walk (s) during which a hand covers both lenses: the scene "
        "goes dark and even, and the auto-exposure turns it into a grey of sensor noise (the "
        "daemon must say vision is blocked); [0, 0]: never",
        unit="s",
        min=0.0,
        max=3600.0,
    )
    frozen_s: tuple[float, float] = param(
        (0.0, 0.0),
        help="[start, end] of the walk (s) during which the camera hands over its first image "
        "of that interval again and again (a driver returning a stale buffer), with fresh "
        "timestamps (the daemon must say vision is offline); [0, 0]: never",
        unit="s",
        min=0.0,
        max=3600.0,
    )
    exposure_ms: float = param(
        0.0,
        help="motion blur: each pixel integrates the scene over this much of the walker's "
        "motion (head nodding, scanning, bob and the walk itself), centred on the frame's "
        "time; 0 renders sharp frames",
        unit="ms",
        min=0.0,
        max=100.0,
    )

    def __post_init__(self) -> None:
        for key in ("covered_s", "frozen_s"):
            start, end = getattr(self, key)
            if end < start:
                raise ValueError(f"{key}: expected [start, end] with start <= end, got "
                                 f"{[start, end]!r}")


@dataclass(frozen=True)
class SimLightConfig:
    """Default lighting of a scenario (a scenario's ``lighting:`` overrides it)."""

    sun_elevation_deg: float = param(
        45.0, help="sun's height above the horizon", unit="deg", min=5.0, max=90.0
    )
    sun_azimuth_deg: float = param(
        -120.0,
        help="sun's direction, 0 = +z, positive toward +x",
        unit="deg",
        min=-180.0,
        max=180.0,
    )
    ambient: float = param(0.35, help="sky light as a fraction of full sunlight", min=0.0, max=1.0)
    exposure: float = param(
        230.0, help="grey level of a white surface in full sun", min=10.0, max=400.0
    )
    target_grey: float = param(
        105.0,
        help="auto-exposure: mean grey level of the left image (0: fixed exposure)",
        min=0.0,
        max=250.0,
    )
    highlight_grey: float = param(
        240.0,
        help="auto-exposure never puts the brightest 1% of the left image above this",
        min=1.0,
        max=255.0,
    )
    sky_zenith: float = param(175.0, help="grey level of the sky overhead", min=0.0, max=255.0)
    sky_horizon: float = param(
        235.0, help="grey level of the sky at the horizon", min=0.0, max=255.0
    )
    penumbra_deg: float = param(
        1.5,
        help="angular softness of shadow edges (sun disc plus blur)",
        unit="deg",
        min=0.1,
        max=20.0,
    )


@dataclass(frozen=True)
class SimRenderConfig:
    """How surfaces are sampled."""

    texel_m: float = param(
        0.008,
        help="size of one texel of the finest texture level",
        unit="m",
        min=0.001,
        max=0.1,
    )
    texture_px: int = param(
        512,
        help="side of each material's texture tile (a power of two)",
        unit="px",
        min=64,
        max=4096,
    )
    macro_texel_m: float = param(
        0.2,
        help="texel of the large-scale brightness variation that hides tiling",
        unit="m",
        min=0.01,
        max=5.0,
    )
    near_m: float = param(
        0.05,
        help="nearest depth that is rendered",
        unit="m",
        min=0.001,
        max=1.0,
        min_exclusive=True,
    )
    far_m: float = param(200.0, help="extent of the ground plane", unit="m", min=5.0, max=5000.0)
    shadow_samples: int = param(
        5,
        help="rays toward the sun's disc per shadow test of a block (soft edges)",
        min=1,
        max=32,
    )
    horizontal_tolerance_deg: float = param(
        15.0,
        help="a surface within this of level is labelled horizontal",
        unit="deg",
        min=0.0,
        max=45.0,
    )
    vertical_tolerance_deg: float = param(
        15.0,
        help="a surface within this of plumb is labelled vertical",
        unit="deg",
        min=0.0,
        max=45.0,
    )

    def __post_init__(self) -> None:
        if self.texture_px & (self.texture_px - 1):
            raise ValueError(f"texture_px: expected a power of two, got {self.texture_px!r}")


@dataclass(frozen=True)
class SimWalkerConfig:
    """How the simulated walker's body carries the eyepiece."""

    height_smoothing_s: float = param(
        0.3,
        help="time over which the head follows a change of walkable height",
        unit="s",
        min=0.0,
        max=3.0,
    )
    step_hz: float = param(
        1.8,
        help="step frequency (head bob and pitch; roll at half of it)",
        unit="Hz",
        min=0.2,
        max=4.0,
    )
    scan_period_s: float = param(
        4.5, help="period of the slow side-to-side head scanning", unit="s", min=0.5, max=60.0
    )
    turn_duration_s: float = param(
        1.0, help="time a heading change of walk.turns takes", unit="s", min=0.0, max=10.0
    )


@dataclass(frozen=True)
class SimConfig:
    """The simulator: rig, noise, default pose and reproducibility."""

    rig: SimRigConfig = param(factory=SimRigConfig, help="the simulated stereo rig")
    noise: SimNoiseConfig = param(factory=SimNoiseConfig, help="image and IMU noise")
    light: SimLightConfig = param(factory=SimLightConfig, help="default lighting")
    render: SimRenderConfig = param(factory=SimRenderConfig, help="surface sampling")
    walker: SimWalkerConfig = param(factory=SimWalkerConfig, help="the walker's gait")
    camera_height_m: float = param(
        1.65, help="eyepiece height above the ground", unit="m", min=0.3, max=2.5
    )
    pitch_deg: float = param(
        30.0, help="downward pitch of the eyepiece", unit="deg", min=0.0, max=80.0
    )
    seed: int = param(0, help="random seed of textures and noise", min=0)
    scenario: str = param("cluttered_street", help="scenario walked when none is given")
    realtime: bool = param(True, help="deliver frames at the rig's rate (false: as fast as read)")
