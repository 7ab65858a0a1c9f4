"""Synthesis of the dry (mono) earcon bursts and of the spoken phrases."""

from __future__ import annotations

import io
import math
import shutil
import subprocess
import wave
import zlib
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from wearaid.cues.config import CueProfile, EarconConfig, SpeechConfig


@dataclass(frozen=True)
class Urgency:
    """What one urgency level sounds like.

    Attributes
    ----------
    level : index into the profile's urgency lists (0 least urgent)
    rate_hz : earcon groups per second within a burst
    frequency_hz : the pitch (noise: the low-pass cutoff), elevation hint included
    gain_db : earcon gain plus the level's gain, re full scale
    """

    level: int
    rate_hz: float
    frequency_hz: float
    gain_db: float


def urgency_at(profile: CueProfile, distance_m: float) -> Urgency | None:
    """The urgency of a hazard at ``distance_m``, or None when it is beyond the profile's range."""
    level = profile.urgency.level_for(distance_m)
    if level is None:
        return None
    return urgency_of_level(profile, level)


def urgency_of_level(profile: CueProfile, level: int) -> Urgency:
    """The urgency of level ``level`` of ``profile``."""
    u = profile.urgency
    return Urgency(
        level=level,
        rate_hz=u.rate_hz[level],
        frequency_hz=profile.earcon.base_frequency_hz
        * u.pitch_factor[level]
        * profile.elevation_pitch_factor,
        gain_db=profile.earcon.gain_db + u.level_db[level],
    )


def _pulse_envelope(n: int, attack_n: int, release_n: int) -> NDArray[np.float64]:
    env = np.ones(n)
    if attack_n > 0:
        env[:attack_n] = 0.5 - 0.5 * np.cos(np.pi * np.arange(attack_n) / attack_n)
    if release_n > 0:
        env[n - release_n :] *= 0.5 + 0.5 * np.cos(np.pi * np.arange(1, release_n + 1) / release_n)
    return env


def _carrier(
    earcon: EarconConfig, frequency_hz: float, n: int, sample_rate_hz: float, seed: int
) -> NDArray[np.float64]:
    t = np.arange(n) / sample_rate_hz
    phase = 2.0 * np.pi * frequency_hz * t
    if earcon.waveform == "sine":
        return np.sin(phase)
    if earcon.waveform == "square":
        # Band-limited (odd harmonics below Nyquist) so the square does not alias.
        out = np.zeros(n)
        k = 1
        while k * frequency_hz < sample_rate_hz / 2.0:
            out += np.sin(k * phase) / k
            k += 2
        return out * (4.0 / np.pi) / 1.1
    if earcon.waveform == "triangle":
        out = np.zeros(n)
        k, sign = 1, 1.0
        while k * frequency_hz < sample_rate_hz / 2.0:
            out += sign * np.sin(k * phase) / (k * k)
            k, sign = k + 2, -sign
        return out * (8.0 / np.pi**2)
    # noise: white, low-passed at the "pitch" so urgency brightens it; zero-phase so the
    # burst's timing is that of the pattern.
    rng = np.random.default_rng(seed)
    white = rng.standard_normal(n)
    cutoff_hz = min(frequency_hz, 0.45 * sample_rate_hz)
    sos = signal.butter(2, cutoff_hz, fs=sample_rate_hz, output="sos")
    shaped = signal.sosfiltfilt(sos, white)
    peak = float(np.max(np.abs(shaped))) if n else 1.0
    return shaped / peak if peak > 0 else shaped


def render_group(
    earcon: EarconConfig, frequency_hz: float, sample_rate_hz: float, seed: int
) -> NDArray[np.float64]:
    """One group of pulses (``earcon.pattern_ms``) at unit peak amplitude.

    Returns
    -------
    (round(group_ms · fs / 1000),) float64
    """
    ms = 1e-3 * sample_rate_hz
    edges = np.round(np.cumsum((0.0, *earcon.pattern_ms)) * ms).astype(int)
    out = np.zeros(int(edges[-1]))
    carrier = _carrier(earcon, frequency_hz, out.size, sample_rate_hz, seed)
    attack_n = round(earcon.attack_ms * ms)
    release_n = round(earcon.release_ms * ms)
    for start, stop in zip(edges[0:-1:2], edges[1::2], strict=True):
        n = int(stop - start)
        out[start:stop] = carrier[start:stop] * _pulse_envelope(n, attack_n, release_n)
    return out


