"""The cue policy and player: priority, concurrency, intervals, urgency, latency on the wav sink."""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wearaid.audio.base import Voice
from wearaid.audio.null_sink import NullSink
from wearaid.audio.wav_sink import WavSink, read_wav
from wearaid.cues.bank import build_bank
from wearaid.cues.config import CuesConfig
from wearaid.cues.earcon import nearest_bin_deg
from wearaid.cues.player import CuePlayer
from wearaid.cues.policy import PolicyState, identity_of, plan_cues
from wearaid.errors import ConfigError, DeviceError
from wearaid.hazards.types import HAZARD_PRIORITY, Hazard, HazardType

RATE_HZ = 22050
FRAME_S = 1.0 / 15.0


def hazard(
    kind: HazardType, distance_m: float, bearing_deg: float = 0.0, track_id: int = 1
) -> Hazard:
    return Hazard(kind, distance_m, bearing_deg, 0.0, 0.5, 0.9, track_id=track_id)


@pytest.fixture(scope="module")
def config() -> CuesConfig:
    base = CuesConfig()
    # Phrases are tested on their own; without espeak here every test stays fast.
    return replace(base, speech=replace(base.speech, enabled=False))


@pytest.fixture(scope="module")
def durations(config: CuesConfig) -> dict[str, float]:
    bank = build_bank(config, 8000)
    return {k: bank.duration_s(k) for k in bank}


