"""Settings of the haptic belt link and of hazards-to-vibration mapping."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class BeltConfig:
    """Where the belt is and how many motors it has."""

    port: str = param("/dev/wearaid-belt", help="pyserial URL or device path of the belt")
    motors: int = param(8, help="vibration motors on the belt", min=4, max=32)
