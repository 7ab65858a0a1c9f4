"""The sd_notify protocol, without libsystemd: datagrams to the socket in ``NOTIFY_SOCKET``.

systemd (``Type=notify``) reads ``READY=1``, ``RELOADING=1``, ``STOPPING=1``, ``STATUS=...``
and ``WATCHDOG=1`` from it (sd_notify(3)). Outside systemd the variable is unset and every
call is a no-op, so the daemon runs the same way from a terminal.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import MutableMapping

log = logging.getLogger(__name__)

_USEC_PER_S = 1_000_000


def monotonic_usec() -> int:
    """CLOCK_MONOTONIC in microseconds, as ``MONOTONIC_USEC=`` wants it."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000


class Notifier:
    """Sends notifications to the service manager.

    Parameters
    ----------
    environ : where ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` are read; the
        first is removed from it, so child processes (the belt emulator, espeak-ng) do not
        speak for this service
    send_timeout_s : give up on one datagram after this long
    """

    def __init__(
        self, environ: MutableMapping[str, str] | None = None, *, send_timeout_s: float = 0.05
    ) -> None:
        env = os.environ if environ is None else environ
        address = env.pop("NOTIFY_SOCKET", "")
        self.address: str | None = None
        if address.startswith("@"):
            self.address = "\0" + address[1:]  # abstract namespace
        elif address.startswith("/"):
            self.address = address
        elif address:
            log.warning("NOTIFY_SOCKET=%r is neither a path nor @abstract: ignored", address)
        self.watchdog_s = _watchdog_interval(env)
        self._sock: socket.socket | None = None
        if self.address is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            # A unix datagram queue holds few messages: a manager that stops reading must not
            # stall the frame loop (the datagram is dropped and logged instead).
            self._sock.settimeout(send_timeout_s)
        self.sent: list[str] = []  # what was sent (for the run's summary and tests)

    @property
    def enabled(self) -> bool:
        """Whether a service manager is listening."""
        return self._sock is not None

    def send(self, *fields: str) -> bool:
        """Send one datagram of ``fields`` (``"READY=1"``, ``"STATUS=..."``); True if sent.

        A failure is logged, never raised: losing a notification must not stop the walk.
        """
        if self._sock is None or self.address is None:
            return False
        message = "\n".join(f.replace("\n", " ") for f in fields)
        try:
            self._sock.sendto(message.encode("utf-8"), self.address)
        except OSError as exc:
            log.warning("sd_notify to %r failed: %s", self.address, exc)
            return False
        self.sent.append(message)
        return True

    def ready(self, status: str) -> bool:
        """``READY=1`` with a status line."""
        return self.send("READY=1", f"STATUS={status}")

    def status(self, status: str) -> bool:
        """A ``STATUS=`` line a person can read (``systemctl status wearaid``)."""
        return self.send(f"STATUS={status}")

    def reloading(self) -> bool:
        """``RELOADING=1`` with the ``MONOTONIC_USEC`` that systemd 253+ requires."""
        return self.send("RELOADING=1", f"MONOTONIC_USEC={monotonic_usec()}",
                         "STATUS=reloading the configuration")  # fmt: skip

    def stopping(self) -> bool:
        """``STOPPING=1``."""
        return self.send("STOPPING=1", "STATUS=stopping")

    def watchdog(self) -> bool:
        """``WATCHDOG=1``: the main loop is alive."""
        return self.send("WATCHDOG=1")

    def close(self) -> None:
        """Close the socket; safe to call twice."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _watchdog_interval(env: MutableMapping[str, str]) -> float | None:
    """The watchdog timeout systemd asked for, in seconds, or None."""
    usec = env.get("WATCHDOG_USEC", "")
    pid = env.get("WATCHDOG_PID", "")
    if not usec:
        return None
    if pid and pid.isdigit() and int(pid) != os.getpid():
        return None  # meant for another process
    try:
        value = int(usec)
    except ValueError:
        log.warning("WATCHDOG_USEC=%r is not an integer: ignored", usec)
        return None
    return value / _USEC_PER_S if value > 0 else None
