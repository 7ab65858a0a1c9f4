"""The ``null`` sink: accepts every buffer and plays nothing (a wearable with sound off)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wearaid.audio.base import AudioSink, Voice


class NullSink(AudioSink):
    """Plays nothing; keeps no state."""

    def _start(self, voice: Voice, samples: NDArray[np.int16]) -> None:
        pass

    def _stop(self, voice: Voice, now_s: float) -> None:
        pass

    def _release(self) -> None:
        pass


def open_null_sink(config: Any, **_options: Any) -> NullSink:
    """The registry's factory."""
    return NullSink(config.audio.sample_rate_hz)
