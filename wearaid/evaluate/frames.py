"""Labelled frames (DESIGN.md "Data formats"): loading, validation, and importing real data.

A labelled frame is one ``.npz`` with any of ``left``/``right`` (rectified uint8), ``points``
(HxWx3 float32, camera frame, NaN unknown) or ``depth`` (HxW float32 metres) with ``K``,
``labels`` (HxW uint8: 0 unlabelled, 1 horizontal, 2 vertical, 3 other), ``up`` and
``planes``. We also read ``baseline_m`` (a stereo pair without points needs it) and ``name``.
"""

from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_VERTICAL
from wearaid.errors import DataError


@dataclass(frozen=True)
class LabelledFrame:
    """A frame to score, from any source.

    Attributes
    ----------
    name : a short name (the file's stem unless the file says otherwise)
    points : (H, W, 3) float32 camera frame or None
    left, right : (H, W) uint8 rectified images or None
    K : (3, 3) float64 or None
    baseline_m : stereo baseline or None
    labels : (H, W) uint8 or None
    up : (3,) float64 or None
    planes : (H, W) int32 or None
    depth_truth : (H, W) float32 ground-truth depth (rendered frames) or None
    """

    name: str
    points: NDArray[np.float32] | None
    left: NDArray[np.uint8] | None
    right: NDArray[np.uint8] | None
    K: NDArray[np.float64] | None
    baseline_m: float | None
    labels: NDArray[np.uint8] | None
    up: NDArray[np.float64] | None
    planes: NDArray[np.int32] | None
    depth_truth: NDArray[np.float32] | None