def render_burst(
    profile: CueProfile, urgency: Urgency, sample_rate_hz: float, name: str
) -> NDArray[np.float64]:
    """A dry cue: earcon groups every ``1/rate_hz`` seconds for ``profile.burst_s``.

    Returns
    -------
    (round(burst_s · fs),) float64, peak at ``gain_db`` re full scale (1.0)
    """
    seed = zlib.crc32(f"{name}/{urgency.level}".encode())
    group = render_group(profile.earcon, urgency.frequency_hz, sample_rate_hz, seed)
    n = round(profile.burst_s * sample_rate_hz)
    out = np.zeros(max(n, group.size))
    period_n = sample_rate_hz / urgency.rate_hz
    k = 0
    while round(k * period_n) + group.size <= out.size:
        start = round(k * period_n)
        out[start : start + group.size] += group
        k += 1
    gain = float(10.0 ** (urgency.gain_db / 20.0))
    return out * gain


@dataclass(frozen=True)
class SpeechResult:
    """A rendered phrase, or why there is none."""

    samples: NDArray[np.float64] | None
    problem: str | None


def render_phrase(text: str, speech: SpeechConfig, sample_rate_hz: int) -> SpeechResult:
    """Speak ``text`` with espeak-ng into a mono buffer at ``sample_rate_hz``.

    Never raises for a missing or failing espeak-ng: the result says what went wrong so the
    bank can report it (a walker must still get the earcons).

    Returns
    -------
    SpeechResult whose samples are (N,) float64 peaking at ``speech.gain_db`` re full scale
    """
    exe = shutil.which(speech.command)
    if exe is None:
        return SpeechResult(None, f"cues.speech.command: {speech.command!r} is not installed")
    try:
        done = subprocess.run(
            [exe, "--stdout", "-v", speech.voice, "-s", str(speech.words_per_minute), text],
            capture_output=True,
            timeout=speech.timeout_s,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return SpeechResult(None, f"cues.speech.command: {speech.command!r} failed: {exc}")
    if done.returncode != 0 or not done.stdout:
        err = done.stderr.decode(errors="replace").strip()
        return SpeechResult(
            None, f"cues.speech: {speech.command!r} exited {done.returncode} for {text!r}: {err}"
        )
    try:
        with wave.open(io.BytesIO(done.stdout)) as wav:
            rate = wav.getframerate()
            width = wav.getsampwidth()
            channels = wav.getnchannels()
            frames = wav.readframes(wav.getnframes())
    except (wave.Error, EOFError) as exc:
        return SpeechResult(None, f"cues.speech: unreadable WAV from {speech.command!r}: {exc}")
    if width != 2:
        return SpeechResult(None, f"cues.speech: expected 16-bit speech, got {8 * width}-bit")
    pcm = np.frombuffer(frames, dtype="<i2").astype(np.float64) / 32768.0
    if channels > 1:
        pcm = pcm.reshape(-1, channels).mean(axis=1)
    if rate != sample_rate_hz:
        ratio = Fraction(sample_rate_hz, rate).limit_denominator(1000)
        pcm = signal.resample_poly(pcm, ratio.numerator, ratio.denominator)
    peak = float(np.max(np.abs(pcm))) if pcm.size else 0.0
    if peak <= 0.0:
        return SpeechResult(None, f"cues.speech: {speech.command!r} produced silence for {text!r}")
    # espeak-ng pads with silence; cut it so the phrase follows its earcon promptly.
    loud = np.flatnonzero(np.abs(pcm) >= peak * 10.0 ** (speech.trim_below_db / 20.0))
    pcm = pcm[loud[0] : loud[-1] + 1]
    return SpeechResult(pcm * (10.0 ** (speech.gain_db / 20.0) / peak), None)


def bin_centres_deg(bin_deg: float, max_bearing_deg: float) -> tuple[float, ...]:
    """The bearings the bank renders: multiples of ``bin_deg`` within ±``max_bearing_deg``."""
    k = round(max_bearing_deg / bin_deg)
    return tuple(i * bin_deg for i in range(-k, k + 1))


def nearest_bin_deg(bearing_deg: float, bin_deg: float, max_bearing_deg: float) -> float:
    """The rendered bearing nearest ``bearing_deg`` (clamped to ±``max_bearing_deg``)."""
    clamped = max(-max_bearing_deg, min(max_bearing_deg, bearing_deg))
    return float(math.floor(clamped / bin_deg + 0.5) * bin_deg)
