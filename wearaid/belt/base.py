"""The haptic belt's interface: a ring of vibration motors that plays pulse commands."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from firmware_bridge.link import LinkState

__all__ = ["BeltState", "HapticBelt", "PulseCommand"]

#: connected / degraded / lost (the link's view of the belt).
BeltState = LinkState


@dataclass(frozen=True)
class PulseCommand:
    """Pulse one motor, timed by the belt.

    Attributes
    ----------
    motor : 0 at the front centre, increasing clockwise seen from above (to the right)
    intensity : fraction of full drive, in [0, 1]; 0 turns the motor off now (the rest of
        the fields are then ignored)
    on_s, off_s : length of each pulse and of the gap after it
    pulses : how many pulses (0: until replaced or stopped)
    """

    motor: int
    intensity: float
    on_s: float
    off_s: float
    pulses: int

    def __post_init__(self) -> None:
        if not 0.0 <= self.intensity <= 1.0:
            raise ValueError(f"PulseCommand.intensity: expected [0, 1], got {self.intensity!r}")
        if self.on_s <= 0.0 or self.off_s < 0.0:
            raise ValueError(
                f"PulseCommand.on_s/off_s: expected on_s > 0 and off_s >= 0, "
                f"got {self.on_s!r}, {self.off_s!r}"
            )
        if self.pulses < 0:
            raise ValueError(f"PulseCommand.pulses: expected >= 0, got {self.pulses!r}")

    @classmethod
    def off(cls, motor: int) -> PulseCommand:
        """Turn ``motor`` off now."""
        return cls(motor, 0.0, 1.0, 0.0, 1)

    @property
    def duration_s(self) -> float:
        """How long the burst lasts (the last gap excluded); inf when it repeats forever."""
        if self.pulses == 0:
            return float("inf")
        return self.pulses * (self.on_s + self.off_s) - self.off_s


class HapticBelt(abc.ABC):
    """A ring of ``motor_count`` vibration motors.

    Subclasses implement :meth:`drive`, :meth:`stop_all` and :meth:`_release`; :meth:`close`
    calls ``_release`` once, however often it is called.

    Parameters
    ----------
    motor_count : motors on the belt
    """

    def __init__(self, motor_count: int) -> None:
        self.motor_count = motor_count
        self._closed = False

    @abc.abstractmethod
    def drive(self, commands: Sequence[PulseCommand]) -> None:
        """Start ``commands`` now; each replaces what its motor was doing.

        Raises
        ------
        DeviceError
            The belt is unreachable or refused a command.
        """

    @abc.abstractmethod
    def stop_all(self) -> None:
        """Every motor off now.

        Raises
        ------
        DeviceError
            The belt is unreachable.
        """

    @abc.abstractmethod
    def _release(self) -> None:
        """Stop the motors if possible and free the device (called once)."""

    @property
    def state(self) -> BeltState:
        """connected, degraded or lost (a backend without a link is always connected)."""
        return BeltState.CONNECTED

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def close(self) -> None:
        """Stop the motors when possible and release the belt; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._release()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
