"""Local plane fits by RANSAC then least squares (the seed's step 2), in cells of the image.

The seed cut the cloud into metric voxels. Stereo noise grows with the square of depth, so a
fixed metric voxel is either too coarse near the walker or far too noisy (a handful of smeared
points) at 5 m. We cut the *image* into square cells instead: a cell covers more ground the
farther it is, which is what the noise asks for, and its neighbours are known without a search.
A cell can straddle a step's edge, so each cell may hold two planar "voxels": RANSAC finds the
dominant plane, then runs again on its outliers.

Planes are fitted in inverse depth: a plane ``n·X + d = 0`` seen by a pinhole camera satisfies
``1/z = a·x/z + b·y/z + c`` with ``(a, b, c) = -n/d``. Fitting there is linear least squares
with nearly uniform noise (stereo measures disparity, which is proportional to 1/z), where a
3D fit is dominated, and tilted, by the far points' scatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wearaid.planes import _kernels
from wearaid.planes.config import VoxelConfig


def cell_size_px(width_px: int, config: VoxelConfig) -> int:
    """Cell side for an image of this width (``cell_px`` is given at 320 px wide)."""
    return max(2, round(config.cell_px * width_px / 320.0))


def plane_from_abc(abc: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse-depth planes (..., 3) to unit normals facing the camera and offsets d."""
    norm = np.linalg.norm(abc, axis=-1)
    safe = np.maximum(norm, 1e-12)
    return -abc / safe[..., None], 1.0 / safe


def solve_sums(sums: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Least-squares inverse-depth planes (P, 3) from (P, 10) sums; ok where well posed.

    The same solve as the compiled kernels use (``_kernels.solve_sums``), row by row.
    """
    abc, ok = _kernels.solve_sums_batch(np.ascontiguousarray(sums, dtype=np.float64))
    return np.asarray(abc, dtype=np.float64), np.asarray(ok, dtype=bool)


def solve_sums_upright(
    sums: NDArray[np.float64], up: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Least-squares inverse-depth planes (P, 3) constrained upright (normal ⟂ ``up``).

    A plane's normal is along ``-abc``, so upright means ``abc · up = 0``: the fit runs over
    the two-dimensional subspace orthogonal to ``up``, ``abc = B t``, solving
    ``(Bᵀ M B) t = Bᵀ v`` with the sums' normal matrix ``M`` and right-hand side ``v``. A
    riser's thin band cannot fix its tilt; the built world's upright faces are upright.
    """
    up = up / np.linalg.norm(up)
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    b1 = np.cross(up, helper)
    b1 /= np.linalg.norm(b1)
    basis = np.ascontiguousarray(np.stack([b1, np.cross(up, b1)], axis=1))  # (3, 2)
    abc, ok = _kernels.solve_sums_upright_batch(np.ascontiguousarray(sums, dtype=np.float64),
                                                basis)
    return np.asarray(abc, dtype=np.float64), np.asarray(ok, dtype=bool)


def rms_of_sums(sums: NDArray[np.float64], abc: NDArray[np.float64]) -> NDArray[np.float64]:
    """RMS inverse-depth residual of each set of points to its plane."""
    a, b, c = abc[:, 0], abc[:, 1], abc[:, 2]
    n = np.maximum(sums[:, 0], 1.0)
    val = (a * a * sums[:, 4] + b * b * sums[:, 6] + c * c * sums[:, 0] + sums[:, 9]
           + 2 * a * b * sums[:, 5] + 2 * a * c * sums[:, 1] + 2 * b * c * sums[:, 2]
           - 2 * a * sums[:, 7] - 2 * b * sums[:, 8] - 2 * c * sums[:, 3])
    return np.sqrt(np.maximum(val / n, 0.0))


@dataclass(frozen=True)
class VoxelFits:
    """Planar voxels: up to ``planes_per_cell`` per cell.

    Attributes
    ----------
    cell : cell side in pixels
    rows, cols : the cell grid
    cell_of : (V,) int64, the cell of each voxel (row-major)
    sums : (V, 10) float64, least-squares sums of its points (see ``_kernels``)
    centroids : (V, 3) float64, mean of its points, camera frame
    normals : (V, 3) float64, unit normal facing the camera; zero for ball voxels
    counts : (V,) int64, points in the voxel
    residual_m : (V,) float64, RMS distance of its points to its plane at its depth
    is_stick : (V,) bool, a normal was fitted (False: a ball voter)
    pixel_voxel : (H, W) int32, the voxel of each pixel, -1 where none
    """

    cell: int
    rows: int
    cols: int
    cell_of: NDArray[np.int64]
    sums: NDArray[np.float64]
    centroids: NDArray[np.float64]
    normals: NDArray[np.float64]
    counts: NDArray[np.int64]
    residual_m: NDArray[np.float64]
    is_stick: NDArray[np.bool_]
    pixel_voxel: NDArray[np.int32]


def fit_voxels(points: NDArray[np.float32], cell: int, config: VoxelConfig) -> VoxelFits:
    """Fit up to ``config.planes_per_cell`` planes in every cell of an (H, W, 3) cloud.

    Cells with some but fewer than ``min_points`` valid points become ball voxels (no normal).
    """
    pts = np.ascontiguousarray(points, dtype=np.float32)
    cell_of, sums, centroids, abc, stick, pixel_voxel = _kernels.fit_cells(
        pts, cell, config.planes_per_cell, config.min_points, config.score_points,
        config.ransac_iterations, config.ransac_inlier_m, config.seed,
    )
    normals, _ = plane_from_abc(abc)
    normals[~stick] = 0.0
    residual = rms_of_sums(sums, abc) * np.maximum(centroids[:, 2], 0.1) ** 2
    residual[~stick] = 0.0
    return VoxelFits(
        cell=cell, rows=pts.shape[0] // cell, cols=pts.shape[1] // cell, cell_of=cell_of,
        sums=sums, centroids=centroids, normals=normals, counts=sums[:, 0].astype(np.int64),
        residual_m=residual, is_stick=stick, pixel_voxel=pixel_voxel,
    )
