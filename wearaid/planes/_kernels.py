"""The planar detector's inner loops, compiled with numba.

numpy alone spent about 100 ms a 320x240 frame here, most of it in temporaries of the per-cell
RANSAC and of the per-pixel plane assignment; these loops touch each pixel a few times and
allocate nothing per pixel. Plane fits are in inverse depth (see ``voxels.py``): a plane is
``w = a·x̃ + b·ỹ + c`` with ``x̃ = x/z``, ``ỹ = y/z``, ``w = 1/z``. Least-squares sums of a set
of points are kept as a 10-vector ``S = (n, Σx̃, Σỹ, Σw, Σx̃², Σx̃ỹ, Σỹ², Σx̃w, Σỹw, Σw²)`` so
sets can be merged by adding their sums.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

N_SUMS = 10

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(fn: _F) -> _F:
    """Compile with numba (cached on disk, releasing the GIL), keeping the signature for mypy."""
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


@_jit
def add_to_sums(s: NDArray[np.float64], x: float, y: float, w: float) -> None:
    """Add one point (x/z, y/z, 1/z) to a least-squares sums vector."""
    s[0] += 1.0
    s[1] += x
    s[2] += y
    s[3] += w
    s[4] += x * x
    s[5] += x * y
    s[6] += y * y
    s[7] += x * w
    s[8] += y * w
    s[9] += w * w


@_jit
def solve_sums(s: NDArray[np.float64]) -> tuple[float, float, float, bool]:
    """Least-squares (a, b, c) from one sums vector; ok False when ill-posed."""
    n, sx, sy, _sw, sxx, sxy, syy, sxw, syw = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8]
    sw = s[3]
    # Normal matrix [[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]], rhs [sxw, syw, sw].
    det = sxx * (syy * n - sy * sy) - sxy * (sxy * n - sy * sx) + sx * (sxy * sy - syy * sx)
    if n < 3 or abs(det) <= 1e-14 * max(n, 1.0) ** 3 * 1e-6:
        return 0.0, 0.0, 0.0, False
    a = (sxw * (syy * n - sy * sy) - sxy * (syw * n - sy * sw) + sx * (syw * sy - syy * sw)) / det
    b = (sxx * (syw * n - sw * sy) - sxw * (sxy * n - sy * sx) + sx * (sxy * sw - syw * sx)) / det
    c = (sxx * (syy * sw - sy * syw) - sxy * (sxy * sw - sy * sxw) + sx * (sxy * syw - syy * sxw)
         ) / det
    return a, b, c, True


@_jit
def solve_sums_upright_batch(
    sums: NDArray[np.float64], basis: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Each row of (P, 10) sums solved for ``abc = B t`` with ``B = basis`` (3, 2): the
    normal equations ``(Bᵀ M B) t = Bᵀ v`` of the sums' normal matrix ``M`` and right-hand
    side ``v`` (see ``voxels.solve_sums_upright``). Planes (P, 3), zero where ill-posed."""
    n_rows = sums.shape[0]
    abc = np.zeros((n_rows, 3))
    ok = np.zeros(n_rows, dtype=np.bool_)
    m = np.empty((3, 3))
    v = np.empty(3)
    for p in range(n_rows):
        s = sums[p]
        m[0, 0], m[0, 1], m[0, 2] = s[4], s[5], s[1]
        m[1, 0], m[1, 1], m[1, 2] = s[5], s[6], s[2]
        m[2, 0], m[2, 1], m[2, 2] = s[1], s[2], s[0]
        v[0], v[1], v[2] = s[7], s[8], s[3]
        r00 = r01 = r10 = r11 = 0.0
        q0 = q1 = 0.0
        for i in range(3):
            q0 += v[i] * basis[i, 0]
            q1 += v[i] * basis[i, 1]
            for j in range(3):
                r00 += basis[i, 0] * m[i, j] * basis[j, 0]
                r01 += basis[i, 0] * m[i, j] * basis[j, 1]
                r10 += basis[i, 1] * m[i, j] * basis[j, 0]
                r11 += basis[i, 1] * m[i, j] * basis[j, 1]
        det = r00 * r11 - r01 * r10
        if not (s[0] >= 3 and abs(det) > 1e-18 * max(s[0], 1.0) ** 2):
            continue
        t0 = (r11 * q0 - r01 * q1) / det
        t1 = (r00 * q1 - r10 * q0) / det
        for k in range(3):
            abc[p, k] = t0 * basis[k, 0] + t1 * basis[k, 1]
        ok[p] = True
    return abc, ok


@_jit
def offset_density(
    values: NDArray[np.float64], sigmas: NDArray[np.float64], weights: NDArray[np.float64],
    grid0: float, step: float, n_grid: int,
) -> NDArray[np.float64]:
    """The Gaussian-kernel vote density of ``values`` over the grid ``grid0 + k step``.

    Each value votes ``weight / sigma_k`` into its nearest bin; votes are grouped into classes
    of similar width (``floor(log2(sigma / min sigma))``, at most 5), and each class's bins are
    blurred with a Gaussian of the class's mean sigma cut at 3 of them: the cost is the bins',
    not values x bins (``detector._offset_peaks``).
    """
    n = values.shape[0]
    density = np.zeros(n_grid)
    if n == 0:
        return density
    s_min = sigmas.min()
    idx = np.empty(n, dtype=np.int64)
    cls = np.empty(n, dtype=np.int64)
    for i in range(n):
        k = int(np.rint((values[i] - grid0) / step))
        idx[i] = min(max(k, 0), n_grid - 1)
        cls[i] = min(math.floor(math.log2(sigmas[i] / s_min)), 5)
    votes = np.empty(n_grid)
    for c in range(6):
        count = 0
        total = 0.0
        for i in range(n):
            if cls[i] == c:
                count += 1
                total += sigmas[i]
        if count == 0:
            continue
        sigma_c = total / count
        votes[:] = 0.0
        for i in range(n):
            if cls[i] == c:
                votes[idx[i]] += weights[i] / sigma_c
        half = max(1, math.ceil(3 * sigma_c / step))
        taps = np.empty(2 * half + 1)
        for t in range(-half, half + 1):
            u = t * step / sigma_c
            taps[t + half] = math.exp(-0.5 * u * u)
        for g in range(n_grid):
            acc = 0.0
            for t in range(-half, half + 1):
                m = g - t
                if 0 <= m < n_grid:
                    acc += votes[m] * taps[t + half]
            density[g] += acc
    return density


