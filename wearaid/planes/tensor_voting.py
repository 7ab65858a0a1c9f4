"""Tensor voting (Medioni, Lee and Tang 2000) over voxel centroids: the seed's step 3.

Each voxel is a voter: a stick tensor ``n nᵀ`` where a normal was fitted, a ball where none was.
A stick at O votes at a receiver P, ``v = P - O``, along the osculating circle through O
(tangent to O's plane) and P: with ``sin θ = |v̂·n|``, arc length ``s = θ l / sin θ`` and
curvature ``κ = 2 sin θ / l``, the strength is ``exp(-(s² + c κ²) / σ²)`` and the voted normal
``n_P = cos 2θ · n - sign(v̂·n) · sin 2θ · t̂``; no vote beyond 45°. A ball votes
``exp(-l²/σ²) (I - v̂ v̂ᵀ)``. The receiver's refined normal is the principal eigenvector of
its summed tensor, ``λ1 - λ2`` its surface saliency and ``λ2 - λ3`` its junction saliency.

``c`` is given as ``c' σ⁴`` (metric units: κ² is 1/m², so c is m⁴); the default c' = 1.7 makes
the weakest allowed vote (θ = 45°, l = σ) about exp(-1.23 - 2·1.7) ≈ 0.01: a corner at that
distance barely bends a neighbour's normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from wearaid.planes import _kernels
from wearaid.planes.arrays import median
from wearaid.planes.config import TensorVotingConfig


@dataclass(frozen=True)
class VotedNormals:
    """The result of tensor voting.

    Attributes
    ----------
    normals : (V, 3) float64, refined unit normals (principal eigenvectors)
    surface_saliency : (V,) float64, λ1 - λ2
    junction_saliency : (V,) float64, λ2 - λ3 (large at creases such as step edges)
    eigenvalues : (V, 3) float64, λ1 ≥ λ2 ≥ λ3
    is_outlier : (V,) bool, surface saliency below the configured fraction of the median
    """

    normals: NDArray[np.float64]
    surface_saliency: NDArray[np.float64]
    junction_saliency: NDArray[np.float64]
    eigenvalues: NDArray[np.float64]
    is_outlier: NDArray[np.bool_]


def voting_pairs(
    centroids: NDArray[np.float64], reach_m: NDArray[np.float64], max_neighbours: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(voter, receiver) pairs: each receiver's nearest voters within the voter's reach."""
    n_vox = len(centroids)
    tree = cKDTree(centroids)
    k = min(max_neighbours + 1, n_vox)
    found_d, found_i = tree.query(centroids, k=k, distance_upper_bound=float(reach_m.max()))
    dist, nbr = np.asarray(found_d).reshape(n_vox, k), np.asarray(found_i).reshape(n_vox, k)
    receiver = np.repeat(np.arange(n_vox), k)
    voter = nbr.ravel()
    found = (voter < n_vox) & (voter != receiver)
    voter, receiver, d = voter[found], receiver[found], dist.ravel()[found]
    keep = d <= reach_m[voter]
    return voter[keep].astype(np.int64), receiver[keep].astype(np.int64)


def tensor_vote(
    centroids: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    is_stick: NDArray[np.bool_],
    sigmas: NDArray[np.float64],
    config: TensorVotingConfig,
    self_weights: NDArray[np.float64] | None = None,
) -> VotedNormals:
    """Refine voxel normals by tensor voting among their centroids.

    Parameters
    ----------
    centroids : (V, 3) float64, voter/receiver positions
    normals : (V, 3) float64, initial unit normals (ignored where ``is_stick`` is False)
    weights : (V,) float64, voter strengths (point counts)
    is_stick : (V,) bool, True where a normal is known, False for ball voters
    sigmas : (V,) float64, each voter's field scale in metres
    config : reach, neighbours, curvature weight, passes, outlier threshold
    self_weights : (V,) weight of each voxel's own initial tensor in its sum (default
        ``config.self_weight * weights``); a confident fit can hold its normal against its
        neighbours' votes (a thin riser between two treads)

    Returns
    -------
    VotedNormals
    """
    n_vox = len(centroids)
    if n_vox == 0:
        empty = np.zeros((0, 3))
        return VotedNormals(empty, np.zeros(0), np.zeros(0), empty, np.zeros(0, dtype=bool))
    voter, receiver = voting_pairs(centroids, config.reach_sigmas * sigmas,
                                   config.max_neighbours)
    current = np.ascontiguousarray(normals, dtype=np.float64)
    own = np.ascontiguousarray(
        config.self_weight * weights if self_weights is None else self_weights, dtype=np.float64
    )
    stick = is_stick.copy()
    eigval = np.zeros((n_vox, 3))
    for _ in range(config.passes):
        total = _kernels.stick_ball_votes(
            voter, receiver, centroids, current, weights, stick, sigmas,
            config.curvature_weight, own,
        )
        eigval, current = _kernels.eigen_sym3(total)
        # Keep the normals facing the camera (at the origin), as the fits do.
        flip = np.einsum("ij,ij->i", current, centroids) > 0
        current[flip] *= -1.0
        stick = (eigval[:, 0] - eigval[:, 1]) > 1e-12
    surface = eigval[:, 0] - eigval[:, 1]
    junction = eigval[:, 1] - eigval[:, 2]
    typical = median(surface[stick]) if np.any(stick) else 0.0
    outlier = surface < config.outlier_saliency * typical
    return VotedNormals(
        normals=current,
        surface_saliency=surface,
        junction_saliency=junction,
        eigenvalues=eigval,
        is_outlier=outlier,
    )
