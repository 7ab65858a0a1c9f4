"""Settings of the hazard-interpretation layer."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class HazardsConfig:
    """Rules that turn planes into hazards."""

    corridor_half_width_m: float = param(
        0.6, help="half width of the walking corridor", unit="m", min=0.1, max=3.0
    )
