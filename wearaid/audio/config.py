"""Settings of the audio sink."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class AudioConfig:
    """Which audio sink plays the cues."""

    backend: str = param("simpleaudio", help="audio sink: simpleaudio, wav or null")
    sample_rate_hz: int = param(44100, help="output sample rate", unit="Hz", min=8000, max=192000)
