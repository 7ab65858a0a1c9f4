"""Settings of the cue policy and the earcon profiles (owned by the audio-cue work)."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class CuesConfig:
    """How hazards become sounds."""

    max_concurrent: int = param(2, help="cues sounding at once at the most", min=1, max=4)
