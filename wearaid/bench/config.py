"""Settings of the benchmarks: what is rendered, and how the peer library detects planes.

These are not part of the wearable's configuration (``wearaid.config.Config``): they say how
the benchmark measures, not how wearaid behaves.
"""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param

#: Built-in scenarios the speed benchmark walks by default: level ground, each kind of step,
#: stairs both ways, obstacles, a wall and the busiest street (clouds of every shape).
DEFAULT_SCENARIOS = (
    "flat_sidewalk",
    "curb_down",
    "step_up",
    "stairs_up",
    "stairs_down",
    "box_obstacle",
    "wall_ahead",
    "cluttered_street",
)


@dataclass(frozen=True)
class SpeedBenchConfig:
    """How ``wearaid bench`` renders and times the pipeline."""

    frames: int = param(
        48, help="timed frames per resolution, shared among the scenarios", min=1, max=100000
    )
    warmup_frames: int = param(
        2,
        help="untimed frames first (numba loads its compiled kernels on first call)",
        min=1,
        max=100,
    )
    seed: int = param(0, help="seed of the rendered textures and noise", min=0)
    scenario_gap_s: float = param(
        60.0,
        help="clock gap between two scenarios' walks fed to the cue policy (longer "
        "than any repeat interval, so one walk's cues do not rate-limit the next's)",
        unit="s",
        min=0.0,
        max=3600.0,
    )


@dataclass(frozen=True)
class PeerConfig:
    """Open3D's plane detection as the peer runs it (DESIGN.md's measure scores its labels).

    ``segment_plane``: RANSAC for the largest plane, its inliers removed, repeated until few
    points remain. ``detect_planar_patches``: Open3D's robust patch detector on estimated
    normals; a point inside a patch's box and near its plane belongs to it.
    """

    distance_threshold_m: float = param(
        0.05,
        help="segment_plane: inlier distance to a plane (best of 0.03 and 0.05 on the "
        "step scenarios; ours is 0.03 m at 1 m growing with depth squared)",
        unit="m",
        min=0.001,
        max=1.0,
    )
    ransac_n: int = param(3, help="segment_plane: points per hypothesis", min=3, max=10)
    num_iterations: int = param(1000, help="segment_plane: hypotheses per plane", min=1, max=100000)
    min_plane_points: int = param(
        60,
        help="a plane needs this many points (ours: planes.clustering.min_plane_points)",
        min=3,
        max=1000000,
    )
    stop_remaining_fraction: float = param(
        0.05,
        help="segment_plane: stop once fewer than this fraction of the valid points is left",
        min=0.0,
        max=1.0,
    )
    max_planes: int = param(40, help="segment_plane: at most this many planes", min=1, max=1000)
    normal_radius_m: float = param(
        0.25,
        help="patches: radius of the normal estimation "
        "(0.1 m leaves stereo-noisy ground tilted past 15 deg)",
        unit="m",
        min=0.005,
        max=2.0,
    )
    normal_max_nn: int = param(
        30, help="patches: neighbours of the normal estimation", min=3, max=1000
    )
    patch_knn: int = param(30, help="patches: neighbours of the patch growing", min=3, max=1000)
    normal_variance_threshold_deg: float = param(
        30.0,
        help="patches: Open3D's normal_variance_threshold_deg (its default 60 scored "
        "worse on the step scenarios)",
        unit="deg",
        min=1.0,
        max=90.0,
    )
    coplanarity_deg: float = param(
        60.0,
        help="patches: Open3D's coplanarity_deg (its default 75 scored worse)",
        unit="deg",
        min=1.0,
        max=90.0,
    )
    outlier_ratio: float = param(
        0.75, help="patches: Open3D's outlier_ratio (its default)", min=0.0, max=1.0
    )
    seed: int = param(0, help="Open3D's random seed (segment_plane's sampling)", min=0)
