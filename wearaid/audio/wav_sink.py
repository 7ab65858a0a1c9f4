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

    The WAV is mixed as the session goes: everything before the latest ``now_s`` is final
    (later voices start no earlier, and a stop only cuts what follows it), so it is written
    out at each call and memory stays bounded on long simulated walks.

    Parameters
    ----------
    wav_path : the WAV (parent folders are created); complete once the sink is closed
    log_path : the JSON-lines event log, written as events happen
    sample_rate_hz : rate of every buffer and of the WAV

    Raises
    ------
    DeviceError
        The files cannot be created (the "device" of this sink is its folder).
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
        try:
            self._wav = wave.open(str(self.wav_path), "wb")  # noqa: SIM115 - closed in _release
        except OSError as exc:
            self._log.close()
            raise DeviceError(f"audio.backend 'wav': cannot write {wav_path}: {exc}") from exc
        self._wav.setnchannels(2)
        self._wav.setsampwidth(2)
        self._wav.setframerate(sample_rate_hz)
        self._origin_s: float | None = None
        self._written = 0  # frames of the WAV already final and written
        self._clipped = 0
        # Voices not yet wholly written: id -> (start frame, samples, end frame after any cut)
        self._active: dict[int, tuple[int, NDArray[np.int16], int]] = {}
        self._pending_end: dict[int, Voice] = {}

    def _write(self, record: dict[str, Any]) -> None:
        try:
            self._log.write(json.dumps(record) + "\n")
            self._log.flush()
        except OSError as exc:
            raise DeviceError(f"audio.backend 'wav': cannot write {self.log_path}: {exc}") from exc

    def _frame(self, t_s: float) -> int:
        origin = self._origin_s if self._origin_s is not None else t_s
        return round((t_s - origin) * self.sample_rate_hz)

    def _flush_audio(self, upto: int | None) -> None:
        """Mix and write frames [written, upto) (None: up to the end of every voice)."""
        if upto is None:
            upto = max((end for _, _, end in self._active.values()), default=self._written)
        if upto <= self._written:
            return
        mix = np.zeros((upto - self._written, 2), np.int32)
        for vid, (start, samples, end) in list(self._active.items()):
            lo, hi = max(start, self._written), min(end, upto)
            if hi > lo:
                mix[lo - self._written : hi - self._written] += samples[lo - start : hi - start]
            if end <= upto:
                del self._active[vid]
        self._clipped += int(np.count_nonzero((mix > 32767) | (mix < -32768)))
        try:
            self._wav.writeframes(np.clip(mix, -32768, 32767).astype("<i2").tobytes())
        except OSError as exc:
            raise DeviceError(f"audio.backend 'wav': cannot write {self.wav_path}: {exc}") from exc
        self._written = upto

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
        # A caller whose clock went backwards cannot rewrite what is final: start it now.
        start = max(self._frame(voice.start_s), self._written)
        self._flush_audio(start)
        record = self._record("start", voice, voice.start_s)
        record["duration_s"] = round(voice.duration_s, 6)
        self._write(record)
        self._active[voice.voice_id] = (start, samples, start + samples.shape[0])
        self._pending_end[voice.voice_id] = voice

    def _stop(self, voice: Voice, now_s: float) -> None:
        self._flush_ends(now_s)
        if voice.voice_id not in self._pending_end:
            return  # already ended by itself (or never played here)
        del self._pending_end[voice.voice_id]
        cut = max(self._frame(now_s), self._written)
        self._flush_audio(cut)
        active = self._active.get(voice.voice_id)
        if active is not None:  # absent when it ends on this very frame
            start, samples, end = active
            self._active[voice.voice_id] = (start, samples, min(end, cut))
        self._write(self._record("stop", voice, now_s))

    def _release(self) -> None:
        try:
            self._flush_ends(None)
            self._flush_audio(None)
            try:
                self._wav.close()
            except OSError as exc:
                raise DeviceError(
                    f"audio.backend 'wav': cannot write {self.wav_path}: {exc}"
                ) from exc
            self._write(
                {
                    "event": "close",
                    "wav": str(self.wav_path),
                    "origin_s": self._origin_s,
                    "frames": self._written,
                    "clipped_samples": self._clipped,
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
