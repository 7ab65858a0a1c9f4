"""The cue bank: every buffer the walker can hear, rendered once at start and on reload.

Keys name what a buffer is, so logs and the ``wav`` sink's record are readable:

- ``<hazard>/L<level>/<bearing>``: one burst of a hazard's earcon at an urgency level, placed at
  a bearing bin (``step_down/L2/+30``);
- ``<hazard>/phrase/<bearing>``: the hazard's spoken phrase at a bearing bin;
- ``<status>``: a status cue (earcon then phrase, centred).

The per-frame path only looks buffers up here and hands them to the sink.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Collection, Iterator, Mapping, MutableMapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wearaid.cues.config import STATUS_CUES, CuesConfig
from wearaid.cues.earcon import (
    bin_centres_deg,
    nearest_bin_deg,
    render_burst,
    render_phrase,
    urgency_of_level,
)
from wearaid.cues.spatial import spatialize
from wearaid.errors import ConfigError
from wearaid.hazards.types import HazardType

log = logging.getLogger(__name__)

#: Full-scale value of the int16 buffers the sinks play.
INT16_FULL_SCALE = 32767.0

#: espeak-ng phrases already rendered, keyed by (text, voice, wpm, gain, rate): across reloads
#: a phrase is spoken once.
PhraseCache = MutableMapping[tuple[str, str, int, float, int], NDArray[np.float64]]


@dataclass(frozen=True)
class BankReport:
    """What a bank holds and what it cost.

    Attributes
    ----------
    buffers : number of buffers
    bytes : memory of their samples
    build_s : wall time of the build
    sample_rate_hz : rate of every buffer
    bearing_bins : bearings rendered per hazard cue
    phrases_rendered : phrase buffers in the bank (all bearings)
    phrases_missing : profile names whose phrase could not be spoken
    speech_problem : why phrases are missing (espeak-ng absent or failing), or None
    clipped_samples : samples that exceeded full scale and were clipped (should be 0)
    """

    buffers: int
    bytes: int
    build_s: float
    sample_rate_hz: int
    bearing_bins: int
    phrases_rendered: int
    phrases_missing: tuple[str, ...]
    speech_problem: str | None
    clipped_samples: int


def bearing_label(bearing_deg: float) -> str:
    """The bearing part of a key: ``+30``, ``-7.5``, ``+0``."""
    return f"{bearing_deg:+g}"


def hazard_cue_key(name: str, level: int, bin_deg: float) -> str:
    """Key of a hazard burst."""
    return f"{name}/L{level}/{bearing_label(bin_deg)}"


def phrase_key(name: str, bin_deg: float) -> str:
    """Key of a hazard's spoken phrase at a bearing."""
    return f"{name}/phrase/{bearing_label(bin_deg)}"


class CueBank:
    """Pre-rendered stereo int16 buffers by key (see the module docstring).

    Parameters
    ----------
    buffers : key to (N, 2) int16, C-contiguous, columns (left, right)
    config : the cue configuration they were rendered from
    report : what the build measured
    """

    def __init__(
        self, buffers: Mapping[str, NDArray[np.int16]], config: CuesConfig, report: BankReport
    ) -> None:
        self._buffers = dict(buffers)
        self.config = config
        self.report = report

    def __contains__(self, key: object) -> bool:
        return key in self._buffers

    def __iter__(self) -> Iterator[str]:
        return iter(self.keys())

    def __len__(self) -> int:
        return len(self._buffers)

    def keys(self) -> list[str]:
        """Every key, sorted."""
        return sorted(self._buffers)

    def buffer(self, key: str) -> NDArray[np.int16]:
        """The (N, 2) int16 buffer of ``key``; KeyError naming the key when absent."""
        try:
            return self._buffers[key]
        except KeyError:
            raise KeyError(f"cue bank has no buffer {key!r}") from None

    def duration_s(self, key: str) -> float:
        """Playing time of ``key``'s buffer."""
        return int(self.buffer(key).shape[0]) / self.report.sample_rate_hz

    def bin_for(self, bearing_deg: float) -> float:
        """The rendered bearing bin nearest ``bearing_deg``."""
        sp = self.config.spatial
        return nearest_bin_deg(bearing_deg, sp.bearing_bin_deg, sp.max_bearing_deg)


def _to_int16(stereo: NDArray[np.float64]) -> tuple[NDArray[np.int16], int]:
    scaled = stereo * INT16_FULL_SCALE
    clipped = int(np.count_nonzero(np.abs(scaled) > INT16_FULL_SCALE))
    out = np.ascontiguousarray(np.clip(np.round(scaled), -32768, 32767).astype(np.int16))
    return out, clipped