def read_log(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def run_script(
    player: CuePlayer, script: list[tuple[float, float, Hazard]], end_s: float
) -> list[float]:
    """Frames every 1/15 s; a hazard is present from its confirm time to its end time."""
    times = list(np.arange(0.0, end_s, FRAME_S))
    for t in times:
        player.update([h for t0, t1, h in script if t0 <= t < t1], float(t))
    return times


def test_cue_starts_within_150_ms_of_confirmation_on_wav_timestamps(
    tmp_path: Path, config: CuesConfig
) -> None:
    confirms = [0.31, 2.57, 5.02, 7.77]  # between frames, as the hazard layer confirms
    kinds = [HazardType.STEP_DOWN, HazardType.OBSTACLE, HazardType.DROP_OFF, HazardType.WALL]
    script = [
        (t0, t0 + 1.5, hazard(kind, 1.2, 20.0, track_id=i + 1))
        for i, (t0, kind) in enumerate(zip(confirms, kinds, strict=True))
    ]
    with WavSink(tmp_path / "s.wav", tmp_path / "s.jsonl", RATE_HZ) as sink:
        player = CuePlayer(config, sink)
        run_script(player, script, 10.0)
    starts = [r for r in read_log(tmp_path / "s.jsonl") if r["event"] == "start"]
    first_starts = {}
    for r in starts:
        first_starts.setdefault(r["key"].split("/")[0], r["t_s"])
    assert len(first_starts) == len(kinds)
    for t0, kind in zip(confirms, kinds, strict=True):
        latency = first_starts[kind.value] - t0
        assert 0.0 <= latency <= 0.150, f"{kind.value}: started {latency * 1000:.0f} ms late"
    # The WAV is the session as heard: it starts at the first cue and covers the last one.
    stereo, rate = read_wav(tmp_path / "s.wav")
    assert rate == RATE_HZ
    last = max(r["wav_offset_s"] + r["duration_s"] for r in starts)
    assert stereo.shape[0] == pytest.approx(last * RATE_HZ, abs=2)
    assert np.abs(stereo).max() > 1000


def test_superseded_cue_stops_within_250_ms(tmp_path: Path, config: CuesConfig) -> None:
    # Two lesser hazards sound; a drop-off is confirmed while they play.
    script = [
        (1.0, 6.0, hazard(HazardType.STEP_UP, 1.2, -30.0, track_id=1)),
        (1.0, 6.0, hazard(HazardType.OBSTACLE, 1.0, 30.0, track_id=2)),
        (1.21, 6.0, hazard(HazardType.DROP_OFF, 2.0, 0.0, track_id=3)),
    ]
    with WavSink(tmp_path / "s.wav", tmp_path / "s.jsonl", RATE_HZ) as sink:
        player = CuePlayer(config, sink)
        run_script(player, script, 3.0)
    log = read_log(tmp_path / "s.jsonl")
    stops = [r for r in log if r["event"] == "stop"]
    starts = {r["voice"]: r for r in log if r["event"] == "start"}
    assert len(stops) == 1, stops
    # The lower priority of the two (step_up and obstacle rank equal: the farther one) goes.
    assert stops[0]["key"].startswith("step_up/")
    assert 0.0 <= stops[0]["t_s"] - 1.21 <= 0.250
    drop = next(r for r in starts.values() if r["key"].startswith("drop_off/"))
    assert 0.0 <= drop["t_s"] - 1.21 <= 0.150
    # The stopped voice was cut before its natural end.
    cut = starts[stops[0]["voice"]]
    assert stops[0]["t_s"] < cut["t_s"] + cut["duration_s"]


def test_more_urgent_version_supersedes_and_gone_hazard_stops(
    tmp_path: Path, config: CuesConfig
) -> None:
    # An obstacle approaching at 1.5 m/s: each urgency level it enters restarts its cue.
    with WavSink(tmp_path / "s.wav", tmp_path / "s.jsonl", RATE_HZ) as sink:
        player = CuePlayer(config, sink)
        levels, t = [], 0.0
        while t < 2.4:
            distance = 3.9 - 1.5 * t
            for e in player.update([hazard(HazardType.OBSTACLE, distance)], t):
                if e.kind == "start":
                    levels.append(e.level)
            t += FRAME_S
        gone = player.update([], t)
    assert levels == sorted(levels), "urgency fell while the hazard came nearer"
    assert levels[0] == 0 and levels[-1] == 3
    log = read_log(tmp_path / "s.jsonl")
    assert [r["event"] for r in log].count("stop") >= 1
    # The hazard vanishing stops what was sounding, at that frame.
    assert all(e.kind == "stop" and e.reason == "gone" for e in gone)


def test_priority_and_concurrency(config: CuesConfig, durations: dict[str, float]) -> None:
    hazards = [
        hazard(HazardType.OBSTACLE, 1.0, 0.0, 1),
        hazard(HazardType.HEAD_OBSTACLE, 2.0, 10.0, 2),
        hazard(HazardType.WALL, 0.5, -10.0, 3),
        hazard(HazardType.DROP_OFF, 3.0, 40.0, 4),
    ]
    plan = plan_cues(
        hazards, 0.0, PolicyState(), config, duration_s=durations.__getitem__,
        has_key=durations.__contains__,
    )  # fmt: skip
    started = [s.key.split("/")[0] for s in plan.starts]
    assert started == ["drop_off", "head_obstacle"]


def test_silence_when_nothing_is_ahead(config: CuesConfig, durations: dict[str, float]) -> None:
    behind = hazard(HazardType.DROP_OFF, 1.0, 150.0, 1)
    too_far = hazard(HazardType.STEP_DOWN, 9.0, 0.0, 2)
    unsure = replace(hazard(HazardType.OBSTACLE, 1.0, 0.0, 3), confidence=0.2)
    plan = plan_cues(
        [behind, too_far, unsure], 0.0, PolicyState(), config,
        duration_s=durations.__getitem__, has_key=durations.__contains__,
    )  # fmt: skip
    assert plan.starts == () and plan.stops == () and plan.state.sounding == ()


def test_unchanged_warning_waits_its_interval(
    config: CuesConfig, durations: dict[str, float]
) -> None:
    state = PolicyState()
    starts: list[float] = []
    h = hazard(HazardType.STEP_DOWN, 2.0, 5.0)
    for t in np.arange(0.0, 9.0, FRAME_S):
        plan = plan_cues(
            [h], float(t), state, config, duration_s=durations.__getitem__,
            has_key=durations.__contains__,
        )  # fmt: skip
        state = plan.state
        starts += [float(t) for s in plan.starts if not s.is_phrase]
    gaps = np.diff(starts)
    assert len(starts) >= 4
    interval = config.profiles["step_down"].repeat_interval_s
    assert np.all(gaps >= interval - 1e-9)
    assert np.all(gaps < interval + FRAME_S + 1e-9)


hazard_st = st.builds(
    hazard,
    st.sampled_from(list(HazardType)),
    st.floats(0.2, 6.0),
    st.floats(-179.0, 180.0),
    st.integers(0, 5),
)


@settings(max_examples=40, deadline=None)
@given(frames=st.lists(st.lists(hazard_st, max_size=6), min_size=1, max_size=40))
def test_policy_invariants_over_random_timelines(
    frames: list[list[Hazard]], config: CuesConfig, durations: dict[str, float]
) -> None:
    state = PolicyState()
    for i, hazards in enumerate(frames):
        t = i * FRAME_S
        plan = plan_cues(
            hazards, t, state, config, duration_s=durations.__getitem__,
            has_key=durations.__contains__,
        )  # fmt: skip
        state = plan.state
        live = [s for s in state.sounding if s.end_s > t]
        assert len(live) <= config.max_concurrent
        assert len({s.identity for s in live}) == len(live)
        for s in plan.starts:
            h = s.target.hazard
            assert abs(h.bearing_deg) <= config.spatial.max_bearing_deg
            assert s.target.level == config.profiles[h.type.value].urgency.level_for(h.distance_m)
            # Nothing of strictly higher priority that qualified was left silent.
            outranked = [
                o for o in hazards
                if HAZARD_PRIORITY[o.type] < HAZARD_PRIORITY[h.type]
                and o.confidence >= config.min_confidence
                and abs(o.bearing_deg) <= config.spatial.max_bearing_deg
                and config.profiles[o.type.value].urgency.level_for(o.distance_m) is not None
            ]  # fmt: skip
            sp = config.spatial
            ids = {
                identity_of(
                    o, nearest_bin_deg(o.bearing_deg, sp.bearing_bin_deg, sp.max_bearing_deg)
                )
                for o in outranked
            }
            assert len(ids) < config.max_concurrent
        if not hazards:
            assert state.sounding == ()


def test_announce_reload_and_missing_speech(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    base = CuesConfig()
    no_espeak = replace(base, speech=replace(base.speech, command="no-such-espeak-ng"))
    with caplog.at_level(logging.WARNING), NullSink(RATE_HZ) as sink:
        player = CuePlayer(no_espeak, sink, profiles=["vision_offline", "step_down"])
        report = player.report
        assert report.speech_problem is not None and "no-such-espeak-ng" in report.speech_problem
        assert set(report.phrases_missing) == {"vision_offline", "step_down"}
        assert report.phrases_rendered == 0
        event = player.announce("vision_offline", 1.0)
        assert event.key == "vision_offline" and event.reason == "status"
        with pytest.raises(ValueError, match="status: expected one of"):
            player.announce("coffee_ready", 1.0)
        # A first cue without a phrase is followed by no phrase.
        events = player.update([hazard(HazardType.STEP_DOWN, 1.0)], 2.0)
        events += player.update([hazard(HazardType.STEP_DOWN, 1.0)], 2.7)
        assert [e.reason for e in events] == ["cue"]
        old = player.bank.buffer("step_down/L2/+0").copy()
        louder = dict(no_espeak.profiles)
        louder["step_down"] = replace(
            louder["step_down"], earcon=replace(louder["step_down"].earcon, gain_db=-6.0)
        )
        player.reload(replace(no_espeak, profiles=louder))
        new = player.bank.buffer("step_down/L2/+0")
        assert np.abs(new).max() > 1.5 * np.abs(old).max()
        shrill = dict(louder)
        shrill["step_down"] = replace(
            louder["step_down"],
            earcon=replace(louder["step_down"].earcon, base_frequency_hz=8000.0),
        )
        with pytest.raises(ConfigError, match=r"cues.profiles.step_down.earcon.base_frequency_hz"):
            player.reload(replace(no_espeak, profiles=shrill))
        assert player.bank.buffer("step_down/L2/+0") is new  # the old bank stays in force
        # A bank built elsewhere (a worker thread) is swapped in without rendering here.
        prebuilt = build_bank(
            no_espeak, RATE_HZ, only=["vision_offline", "step_down"],
            phrase_cache=player.phrase_cache,
        )  # fmt: skip
        assert player.reload(no_espeak, bank=prebuilt) is prebuilt.report
        assert player.bank is prebuilt
        with pytest.raises(ValueError, match="another config"):
            player.reload(replace(no_espeak, profiles=louder), bank=prebuilt)
        player.close(3.0)
        player.close(3.0)
    assert "phrase(s) not spoken" in caplog.text


def test_phrase_follows_the_first_burst_once(tmp_path: Path) -> None:
    with NullSink(RATE_HZ) as sink:
        player = CuePlayer(CuesConfig(), sink, profiles=["stairs_down"])
        if player.report.speech_problem:
            pytest.skip(f"espeak-ng unavailable here: {player.report.speech_problem}")
        assert player.report.phrases_rendered == player.report.bearing_bins
        reasons = []
        for t in np.arange(0.0, 6.0, FRAME_S):
            events = player.update([hazard(HazardType.STAIRS_DOWN, 3.0, -45.0)], float(t))
            reasons += [e.reason for e in events if e.kind == "start"]
        assert reasons[:2] == ["cue", "phrase"]
        assert reasons.count("phrase") == 1
        assert reasons.count("cue") >= 2


class UnpluggedAfter(NullSink):
    """A sink whose device goes away after ``n`` plays (as a USB sound card pulled out)."""

    def __init__(self, sample_rate_hz: int, n: int) -> None:
        super().__init__(sample_rate_hz)
        self.left = n

    def _start(self, voice: Voice, samples: np.ndarray) -> None:
        if self.left == 0:
            raise DeviceError("audio: test device unplugged")
        self.left -= 1


def test_device_error_leaves_the_player_usable(config: CuesConfig) -> None:
    h1 = hazard(HazardType.DROP_OFF, 2.0, 0.0, 1)
    h2 = hazard(HazardType.OBSTACLE, 1.0, 30.0, 2)
    with UnpluggedAfter(RATE_HZ, 1) as broken, NullSink(RATE_HZ) as spare:
        player = CuePlayer(config, broken, profiles=["drop_off", "obstacle"])
        with pytest.raises(DeviceError, match="unplugged"):
            player.update([h1, h2], 0.0)
        # The cue that failed to start is not counted as sounding.
        assert [s.identity for s in player.state.sounding] == ["drop_off#1"]
        player.use_sink(spare)
        events = player.update([h1, h2], 0.1)
        assert {e.key.split("/")[0] for e in events if e.kind == "start"} == {"obstacle"}
        player.close(0.2)
