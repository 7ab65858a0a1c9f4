"""The ``simpleaudio`` sink: the wearable's sound card through ALSA.

Each voice is one ``simpleaudio.play_buffer`` call; simpleaudio copies the buffer and plays it
on its own (C) thread, so starting a cue never blocks the frame loop. Several voices at once
need a PCM that mixes (ALSA's ``dmix``, which the default device uses on most cards).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wearaid.audio.base import AudioSink, Voice
from wearaid.errors import DeviceError

_BYTES_PER_SAMPLE = 2
_CHANNELS = 2


class SimpleaudioSink(AudioSink):
    """Plays through ``simpleaudio`` (ALSA's default PCM, or whatever ``ALSA_CONFIG_PATH`` says).

    Parameters
    ----------
    sample_rate_hz : rate of every buffer
    probe_s : length of a silent buffer played on open, so a missing or busy device is found
        at start (a DeviceError from the constructor) rather than at the first warning;
        0 skips the probe

    Raises
    ------
    DeviceError
        simpleaudio is not importable or the probe could not play.
    """

    def __init__(self, sample_rate_hz: int, *, probe_s: float = 0.02) -> None:
        super().__init__(sample_rate_hz)
        try:
            import simpleaudio
        except ImportError as exc:
            raise DeviceError(
                f"audio.backend 'simpleaudio': cannot import simpleaudio: {exc}"
            ) from exc
        self._sa: Any = simpleaudio
        self._playing: dict[int, Any] = {}
        if probe_s > 0:
            silence = np.zeros((max(1, round(probe_s * sample_rate_hz)), _CHANNELS), np.int16)
            play = self._play_buffer(silence, "probe")
            play.wait_done()

    def _play_buffer(self, samples: NDArray[np.int16], key: str) -> Any:
        try:
            return self._sa.play_buffer(samples, _CHANNELS, _BYTES_PER_SAMPLE, self.sample_rate_hz)
        except Exception as exc:  # simpleaudio raises its own SimpleaudioError (an Exception)
            raise DeviceError(
                f"audio.backend 'simpleaudio': cannot play {key!r} "
                f"({samples.shape[0]} frames at {self.sample_rate_hz} Hz): {exc}"
            ) from exc

    def _start(self, voice: Voice, samples: NDArray[np.int16]) -> None:
        # Forget voices that have finished so the table does not grow over a walk.
        for vid in [v for v, p in self._playing.items() if not p.is_playing()]:
            del self._playing[vid]
        self._playing[voice.voice_id] = self._play_buffer(samples, voice.key)

    def _stop(self, voice: Voice, now_s: float) -> None:
        play = self._playing.pop(voice.voice_id, None)
        if play is not None:
            play.stop()

    def _release(self) -> None:
        for play in self._playing.values():
            play.stop()
        self._playing.clear()

    def wait_done(self) -> None:
        """Block until every voice has finished (for tests and the command line)."""
        for play in list(self._playing.values()):
            play.wait_done()


def open_simpleaudio_sink(config: Any, **_options: Any) -> SimpleaudioSink:
    """The registry's factory."""
    return SimpleaudioSink(config.audio.sample_rate_hz, probe_s=config.audio.probe_s)
