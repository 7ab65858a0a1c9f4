"""The cue bank: what it holds, pitch by urgency and the elevation hint, measured on the buffers."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from wearaid.cues.bank import build_bank, hazard_cue_key, phrase_key
from wearaid.cues.config import STATUS_CUES, CuesConfig
from wearaid.cues.earcon import bin_centres_deg
from wearaid.errors import ConfigError
from wearaid.hazards.types import HazardType

RATE_HZ = 44100


@pytest.fixture(scope="module")
def config() -> CuesConfig:
    base = CuesConfig()
    return replace(base, speech=replace(base.speech, enabled=False))


def peak_frequency_hz(stereo: np.ndarray) -> float:
    mono = stereo.astype(np.float64).mean(axis=1)
    spectrum = np.abs(np.fft.rfft(mono * np.hanning(mono.size)))
    return float(np.fft.rfftfreq(mono.size, 1.0 / RATE_HZ)[int(np.argmax(spectrum))])


def test_bank_holds_every_type_bin_and_level(config: CuesConfig) -> None:
    bank = build_bank(config, RATE_HZ)
    bins = bin_centres_deg(config.spatial.bearing_bin_deg, config.spatial.max_bearing_deg)
    assert bins[0] == -90.0 and bins[-1] == 90.0 and 30.0 in bins and -60.0 in bins
    expected = 0
    for kind in HazardType:
        levels = len(config.profiles[kind.value].urgency.distances_m)
        expected += levels * len(bins)
        for level in range(levels):
            for b in bins:
                assert hazard_cue_key(kind.value, level, b) in bank
    assert len(bank) == expected + len(STATUS_CUES)
    assert bank.report.buffers == len(bank)
    assert bank.report.bytes == sum(bank.buffer(k).nbytes for k in bank)
    assert bank.report.clipped_samples == 0
    assert phrase_key("step_down", 0.0) not in bank  # speech disabled here
    for status in STATUS_CUES:
        stereo = bank.buffer(status)
        np.testing.assert_array_equal(stereo[:, 0], stereo[:, 1])  # centred
    with pytest.raises(KeyError, match="cue bank has no buffer 'step_down/L9/\\+0'"):
        bank.buffer("step_down/L9/+0")


def test_pitch_rises_with_urgency_and_head_obstacles_sound_higher(config: CuesConfig) -> None:
    bank = build_bank(config, RATE_HZ, only=["obstacle", "head_obstacle"])
    for name in ("obstacle", "head_obstacle"):
        profile = config.profiles[name]
        measured = [
            peak_frequency_hz(bank.buffer(hazard_cue_key(name, level, 0.0)))
            for level in range(len(profile.urgency.distances_m))
        ]
        expected = [
            profile.earcon.base_frequency_hz * f * profile.elevation_pitch_factor
            for f in profile.urgency.pitch_factor
        ]
        assert measured == pytest.approx(expected, rel=0.02)
        assert measured == sorted(measured)
    head = config.profiles["head_obstacle"]
    assert head.elevation_pitch_factor > 1.0
    assert peak_frequency_hz(bank.buffer("head_obstacle/L0/+0")) == pytest.approx(
        head.earcon.base_frequency_hz * head.elevation_pitch_factor, rel=0.02
    )


def test_pitch_above_nyquist_is_a_config_error_naming_the_key(config: CuesConfig) -> None:
    with pytest.raises(ConfigError) as err:
        build_bank(config, 6000, only=["wall"])
    assert "cues.profiles.wall.earcon.base_frequency_hz: expected the most urgent pitch" in str(
        err.value
    )
    assert "got 2500.0" in str(err.value)
