"""Settings of the audio sink."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from wearaid.schema import param


@dataclass(frozen=True)
class AudioConfig:
    """Which audio sink plays the cues."""

    backend: str = param("simpleaudio", help="audio sink: simpleaudio, wav or null")
    sample_rate_hz: int = param(44100, help="output sample rate", unit="Hz", min=8000, max=192000)
    probe_s: float = param(
        0.02,
        help="simpleaudio: silence played on open so a missing device fails at start (0: no probe)",
        unit="s",
        min=0.0,
        max=1.0,
    )
    mix: Literal["auto", "device", "sink"] = param(
        "auto",
        help="simpleaudio: who mixes overlapping cues: the PCM (dmix), this sink, or auto-detect",
    )
    wav_dir: str = param(
        "out/audio", help="wav: folder of cues.wav and cues.jsonl when the caller gives none"
    )