def points_from_depth(depth: NDArray[np.floating], K: NDArray[np.float64]) -> NDArray[np.float32]:
    """(H, W) metric depth (0 or NaN unknown) to an (H, W, 3) float32 camera-frame cloud."""
    height, width = depth.shape
    z = np.asarray(depth, dtype=np.float32).copy()
    z[~np.isfinite(z) | (z <= 0)] = np.nan
    u = (np.arange(width, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
    v = (np.arange(height, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1])
    return np.stack([u[None, :] * z, v[:, None] * z, z], axis=-1)


def read_image(path: Path, flags: int) -> NDArray[Any]:
    """An image file read by OpenCV with ``flags``; a DataError names the file it cannot read."""
    image = cv2.imread(str(path), flags)
    if image is None:
        raise DataError(f"{path}: cannot read the image")
    return np.asarray(image)


def load_labelled_frame(path: Path) -> LabelledFrame:
    """Read and validate a labelled frame file; a DataError names the key and what is wrong."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise DataError(f"{path}: not a readable .npz labelled frame: {exc}") from exc

    def get(key: str, dtype: type, ndim: int, last: int | None = None) -> NDArray[Any] | None:
        if key not in arrays:
            return None
        arr = arrays[key]
        if arr.ndim != ndim or (last is not None and arr.shape[-1] != last):
            raise DataError(f"{path}: {key}: expected {ndim} dimensions"
                            f"{'' if last is None else f' ending in {last}'}, got shape "
                            f"{arr.shape}")
        if dtype is np.uint8 and arr.dtype != np.uint8:
            raise DataError(f"{path}: {key}: expected uint8, got {arr.dtype}")
        return np.asarray(arr, dtype=dtype)

    left = get("left", np.uint8, 2)
    right = get("right", np.uint8, 2)
    points = get("points", np.float32, 3, 3)
    depth = get("depth", np.float32, 2)
    labels = get("labels", np.uint8, 2)
    planes = get("planes", np.int32, 2)
    K = get("K", np.float64, 2)
    if K is not None and K.shape != (3, 3):
        raise DataError(f"{path}: K: expected shape (3, 3), got {K.shape}")
    up = arrays.get("up")
    if up is not None:
        up = np.asarray(up, dtype=np.float64).reshape(-1)
        if up.shape != (3,) or not np.all(np.isfinite(up)) or np.linalg.norm(up) < 1e-9:
            raise DataError(f"{path}: up: expected a finite non-zero 3-vector, got {up!r}")
        up = up / np.linalg.norm(up)
    baseline = arrays.get("baseline_m")
    baseline_m = float(baseline) if baseline is not None else None
    name = str(arrays["name"]) if "name" in arrays else path.stem
    shapes = {k: a.shape[:2] for k, a in
              (("left", left), ("right", right), ("points", points), ("depth", depth),
               ("labels", labels), ("planes", planes)) if a is not None}
    if len(set(shapes.values())) > 1:
        raise DataError(f"{path}: arrays disagree in size: {shapes}")
    if points is None and depth is not None:
        if K is None:
            raise DataError(f"{path}: depth: needs K (3x3 intrinsics) to make points")
        points = points_from_depth(depth, K)
    if points is None and (left is None or right is None):
        raise DataError(f"{path}: expected points, depth with K, or left and right images")
    if points is None and (K is None or baseline_m is None):
        raise DataError(f"{path}: left/right without points need K and baseline_m")
    return LabelledFrame(
        name=name, points=None if points is None else points.astype(np.float32), left=left,
        right=right, K=K, baseline_m=baseline_m, labels=labels,
        up=up, planes=planes,
        depth_truth=depth if "points" in arrays and depth is not None else None,
    )


# ----------------------------------------------------------------------------- Kinect stairs


def read_pcd_xyz(path: Path, width: int, height: int) -> NDArray[np.float32]:
    """The x, y, z fields of an organised binary PCL cloud with fields x y z rgba (float32)."""
    raw = path.read_bytes()
    marker = raw.find(b"DATA binary\n")
    if marker < 0:
        raise DataError(f"{path}: not a binary PCD file (no 'DATA binary' line)")
    header = raw[:marker].decode("ascii", errors="replace")
    if not re.search(r"^FIELDS x y z rgba$", header, re.MULTILINE):
        raise DataError(f"{path}: expected FIELDS x y z rgba")
    body = raw[marker + len(b"DATA binary\n"):][: width * height * 16]
    if len(body) != width * height * 16:
        raise DataError(f"{path}: expected {width * height * 16} data bytes, got {len(body)}")
    rec = np.frombuffer(body, dtype=np.float32).reshape(height, width, 4)
    return rec[..., :3].copy()


def kabsch(src: NDArray[np.float64], dst: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation R minimising |R src - dst| over matched (N, 3) point sets (no translation)."""
    h = src.T @ dst
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation: NDArray[np.float64] = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation


def label_by_local_normals(
    points: NDArray[np.float32], up: NDArray[np.float64], *, window: int = 7,
    horizontal_deg: float = 20.0, vertical_deg: float = 70.0, max_roughness_m: float = 0.006,
) -> NDArray[np.uint8]:
    """Horizontal/vertical labels from local PCA normals of an organized cloud and true up.

    A pixel is labelled only where its ``window`` x ``window`` neighbourhood is complete and
    flat (RMS distance to its plane under ``max_roughness_m``, so edges and depth jumps are left
    out) and its normal is clearly level (within ``horizontal_deg``) or upright (beyond
    ``vertical_deg``); everything else stays 0 (unlabelled) and is not scored.
    """
    valid = np.asarray(np.isfinite(points).all(axis=2), dtype=bool)
    p = np.where(valid[..., None], points, 0.0).astype(np.float64)
    box = (window, window)
    n = np.asarray(cv2.boxFilter(valid.astype(np.float64), -1, box, normalize=False))
    mean = np.stack([np.asarray(cv2.boxFilter(p[..., i], -1, box, normalize=False))
                     for i in range(3)], -1) / np.maximum(n, 1)[..., None]
    cov = np.empty((*valid.shape, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            s = cv2.boxFilter(p[..., i] * p[..., j], -1, box, normalize=False)
            cov[..., i, j] = s / np.maximum(n, 1) - mean[..., i] * mean[..., j]
            cov[..., j, i] = cov[..., i, j]
    vals, vecs = np.linalg.eigh(cov)
    normal = vecs[..., 0]
    rough = np.sqrt(np.maximum(vals[..., 0], 0.0))
    angle = np.degrees(np.arccos(np.clip(np.abs(normal @ up), 0.0, 1.0)))
    ok = valid & (n >= window * window) & (rough <= max_roughness_m)
    labels = np.zeros(valid.shape, dtype=np.uint8)
    labels[ok & (angle <= horizontal_deg)] = LABEL_HORIZONTAL
    labels[ok & (angle >= vertical_deg)] = LABEL_VERTICAL
    return labels


def import_kinect_stairs(folder: Path, out_dir: Path) -> list[Path]:
    """Turn the Kinect v2 stair frames of ``../shared/data/kinect2_stairs`` into labelled frames.

    Points come from ``000X_depth.png`` (millimetres) through the intrinsics recovered from the
    clouds; the up vector from the rotation between those points and the gravity-aligned
    ``000X_cloud.pcd`` (its +x is down), fitted here by Kabsch rather than copied; labels from
    :func:`label_by_local_normals`.
    """
    fx = fy = 365.32
    cx, cy = 254.69, 208.55
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    depth_files = sorted(folder.glob("*_depth.png"))
    if not depth_files:
        raise DataError(f"{folder}: no *_depth.png files (expected the kinect2_stairs set)")
    for depth_path in depth_files:
        stem = depth_path.name.removesuffix("_depth.png")
        raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16:
            raise DataError(f"{depth_path}: expected a 16-bit depth PNG")
        depth = raw.astype(np.float32) / 1000.0
        points = points_from_depth(depth, K)
        cloud = read_pcd_xyz(folder / f"{stem}_cloud.pcd", raw.shape[1], raw.shape[0])
        both = np.isfinite(points).all(2) & (np.abs(cloud).sum(2) > 0) & np.isfinite(cloud).all(2)
        R = kabsch(points[both].astype(np.float64), cloud[both].astype(np.float64))
        up = -R[0, :]  # the cloud's +x is down; R maps camera to cloud
        labels = label_by_local_normals(points, up)
        path = out_dir / f"kinect2_stairs_{stem}.npz"
        np.savez_compressed(path, points=points, depth=depth, K=K, labels=labels, up=up,
                            name=np.array(f"kinect2_stairs_{stem}"))
        written.append(path)
    return written


# ----------------------------------------------------------------------------- KITTI stereo


def label_by_neighbours(
    points: NDArray[np.float32], up: NDArray[np.float64], *, neighbours: int = 24,
    horizontal_deg: float = 20.0, vertical_deg: float = 70.0, roughness_m: float = 0.01,
    roughness_per_m: float = 0.002, reach_m: float = 0.1, reach_per_m: float = 0.05,
    min_flatness: float = 3.0,
) -> NDArray[np.uint8]:
    """Horizontal/vertical labels of a sparse organized cloud (a LiDAR's scan lines) from the
    PCA normal of each point's ``neighbours`` nearest points in 3D.

    :func:`label_by_local_normals` needs complete image windows, which a LiDAR's lines never
    give. Here a point is labelled only where its neighbours all lie within ``reach_m`` plus
    ``reach_per_m`` of its depth (no plane bridging a gap), their RMS distance to the fitted
    plane is under ``roughness_m`` plus ``roughness_per_m`` of its depth (no edge, no car's
    curve), and the spread within the plane's second direction is ``min_flatness`` times the
    roughness (a surface, not one scan line); then as there: within ``horizontal_deg`` of
    level, beyond ``vertical_deg`` upright, the rest unlabelled and not scored.
    """
    from scipy.spatial import cKDTree

    valid = np.asarray(np.isfinite(points).all(axis=2), dtype=bool)
    labels = np.zeros(valid.shape, dtype=np.uint8)
    index = np.flatnonzero(valid.reshape(-1))
    if len(index) <= neighbours:
        return labels
    cloud = points.reshape(-1, 3)[index].astype(np.float64)
    found_d, found_i = cKDTree(cloud).query(cloud, k=neighbours)
    dist, near = np.asarray(found_d), np.asarray(found_i)
    group = cloud[near]  # (N, k, 3)
    centred = group - group.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred) / neighbours
    vals, vecs = np.linalg.eigh(cov)
    depth = cloud[:, 2]
    rough = np.sqrt(np.maximum(vals[:, 0], 0.0))
    ok = ((dist[:, -1] <= reach_m + reach_per_m * depth)
          & (rough <= roughness_m + roughness_per_m * depth)
          & (vals[:, 1] > min_flatness**2 * np.maximum(vals[:, 0], 1e-12)))
    angle = np.degrees(np.arccos(np.clip(np.abs(vecs[:, :, 0] @ up), 0.0, 1.0)))
    flat = labels.reshape(-1)
    flat[index[ok & (angle <= horizontal_deg)]] = LABEL_HORIZONTAL
    flat[index[ok & (angle >= vertical_deg)]] = LABEL_VERTICAL
    return labels


def ground_up(
    points: NDArray[np.float32], *, first_row: int, inlier_m: float = 0.05,
    iterations: int = 500, max_tilt_deg: float = 15.0, seed: int = 0,
) -> tuple[NDArray[np.float64], float]:
    """The up vector and the camera's height from the ground in a cloud's rows from
    ``first_row`` down (a car's camera sees mostly road there): RANSAC on ``inlier_m``, then
    least squares on the inliers and again on those within half of it, turned to face the
    camera's -y. A DataError if the plane
    found is more than ``max_tilt_deg`` from the camera's -y (that is no road ahead)."""
    below = np.asarray(np.isfinite(points).all(axis=2), dtype=bool)
    below[:first_row] = False
    cloud = points[below].astype(np.float64)
    if len(cloud) < 100:
        raise DataError(f"ground: {len(cloud)} points below row {first_row}, need 100")
    rng = np.random.default_rng(seed)
    best = np.zeros(len(cloud), dtype=bool)
    for _ in range(iterations):
        a, b, c = cloud[rng.choice(len(cloud), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = float(np.linalg.norm(normal))
        if norm < 1e-9:
            continue
        inliers = np.abs((cloud - a) @ (normal / norm)) < inlier_m
        if inliers.sum() > best.sum():
            best = inliers
    # Least squares on the inliers, then again on those within half the band of that fit
    # (the foot of a wall or a car is within the band of the road, not of its fit).
    def fit(mask: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        centre = cloud[mask].mean(axis=0)
        return centre, np.linalg.svd(cloud[mask] - centre, full_matrices=False)[2][2]

    centroid, up = fit(best)
    centroid, up = fit(np.abs((cloud - centroid) @ up) < inlier_m / 2)
    if up[1] > 0:
        up = -up
    tilt = float(np.degrees(np.arccos(np.clip(-up[1], -1.0, 1.0))))
    if tilt > max_tilt_deg:
        raise DataError(f"ground: the plane fitted below row {first_row} is {tilt:.1f} deg "
                        f"from the camera's level (more than {max_tilt_deg:g}): no road there")
    return up, float(abs(centroid @ up))


def read_kitti_calib(path: Path) -> tuple[NDArray[np.float64], float]:
    """K of the left gray camera and the baseline from a KITTI ``calib/NNNNNN.txt`` (P0, P1)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise DataError(f"{path}: cannot read the calibration: {exc}") from exc
    rows: dict[str, NDArray[np.float64]] = {}
    for line in text.splitlines():
        key, _, values = line.partition(":")
        if key.strip() in ("P0", "P1"):
            try:
                rows[key.strip()] = np.array(values.split(), dtype=np.float64).reshape(3, 4)
            except ValueError as exc:
                raise DataError(f"{path}: {key.strip()}: expected 12 numbers, got "
                                f"{values.strip()!r}") from exc
    for key in ("P0", "P1"):
        if key not in rows:
            raise DataError(f"{path}: {key}: missing (expected the gray pair's projections)")
    p0, p1 = rows["P0"], rows["P1"]
    if p0[0, 0] <= 0 or p1[0, 3] >= 0:
        raise DataError(f"{path}: P0/P1: expected a positive focal length and the right "
                        f"camera to the left's right, got f {p0[0, 0]!r}, P1[0,3] {p1[0, 3]!r}")
    return p0[:, :3].copy(), float(-p1[0, 3] / p1[0, 0])


def import_kitti_stereo(folder: Path, out_dir: Path) -> list[Path]:
    """Turn KITTI stereo frames (``../shared/data/kitti2012_000070``'s layout: ``image_0``,
    ``image_1``, ``disp_occ``, ``disp_noc``, ``calib``) into labelled frames holding the pair.

    The truth is the LiDAR's: its disparities (``disp_occ``, denser) give points whose
    :func:`label_by_neighbours` are the labels, kept where ``disp_noc`` says both cameras see
    the point; the up vector is the road's (:func:`ground_up`, the bottom third of the rows).
    The pair goes in, not the points, so ``wearaid eval planes`` runs our own depth stage.
    """
    lefts = sorted((folder / "image_0").glob("*_10.png"))
    if not lefts:
        raise DataError(f"{folder}: no image_0/*_10.png (expected a KITTI stereo folder)")
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for left_path in lefts:
        stem = left_path.name.removesuffix("_10.png")
        K, baseline = read_kitti_calib(folder / "calib" / f"{stem}.txt")
        left = read_image(left_path, cv2.IMREAD_GRAYSCALE)
        right = read_image(folder / "image_1" / left_path.name, cv2.IMREAD_GRAYSCALE)
        occ = read_image(folder / "disp_occ" / left_path.name, cv2.IMREAD_UNCHANGED)
        noc = read_image(folder / "disp_noc" / left_path.name, cv2.IMREAD_UNCHANGED)
        for name, image in (("image_1", right), ("disp_occ", occ), ("disp_noc", noc)):
            if image.shape[:2] != left.shape:
                raise DataError(f"{folder / name / left_path.name}: size {image.shape[:2]} "
                                f"differs from the left image's {left.shape}")
        if occ.dtype != np.uint16 or noc.dtype != np.uint16:
            raise DataError(f"{folder}: disp_occ/disp_noc {left_path.name}: expected 16-bit "
                            "PNGs (disparity x 256)")
        disparity = occ.astype(np.float64) / 256.0
        depth = np.where(occ > 0, K[0, 0] * baseline / np.maximum(disparity, 1e-6), np.nan)
        points = points_from_depth(depth, K)
        up, _height = ground_up(points, first_row=2 * left.shape[0] // 3)
        labels = label_by_neighbours(points, up)
        labels[noc == 0] = 0
        path = out_dir / f"kitti_{stem}.npz"
        np.savez_compressed(path, left=left, right=right, K=K, baseline_m=np.float64(baseline),
                            labels=labels, up=up, name=np.array(f"kitti_{stem}"))
        written.append(path)
    return written


# ----------------------------------------------------------------------------- Middlebury

#: Middlebury 2014 motorcycle at the quarter size scikit-image ships (741x500): focal length
#: (px), baseline (m) and the principal points' offset ``doffs`` (px; depth = f B / (d + doffs)).
MIDDLEBURY_MOTORCYCLE_CALIB = (994.978, 0.193001, 31.086)


def read_middlebury_motorcycle(folder: Path) -> tuple[
        NDArray[np.uint8], NDArray[np.uint8], NDArray[np.float64]]:
    """Middlebury's motorcycle as shipped: the left and right grey images and the left's
    disparity (pixels, NaN where unknown); a DataError names the file that is missing or
    unreadable."""
    left_path = folder / "motorcycle_left.png"
    if not left_path.is_file():
        raise DataError(f"{folder}: no motorcycle_left.png (expected Middlebury's motorcycle)")
    left = read_image(left_path, cv2.IMREAD_GRAYSCALE)
    right = read_image(folder / "motorcycle_right.png", cv2.IMREAD_GRAYSCALE)
    try:
        with np.load(folder / "motorcycle_disp.npz") as data:
            disp = np.asarray(data["arr_0"], dtype=np.float64)
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"{folder / 'motorcycle_disp.npz'}: unreadable disparity: {exc}") from exc
    if right.shape != left.shape or disp.shape != left.shape:
        raise DataError(f"{folder}: sizes differ: left {left.shape}, right {right.shape}, "
                        f"disparity {disp.shape}")
    disp[~np.isfinite(disp)] = np.nan
    return left, right, disp


def import_middlebury_stereo(folder: Path, out_dir: Path, *, scale: float = 0.5,
                             calib: tuple[float, float, float] = MIDDLEBURY_MOTORCYCLE_CALIB,
                             ) -> list[Path]:
    """Turn Middlebury's motorcycle (``../shared/data/middlebury2014_motorcycle``) into a
    labelled frame holding the pair, at ``scale`` of the shipped size (370x250 by default, the
    eyepiece's 320x240 nearest).

    The truth is the dense disparity's: its points' :func:`label_by_neighbours`, with the up
    vector the floor's (the level points' plane, found with the camera's -y as the first up;
    for this pair 15° from it, the camera 1.10 m above the floor: score with
    ``--config config/middlebury.yaml``). The right image is moved ``doffs`` left, so the
    pair's disparity is ``f B / depth`` as our depth stage assumes.
    """
    left, right, disp = read_middlebury_motorcycle(folder)
    f_px, baseline, doffs = calib
    size = (round(left.shape[1] * scale), round(left.shape[0] * scale))
    small_l = np.asarray(cv2.resize(left, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    small_r = np.asarray(cv2.resize(right, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    shift = np.array([[1.0, 0.0, -doffs * scale], [0.0, 1.0, 0.0]], dtype=np.float32)
    small_r = np.asarray(cv2.warpAffine(small_r, shift, size, flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REPLICATE), dtype=np.uint8)
    truth = np.asarray(cv2.resize(disp.astype(np.float32), size,
                                  interpolation=cv2.INTER_NEAREST), dtype=np.float64) * scale
    K = np.array([[f_px * scale, 0.0, size[0] / 2.0], [0.0, f_px * scale, size[1] / 2.0],
                  [0.0, 0.0, 1.0]])
    with np.errstate(invalid="ignore", divide="ignore"):
        depth = K[0, 0] * baseline / (truth + doffs * scale)
    points = points_from_depth(depth, K)
    first = label_by_neighbours(points, np.array([0.0, -1.0, 0.0]), horizontal_deg=30.0)
    floor = points[first == LABEL_HORIZONTAL].astype(np.float64)
    if len(floor) < 500:
        raise DataError(f"{folder}: {len(floor)} level points in the truth, need 500 for a floor")
    up = np.linalg.svd(floor - floor.mean(axis=0), full_matrices=False)[2][2]
    up = up if up[1] < 0 else -up
    labels = label_by_neighbours(points, up)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "middlebury_motorcycle.npz"
    np.savez_compressed(path, left=small_l, right=small_r, K=K, baseline_m=np.float64(baseline),
                        labels=labels, up=up, name=np.array("middlebury_motorcycle"))
    return [path]
