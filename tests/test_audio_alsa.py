"""The real simpleaudio module plays the cue bank into ALSA's file plugin; we read it back.

Each test writes an ALSA configuration whose default PCM is ``plug`` (to 44.1 kHz stereo
S16_LE) into the ``file`` plugin over the ``null`` PCM, and runs the playback in a subprocess
with ``ALSA_CONFIG_PATH`` pointing at it (libasound reads its configuration when first
loaded). The file plugin's output is ``|cat >> capture.raw``, so successive cues append in the
order played and the capture can be cut back into cues by their known lengths.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy import signal

from wearaid.cues.bank import CueBank, build_bank, hazard_cue_key
from wearaid.cues.config import CuesConfig
from wearaid.cues.spatial import woodworth_itd_s

pytest.importorskip("simpleaudio", reason="simpleaudio is not installed")

RATE_HZ = 44100
PROBE_S = 0.02
ITD_BEARINGS_DEG = (-90.0, -60.0, -30.0, 30.0, 60.0, 90.0)
RATE_DISTANCES_M = (4.0, 2.5, 1.5, 0.7)  # drop_off levels 0, 1, 2, 3

PLAYER = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from wearaid.audio.registry import open_audio_sink
    from wearaid.config import config_from_mapping
    from wearaid.errors import DeviceError

    mix, overlap_s = sys.argv[3], float(sys.argv[4])
    config = config_from_mapping(
        {"audio": {"backend": "simpleaudio", "sample_rate_hz": %(rate)d, "probe_s": %(probe)r,
                   "mix": mix}}
    )
    buffers = np.load(sys.argv[1])
    try:
        with open_audio_sink(config) as sink:
            print("mix:", sink.mix)
            for i, key in enumerate(json.loads(sys.argv[2])):
                # overlap_s > 0: each cue starts that long after the previous one (on the
                # caller's clock), without waiting for it to end.
                sink.play(buffers[f"b{i}"], key=key, now_s=i * (overlap_s or 1.0))
                if not overlap_s:
                    sink.wait_done()
            sink.wait_done()
    except DeviceError as exc:
        print("DeviceError:", exc)
        sys.exit(3)
    print("played")
    """
)


def alsa_file_config(capture: Path) -> str:
    """An ALSA configuration whose default PCM appends 44.1 kHz S16_LE stereo to ``capture``."""
    return textwrap.dedent(
        f"""
        pcm.!default {{
          type plug
          slave {{
            pcm {{
              type file
              slave.pcm {{ type null }}
              file "|cat >> {capture}"
              format "raw"
            }}
            format S16_LE
            rate {RATE_HZ}
            channels 2
          }}
        }}
        """
    )