@_jit
def offset_peaks_from_density(
    grid: NDArray[np.float64], density: NDArray[np.float64], order: NDArray[np.int64],
    values: NDArray[np.float64], sigmas: NDArray[np.float64], weights: NDArray[np.float64],
    separation: float, min_weight: float,
) -> NDArray[np.float64]:
    """Of the candidate bins ``order`` (strongest first), those at least ``separation`` from
    every stronger accepted one whose votes within max(2.5 sigma, separation) weigh at least
    ``min_weight``; their positions, ascending."""
    peaks = np.empty(order.shape[0])
    n_peaks = 0
    for j in range(order.shape[0]):
        pos = grid[order[j]]
        clear = True
        for q in range(n_peaks):
            if abs(pos - peaks[q]) < separation:
                clear = False
                break
        if not clear:
            continue
        mass = 0.0
        for i in range(values.shape[0]):
            if abs(values[i] - pos) <= max(2.5 * sigmas[i], separation):
                mass += weights[i]
        if mass >= min_weight:
            peaks[n_peaks] = pos
            n_peaks += 1
    return np.sort(peaks[:n_peaks])


@_jit
def compose_labels(
    pts: NDArray[np.float32], pixel_voxel: NDArray[np.int32], vox_cls: NDArray[np.uint8],
    cell_cls: NDArray[np.uint8], cell: int, rows: int, cols: int,
    point_plane: NDArray[np.int32], plane_cls: NDArray[np.uint8], none: int,
) -> NDArray[np.uint8]:
    """Each pixel's class: its plane's where it joined one, else its voxel's, else its cell's
    (the last row and column of cells take the image's remainder); ``none`` where its point
    is not finite and in front of the camera."""
    height, width = pixel_voxel.shape
    labels = np.empty((height, width), dtype=np.uint8)
    for r in range(height):
        cr = min(r // cell, rows - 1)
        for c in range(width):
            z = pts[r, c, 2]
            if not (math.isfinite(pts[r, c, 0]) and math.isfinite(pts[r, c, 1]) and z > 0
                    and z < math.inf):
                labels[r, c] = none
            elif point_plane[r, c] >= 0:
                labels[r, c] = plane_cls[point_plane[r, c]]
            elif pixel_voxel[r, c] >= 0:
                labels[r, c] = vox_cls[pixel_voxel[r, c]]
            else:
                labels[r, c] = cell_cls[cr * cols + min(c // cell, cols - 1)]
    return labels


@_jit
def fill_unassigned(
    pts: NDArray[np.float32], labels: NDArray[np.uint8], none: int, max_r: int
) -> NDArray[np.uint8]:
    """The labels with each pixel that has a point but class ``none`` given the class of the
    nearest pixel (Euclidean, within ``max_r``) that has one; the first found on a tie,
    scanning rows then columns. Only the input's classes are copied: nothing filled spreads."""
    height, width = labels.shape
    out = labels.copy()
    for r in range(height):
        for c in range(width):
            if labels[r, c] != none:
                continue
            z = pts[r, c, 2]
            if not (math.isfinite(pts[r, c, 0]) and math.isfinite(pts[r, c, 1]) and z > 0
                    and z < math.inf):
                continue
            best_d = max_r * max_r + 1
            best = none
            for dr in range(-max_r, max_r + 1):
                rr = r + dr
                if rr < 0 or rr >= height:
                    continue
                for dc in range(-max_r, max_r + 1):
                    cc = c + dc
                    if cc < 0 or cc >= width:
                        continue
                    d = dr * dr + dc * dc
                    if d < best_d and labels[rr, cc] != none:
                        best_d = d
                        best = labels[rr, cc]
            out[r, c] = best
    return out


@_jit
def snap_class_edges(labels: NDArray[np.uint8], edges: NDArray[np.float32], a_cls: int,
                     b_cls: int, reach: int, min_edge: float, ratio: float,
                     min_run: int) -> NDArray[np.uint8]:
    """The labels with each boundary between classes ``a_cls`` and ``b_cls`` along a row moved
    to the strongest intensity edge within ``reach`` pixels of it, where that edge is at least
    ``min_edge`` and ``ratio`` times the one the boundary lies on.

    ``edges[r, c]`` is the intensity change between pixels c - 1 and c of row r. A boundary
    moves only through the two runs it separates, each keeping a pixel, and never into the
    part of a run that the boundary before it has already moved through.
    """
    height, width = labels.shape
    out = labels.copy()
    for r in range(height):
        start = 0  # the first pixel of the row a boundary may still move through
        c = 0
        while c < width - 1:
            a, b = labels[r, c], labels[r, c + 1]
            if a == b or not ((a == a_cls and b == b_cls) or (a == b_cls and b == a_cls)):
                c += 1
                continue
            lo = c  # the runs' pixels within reach: a over [lo, c], b over [c + 1, hi]
            while lo - 1 >= start and labels[r, lo - 1] == a and c - (lo - 1) <= reach:
                lo -= 1
            hi = c + 1
            while hi + 1 < width and labels[r, hi + 1] == b and hi + 1 - (c + 1) <= reach:
                hi += 1
            # Both runs whole (not only within reach) at least min_run long: a boundary in
            # speckled labels (a car's curved body) is no surface's edge to move.
            run_a = c - lo + 1
            while run_a < min_run and c - run_a >= 0 and labels[r, c - run_a] == a:
                run_a += 1
            run_b = hi - c
            while run_b < min_run and c + 1 + run_b < width and labels[r, c + 1 + run_b] == b:
                run_b += 1
            if run_a < min_run or run_b < min_run:
                start = c + 1
                c += 1
                continue
            here = edges[r, c + 1]
            best, best_e = c + 1, here
            for k in range(lo + 1, hi + 1):  # the boundary between k - 1 and k
                if edges[r, k] > best_e:
                    best, best_e = k, edges[r, k]
            if best != c + 1 and best_e >= min_edge and best_e >= ratio * here:
                for k in range(min(best, c + 1), max(best, c + 1)):
                    out[r, k] = b if best < c + 1 else a
                start = max(best, c + 1)
                c = start
            else:
                start = c + 1
                c += 1
    return out


@_jit
def sum_rows_by_index(index: NDArray[np.int64], rows: NDArray[np.float64],
                      n_out: int) -> NDArray[np.float64]:
    """(n_out, C): the rows of ``rows`` (N, C) added up by ``index`` (N,), in order; rows whose
    index is negative are left out (``np.add.at`` over the others)."""
    out = np.zeros((n_out, rows.shape[1]))
    for i in range(index.shape[0]):
        k = index[i]
        if k >= 0:
            for j in range(rows.shape[1]):
                out[k, j] += rows[i, j]
    return out


@_jit
def near_plane_counts(pts: NDArray[np.float32], point_plane: NDArray[np.int32],
                      near_m: float, n_planes: int) -> NDArray[np.int64]:
    """Points of each plane no farther than ``near_m`` (finite depth)."""
    counts = np.zeros(n_planes, dtype=np.int64)
    height, width = point_plane.shape
    for r in range(height):
        for c in range(width):
            pid = point_plane[r, c]
            z = pts[r, c, 2]
            if pid >= 0 and math.isfinite(z) and z <= near_m:
                counts[pid] += 1
    return counts


@_jit
def near_plane_mask(pts: NDArray[np.float32], point_plane: NDArray[np.int32],
                    near_m: float, plane: int) -> NDArray[np.bool_]:
    """(H, W) the points of ``plane`` no farther than ``near_m``."""
    height, width = point_plane.shape
    mask = np.zeros((height, width), dtype=np.bool_)
    for r in range(height):
        for c in range(width):
            z = pts[r, c, 2]
            mask[r, c] = point_plane[r, c] == plane and math.isfinite(z) and z <= near_m
    return mask


@_jit
def group_image(seg_img: NDArray[np.int32], seg_group: NDArray[np.int64],
                n_groups: int) -> tuple[NDArray[np.int32], NDArray[np.int64]]:
    """Each pixel's group (``seg_group`` of its segment; -1 for no segment or a segment in no
    group) and each group's pixel count."""
    height, width = seg_img.shape
    out = np.full((height, width), -1, dtype=np.int32)
    sizes = np.zeros(n_groups, dtype=np.int64)
    for r in range(height):
        for c in range(width):
            sid = seg_img[r, c]
            if sid >= 0:
                g = seg_group[sid]
                if g >= 0:
                    out[r, c] = g
                    sizes[g] += 1
    return out, sizes


@_jit
def plane_fit_of_points(pts: NDArray[np.float32], index: NDArray[np.int64],
                        stride: int) -> tuple[float, float, float, bool]:
    """The least-squares inverse-depth plane (a, b, c) of every ``stride``-th of the flat
    pixel ``index``es of an (H, W, 3) cloud; ok False when ill-posed."""
    width = pts.shape[1]
    s = np.zeros(N_SUMS)
    for j in range(0, index.shape[0], stride):
        r, c = index[j] // width, index[j] % width
        z = np.float64(pts[r, c, 2])
        add_to_sums(s, pts[r, c, 0] / z, pts[r, c, 1] / z, 1.0 / z)
    return solve_sums(s)


@_jit
def solve_sums_batch(sums: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`solve_sums` for each row of (P, 10) sums: planes (P, 3) and ok (P,)."""
    n_rows = sums.shape[0]
    abc = np.zeros((n_rows, 3))
    ok = np.zeros(n_rows, dtype=np.bool_)
    for i in range(n_rows):
        a, b, c, good = solve_sums(sums[i])
        abc[i, 0], abc[i, 1], abc[i, 2] = a, b, c
        ok[i] = good
    return abc, ok


@_jit
def fit_cells(
    pts: NDArray[np.float32], cell: int, planes_per_cell: int, min_points: int,
    score_points: int, iterations: int, tol_w: float, seed: int,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
           NDArray[np.bool_], NDArray[np.int32]]:
    """RANSAC then least squares in inverse depth, up to ``planes_per_cell`` per cell.

    Returns
    -------
    vox_cell : (V,) cell index (row-major over the cell grid)
    vox_sums : (V, 10) least-squares sums of each voxel's points
    vox_centroid : (V, 3) mean point, camera frame
    vox_abc : (V, 3) inverse-depth plane (zero for ball voxels)
    vox_stick : (V,) a plane was fitted
    pixel_voxel : (H, W) voxel of each pixel, -1 where none
    """
    np.random.seed(seed)  # noqa: NPY002 - numba supports only the legacy global generator
    height, width = pts.shape[0], pts.shape[1]
    rows, cols = height // cell, width // cell
    m = cell * cell
    max_vox = rows * cols * planes_per_cell
    vox_cell = np.empty(max_vox, dtype=np.int64)
    vox_sums = np.zeros((max_vox, N_SUMS))
    vox_centroid = np.zeros((max_vox, 3))
    vox_abc = np.zeros((max_vox, 3))
    vox_stick = np.zeros(max_vox, dtype=np.bool_)
    pixel_voxel = np.full((height, width), -1, dtype=np.int32)
    fx = np.empty(m)
    fy = np.empty(m)
    fw = np.empty(m)
    px = np.empty((m, 3))
    pix_r = np.empty(m, dtype=np.int64)
    pix_c = np.empty(m, dtype=np.int64)
    avail = np.empty(m, dtype=np.bool_)
    idx = np.empty(m, dtype=np.int64)
    n_vox = 0
    for cr in range(rows):
        for cc in range(cols):
            n = 0
            for dr in range(cell):
                for dc in range(cell):
                    r, c = cr * cell + dr, cc * cell + dc
                    z = pts[r, c, 2]
                    if z > 0 and math.isfinite(z) and math.isfinite(pts[r, c, 0]) and \
                            math.isfinite(pts[r, c, 1]):
                        fx[n] = pts[r, c, 0] / z
                        fy[n] = pts[r, c, 1] / z
                        fw[n] = 1.0 / z
                        px[n, 0], px[n, 1], px[n, 2] = pts[r, c, 0], pts[r, c, 1], z
                        pix_r[n], pix_c[n] = r, c
                        avail[n] = True
                        n += 1
            if n == 0:
                continue
            cell_id = cr * cols + cc
            if n < min_points:  # a ball voxel over all its points
                s = vox_sums[n_vox]
                for i in range(n):
                    pixel_voxel[pix_r[i], pix_c[i]] = n_vox
                    vox_centroid[n_vox] += px[i]
                    s[0] += 1.0
                vox_centroid[n_vox] /= n
                vox_cell[n_vox] = cell_id
                n_vox += 1
                continue
            for _round in range(planes_per_cell):
                k = 0
                for i in range(n):
                    if avail[i]:
                        idx[k] = i
                        k += 1
                if k < min_points:
                    break
                stride = max(1, k // score_points)
                best_score, ba, bb, bc = -1, 0.0, 0.0, 0.0
                for _it in range(iterations):
                    i0 = idx[np.random.randint(k)]  # noqa: NPY002
                    i1 = idx[np.random.randint(k)]  # noqa: NPY002
                    i2 = idx[np.random.randint(k)]  # noqa: NPY002
                    # Solve [x y 1] (a b c) = w through the three points (Cramer).
                    det = (fx[i0] * (fy[i1] - fy[i2]) - fy[i0] * (fx[i1] - fx[i2])
                           + (fx[i1] * fy[i2] - fx[i2] * fy[i1]))
                    if abs(det) < 1e-12:
                        continue
                    ha = (fw[i0] * (fy[i1] - fy[i2]) - fy[i0] * (fw[i1] - fw[i2])
                         + (fw[i1] * fy[i2] - fw[i2] * fy[i1])) / det
                    hb = (fx[i0] * (fw[i1] - fw[i2]) - fw[i0] * (fx[i1] - fx[i2])
                         + (fx[i1] * fw[i2] - fx[i2] * fw[i1])) / det
                    hc = (fx[i0] * (fy[i1] * fw[i2] - fy[i2] * fw[i1])
                         - fy[i0] * (fx[i1] * fw[i2] - fx[i2] * fw[i1])
                         + fw[i0] * (fx[i1] * fy[i2] - fx[i2] * fy[i1])) / det
                    score = 0
                    for j in range(0, k, stride):
                        q = idx[j]
                        if abs(ha * fx[q] + hb * fy[q] + hc - fw[q]) <= tol_w:
                            score += 1
                    if score > best_score:
                        best_score, ba, bb, bc = score, ha, hb, hc
                if best_score < 3:
                    break
                s = np.zeros(N_SUMS)
                for _refine in range(2):  # inliers of the hypothesis, then of the LS plane
                    s[:] = 0.0
                    for j in range(k):
                        q = idx[j]
                        if abs(ba * fx[q] + bb * fy[q] + bc - fw[q]) <= tol_w:
                            x, y, w = fx[q], fy[q], fw[q]
                            add_to_sums(s, x, y, w)
                    la, lb, lc, ok = solve_sums(s)
                    if not ok:
                        break
                    ba, bb, bc = la, lb, lc
                if s[0] < min_points:
                    break
                centroid = np.zeros(3)
                count = 0
                for j in range(k):
                    q = idx[j]
                    if abs(ba * fx[q] + bb * fy[q] + bc - fw[q]) <= tol_w:
                        avail[q] = False
                        pixel_voxel[pix_r[q], pix_c[q]] = n_vox
                        centroid += px[q]
                        count += 1
                if count < min_points:
                    break
                vox_centroid[n_vox] = centroid / count
                vox_sums[n_vox] = s
                vox_abc[n_vox, 0], vox_abc[n_vox, 1], vox_abc[n_vox, 2] = ba, bb, bc
                vox_stick[n_vox] = True
                vox_cell[n_vox] = cell_id
                n_vox += 1
    return (vox_cell[:n_vox], vox_sums[:n_vox], vox_centroid[:n_vox], vox_abc[:n_vox],
            vox_stick[:n_vox], pixel_voxel)


@_jit
def stick_ball_votes(
    voter: NDArray[np.int64], receiver: NDArray[np.int64], centroids: NDArray[np.float64],
    normals: NDArray[np.float64], weights: NDArray[np.float64], is_stick: NDArray[np.bool_],
    sigmas: NDArray[np.float64], curvature_weight: float, self_weights: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Summed tensors (V, 6: xx, xy, xz, yy, yz, zz) of one tensor-voting pass.

    The stick field and the ball field exactly as in ``tensor_voting.py``'s docstring.
    """
    n_vox = centroids.shape[0]
    total = np.zeros((n_vox, 6))
    max_angle = math.pi / 4
    for i in range(n_vox):
        if is_stick[i]:
            w = self_weights[i]
            nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
            total[i, 0] += w * nx * nx
            total[i, 1] += w * nx * ny
            total[i, 2] += w * nx * nz
            total[i, 3] += w * ny * ny
            total[i, 4] += w * ny * nz
            total[i, 5] += w * nz * nz
    for e in range(voter.shape[0]):
        o, p = voter[e], receiver[e]
        vx = centroids[p, 0] - centroids[o, 0]
        vy = centroids[p, 1] - centroids[o, 1]
        vz = centroids[p, 2] - centroids[o, 2]
        length = math.sqrt(vx * vx + vy * vy + vz * vz)
        if length < 1e-9:
            continue
        sigma = sigmas[o]
        weight = weights[o]
        if is_stick[o]:
            nx, ny, nz = normals[o, 0], normals[o, 1], normals[o, 2]
            cos_vn = (vx * nx + vy * ny + vz * nz) / length
            sin_t = min(abs(cos_vn), 1.0)
            theta = math.asin(sin_t)
            if theta > max_angle:
                continue
            arc = theta * length / sin_t if theta > 1e-6 else length
            kappa = 2.0 * sin_t / length
            c = curvature_weight * sigma**4
            strength = weight * math.exp(-(arc * arc + c * kappa * kappa) / (sigma * sigma))
            dot = vx * nx + vy * ny + vz * nz
            tx, ty, tz = vx - dot * nx, vy - dot * ny, vz - dot * nz
            tn = math.sqrt(tx * tx + ty * ty + tz * tz)
            if tn > 1e-12:
                tx, ty, tz = tx / tn, ty / tn, tz / tn
            sign = 1.0 if cos_vn >= 0 else -1.0
            c2, s2 = math.cos(2 * theta), math.sin(2 * theta) * sign
            qx, qy, qz = c2 * nx - s2 * tx, c2 * ny - s2 * ty, c2 * nz - s2 * tz
            total[p, 0] += strength * qx * qx
            total[p, 1] += strength * qx * qy
            total[p, 2] += strength * qx * qz
            total[p, 3] += strength * qy * qy
            total[p, 4] += strength * qy * qz
            total[p, 5] += strength * qz * qz
        else:
            strength = weight * math.exp(-(length * length) / (sigma * sigma))
            ux, uy, uz = vx / length, vy / length, vz / length
            total[p, 0] += strength * (1.0 - ux * ux)
            total[p, 1] -= strength * ux * uy
            total[p, 2] -= strength * ux * uz
            total[p, 3] += strength * (1.0 - uy * uy)
            total[p, 4] -= strength * uy * uz
            total[p, 5] += strength * (1.0 - uz * uz)
    return total


@_jit
def assign_points(
    pts: NDArray[np.float32], cell: int, cols: int, rows: int, cand: NDArray[np.int64],
    plane_abc: NDArray[np.float64], tol_w: float, tol_max_m: float,
) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
    """Each point joins the nearest candidate plane of its cell, in inverse depth.

    Returns the (H, W) plane of each pixel (-1 none) and the (P, 10) sums of each plane's points.
    """
    height, width = pts.shape[0], pts.shape[1]
    n_planes = plane_abc.shape[0]
    out = np.full((height, width), -1, dtype=np.int32)
    sums = np.zeros((n_planes, N_SUMS))
    n_cand = cand.shape[1]
    for r in range(height):
        cr = min(r // cell, rows - 1)
        for c in range(width):
            z = pts[r, c, 2]
            if not (z > 0 and math.isfinite(z)):
                continue
            x, y, w = pts[r, c, 0] / z, pts[r, c, 1] / z, 1.0 / z
            if not (math.isfinite(x) and math.isfinite(y)):
                continue
            cell_id = cr * cols + min(c // cell, cols - 1)
            tol = min(tol_w, tol_max_m * w * w)
            best, best_d = -1, tol
            for k in range(n_cand):
                pid = cand[cell_id, k]
                if pid < 0:
                    break
                d = abs(plane_abc[pid, 0] * x + plane_abc[pid, 1] * y + plane_abc[pid, 2] - w)
                if d <= best_d:
                    best, best_d = pid, d
            if best >= 0:
                out[r, c] = best
                s = sums[best]
                add_to_sums(s, x, y, w)
    return out, sums


@_jit
def _find(parent: NDArray[np.int64], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@_jit
def _union(parent: NDArray[np.int64], i: int, j: int) -> None:
    a, b = _find(parent, i), _find(parent, j)
    if a != b:
        parent[max(a, b)] = min(a, b)


@_jit
def label_segments(plane_img: NDArray[np.int32], min_pixels: int) -> tuple[NDArray[np.int32],
                                                                           NDArray[np.int64]]:
    """8-connected segments of equal plane id; segments under ``min_pixels`` are dropped.

    Returns the (H, W) segment id (-1 none, contiguous from 0) and each segment's plane id.
    """
    height, width = plane_img.shape
    n = height * width
    parent = np.arange(n)  # a root is its own parent; every other parent is an earlier pixel
    for r in range(height):
        for c in range(width):
            pid = plane_img[r, c]
            if pid < 0:
                continue
            i = r * width + c
            # Previous neighbours in raster order: left, up-left, up, up-right. Those already
            # joined to each other through the rows above are not joined again.
            left = c > 0 and plane_img[r, c - 1] == pid
            if left:
                _union(parent, i, i - 1)
            if r == 0:
                continue
            above = (r - 1) * width + c
            if plane_img[r - 1, c] == pid:
                _union(parent, i, above)
                continue
            if c > 0 and not left and plane_img[r - 1, c - 1] == pid:
                _union(parent, i, above - 1)
            if c + 1 < width and plane_img[r - 1, c + 1] == pid:
                _union(parent, i, above + 1)
    # Parents point to earlier pixels, so one pass in raster order makes each point at its root.
    for i in range(n):
        parent[i] = parent[parent[i]]
    size = np.zeros(n, dtype=np.int64)
    for i in range(n):
        if plane_img.flat[i] >= 0:
            size[parent[i]] += 1
    new_id = np.full(n, -1, dtype=np.int64)
    seg_plane = np.empty(n, dtype=np.int64)
    n_seg = 0
    out = np.full((height, width), -1, dtype=np.int32)
    for i in range(n):
        if plane_img.flat[i] < 0:
            continue
        root = parent[i]
        if size[root] < min_pixels:
            continue
        if new_id[root] < 0:
            new_id[root] = n_seg
            seg_plane[n_seg] = plane_img.flat[i]
            n_seg += 1
        out.flat[i] = new_id[root]
    return out, seg_plane[:n_seg]


@_jit
def segment_stats(
    pts: NDArray[np.float32], seg_img: NDArray[np.int32], n_seg: int,
    rotation: NDArray[np.float64], camera_height_m: float, fx: float,
    seg_normals: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
           NDArray[np.float64]]:
    """Per segment: sums (n, 10), body-frame min and max (n, 3), area (n,) m², mean (n, 3)."""
    sums = np.zeros((n_seg, N_SUMS))
    mean = np.zeros((n_seg, 3))
    mins = np.full((n_seg, 3), np.inf)
    maxs = np.full((n_seg, 3), -np.inf)
    area = np.zeros(n_seg)
    height, width = seg_img.shape
    for r in range(height):
        for c in range(width):
            sid = seg_img[r, c]
            if sid < 0:
                continue
            px, py, pz = pts[r, c, 0], pts[r, c, 1], pts[r, c, 2]
            x, y, w = px / pz, py / pz, 1.0 / pz
            s = sums[sid]
            add_to_sums(s, x, y, w)
            mean[sid, 0] += px
            mean[sid, 1] += py
            mean[sid, 2] += pz
            for k in range(3):
                v = rotation[k, 0] * px + rotation[k, 1] * py + rotation[k, 2] * pz
                if k == 1:
                    v += camera_height_m
                mins[sid, k] = min(mins[sid, k], v)
                maxs[sid, k] = max(maxs[sid, k], v)
            norm = math.sqrt(px * px + py * py + pz * pz)
            cos_inc = abs(px * seg_normals[sid, 0] + py * seg_normals[sid, 1]
                          + pz * seg_normals[sid, 2]) / norm
            area[sid] += pz * pz / (fx * fx * max(cos_inc, 0.1))
    for i in range(n_seg):
        if sums[i, 0] > 0:
            mean[i] /= sums[i, 0]
    return sums, mins, maxs, area, mean


@_jit
def column_extents(seg_img: NDArray[np.int32], n_seg: int, min_run: int) -> tuple[
    NDArray[np.int64], NDArray[np.int64]
]:
    """(S, W) top (smallest row, H where absent) and bottom (largest row, -1) of each segment's
    pixels in each image column, counting only runs of at least ``min_run`` rows (a stray
    pixel of a segment far up or down its column does not move its extent)."""
    height, width = seg_img.shape
    top = np.full((n_seg, width), height, dtype=np.int64)
    bottom = np.full((n_seg, width), -1, dtype=np.int64)
    for c in range(width):
        run_seg, run = -1, 0
        for r in range(height):
            s = seg_img[r, c]
            run = run + 1 if s == run_seg else 1
            run_seg = s
            if s >= 0 and run == min_run and top[s, c] == height:
                top[s, c] = r - min_run + 1
        run_seg, run = -1, 0
        for r in range(height - 1, -1, -1):
            s = seg_img[r, c]
            run = run + 1 if s == run_seg else 1
            run_seg = s
            if s >= 0 and run == min_run and bottom[s, c] == -1:
                bottom[s, c] = r + min_run - 1
    return top, bottom


@_jit
def eigen_sym3(sym: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues (V, 3, descending) and principal unit eigenvectors (V, 3) of symmetric 3x3
    tensors given as (V, 6: xx, xy, xz, yy, yz, zz).

    Closed form (the trigonometric solution of the characteristic cubic), the eigenvector the
    longest cross product of two rows of ``T - λ1 I``: ten times faster than LAPACK's batched
    eigh on a few hundred tensors, and as exact where ``λ1 - λ2`` is not vanishingly small.
    Where it is (a ball), the vector is any unit vector perpendicular to the rest of the
    tensor's span, as LAPACK's would be.
    """
    n = sym.shape[0]
    vals = np.zeros((n, 3))
    vecs = np.zeros((n, 3))
    rows = np.empty((3, 3))
    for i in range(n):
        a00, a01, a02 = sym[i, 0], sym[i, 1], sym[i, 2]
        a11, a12, a22 = sym[i, 3], sym[i, 4], sym[i, 5]
        q = (a00 + a11 + a22) / 3.0
        off = a01 * a01 + a02 * a02 + a12 * a12
        p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * off
        if p2 <= 1e-30 * max(q * q, 1e-300):  # a multiple of the identity
            vals[i, 0] = vals[i, 1] = vals[i, 2] = q
            vecs[i, 2] = 1.0
            continue
        p = math.sqrt(p2 / 6.0)
        b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
        b01, b02, b12 = a01 / p, a02 / p, a12 / p
        det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
               + b02 * (b01 * b12 - b11 * b02))
        phi = math.acos(min(1.0, max(-1.0, det / 2.0))) / 3.0
        e1 = q + 2.0 * p * math.cos(phi)
        e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
        vals[i, 0], vals[i, 1], vals[i, 2] = e1, 3.0 * q - e1 - e3, e3
        rows[0, 0], rows[0, 1], rows[0, 2] = a00 - e1, a01, a02
        rows[1, 0], rows[1, 1], rows[1, 2] = a01, a11 - e1, a12
        rows[2, 0], rows[2, 1], rows[2, 2] = a02, a12, a22 - e1
        best, bx, by, bz = -1.0, 0.0, 0.0, 1.0
        for j, k in ((0, 1), (0, 2), (1, 2)):
            cx = rows[j, 1] * rows[k, 2] - rows[j, 2] * rows[k, 1]
            cy = rows[j, 2] * rows[k, 0] - rows[j, 0] * rows[k, 2]
            cz = rows[j, 0] * rows[k, 1] - rows[j, 1] * rows[k, 0]
            norm = cx * cx + cy * cy + cz * cz
            if norm > best:
                best, bx, by, bz = norm, cx, cy, cz
        scale = max(abs(e1), abs(e3))
        if best <= (1e-10 * scale * scale) ** 2:
            # λ1 = λ2: any vector perpendicular to the largest row of T - λ1 I.
            j = 0
            for k in (1, 2):
                if (rows[k, 0] ** 2 + rows[k, 1] ** 2 + rows[k, 2] ** 2
                        > rows[j, 0] ** 2 + rows[j, 1] ** 2 + rows[j, 2] ** 2):
                    j = k
            rx, ry, rz = rows[j, 0], rows[j, 1], rows[j, 2]
            # cross with the axis the row is least along
            if abs(rx) <= abs(ry) and abs(rx) <= abs(rz):
                bx, by, bz = 0.0, rz, -ry
            elif abs(ry) <= abs(rz):
                bx, by, bz = -rz, 0.0, rx
            else:
                bx, by, bz = ry, -rx, 0.0
            best = bx * bx + by * by + bz * bz
            if best <= 0.0:
                bx, by, bz, best = 0.0, 0.0, 1.0, 1.0
        inv = 1.0 / math.sqrt(best)
        vecs[i, 0], vecs[i, 1], vecs[i, 2] = bx * inv, by * inv, bz * inv
    return vals, vecs


@_jit
def cell_candidates(
    cell_of: NDArray[np.int64], vox_plane: NDArray[np.int64], rows: int, cols: int, n_cand: int
) -> NDArray[np.int64]:
    """(C, n_cand) distinct plane ids of each cell's voxels, then of its 8 neighbours' (rows
    above, its own row, rows below; left to right), -1 padded. A cell lists at most three of its
    voxels' planes, in voxel order."""
    per_cell = np.full((rows * cols, 3), -1, dtype=np.int64)
    filled = np.zeros(rows * cols, dtype=np.int64)
    for v in range(cell_of.shape[0]):
        pid = vox_plane[v]
        c = cell_of[v]
        if pid >= 0 and filled[c] < 3:
            per_cell[c, filled[c]] = pid
            filled[c] += 1
    cand = np.full((rows * cols, n_cand), -1, dtype=np.int64)
    shifts = ((0, 0), (-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
    for r in range(rows):
        for c in range(cols):
            cell = r * cols + c
            count = 0
            for dr, dc in shifts:
                rr, cc = r + dr, c + dc
                if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
                    continue
                other = rr * cols + cc
                for s in range(3):
                    pid = per_cell[other, s]
                    if pid < 0 or count >= n_cand:
                        continue
                    seen = False
                    for k in range(count):
                        if cand[cell, k] == pid:
                            seen = True
                            break
                    if not seen:
                        cand[cell, count] = pid
                        count += 1
    return cand


@_jit
def plateau_risers(
    pts: NDArray[np.float32], suspicious: NDArray[np.bool_], labels: NDArray[np.uint8],
    up: NDArray[np.float64], fwd: NDArray[np.float64], fy: float, half_window: int,
    tolerance: float, min_rows: int, context: int, min_rise: float, max_rise: float,
    vertical: int, max_depth: float, min_below: float,
) -> int:
    """Label as ``vertical`` the runs of ``suspicious`` pixels down each column whose inverse
    depth w = 1/z keeps a riser's slope, between a rise of ``min_rise``-``max_rise``.

    Down a column, a level surface ``up·p = h`` has ``dw/dv = up_y / (fy h)`` and a face facing
    the walker ``fwd·p = D`` has ``dw/dv = fwd_y / (fy D)`` (both exact in inverse depth, where
    stereo's noise is nearly uniform). Each pixel's slope is fitted over ``half_window`` rows
    each side; a run of at least ``min_rows`` pixels nearer the riser's slope than ``tolerance``
    of the gap between the two, whose ``context`` pixels above stand ``min_rise``-``max_rise``
    higher than those below, is a riser; pixels deeper than ``max_depth``, or less than
    ``min_below`` below the camera, are not searched.
    Changes ``labels`` in place; returns the pixels changed.
    """
    height, width = suspicious.shape
    changed = 0
    riser_like = np.zeros(height, dtype=np.bool_)
    h_col = np.full(height, np.nan)
    buf = np.empty(context)
    for c in range(width):
        for r in range(height):
            riser_like[r] = False
            z = pts[r, c, 2]
            h_col[r] = np.nan
            if not (z > 0 and math.isfinite(z)):
                continue
            px, py = pts[r, c, 0], pts[r, c, 1]
            h = up[0] * px + up[1] * py + up[2] * z
            h_col[r] = h
            if not suspicious[r, c] or h > -min_below or z > max_depth:
                continue
            d = fwd[0] * px + fwd[1] * py + fwd[2] * z
            if d <= 0.05:
                continue
            n = sv = sw = svv = svw = 0.0
            for rr in range(max(0, r - half_window), min(height, r + half_window + 1)):
                zz = pts[rr, c, 2]
                if zz > 0 and math.isfinite(zz):
                    w = 1.0 / zz
                    n += 1.0
                    sv += rr
                    sw += w
                    svv += rr * rr
                    svw += rr * w
            den = n * svv - sv * sv
            if n < half_window + 2 or den <= 0.0:
                continue
            slope = (n * svw - sv * sw) / den
            s_level = up[1] / (fy * h)
            s_riser = fwd[1] / (fy * d)
            riser_like[r] = abs(slope - s_riser) < tolerance * abs(s_level - s_riser)
        r = 0
        while r < height:
            if not riser_like[r]:
                r += 1
                continue
            r0 = r
            while r < height and riser_like[r]:
                r += 1
            if r - r0 < min_rows:
                continue
            k = 0
            for rr in range(max(0, r0 - context), r0):
                if math.isfinite(h_col[rr]):
                    buf[k] = h_col[rr]
                    k += 1
            if k < 2:
                continue
            above = np.median(buf[:k])
            k = 0
            for rr in range(r, min(height, r + context)):
                if math.isfinite(h_col[rr]):
                    buf[k] = h_col[rr]
                    k += 1
            if k < 2:
                continue
            rise = above - np.median(buf[:k])
            if min_rise <= rise <= max_rise:
                for rr in range(r0, r):
                    if labels[rr, c] != vertical:
                        labels[rr, c] = vertical
                        changed += 1
    return changed


@_jit
def cast_flight(
    dx: NDArray[np.float64], dy: NDArray[np.float64], dz: NDArray[np.float64],
    depth: NDArray[np.float64], camera_height_m: float, z0: float, run: float, slope: float,
    heights: NDArray[np.float64], tol_at_1m: float, tol_max: float, horizontal: int,
    vertical: int,
) -> tuple[NDArray[np.bool_], NDArray[np.uint8], NDArray[np.float64]]:
    """Each point's ray (body frame, from the camera at ``camera_height_m``; the point at
    t = 1) against a flight of treads at ``heights`` (the last a landing) and the risers under
    them, face k at ``z = z0 + run k + slope x``: whether the point lies where its ray first
    meets the flight (within ``tol_at_1m`` times its squared depth, at most ``tol_max``), the
    class of the surface met and the point's distance from it along the ray (inf: a miss)."""
    n = dx.shape[0]
    n_steps = heights.shape[0]
    on = np.zeros(n, dtype=np.bool_)
    cls = np.zeros(n, dtype=np.uint8)
    res = np.full(n, np.inf)
    for i in range(n):
        u_dir = dz[i] - slope * dx[i]  # distance along the flight per unit of t
        best_t, best_c = math.inf, 0
        for k in range(n_steps):
            # Tread k, from face k (tread 0: from the walker) to face k + 1 (the landing: on).
            if dy[i] != 0.0:
                t = (heights[k] - camera_height_m) / dy[i]
                u = t * u_dir
                if t > 0.0 and t < best_t and u >= (z0 + run * k if k else 0.0) and (
                    k + 1 == n_steps or u <= z0 + run * (k + 1)
                ):
                    best_t, best_c = t, horizontal
            # Riser k, from tread k - 1's height to tread k's.
            if k and u_dir != 0.0:
                t = (z0 + run * k) / u_dir
                y = camera_height_m + t * dy[i]
                if t > 0.0 and t < best_t and heights[k - 1] <= y <= heights[k]:
                    best_t, best_c = t, vertical
        if best_t < math.inf:
            r = abs(best_t - 1.0) * depth[i]
            res[i] = r
            cls[i] = best_c
            on[i] = r <= min(tol_max, tol_at_1m * depth[i] * depth[i])
    return on, cls, res


@_jit
def far_flight_bands(
    pts: NDArray[np.float32], up: NDArray[np.float64], camera_height_m: float,
    grey: NDArray[np.float32], labels: NDArray[np.uint8], out: NDArray[np.uint8],
    flight: NDArray[np.bool_], strip: int, step: int, margin: int, min_distance: float,
    extend_to: float, min_height: float, min_rows: int, min_rise: float, max_correlation: float,
    min_edge: float, edge_share: float, thin_ratio: float, regular_ratio: float,
    min_bands: int, min_slope_deg: float, max_slope_deg: float, max_upright_share: float,
    min_blocks: int, row_slope: float, level: int, upright: int,
) -> None:
    """Label a far flight's treads and risers from the image's bands (flight_bands.py says why).

    The image is cut into blocks of ``step`` columns, each judged on the ``strip`` columns
    centred on it: per row, the median height above the ground (``up``, the camera
    ``camera_height_m`` above it) and horizontal distance of its points (camera frame, NaN
    unknown), and the mean grey level, each row followed across the strip at ``row_slope`` rows
    per column (the horizon's slope in the image: a rolled head tilts every step's edges alike).
    A block whose rows at least ``min_distance`` away and ``min_height`` above the ground number
    ``min_rows``, rise by ``min_rise`` from their lowest to their highest and climb up the image
    (the correlation of height with row at most ``max_correlation``) is searched for band edges
    within ``margin`` rows of them: local maxima of the grey change between rows of at least
    ``min_edge`` and ``edge_share`` of the strongest change there. The longest run of at least
    ``min_bands`` consecutive bands that alternate thin and thick (a thin band ``thin_ratio``
    times thinner than each neighbour, each thick band within ``regular_ratio`` of the thick
    band before it) whose points climb at ``min_slope_deg``-``max_slope_deg`` and which the
    model labelled ``upright`` in at most ``max_upright_share`` of its classed pixels is the
    flight: thin bands are treads (``level``), thick ones risers (``upright``). The run must
    begin among the far rows, but may go on down to rows ``extend_to`` away (edges are searched
    that far too) for as long as its bands keep alternating. Only pixels
    already labelled ``level`` or ``upright`` change, and only in runs of at least
    ``min_blocks`` adjacent blocks that found a flight. Writes the classes into ``out`` (a copy
    of ``labels`` on entry) and marks the runs' pixels in ``flight``.
    """
    n_rows, width = labels.shape
    n_blocks = (width + step - 1) // step
    fired = np.zeros(n_blocks, dtype=np.bool_)
    buf = np.empty(strip)
    h_row = np.empty(n_rows)
    d_row = np.empty(n_rows)
    profile = np.empty(n_rows)
    edges = np.empty(n_rows, dtype=np.int64)
    height = np.full((n_rows, width), np.nan, dtype=np.float32)
    dist = np.full((n_rows, width), np.nan, dtype=np.float32)
    for r in range(n_rows):
        for c in range(width):
            px, py, pz = pts[r, c, 0], pts[r, c, 1], pts[r, c, 2]
            if math.isfinite(pz):
                along = up[0] * px + up[1] * py + up[2] * pz
                height[r, c] = along + camera_height_m
                dist[r, c] = math.sqrt(max(px * px + py * py + pz * pz - along * along, 0.0))
    shift = np.zeros(width, dtype=np.int64)
    for c0 in range(0, width, step):
        c1 = min(width, c0 + step)
        w_lo = max(0, c0 + step // 2 - strip // 2)
        w_hi = min(width, w_lo + strip)
        for c in range(w_lo, w_hi):  # row r of the strip is row r + shift[c] of column c
            shift[c] = round((c - (c0 + 0.5 * step)) * row_slope)
        r_top, r_bottom, n_far = n_rows, -1, 0
        for r in range(n_rows):
            # the medians of the row's finite distances and (if extend_to away) heights, by
            # insertion sort
            h_row[r] = math.nan
            for which in range(2):
                k = 0
                for c in range(w_lo, w_hi):
                    rc = r + shift[c]
                    if rc < 0 or rc >= n_rows:
                        continue
                    v = dist[rc, c] if which == 0 else height[rc, c]
                    if math.isfinite(v):
                        j = k
                        while j > 0 and buf[j - 1] > v:
                            buf[j] = buf[j - 1]
                            j -= 1
                        buf[j] = v
                        k += 1
                med = math.nan if k == 0 else 0.5 * (buf[(k - 1) // 2] + buf[k // 2])
                if which == 0:
                    d_row[r] = med
                    if not med >= extend_to:
                        break
                else:
                    h_row[r] = med
            s = 0.0
            n_grey = 0
            for c in range(w_lo, w_hi):
                rc = r + shift[c]
                if 0 <= rc < n_rows:
                    s += grey[rc, c]
                    n_grey += 1
            profile[r] = s / max(n_grey, 1)
            if d_row[r] >= min_distance and h_row[r] > min_height:
                n_far += 1
                r_top = min(r_top, r)
                r_bottom = max(r_bottom, r)
        if n_far < min_rows:
            continue
        # Rising, over the far rows: the highest rows' height over the lowest's, and height
        # against row.
        n = sr = sh = srr = shh = srh = 0.0
        for r in range(r_top, r_bottom + 1):
            if d_row[r] >= min_distance and math.isfinite(h_row[r]):
                n += 1.0
                sr += r
                sh += h_row[r]
                srr += r * r
                shh += h_row[r] * h_row[r]
                srh += r * h_row[r]
        var_r, var_h = n * srr - sr * sr, n * shh - sh * sh
        if n < min_rows or var_r <= 0.0 or var_h <= 0.0:
            continue
        if (n * srh - sr * sh) / math.sqrt(var_r * var_h) > max_correlation:
            continue
        k = 0
        for r in range(r_top, r_bottom + 1):
            if d_row[r] >= min_distance and math.isfinite(h_row[r]) and k < 4:
                buf[k] = h_row[r]
                k += 1
        top = np.median(buf[:k])
        k = 0
        for r in range(r_bottom, r_top - 1, -1):
            if d_row[r] >= min_distance and math.isfinite(h_row[r]) and k < 4:
                buf[k] = h_row[r]
                k += 1
        if top - np.median(buf[:k]) < min_rise:
            continue
        # Band edges: rows i where the change from row i to i + 1 is a local maximum, at
        # least min_edge and edge_share of the strongest change searched.
        r_near = r_bottom  # the lowest row a run may go on to, nearer than min_distance
        for r in range(r_bottom + 1, n_rows):
            if d_row[r] >= extend_to and h_row[r] > min_height:
                r_near = r
        i_lo, i_hi = max(1, r_top - margin), min(n_rows - 2, max(r_bottom, r_near) + margin)
        strongest = 0.0
        for i in range(i_lo, i_hi + 1):
            strongest = max(strongest, abs(profile[i + 1] - profile[i]))
        threshold = max(min_edge, edge_share * strongest)
        n_edges = 0
        for i in range(i_lo, i_hi + 1):
            g = abs(profile[i + 1] - profile[i])
            if (g >= threshold and g >= abs(profile[i] - profile[i - 1])
                    and g > abs(profile[i + 2] - profile[i + 1])):
                edges[n_edges] = i
                n_edges += 1
        n_bands = n_edges - 1
        if n_bands < min_bands:
            continue
        # The longest alternating run: band j spans rows edges[j] + 1 .. edges[j + 1].
        best_start, best_len, best_thin_first = -1, 0, False
        for start in range(n_bands):
            if start + min_bands < n_edges and edges[start + min_bands] > r_bottom + margin:
                break  # a run starts among the far rows
            for thin_first in (True, False):
                j = start
                while j < n_bands:
                    w_j = edges[j + 1] - edges[j]
                    thin = ((j - start) % 2 == 0) == thin_first
                    if thin:
                        if j > start and w_j * thin_ratio > edges[j] - edges[j - 1]:
                            break
                        if j + 1 < n_bands and w_j * thin_ratio > edges[j + 2] - edges[j + 1]:
                            break
                    elif j - 2 >= start:
                        w_prev = edges[j - 1] - edges[j - 2]
                        if w_j > regular_ratio * w_prev or w_prev > regular_ratio * w_j:
                            break
                    j += 1
                if j - start > best_len:
                    best_start, best_len, best_thin_first = start, j - start, thin_first
        if best_len < min_bands:
            continue
        # Nearer the walker a tread grows toward its riser's height: the run's last tread and
        # the riser below it join it when that tread is still the thinner band and that riser
        # is as regular as the others.
        j = best_start + best_len
        last_thin = ((best_len - 1) % 2 == 0) == best_thin_first
        if not last_thin and j + 1 < n_bands:
            w_tread, w_riser = edges[j + 1] - edges[j], edges[j + 2] - edges[j + 1]
            w_above = edges[j] - edges[j - 1]
            if (w_tread < w_riser and w_tread < w_above and w_riser <= regular_ratio * w_above
                    and w_above <= regular_ratio * w_riser):
                best_len += 2
        ra, rb = edges[best_start] + 1, edges[best_start + best_len]
        # The run's climb: horizontal distance against height (the distance is the noisy one),
        # over its rows above the ground (the ground at a wall's foot would lend it a slope).
        n = sh = sd = shh = shd = 0.0
        for r in range(ra, rb + 1):
            if h_row[r] > min_height and math.isfinite(d_row[r]):
                n += 1.0
                sh += h_row[r]
                sd += d_row[r]
                shh += h_row[r] * h_row[r]
                shd += h_row[r] * d_row[r]
        den = n * shh - sh * sh
        if n < min_rows // 2 or den <= 0.0:
            continue
        run_per_rise = (n * shd - sh * sd) / den
        slope_deg = math.degrees(math.atan2(1.0, run_per_rise))
        if not min_slope_deg <= slope_deg <= max_slope_deg:
            continue
        n_classed = n_upright = 0
        for r in range(ra, rb + 1):
            for c in range(w_lo, w_hi):
                rc = r + shift[c]
                if 0 <= rc < n_rows and (out[rc, c] == level or out[rc, c] == upright):
                    n_classed += 1
                    if out[rc, c] == upright:
                        n_upright += 1
        if n_classed == 0 or n_upright > max_upright_share * n_classed:
            continue
        for j in range(best_start, best_start + best_len):
            cls = level if ((j - best_start) % 2 == 0) == best_thin_first else upright
            for r in range(edges[j] + 1, edges[j + 1] + 1):
                for c in range(c0, c1):
                    rc = r + shift[c]
                    if rc < 0 or rc >= n_rows:
                        continue
                    flight[rc, c] = True
                    if out[rc, c] == level or out[rc, c] == upright:
                        out[rc, c] = cls
        fired[c0 // step] = True
    # A flight is wide: blocks that found one with fewer than min_blocks side by side (a pole
    # against a textured background) are undone.
    b = 0
    while b < n_blocks:
        if not fired[b]:
            b += 1
            continue
        b_end = b
        while b_end < n_blocks and fired[b_end]:
            b_end += 1
        if b_end - b < min_blocks:
            for c in range(b * step, min(width, b_end * step)):
                for r in range(n_rows):
                    out[r, c] = labels[r, c]
                    flight[r, c] = False
        b = b_end
