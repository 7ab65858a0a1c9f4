"""The audio sink interface: something that plays pre-rendered stereo int16 buffers."""

from __future__ import annotations

import abc
import itertools
from dataclasses import dataclass
from types import TracebackType
from typing import Self

import numpy as np
from numpy.typing import NDArray

from wearaid.errors import DataError


@dataclass(frozen=True)
class Voice:
    """One buffer started on a sink.

    Attributes
    ----------
    voice_id : unique on its sink, from 1
    key : the cue bank key of what is playing (for logs)
    start_s : when it was started, on the caller's clock
    duration_s : its full playing time; it ends by itself at ``start_s + duration_s``
    """

    voice_id: int
    key: str
    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        """When it ends unless stopped first."""
        return self.start_s + self.duration_s


def check_stereo_int16(samples: NDArray[np.int16], key: str) -> NDArray[np.int16]:
    """``samples`` as a C-contiguous (N, 2) int16 array, or DataError naming ``key``."""
    if samples.dtype != np.int16 or samples.ndim != 2 or samples.shape[1] != 2:
        raise DataError(
            f"audio: buffer {key!r}: expected (N, 2) int16, got {samples.shape} {samples.dtype}"
        )
    return np.ascontiguousarray(samples)


class AudioSink(abc.ABC):
    """Plays (N, 2) int16 buffers, several at once, at one sample rate.

    Subclasses implement :meth:`_start`, :meth:`_stop` and :meth:`_release`. The caller passes
    its own clock (``now_s``) so a recorded session (the ``wav`` sink) has the times the
    daemon saw.

    Parameters
    ----------
    sample_rate_hz : the rate every buffer is played at
    """

    def __init__(self, sample_rate_hz: int) -> None:
        self.sample_rate_hz = sample_rate_hz
        self._ids = itertools.count(1)
        self._closed = False

    def play(self, samples: NDArray[np.int16], *, key: str, now_s: float) -> Voice:
        """Start ``samples`` (N, 2) int16 (left, right) now, mixed with whatever is playing.

        Raises
        ------
        DeviceError
            The device is missing, busy or failed; nothing was started.
        """
        if self._closed:
            raise ValueError(f"audio: {type(self).__name__} is closed")
        samples = check_stereo_int16(samples, key)
        voice = Voice(next(self._ids), key, now_s, samples.shape[0] / self.sample_rate_hz)
        self._start(voice, samples)
        return voice

    def stop(self, voice: Voice, *, now_s: float) -> None:
        """Stop ``voice`` if it is still playing (no effect once it has ended)."""
        if not self._closed:
            self._stop(voice, now_s)

    def close(self) -> None:
        """Stop everything and release the device; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._release()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    @abc.abstractmethod
    def _start(self, voice: Voice, samples: NDArray[np.int16]) -> None:
        """Begin playing ``samples`` as ``voice``; raise DeviceError on failure."""

    @abc.abstractmethod
    def _stop(self, voice: Voice, now_s: float) -> None:
        """Stop ``voice`` early (it may already have ended)."""

    @abc.abstractmethod
    def _release(self) -> None:
        """Stop all voices and free the device (called once)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
