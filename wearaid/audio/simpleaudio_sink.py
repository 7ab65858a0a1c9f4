"""The ``simpleaudio`` sink: the wearable's sound card through ALSA.

Each ``simpleaudio.play_buffer`` call copies its buffer and plays it on simpleaudio's own (C)
thread, so starting a cue never blocks the frame loop. Two ways to sound several voices at
once (``audio.mix``):

- ``device``: one stream per voice; needs a PCM that mixes (ALSA's ``dmix``, which the
  default device uses on most cards). On a PCM that does not, the second stream fails "busy".
- ``sink``: one stream at a time; a start or stop re-mixes what remains of every live voice
  (from the caller's clock) and replaces the stream. Works on any PCM, at the cost of a few
  milliseconds' seam at each change.
- ``auto``: ``device`` if the PCM accepts two overlapping streams when the sink opens, else
  ``sink``.
"""

from __future__ import annotations

import logging
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from wearaid.audio.base import AudioSink, Voice
from wearaid.errors import DeviceError

log = logging.getLogger(__name__)

_BYTES_PER_SAMPLE = 2
_CHANNELS = 2

MixMode = Literal["auto", "device", "sink"]


class SimpleaudioSink(AudioSink):
    """Plays through ``simpleaudio`` (ALSA's default PCM, or whatever ``ALSA_CONFIG_PATH`` says).

    Parameters
    ----------
    sample_rate_hz : rate of every buffer
    probe_s : length of a silent buffer played on open, so a missing or busy device is found
        at start (a DeviceError from the constructor) rather than at the first warning;
        0 skips the probe (and ``auto`` then means ``device``)
    mix : who mixes overlapping voices (see the module docstring)

    Attributes
    ----------
    mix : the mode in force after ``auto`` was resolved (``device`` or ``sink``)

    Raises
    ------
    DeviceError
        simpleaudio is not importable or the probe could not play.
    """

    def __init__(
        self, sample_rate_hz: int, *, probe_s: float = 0.02, mix: MixMode = "auto"
    ) -> None:
        super().__init__(sample_rate_hz)
        try:
            import simpleaudio
        except ImportError as exc:
            raise DeviceError(
                f"audio.backend 'simpleaudio': cannot import simpleaudio: {exc}"
            ) from exc
        self._sa: Any = simpleaudio
        self._playing: dict[int, Any] = {}
        # sink mixing: the live voices and their samples, and the one stream playing them.
        self._live: dict[int, tuple[Voice, NDArray[np.int16]]] = {}
        self._stream: Any = None
        self.mix: Literal["device", "sink"] = "sink" if mix == "sink" else "device"
        if probe_s > 0:
            silence = np.zeros((max(1, round(probe_s * sample_rate_hz)), _CHANNELS), np.int16)
            first = self._play_buffer(silence, "probe")
            if mix == "auto":
                try:
                    second = self._play_buffer(silence, "probe")
                except DeviceError as exc:
                    self.mix = "sink"
                    log.info("audio: the PCM does not mix two streams (%s); mixing here", exc)
                else:
                    second.wait_done()
            first.wait_done()

    def _play_buffer(self, samples: NDArray[np.int16], key: str) -> Any:
        try:
            return self._sa.play_buffer(samples, _CHANNELS, _BYTES_PER_SAMPLE, self.sample_rate_hz)
        except Exception as exc:  # simpleaudio raises its own SimpleaudioError (an Exception)
            raise DeviceError(
                f"audio.backend 'simpleaudio': cannot play {key!r} "
                f"({samples.shape[0]} frames at {self.sample_rate_hz} Hz): {exc}"
            ) from exc

    def _remix(self, now_s: float, key: str) -> None:
        """Replace the stream by the remainder, from ``now_s``, of every live voice."""
        fs = self.sample_rate_hz
        parts = []
        for vid, (voice, samples) in list(self._live.items()):
            offset = max(0, round((now_s - voice.start_s) * fs))
            if offset >= samples.shape[0]:
                del self._live[vid]
            else:
                parts.append(samples[offset:])
        if self._stream is not None:
            # Wait for the old stream to let go of the PCM: on a PCM that does not mix, the
            # new one could not open while it is held.
            self._stream.stop()
            self._stream.wait_done()
            self._stream = None
        if not parts:
            return
        mixed = np.zeros((max(p.shape[0] for p in parts), _CHANNELS), np.int32)
        for p in parts:
            mixed[: p.shape[0]] += p
        out = np.ascontiguousarray(np.clip(mixed, -32768, 32767).astype(np.int16))
        self._stream = self._play_buffer(out, key)

    def _start(self, voice: Voice, samples: NDArray[np.int16]) -> None:
        if self.mix == "sink":
            self._live[voice.voice_id] = (voice, samples)
            try:
                self._remix(voice.start_s, voice.key)
            except DeviceError:
                del self._live[voice.voice_id]
                raise
            return
        # Forget voices that have finished so the table does not grow over a walk.
        for vid in [v for v, p in self._playing.items() if not p.is_playing()]:
            del self._playing[vid]
        self._playing[voice.voice_id] = self._play_buffer(samples, voice.key)

    def _stop(self, voice: Voice, now_s: float) -> None:
        if self.mix == "sink":
            if self._live.pop(voice.voice_id, None) is not None and now_s < voice.end_s:
                self._remix(now_s, f"remix after stopping {voice.key!r}")
            return
        play = self._playing.pop(voice.voice_id, None)
        if play is not None:
            play.stop()

    def _release(self) -> None:
        for play in self._playing.values():
            play.stop()
        self._playing.clear()
        if self._stream is not None:
            self._stream.stop()
            self._stream = None
        self._live.clear()

    def wait_done(self) -> None:
        """Block until every voice has finished (for tests and the command line)."""
        for play in list(self._playing.values()):
            play.wait_done()
        if self._stream is not None:
            self._stream.wait_done()


def open_simpleaudio_sink(config: Any, **_options: Any) -> SimpleaudioSink:
    """The registry's factory."""
    audio = config.audio
    return SimpleaudioSink(audio.sample_rate_hz, probe_s=audio.probe_s, mix=audio.mix)
