"""The AudioSink contract over every backend that runs in-process, and the wav sink's record."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from wearaid.audio.base import AudioSink
from wearaid.audio.null_sink import NullSink
from wearaid.audio.registry import AUDIO_BACKENDS, open_audio_sink
from wearaid.audio.wav_sink import WavSink, read_wav
from wearaid.config import config_from_mapping
from wearaid.errors import ConfigError, DataError, DeviceError

RATE_HZ = 8000

SinkFactory = Callable[[Path], AudioSink]
FACTORIES: dict[str, SinkFactory] = {
    "null": lambda tmp: NullSink(RATE_HZ),
    "wav": lambda tmp: WavSink(tmp / "a.wav", tmp / "a.jsonl", RATE_HZ),
}


def tone(n: int, amplitude: int, right_scale: float = 1.0) -> np.ndarray:
    t = np.arange(n)
    left = (amplitude * np.sin(2 * np.pi * 440 * t / RATE_HZ)).astype(np.int16)
    return np.stack([left, (left * right_scale).astype(np.int16)], axis=1)


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_sink_contract(name: str, tmp_path: Path) -> None:
    with FACTORIES[name](tmp_path) as sink:
        assert sink.sample_rate_hz == RATE_HZ
        voice = sink.play(tone(800, 1000), key="a", now_s=1.0)
        assert voice.duration_s == pytest.approx(0.1)
        assert voice.end_s == pytest.approx(1.1)
        sink.stop(voice, now_s=1.05)
        sink.stop(voice, now_s=1.06)  # stopping twice is harmless
        with pytest.raises(DataError, match=r"buffer 'mono': expected \(N, 2\) int16"):
            sink.play(np.zeros(10, np.int16), key="mono", now_s=1.2)
        with pytest.raises(DataError):
            sink.play(np.zeros((10, 2), np.float32), key="float", now_s=1.2)  # type: ignore[arg-type]
    assert sink.closed
    sink.close()  # twice is safe
    with pytest.raises(ValueError, match="is closed"):
        sink.play(tone(10, 1), key="late", now_s=2.0)


def test_registry_names_every_backend_and_rejects_unknown(tmp_path: Path) -> None:
    assert set(AUDIO_BACKENDS) == {"simpleaudio", "wav", "null"}
    with open_audio_sink(config_from_mapping({"audio": {"backend": "null"}})) as sink:
        assert isinstance(sink, NullSink)
    config = config_from_mapping({"audio": {"backend": "wav", "sample_rate_hz": RATE_HZ}})
    with open_audio_sink(config, out_dir=tmp_path / "run") as sink:
        assert isinstance(sink, WavSink)
        assert sink.wav_path == tmp_path / "run" / "cues.wav"
    with pytest.raises(
        ConfigError,
        match=r"audio.backend: expected one of 'null', 'simpleaudio', 'wav', got 'pulse'",
    ):
        open_audio_sink(config_from_mapping({"audio": {"backend": "pulse"}}))


def test_wav_sink_records_the_session_as_heard(tmp_path: Path) -> None:
    a, b = tone(800, 4000), tone(400, 2000, right_scale=0.5)
    with WavSink(tmp_path / "s.wav", tmp_path / "s.jsonl", RATE_HZ) as sink:
        va = sink.play(a, key="A", now_s=10.0)
        sink.play(b, key="B", now_s=10.05)
        sink.stop(va, now_s=10.075)
    log = [json.loads(line) for line in (tmp_path / "s.jsonl").read_text().splitlines()]
    assert [(r["event"], r.get("key")) for r in log] == [
        ("start", "A"), ("start", "B"), ("stop", "A"), ("end", "B"), ("close", None),
    ]  # fmt: skip
    assert [r.get("t_s") for r in log[:4]] == [10.0, 10.05, 10.075, 10.1]
    assert log[1]["wav_offset_s"] == pytest.approx(0.05)
    stereo, rate = read_wav(tmp_path / "s.wav")
    assert rate == RATE_HZ
    assert stereo.shape == (800, 2)  # B ends at 0.1 s; A was cut at 0.075 s
    cut, start_b = 600, 400
    np.testing.assert_array_equal(stereo[:start_b], a[:start_b])
    expected_mid = a[start_b:cut].astype(np.int32) + b[: cut - start_b]
    np.testing.assert_array_equal(stereo[start_b:cut], expected_mid)
    np.testing.assert_array_equal(stereo[cut:], b[cut - start_b :])
    assert log[-1]["clipped_samples"] == 0


def test_wav_sink_unwritable_folder_is_a_device_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(DeviceError, match=r"audio.backend 'wav': cannot write"):
        WavSink(blocker / "s.wav", blocker / "s.jsonl", RATE_HZ)
