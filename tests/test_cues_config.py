"""Cue profiles in YAML: shipped defaults, errors naming key and value, urgency monotone."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from wearaid.cli import main
from wearaid.config import CONFIG_DIR, config_from_mapping, load_config
from wearaid.cues.config import (
    PROFILE_NAMES,
    CueProfile,
    CuesConfig,
    EarconConfig,
    UrgencyConfig,
)
from wearaid.cues.earcon import urgency_at
from wearaid.errors import ConfigError
from wearaid.hazards.types import HazardType
from wearaid.schema import build


def test_default_yaml_is_the_dataclass_default() -> None:
    config = load_config(CONFIG_DIR / "default.yaml")
    assert config.cues == CuesConfig()
    assert set(config.cues.profiles) == set(PROFILE_NAMES)
    assert {t.value for t in HazardType} <= set(config.cues.profiles)
    assert load_config(CONFIG_DIR / "sim.yaml").audio.backend == "wav"


def _override(tmp_path: Path, cues: dict[str, object]) -> Path:
    path = tmp_path / "tuned.yaml"
    text = f"extends: {CONFIG_DIR / 'default.yaml'}\n" + yaml.safe_dump({"cues": cues})
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            {"profiles": {"step_down": {"urgency": {"distances_m": [1.0, 2.5, 1.5, 0.8]}}}},
            "cues.profiles.step_down.urgency.distances_m: expected strictly decreasing "
            "distances, got [1.0, 2.5, 1.5, 0.8]",
        ),
        (
            {"profiles": {"wall": {"urgency": {"rate_hz": [6.0, 3.0, 4.0, 6.0]}}}},
            "cues.profiles.wall.urgency.rate_hz: expected non-decreasing values",
        ),
        (
            {"profiles": {"obstacle": {"urgency": {"level_db": [-9.0, -6.0]}}}},
            "cues.profiles.obstacle.urgency.level_db: expected 4 values",
        ),
        (
            {"profiles": {"wall": {"earcon": {"waveform": "sawtooth"}}}},
            "cues.profiles.wall.earcon.waveform: expected 'sine' or 'square' or 'triangle' or "
            "'noise', got 'sawtooth'",
        ),
        (
            {"profiles": {"step_up": {"earcon": {"pattern_ms": [50.0, 30.0]}}}},
            "cues.profiles.step_up.earcon.pattern_ms: expected an odd number of durations",
        ),
        (
            {"profiles": {"drop_off": {"earcon": {"pattern_ms": [300.0]}}}},
            "cues.profiles.drop_off.urgency.rate_hz: the fastest rate 6.0 Hz leaves",
        ),
        (
            {"profiles": {"drop_off": {"earcon": {"gain_db": 3}}}},
            "cues.profiles.drop_off.earcon.gain_db: expected a number <= 0.0 dB, got 3",
        ),
        (
            {"profiles": {"steps_down": {}}},
            "cues.profiles: unknown profile name(s) ['steps_down']",
        ),
        (
            {"spatial": {"bearing_bin_deg": 25.0}},
            "cues.spatial.bearing_bin_deg: expected a divisor of max_bearing_deg 90.0, got 25.0",
        ),
    ],
)
def test_bad_profile_names_key_and_value(
    tmp_path: Path, override: dict[str, object], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _override(tmp_path, override)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert message in str(err.value)
    assert main(["config", "check", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_missing_profile_is_named() -> None:
    profiles = {n: {} for n in PROFILE_NAMES if n != "wall"}
    with pytest.raises(ConfigError, match=r"cues.profiles: missing profile\(s\) \['wall'\]"):
        config_from_mapping({"cues": {"profiles": profiles}})


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 5),
    distances=st.lists(st.floats(0.05, 50.0), min_size=5, max_size=5),
    rates=st.lists(st.floats(0.2, 20.0), min_size=5, max_size=5),
    pitches=st.lists(st.floats(0.25, 2.0), min_size=5, max_size=5),
    levels=st.lists(st.floats(-40.0, 0.0), min_size=5, max_size=5),
    shuffle=st.booleans(),
    probe=st.lists(st.floats(0.0, 60.0), min_size=2, max_size=12),
)
def test_urgency_never_decreases_as_distance_shrinks(
    n: int,
    distances: list[float],
    rates: list[float],
    pitches: list[float],
    levels: list[float],
    shuffle: bool,
    probe: list[float],
) -> None:
    # Mostly sorted (valid) mappings; with shuffle, arbitrary ones the loader must judge.
    def pick(values: list[float], descending: bool) -> list[float]:
        v = values[:n]
        return v if shuffle else sorted(v, reverse=descending)

    data = {
        "distances_m": pick(distances, True),
        "rate_hz": pick(rates, False),
        "pitch_factor": pick(pitches, False),
        "level_db": pick(levels, False),
    }
    try:
        urgency = build(UrgencyConfig, data, "urgency")
    except ConfigError as exc:
        d = data["distances_m"]
        monotone = all(b < a for a, b in itertools.pairwise(d)) and all(
            all(b >= a for a, b in itertools.pairwise(data[k]))
            for k in ("rate_hz", "pitch_factor", "level_db")
        )
        assert not monotone, f"a valid mapping was rejected: {exc}"
        return
    # A 40 ms earcon fits even the fastest allowed rate (20 Hz), so every mapping is usable.
    earcon = EarconConfig(pattern_ms=(40.0,), attack_ms=5.0, release_ms=15.0)
    profile = CueProfile(earcon=earcon, urgency=urgency, burst_s=5.0)
    cues = [(d, urgency_at(profile, d)) for d in sorted(probe, reverse=True)]
    for (far_m, far), (near_m, near) in itertools.pairwise(cues):
        if far is None:
            continue
        assert near is not None, f"silent at {near_m} m but cued at {far_m} m"
        assert near.level >= far.level
        assert near.rate_hz >= far.rate_hz
        assert near.frequency_hz >= far.frequency_hz
        assert near.gain_db >= far.gain_db
    beyond = urgency_at(profile, urgency.distances_m[0] + 0.01)
    assert beyond is None
