"""Settings of the planar step detector (normals, tensor voting, Hough clustering)."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class PlanesConfig:
    """The planar step detector."""

    method: str = param("tensor_voting", help="'ransac' (the seed's baseline) or 'tensor_voting'")
    voxel_size_m: float = param(
        0.1, help="side of the voxels whose points share a plane fit", unit="m", min=0.01, max=1.0
    )

    def __post_init__(self) -> None:
        if self.method not in ("ransac", "tensor_voting"):
            raise ValueError(f"method: expected 'ransac' or 'tensor_voting', got {self.method!r}")