def play_through_alsa(
    tmp_path: Path,
    alsa_conf: str,
    keys: list[str],
    buffers: list[NDArray[np.int16]],
    mix: str = "device",
    overlap_s: float = 0.0,
) -> subprocess.CompletedProcess[str]:
    conf = tmp_path / "asound.conf"
    conf.write_text(alsa_conf, encoding="utf-8")
    (tmp_path / "player.py").write_text(PLAYER % {"rate": RATE_HZ, "probe": PROBE_S})
    np.savez(tmp_path / "buffers.npz", **{f"b{i}": b for i, b in enumerate(buffers)})
    env = dict(os.environ, ALSA_CONFIG_PATH=str(conf))
    return subprocess.run(
        [sys.executable, str(tmp_path / "player.py"), str(tmp_path / "buffers.npz"),
         json.dumps(keys), mix, str(overlap_s)],
        env=env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip


def capture_cues(tmp_path: Path, bank: CueBank, keys: list[str]) -> dict[str, NDArray[np.float64]]:
    """Play ``keys`` through the real sink; the captured (N, 2) float samples of each."""
    capture = tmp_path / "capture.raw"
    buffers = [bank.buffer(k) for k in keys]
    done = play_through_alsa(tmp_path, alsa_file_config(capture), keys, buffers)
    assert done.returncode == 0, f"player failed: {done.stdout}\n{done.stderr}"
    raw = np.fromfile(capture, dtype="<i2").reshape(-1, 2).astype(np.float64)
    probe_n = round(PROBE_S * RATE_HZ)
    lengths = [probe_n, *(b.shape[0] for b in buffers)]
    assert raw.shape[0] == sum(lengths), "captured length differs from what was played"
    cuts = np.cumsum(lengths)
    assert np.all(raw[:probe_n] == 0), "the probe should be silence"
    out = {}
    for key, start, stop in zip(keys, cuts[:-1], cuts[1:], strict=True):
        out[key] = raw[start:stop]
    return out


def interaural_delay_samples(stereo: NDArray[np.float64], max_lag: int) -> float:
    """How many samples the left channel lags the right (positive: the source is right)."""
    left, right = stereo[:, 0], stereo[:, 1]
    corr = signal.correlate(left, right, mode="full", method="fft")
    lags = signal.correlation_lags(left.size, right.size, mode="full")
    window = np.abs(lags) <= max_lag
    corr, lags = corr[window], lags[window]
    i = int(np.argmax(corr))
    # Parabolic interpolation of the peak for a sub-sample estimate.
    if 0 < i < corr.size - 1:
        y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
        return float(lags[i] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2))
    return float(lags[i])


def onsets_s(mono: NDArray[np.float64], rate_hz: int) -> NDArray[np.float64]:
    """Times at which the smoothed envelope rises through 10 % of its peak."""
    win = round(0.002 * rate_hz)
    env = np.convolve(np.abs(mono), np.ones(win) / win, mode="same")
    above = env > 0.1 * env.max()
    rising = np.flatnonzero(above[1:] & ~above[:-1]) + 1
    return rising / rate_hz


@pytest.fixture(scope="module")
def itd_bank() -> CueBank:
    base = CuesConfig()
    profiles = dict(base.profiles)
    # Short bursts keep the capture quick; timing does not depend on the burst length.
    for name in ("wall", "step_down"):
        profiles[name] = replace(profiles[name], burst_s=0.2)
    config = replace(base, profiles=profiles, speech=replace(base.speech, enabled=False))
    return build_bank(config, RATE_HZ, only=["wall", "step_down", "drop_off"])


def test_bearing_sets_louder_and_earlier_ear_and_woodworth_delay(
    tmp_path: Path, itd_bank: CueBank
) -> None:
    sp = itd_bank.config.spatial
    keys = [hazard_cue_key(n, 2, b) for n in ("wall", "step_down") for b in ITD_BEARINGS_DEG]
    captured = capture_cues(tmp_path, itd_bank, keys)
    max_lag = math.ceil(sp.head_radius_m / sp.speed_of_sound_mps * (math.pi / 2 + 1) * RATE_HZ)
    for name in ("wall", "step_down"):
        for bearing in ITD_BEARINGS_DEG:
            stereo = captured[hazard_cue_key(name, 2, bearing)]
            rms_left, rms_right = np.sqrt(np.mean(stereo**2, axis=0))
            delay = interaural_delay_samples(stereo, max_lag + 10)
            expected = woodworth_itd_s(bearing, sp.head_radius_m, sp.speed_of_sound_mps) * RATE_HZ
            side = math.copysign(1.0, bearing)
            where = f"{name} at {bearing:+.0f} deg"
            assert (rms_right - rms_left) * side > 0, f"{where}: louder ear on the wrong side"
            assert 20 * math.log10(max(rms_left, rms_right) / min(rms_left, rms_right)) > 1.0
            assert delay * side > 0, f"{where}: the hazard's ear is not the earlier one"
            assert abs(delay - expected) <= 1.0, f"{where}: delay {delay:.2f} vs {expected:.2f}"


