"""Placing a mono sound at a bearing with a spherical-head model.

Two cues carry direction: the interaural time difference (ITD), from Woodworth's spherical
head, and the interaural level difference (ILD), from Brown and Duda's one-pole/one-zero
head-shadow filter, one per ear.

Why the head-shadow filter is applied zero-phase: Brown and Duda's filter is minimum-phase,
and at low frequency its group delay is (1 - α)/(2 ω0), about +115 µs at the shadowed ear and
-130 µs at the near ear with the default head. Applied as designed it would add up to ~10
samples at 44.1 kHz to the interaural delay, so the delay the walker hears would no longer be
Woodworth's and would vary with the earcon's spectrum. We apply the filter's exact magnitude
response with zero phase and carry the whole ITD in one explicit fractional delay, so the
interaural delay of every cue is Woodworth's by construction (a test measures it).

Conventions: bearing in degrees, 0 straight ahead, positive to the right (DESIGN.md).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sp_fft

from wearaid.cues.config import SpatialConfig


def woodworth_itd_s(bearing_deg: float, head_radius_m: float, speed_of_sound_mps: float) -> float:
    """Woodworth's interaural time difference, positive when the right ear leads.

    τ = (a/c)(θ + sin θ) for |θ| ≤ 90°; a source behind is mirrored to the front (the
    spherical head cannot tell front from back).

    Parameters
    ----------
    bearing_deg : source bearing, 0 ahead, positive right, in (-180, 180]
    head_radius_m, speed_of_sound_mps : the head model
    """
    theta = math.radians(((bearing_deg + 180.0) % 360.0) - 180.0)
    if abs(theta) > math.pi / 2:
        theta = math.copysign(math.pi, theta) - theta
    return (head_radius_m / speed_of_sound_mps) * (theta + math.sin(theta))


def head_shadow_alpha(incidence_deg: float, alpha_min: float, theta_min_deg: float) -> float:
    """Brown-Duda zero factor α(θ) for one ear, θ the angle between source and the ear's axis.

    α = (1 + α_min/2) + (1 - α_min/2) cos(θ/θ_min · 180°): 2 (a +6 dB high-frequency boost)
    facing the ear, α_min (deep shadow) at θ_min.
    """
    return (1.0 + alpha_min / 2.0) + (1.0 - alpha_min / 2.0) * math.cos(
        math.radians(incidence_deg / theta_min_deg * 180.0)
    )


def head_shadow_coefficients(
    alpha: float, head_radius_m: float, speed_of_sound_mps: float, sample_rate_hz: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Brown-Duda's one-pole/one-zero filter, bilinear-transformed: ``(b, a)`` for lfilter.

    H(s) = (1 + α s/(2ω0)) / (1 + s/(2ω0)), ω0 = c/a, becomes
    H(z) = ((ω0 + α Fs) + (ω0 - α Fs) z⁻¹) / ((ω0 + Fs) + (ω0 - Fs) z⁻¹).
    """
    omega0 = speed_of_sound_mps / head_radius_m
    fs = float(sample_rate_hz)
    b = np.array([omega0 + alpha * fs, omega0 - alpha * fs])
    a = np.array([omega0 + fs, omega0 - fs])
    return b / a[0], a / a[0]


def ear_incidence_deg(bearing_deg: float) -> tuple[float, float]:
    """Angles (left, right) between the source direction and each ear's axis, in [0, 180]."""
    wrapped = ((bearing_deg + 180.0) % 360.0) - 180.0
    right = abs(90.0 - wrapped)
    left = abs(-90.0 - wrapped)
    return (360.0 - left if left > 180.0 else left), (360.0 - right if right > 180.0 else right)


def spatialize(
    mono: NDArray[np.float64],
    bearing_deg: float,
    sample_rate_hz: float,
    spatial: SpatialConfig,
) -> NDArray[np.float64]:
    """Render a mono sound at a bearing.

    Parameters
    ----------
    mono : (N,) float64, the dry sound
    bearing_deg : 0 ahead, positive right
    sample_rate_hz : sample rate of ``mono`` and of the result
    spatial : the head model

    Returns
    -------
    (N + 2 P, 2) float64, columns (left, right); P = ``spatial.pad_ms`` of silence either side
    holds the delayed ear and the zero-phase filter's short two-sided response. The near ear
    is not delayed; the far ear lags it by Woodworth's ITD (fractional, exact to the FFT bin).
    """
    pad = math.ceil(spatial.pad_ms * 1e-3 * sample_rate_hz)
    itd_s = woodworth_itd_s(bearing_deg, spatial.head_radius_m, spatial.speed_of_sound_mps)
    max_itd = spatial.head_radius_m / spatial.speed_of_sound_mps * (math.pi / 2 + 1.0)
    pad = max(pad, math.ceil(max_itd * sample_rate_hz) + 1)
    padded = np.concatenate([np.zeros(pad), mono, np.zeros(pad)])
    n = padded.size
    # The pads already hold the delay and the zero-phase filter's short two-sided response
    # (it decays as exp(-2 ω0 |t|), ~1e-7 after 2 ms), so a little extra length stops wrap.
    n_fft = sp_fft.next_fast_len(n + pad, real=True)
    spectrum = sp_fft.rfft(padded, n_fft)
    freqs_hz = sp_fft.rfftfreq(n_fft, 1.0 / sample_rate_hz)
    z_inv = np.exp(-2j * np.pi * freqs_hz / sample_rate_hz)
    left_inc, right_inc = ear_incidence_deg(bearing_deg)
    # itd > 0: the right ear leads, so the left is delayed.
    delays_s = (max(itd_s, 0.0), max(-itd_s, 0.0))
    out = np.empty((n, 2))
    for ch, (incidence, delay_s) in enumerate(zip((left_inc, right_inc), delays_s, strict=True)):
        alpha = head_shadow_alpha(incidence, spatial.shadow_alpha_min, spatial.shadow_theta_min_deg)
        b, a = head_shadow_coefficients(
            alpha, spatial.head_radius_m, spatial.speed_of_sound_mps, sample_rate_hz
        )
        magnitude = np.abs((b[0] + b[1] * z_inv) / (a[0] + a[1] * z_inv))
        shaped = spectrum * magnitude * np.exp(-2j * np.pi * freqs_hz * delay_s)
        out[:, ch] = sp_fft.irfft(shaped, n_fft)[:n]
    return out
