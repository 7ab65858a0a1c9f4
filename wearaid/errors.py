"""The one exception root of wearaid, and its families.

Configuration mistakes (a typo in a tuned file) are separate from runtime device failures (a
cable pulled mid-walk) and from bad data (a corrupt frame or calibration), because the daemon
treats them differently: a config error is rejected before it takes effect, a device error
degrades the system and is announced to the walker, a data error drops one input and goes on.
"""

from __future__ import annotations


class WearaidError(Exception):
    """Root of every error wearaid raises on purpose."""


class ConfigError(WearaidError, ValueError):
    """A configuration, scenario or profile is invalid.

    Parameters
    ----------
    problems : one message per problem, each naming the full key path, the bad value (repr)
        and what was expected.
    """

    def __init__(self, problems: list[str] | str) -> None:
        self.problems: list[str] = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class DataError(WearaidError, ValueError):
    """An input (frame, calibration, recording, serial bytes) is malformed."""


class DeviceError(WearaidError, OSError):
    """A hardware device is missing, busy or stopped responding."""


class EndOfStream(WearaidError, EOFError):  # noqa: N818 - not a failure
    """A finite source (a replayed recording, a simulated walk) has no more frames."""