def test_repetition_rate_and_level_rise_as_distance_shrinks(
    tmp_path: Path, itd_bank: CueBank
) -> None:
    profile = itd_bank.config.profiles["drop_off"]
    levels = [profile.urgency.level_for(d) for d in RATE_DISTANCES_M]
    assert levels == [0, 1, 2, 3]
    keys = [hazard_cue_key("drop_off", level, 0.0) for level in (0, 1, 2, 3)]
    captured = capture_cues(tmp_path, itd_bank, keys)
    rates, levels_db = [], []
    for level, key in enumerate(keys):
        mono = captured[key].mean(axis=1)
        times = onsets_s(mono, RATE_HZ)
        assert times.size >= 2, f"{key}: expected several repetitions, got {times.size}"
        period = float(np.mean(np.diff(times)))
        assert period == pytest.approx(1.0 / profile.urgency.rate_hz[level], abs=0.003)
        rates.append(1.0 / period)
        levels_db.append(20 * math.log10(float(np.max(np.abs(mono)))))
    assert all(b > a for a, b in itertools.pairwise(rates)), rates
    assert all(b > a for a, b in itertools.pairwise(levels_db)), levels_db


def test_missing_device_is_a_device_error_not_a_crash(tmp_path: Path, itd_bank: CueBank) -> None:
    conf = "pcm.!default { type hw card 7 device 0 }\nctl.!default { type hw card 7 }\n"
    key = hazard_cue_key("wall", 0, 0.0)
    done = play_through_alsa(tmp_path, conf, [key], [itd_bank.buffer(key)])
    assert done.returncode == 3, f"{done.stdout}\n{done.stderr}"
    assert "DeviceError: audio.backend 'simpleaudio': cannot play 'probe'" in done.stdout


def test_sink_mixing_replaces_the_stream_with_the_remainder_of_both(
    tmp_path: Path, itd_bank: CueBank
) -> None:
    # For a PCM without dmix: one stream at a time, re-mixed when a second cue starts.
    first, second = hazard_cue_key("drop_off", 0, 0.0), hazard_cue_key("wall", 2, 60.0)
    a, b = itd_bank.buffer(first), itd_bank.buffer(second)
    capture = tmp_path / "capture.raw"
    overlap_s = 0.1
    done = play_through_alsa(
        tmp_path, alsa_file_config(capture), [first, second], [a, b], "sink", overlap_s
    )
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr}"
    assert "mix: sink" in done.stdout
    raw = np.fromfile(capture, dtype="<i2").reshape(-1, 2)
    offset = round(overlap_s * RATE_HZ)
    rest = a[offset:].astype(np.int32)
    remix = np.zeros((max(rest.shape[0], b.shape[0]), 2), np.int32)
    remix[: rest.shape[0]] += rest
    remix[: b.shape[0]] += b
    remix = np.clip(remix, -32768, 32767).astype(np.int16)
    probe_n = round(PROBE_S * RATE_HZ)
    # probe, then however much of the first stream played before the second cue, then the
    # re-mix in full.
    head = raw[probe_n : raw.shape[0] - remix.shape[0]]
    assert raw.shape[0] >= probe_n + remix.shape[0]
    assert head.shape[0] <= a.shape[0]
    np.testing.assert_array_equal(head, a[: head.shape[0]])
    np.testing.assert_array_equal(raw[raw.shape[0] - remix.shape[0] :], remix)


def test_auto_mix_uses_the_pcm_when_it_takes_two_streams(tmp_path: Path, itd_bank: CueBank) -> None:
    key = hazard_cue_key("wall", 0, 0.0)
    capture = tmp_path / "capture.raw"
    done = play_through_alsa(
        tmp_path, alsa_file_config(capture), [key], [itd_bank.buffer(key)], "auto"
    )
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr}"
    assert "mix: device" in done.stdout
    raw = np.fromfile(capture, dtype="<i2").reshape(-1, 2)
    # Two overlapping probes of silence, then the cue.
    assert raw.shape[0] == 2 * round(PROBE_S * RATE_HZ) + itd_bank.buffer(key).shape[0]
