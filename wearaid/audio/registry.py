"""The audio sinks that ``audio.backend`` can name."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from wearaid.audio.base import AudioSink
from wearaid.registry import load_backend

#: audio.backend -> factory ``(config: Config, *, out_dir: Path | None) -> AudioSink``
AUDIO_BACKENDS = {
    "simpleaudio": "wearaid.audio.simpleaudio_sink:open_simpleaudio_sink",
    "wav": "wearaid.audio.wav_sink:open_wav_sink",
    "null": "wearaid.audio.null_sink:open_null_sink",
}


def open_audio_sink(config: Any, *, out_dir: Path | None = None) -> AudioSink:
    """Open the sink that ``config.audio.backend`` names.

    Parameters
    ----------
    config : the whole :class:`wearaid.config.Config`
    out_dir : where the ``wav`` sink writes (default ``audio.wav_dir``); others ignore it

    Raises
    ------
    ConfigError
        Unknown backend (the message lists the valid ones).
    DeviceError
        The device is missing or busy.
    """
    factory = load_backend("audio.backend", config.audio.backend, AUDIO_BACKENDS)
    sink: AudioSink = factory(config, out_dir=out_dir)
    return sink
