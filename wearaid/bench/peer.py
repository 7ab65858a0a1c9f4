"""The peer: Open3D's plane detection on our clouds, scored and timed as ours are.

The frames are those of ``wearaid eval planes`` (rendered step scenarios through our depth
stage). Each Open3D plane is classified horizontal, vertical or other by the angle between its
normal and the frame's up vector, with our thresholds (``planes.clustering.horizontal_max_deg``
and ``vertical_min_deg``); every point takes its plane's class, and a point on no plane is
unassigned, which DESIGN.md's measure counts as misclassified. The time is the wall time from
the (H, W, 3) cloud to the (H, W) labels, Open3D's conversions included, as
:func:`wearaid.evaluate.planes.run_method` times ours from the cloud to the model.

Open3D is an optional benchmark extra (``pip install -e .[bench]``); without it the
comparison is skipped with :data:`MISSING_OPEN3D`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wearaid.bench.config import PeerConfig
from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_OTHER, LABEL_VERTICAL
from wearaid.config import Config
from wearaid.errors import ConfigError, DataError
from wearaid.evaluate.planes import METHODS, EvalFrame, misclassification, run_method
from wearaid.planes.config import ClusterConfig

#: The peer's methods, beside ours (wearaid.evaluate.planes.METHODS).
PEER_METHODS = ("open3d_segment_plane", "open3d_planar_patches")

MISSING_OPEN3D = (
    "open3d is not installed: the peer comparison is skipped (install it with "
    "`pip install -e .[bench]` or `pip install open3d`; on Debian its wheel also "
    "needs the libusb-1.0-0 package)"
)


def open3d_problem() -> str | None:
    """None when Open3D imports, else why it does not (a message for the walker's engineer)."""
    try:
        import open3d  # noqa: F401
    except ModuleNotFoundError as exc:
        if exc.name == "open3d":
            return MISSING_OPEN3D
        return f"open3d is installed but does not import ({exc}): the peer comparison is skipped"
    except (ImportError, OSError) as exc:
        return f"open3d is installed but does not import ({exc}): the peer comparison is skipped"
    return None


def class_of_normal(
    normal: NDArray[np.float64], up: NDArray[np.float64], cluster: ClusterConfig
) -> int:
    """LABEL_HORIZONTAL, LABEL_VERTICAL or LABEL_OTHER of a plane by its tilt from level.

    Parameters
    ----------
    normal, up : (3,) float64, camera frame (any length, either sign)
    cluster : our thresholds (``horizontal_max_deg``, ``vertical_min_deg``)
    """
    n = np.asarray(normal, dtype=np.float64)
    u = np.asarray(up, dtype=np.float64)
    norms = float(np.linalg.norm(n) * np.linalg.norm(u))
    if not norms > 0:
        raise DataError(f"normal: expected a non-zero vector, got {normal!r} (up {up!r})")
    tilt_deg = float(np.degrees(np.arccos(min(1.0, abs(float(n @ u)) / norms))))
    if tilt_deg <= cluster.horizontal_max_deg:
        return LABEL_HORIZONTAL
    if tilt_deg >= cluster.vertical_min_deg:
        return LABEL_VERTICAL
    return LABEL_OTHER


def _valid_points(points: NDArray[np.float32]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    flat = points.reshape(-1, 3)
    valid = np.flatnonzero(np.isfinite(flat).all(axis=1) & (flat[:, 2] > 0))
    return valid, flat[valid].astype(np.float64)


def segment_plane_labels(
    points: NDArray[np.float32],
    up: NDArray[np.float64],
    peer: PeerConfig,
    cluster: ClusterConfig,
) -> tuple[NDArray[np.uint8], int]:
    """Open3D ``segment_plane`` repeated: the largest plane, its inliers out, again.

    Parameters
    ----------
    points : (H, W, 3) float32, camera frame, metres, NaN where unknown
    up : (3,) float64 up vector of the frame, camera frame

    Returns
    -------
    (H, W) uint8 labels (0 where no plane took the point) and the number of planes.
    """
    import open3d as o3d

    height, width = points.shape[:2]
    labels = np.zeros(height * width, dtype=np.uint8)
    index, xyz = _valid_points(points)
    o3d.utility.random.seed(peer.seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    remaining = index
    stop = max(peer.min_plane_points, int(peer.stop_remaining_fraction * len(index)))
    planes = 0
    while len(remaining) >= stop and planes < peer.max_planes:
        model, inliers = cloud.segment_plane(
            peer.distance_threshold_m, peer.ransac_n, peer.num_iterations
        )
        if len(inliers) < peer.min_plane_points:
            break
        inliers_arr = np.asarray(inliers, dtype=np.int64)
        labels[remaining[inliers_arr]] = class_of_normal(np.asarray(model[:3]), up, cluster)
        planes += 1
        cloud = cloud.select_by_index(inliers, invert=True)
        remaining = np.delete(remaining, inliers_arr)
    return labels.reshape(height, width), planes


def planar_patches_labels(
    points: NDArray[np.float32],
    up: NDArray[np.float64],
    peer: PeerConfig,
    cluster: ClusterConfig,
) -> tuple[NDArray[np.uint8], int]:
    """Open3D ``detect_planar_patches`` on estimated normals; a point takes its patch's class.

    A patch is an oriented box whose third axis is the plane's normal; a point inside several
    boxes belongs to the one with the most points (boxes taken largest first).

    Returns
    -------
    (H, W) uint8 labels (0 where no patch holds the point) and the number of patches.
    """
    import open3d as o3d

    height, width = points.shape[:2]
    labels = np.zeros(height * width, dtype=np.uint8)
    index, xyz = _valid_points(points)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    cloud.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=peer.normal_radius_m, max_nn=peer.normal_max_nn)
    )
    patches = cloud.detect_planar_patches(
        normal_variance_threshold_deg=peer.normal_variance_threshold_deg,
        coplanarity_deg=peer.coplanarity_deg,
        outlier_ratio=peer.outlier_ratio,
        min_plane_edge_length=0.0,
        min_num_points=peer.min_plane_points,
        search_param=o3d.geometry.KDTreeSearchParamKNN(knn=peer.patch_knn),
    )
    members = [
        np.asarray(box.get_point_indices_within_bounding_box(cloud.points), dtype=np.int64)
        for box in patches
    ]
    taken = np.zeros(len(index), dtype=bool)
    for k in sorted(range(len(patches)), key=lambda k: -len(members[k])):
        free = members[k][~taken[members[k]]]
        normal = np.asarray(patches[k].R, dtype=np.float64)[:, 2]
        labels[index[free]] = class_of_normal(normal, up, cluster)
        taken[free] = True
    return labels.reshape(height, width), len(patches)


_PEERS: dict[str, Callable[..., tuple[NDArray[np.uint8], int]]] = {
    "open3d_segment_plane": segment_plane_labels,
    "open3d_planar_patches": planar_patches_labels,
}


def run_peer_method(
    frame: EvalFrame, config: Config, peer: PeerConfig, method: str
) -> tuple[NDArray[np.uint8], int, float]:
    """Labels, plane count and wall time (ms) of one peer method on one frame."""
    if frame.up is None:
        raise DataError(f"{frame.name}: up: the peer needs the frame's up vector, got None")
    detect = _PEERS[method]
    t0 = time.perf_counter()
    labels, planes = detect(frame.points, frame.up, peer, config.planes.clustering)
    return labels, planes, (time.perf_counter() - t0) * 1e3


def _detect(
    frame: EvalFrame, config: Config, peer: PeerConfig, method: str
) -> tuple[NDArray[np.uint8], int, float]:
    if method in _PEERS:
        return run_peer_method(frame, config, peer, method)
    model, ms = run_method(frame, config, method)
    return model.labels, len(model.planes), ms


def compare(
    frames: Iterable[EvalFrame],
    config: Config,
    peer: PeerConfig,
    methods: Sequence[str] = (*METHODS, *PEER_METHODS),
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Score ours and the peer's on the same clouds; the JSON of ``wearaid bench --peer``.

    The first frame is run once untimed by every method first (a warm-up).

    Returns
    -------
    ``{"frames": [{"name": ..., method: {"misclassification", "planes", "ms"}}],
    "summary": {method: {"mean", "max", "median_ms", "p95_ms"}}, "methods": [...]}``
    """
    unknown = [m for m in methods if m not in _PEERS and m not in METHODS]
    if unknown:
        raise ConfigError(f"methods: expected some of {[*METHODS, *PEER_METHODS]}, got {unknown!r}")
    results: list[dict[str, Any]] = []
    warmed = False
    for frame in frames:
        if not warmed:
            # numba compiles (or loads) our kernels on first call, and Open3D sets up its
            # threads: neither belongs in a frame's time.
            for method in methods:
                _detect(frame, config, peer, method)
            warmed = True
        entry: dict[str, Any] = {"name": frame.name}
        for method in methods:
            labels, planes, ms = _detect(frame, config, peer, method)
            mis, n = misclassification(labels, frame.labels, frame.points)
            entry[method] = {
                "misclassification": mis,
                "planes": planes,
                "ms": ms,
                "scored_points": n,
            }
        results.append(entry)
        if progress is not None:
            parts = [
                f"{m}={entry[m]['misclassification']:.3f}/{entry[m]['ms']:.0f}ms" for m in methods
            ]
            progress(f"{frame.name}: {' '.join(parts)}")
    summary: dict[str, Any] = {}
    for method in methods:
        scores = [
            r[method]["misclassification"]
            for r in results
            if np.isfinite(r[method]["misclassification"])
        ]
        times = [r[method]["ms"] for r in results]
        summary[method] = {
            "mean": float(np.mean(scores)) if scores else float("nan"),
            "max": float(np.max(scores)) if scores else float("nan"),
            "median_ms": float(np.median(times)) if times else float("nan"),
            "p95_ms": float(np.percentile(times, 95)) if times else float("nan"),
        }
    return {"frames": results, "summary": summary, "methods": list(methods)}
