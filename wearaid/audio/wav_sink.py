"""The ``wav`` sink: writes what would have been played, with timestamps.

Two files: a stereo 16-bit WAV of the session as heard (each voice mixed in at its start time,
cut where it was stopped; time 0 is the first start) and a JSON-lines log with one record per
event, in time order:

``{"event": "start", "t_s": 12.40, "wav_offset_s": 0.0, "voice": 1, "key": "step_down/L1/+30",
"duration_s": 0.604}``; ``"stop"`` when a voice is cut early; ``"end"`` when it ends by itself;
a final ``"close"`` record with the WAV's path and any clipped samples.
"""

from __future__ import annotations

import json
import wave
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from wearaid.audio.base import AudioSink, Voice
from wearaid.errors import DeviceError


class WavSink(AudioSink):
    """Records every voice to ``wav_path`` and ``log_path``.

    Parameters
    ----------
    wav_path : the WAV written on close (parent folders are created)
    log_path : the JSON-lines event log, written as events happen
    sample_rate_hz : rate of every buffer and of the WAV

    Raises
    ------
    DeviceError
        The log cannot be created (the "device" of this sink is its folder).
    """

    def __init__(self, wav_path: Path, log_path: Path, sample_rate_hz: int) -> None:
        super().__init__(sample_rate_hz)
        self.wav_path = Path(wav_path)
        self.log_path = Path(log_path)
        try:
            self.wav_path.parent.mkdir(parents=True, exist_ok=True)
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log: IO[str] = self.log_path.open("w", encoding="utf-8")
        except OSError as exc:
            raise DeviceError(f"audio.backend 'wav': cannot write {log_path}: {exc}") from exc
        self._origin_s: float | None = None
        # voice id -> (voice, samples, cut time or None)
        self._voices: dict[int, tuple[Voice, NDArray[np.int16], float | None]] = {}
        self._pending_end: dict[int, Voice] = {}

    def _write(self, record: dict[str, Any]) -> None:
        try:
            self._log.write(json.dumps(record) + "\n")
            self._log.flush()
        except OSError as exc:
            raise DeviceError(f"audio.backend 'wav': cannot write {self.log_path}: {exc}") from exc

    def _flush_ends(self, now_s: float | None) -> None:
        ended = sorted(
            (v for v in self._pending_end.values() if now_s is None or v.end_s <= now_s),
            key=lambda v: v.end_s,
        )
        for voice in ended:
            del self._pending_end[voice.voice_id]
            self._write(self._record("end", voice, voice.end_s))

    def _record(self, event: str, voice: Voice, t_s: float) -> dict[str, Any]:
        origin = self._origin_s if self._origin_s is not None else t_s
        return {
            "event": event,
            "t_s": round(t_s, 6),
            "wav_offset_s": round(t_s - origin, 6),
            "voice": voice.voice_id,
            "key": voice.key,
        }

    def _start(self, voice: Voice, samples: NDArray[np.int16]) -> None:
        self._flush_ends(voice.start_s)
        if self._origin_s is None:
            self._origin_s = voice.start_s
        record = self._record("start", voice, voice.start_s)
        record["duration_s"] = round(voice.duration_s, 6)
        self._write(record)
        self._voices[voice.voice_id] = (voice, samples, None)
        self._pending_end[voice.voice_id] = voice

    def _stop(self, voice: Voice, now_s: float) -> None:
        self._flush_ends(now_s)
        if voice.voice_id not in self._pending_end:
            return  # already ended by itself (or never played here)
        del self._pending_end[voice.voice_id]
        v, samples, _ = self._voices[voice.voice_id]
        self._voices[voice.voice_id] = (v, samples, now_s)
        self._write(self._record("stop", voice, now_s))

    def _mix(self) -> tuple[NDArray[np.int16], int]:
        if not self._voices or self._origin_s is None:
            return np.zeros((0, 2), np.int16), 0
        fs = self.sample_rate_hz
        spans = []
        for voice, samples, cut_s in self._voices.values():
            start = round((voice.start_s - self._origin_s) * fs)
            n = samples.shape[0]
            if cut_s is not None:
                n = max(0, min(n, round((cut_s - voice.start_s) * fs)))
            spans.append((start, samples[:n]))
        total = max(start + s.shape[0] for start, s in spans)
        mix = np.zeros((total, 2), np.int32)
        for start, s in spans:
            mix[start : start + s.shape[0]] += s
        clipped = int(np.count_nonzero((mix > 32767) | (mix < -32768)))
        return np.clip(mix, -32768, 32767).astype(np.int16), clipped

    def _release(self) -> None:
        try:
            self._flush_ends(None)
            mix, clipped = self._mix()
            try:
                with wave.open(str(self.wav_path), "wb") as out:
                    out.setnchannels(2)
                    out.setsampwidth(2)
                    out.setframerate(self.sample_rate_hz)
                    out.writeframes(mix.astype("<i2").tobytes())
            except OSError as exc:
                raise DeviceError(
                    f"audio.backend 'wav': cannot write {self.wav_path}: {exc}"
                ) from exc
            self._write(
                {
                    "event": "close",
                    "wav": str(self.wav_path),
                    "origin_s": self._origin_s,
                    "frames": int(mix.shape[0]),
                    "clipped_samples": clipped,
                }
            )
        finally:
            self._log.close()


def open_wav_sink(config: Any, *, out_dir: Path | None = None, **_options: Any) -> WavSink:
    """The registry's factory: ``<out_dir>/cues.wav`` and ``cues.jsonl``.

    ``out_dir`` defaults to ``audio.wav_dir``.
    """
    folder = Path(out_dir) if out_dir is not None else Path(config.audio.wav_dir)
    return WavSink(folder / "cues.wav", folder / "cues.jsonl", config.audio.sample_rate_hz)


def read_wav(path: Path) -> tuple[NDArray[np.int16], int]:
    """A 16-bit WAV as ((N, channels) int16, sample rate) (for tests and the demo's plot)."""
    with wave.open(str(path), "rb") as wav:
        if wav.getsampwidth() != 2:
            raise ValueError(f"{path}: expected 16-bit samples, got {8 * wav.getsampwidth()}-bit")
        frames = wav.readframes(wav.getnframes())
        data = np.frombuffer(frames, dtype="<i2").reshape(-1, wav.getnchannels())
        return data.astype(np.int16), wav.getframerate()
