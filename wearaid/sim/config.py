"""Settings of the simulated eyepiece: the stereo rig it renders, its noise, and the walker."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class SimRigConfig:
    """The simulated stereo camera (Bumblebee-like by default)."""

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


@dataclass(frozen=True)
class SimConfig:
    """The simulator: rig, noise, default pose and reproducibility."""

    rig: SimRigConfig = param(factory=SimRigConfig, help="the simulated stereo rig")
    noise: SimNoiseConfig = param(factory=SimNoiseConfig, help="image and IMU noise")
    camera_height_m: float = param(
        1.65, help="eyepiece height above the ground", unit="m", min=0.3, max=2.5
    )
    pitch_deg: float = param(
        30.0, help="downward pitch of the eyepiece", unit="deg", min=0.0, max=80.0
    )
    seed: int = param(0, help="random seed of textures and noise", min=0)
    scenario: str = param("cluttered_street", help="scenario walked when none is given")
    realtime: bool = param(True, help="deliver frames at the rig's rate (false: as fast as read)")