def _check_nyquist(config: CuesConfig, names: Collection[str], sample_rate_hz: int) -> None:
    problems = []
    for name in names:
        profile = config.profiles[name]
        top_hz = (
            profile.earcon.base_frequency_hz
            * max(profile.urgency.pitch_factor)
            * profile.elevation_pitch_factor
        )
        if top_hz >= sample_rate_hz / 2:
            problems.append(
                f"cues.profiles.{name}.earcon.base_frequency_hz: expected the most urgent pitch "
                f"(x pitch_factor x elevation_pitch_factor = {top_hz:.0f} Hz) below half of "
                f"audio.sample_rate_hz {sample_rate_hz!r}, got {profile.earcon.base_frequency_hz!r}"
            )
    if problems:
        raise ConfigError(problems)


def build_bank(
    config: CuesConfig,
    sample_rate_hz: int,
    *,
    only: Collection[str] | None = None,
    phrase_cache: PhraseCache | None = None,
) -> CueBank:
    """Render every cue of ``config`` (or of the profiles named in ``only``).

    Parameters
    ----------
    config : profiles, head model and speech settings
    sample_rate_hz : rate of the sink that will play the buffers
    only : profile names to render (the preview renders one); None for all
    phrase_cache : spoken phrases kept across builds, filled in place

    Raises
    ------
    ConfigError
        A profile cannot be rendered at this sample rate.
    """
    started = time.perf_counter()
    names = [n for n in config.profiles if only is None or n in only]
    _check_nyquist(config, names, sample_rate_hz)
    sp = config.spatial
    bins = bin_centres_deg(sp.bearing_bin_deg, sp.max_bearing_deg)
    cache: PhraseCache = phrase_cache if phrase_cache is not None else {}
    hazard_names = {t.value for t in HazardType}
    buffers: dict[str, NDArray[np.int16]] = {}
    clipped = 0
    phrases_rendered = 0
    missing: list[str] = []
    problem: str | None = None

    def phrase_of(name: str) -> NDArray[np.float64] | None:
        nonlocal problem
        text = config.profiles[name].phrase.strip()
        if not text or not config.speech.enabled:
            return None
        sc = config.speech
        cache_key = (text, sc.voice, sc.words_per_minute, sc.gain_db, sample_rate_hz)
        if cache_key not in cache:
            result = render_phrase(text, sc, sample_rate_hz)
            if result.samples is None:
                problem = problem or result.problem
                missing.append(name)
                return None
            cache[cache_key] = result.samples
        return cache[cache_key]

    for name in names:
        profile = config.profiles[name]
        if name in hazard_names:
            dry = [
                render_burst(profile, urgency_of_level(profile, level), sample_rate_hz, name)
                for level in range(len(profile.urgency.distances_m))
            ]
            speech = phrase_of(name)
            for bearing in bins:
                for level, mono in enumerate(dry):
                    buf, n_clip = _to_int16(spatialize(mono, bearing, sample_rate_hz, sp))
                    buffers[hazard_cue_key(name, level, bearing)] = buf
                    clipped += n_clip
                if speech is not None:
                    buf, n_clip = _to_int16(spatialize(speech, bearing, sample_rate_hz, sp))
                    buffers[phrase_key(name, bearing)] = buf
                    clipped += n_clip
                    phrases_rendered += 1
        elif name in STATUS_CUES:
            # A status is about the system, not a place: centred, earcon then phrase.
            mono = render_burst(profile, urgency_of_level(profile, 0), sample_rate_hz, name)
            speech = phrase_of(name)
            if speech is not None:
                mono = np.concatenate([mono, speech])
                phrases_rendered += 1
            buf, n_clip = _to_int16(spatialize(mono, 0.0, sample_rate_hz, sp))
            buffers[name] = buf
            clipped += n_clip
    if problem is not None:
        log.warning(
            "cue bank: %d phrase(s) not spoken (%s): %s",
            len(missing),
            ", ".join(missing),
            problem,
        )
    if clipped:
        log.warning("cue bank: %d samples clipped; lower the profiles' gain_db", clipped)
    report = BankReport(
        buffers=len(buffers),
        bytes=sum(b.nbytes for b in buffers.values()),
        build_s=time.perf_counter() - started,
        sample_rate_hz=sample_rate_hz,
        bearing_bins=len(bins),
        phrases_rendered=phrases_rendered,
        phrases_missing=tuple(missing),
        speech_problem=problem,
        clipped_samples=clipped,
    )
    return CueBank(buffers, config, report)
