"""An emulator of the belt firmware, speaking PROTOCOL.md over a pseudo-terminal.

``python -m firmware_bridge.emulator --pty [--motors N] [--link PATH]`` opens a pty, prints the
slave device path as the first line of stdout, then one JSON line per change of motor state::

    {"t": 12345.678901, "motors": [0, 0, 200, 0, 0, 0, 0, 0]}

``t`` is ``time.monotonic()`` in seconds (CLOCK_MONOTONIC is system-wide on Linux, so a test
can line the log up with events in other processes). Events (HELLO, fail-safe, rejected
frames) go to stderr as text. The firmware logic, :class:`BeltFirmware`, is a pure state
machine over explicit times, so tests can drive it without a pty.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import os
import random
import select
import signal
import sys
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from firmware_bridge.protocol import (
    DELIMITER,
    MIN_PROTOCOL_VERSION,
    PROTOCOL_VERSION,
    Ack,
    DecodeError,
    Fault,
    FrameReader,
    GetStatus,
    Heartbeat,
    Hello,
    Message,
    Nack,
    NackCode,
    Packet,
    Pattern,
    Set,
    Status,
    Stop,
    encode_frame,
)

#: The firmware guarantees all motors off within this time of the last valid frame.
FAILSAFE_LIMIT_S = 0.5
#: When the reference emulator trips: a margin under the limit for its own loop latency.
DEFAULT_FAILSAFE_S = 0.4
#: Longest sleep of the emulator's loop, so a signal or a disconnect deadline is seen soon.
_MAX_WAIT_S = 0.05
_READ_CHUNK = 4096
_MS = 1e-3


@dataclass
class _Drive:
    """What one motor is doing: a held or timed SET, or a firmware-timed PATTERN."""

    intensity: int
    start_s: float
    until_s: float | None = None
    on_s: float = 0.0
    off_s: float = 0.0
    count: int = 0
    is_pattern: bool = False

    def level(self, now_s: float) -> int | None:
        """Intensity at ``now_s``; None once the drive has ended."""
        if not self.is_pattern:
            if self.until_s is not None and now_s >= self.until_s:
                return None
            return self.intensity
        elapsed = now_s - self.start_s
        period = self.on_s + self.off_s
        pulse = int(elapsed // period) if period > 0 else 0
        if self.count and pulse >= self.count:
            return None
        return self.intensity if elapsed - pulse * period < self.on_s else 0

    def next_change_s(self, now_s: float) -> float | None:
        """The next time :meth:`level` may change after ``now_s``."""
        if not self.is_pattern:
            return self.until_s
        period = self.on_s + self.off_s
        elapsed = now_s - self.start_s
        pulse = int(elapsed // period) if period > 0 else 0
        start = self.start_s + pulse * period
        return start + self.on_s if now_s < start + self.on_s else start + period


class BeltFirmware:
    """The belt firmware's behaviour, as a state machine over explicit times.

    Parameters
    ----------
    motors : motors on the belt, 1..32
    firmware_id : sent in the HELLO answer
    failsafe_s : all motors off this long after the last valid frame (<= 0.5 s by the spec)
    battery_mv, battery_percent : what STATUS reports
    on_event : receives a line of text for each notable event (HELLO, fail-safe, rejection)
    """

    def __init__(
        self,
        motors: int,
        *,
        firmware_id: str = "wearaid-emulator 0.1",
        failsafe_s: float = DEFAULT_FAILSAFE_S,
        battery_mv: int = 3900,
        battery_percent: int = 80,
        on_event: Callable[[str], None] | None = None,
    ) -> None:
        if not 1 <= motors <= 32:
            raise ValueError(f"motors: expected 1..32, got {motors!r}")
        if not 0 < failsafe_s <= FAILSAFE_LIMIT_S:
            raise ValueError(
                f"failsafe_s: expected 0 < s <= {FAILSAFE_LIMIT_S}, got {failsafe_s!r}"
            )
        self.motor_count = motors
        self.firmware_id = firmware_id
        self.failsafe_s = failsafe_s
        self.battery_mv = battery_mv
        self.battery_percent = battery_percent
        self._on_event = on_event
        self._reader = FrameReader()
        self._drives: list[_Drive | None] = [None] * motors
        self._session_version: int | None = None
        self._last_valid_s: float | None = None
        self._last_frame: Packet | None = None
        self._last_reply: bytes = b""
        self._faults = Fault.NONE
        #: Frames acted on, frames rejected (counters a firmware would keep for STATUS).
        self.acted = 0
        self.rejected = 0

    def reboot(self) -> None:
        """Lose all state as a brownout would: motors off, no session, nothing latched."""
        self._reader.reset()
        self._drives = [None] * self.motor_count
        self._session_version = None
        self._last_valid_s = None
        self._last_frame = None
        self._last_reply = b""
        self._faults = Fault.NONE
        self._event("reboot: firmware state lost (injected fault)")

    # -- inputs ---------------------------------------------------------------------------

    def receive(self, data: bytes, now_s: float) -> bytes:
        """Consume bytes from the host at ``now_s``; return the bytes to answer with."""
        self.tick(now_s)
        out = bytearray()
        for item in self._reader.feed(data):
            if isinstance(item, DecodeError):
                out += self._reject(item, now_s)
            else:
                out += self._handle(item, now_s)
        return bytes(out)

    def tick(self, now_s: float) -> None:
        """Advance timers to ``now_s``: end timed drives and patterns, apply the fail-safe."""
        if (
            self._last_valid_s is not None
            and now_s - self._last_valid_s >= self.failsafe_s
            and any(d is not None for d in self._drives)
        ):
            self._drives = [None] * self.motor_count
            self._faults |= Fault.FAILSAFE_TRIPPED
            self._event(
                f"failsafe: all motors off {now_s - self._last_valid_s:.3f} s after the last "
                "valid frame"
            )
        for i, drive in enumerate(self._drives):
            if drive is not None and drive.level(now_s) is None:
                self._drives[i] = None

    # -- outputs --------------------------------------------------------------------------

    def levels(self, now_s: float) -> tuple[int, ...]:
        """Each motor's intensity (0..255) at ``now_s``; call :meth:`tick` first."""
        return tuple(0 if d is None else (d.level(now_s) or 0) for d in self._drives)

    def next_deadline_s(self, now_s: float) -> float | None:
        """The next time the motor state may change without input (timer or fail-safe)."""
        times = [d.next_change_s(now_s) for d in self._drives if d is not None]
        if self._last_valid_s is not None and any(d is not None for d in self._drives):
            times.append(self._last_valid_s + self.failsafe_s)
        found = [t for t in times if t is not None]
        return min(found) if found else None

    @property
    def active_mask(self) -> int:
        """Bit i set = motor i has a drive (on, or in a pattern)."""
        return sum(1 << i for i, d in enumerate(self._drives) if d is not None)

    # -- internals ------------------------------------------------------------------------

    def _event(self, text: str) -> None:
        if self._on_event is not None:
            self._on_event(text)

    def _reject(self, error: DecodeError, now_s: float) -> bytes:
        self.rejected += 1
        self._faults |= Fault.RX_ERRORS
        self._event(f"rejected frame: {error}")
        code = error.nack_code
        if code is None:
            return b""
        if error.seq is not None:
            # The CRC was valid: a live host sent it, so it feeds the watchdog.
            self._last_valid_s = now_s
            return encode_frame(Packet(error.seq, Nack(code)))
        if error.unverified_seq is not None:
            # Damaged on the line: ask for a retransmission, but trust nothing else in it.
            return encode_frame(Packet(error.unverified_seq, Nack(code)))
        return b""

    def _handle(self, packet: Packet, now_s: float) -> bytes:
        self._last_valid_s = now_s
        if packet == self._last_frame:
            # A retransmission after a lost answer: answer again, do not act twice.
            return self._last_reply
        reply = self._act(packet.message, now_s)
        frame = encode_frame(Packet(packet.seq, reply))
        self._last_frame, self._last_reply = packet, frame
        return frame

    def _act(self, message: Message, now_s: float) -> Message:
        if isinstance(message, Hello):
            if message.version < MIN_PROTOCOL_VERSION:
                return Nack(NackCode.UNSUPPORTED_VERSION)
            self._session_version = min(message.version, PROTOCOL_VERSION)
            self._event(f"hello from {message.firmware_id!r}: version {self._session_version}")
            return Hello(self._session_version, self.motor_count, self.firmware_id)
        if self._session_version is None:
            return Nack(NackCode.NO_SESSION)
        if isinstance(message, Heartbeat):
            return Ack()
        if isinstance(message, GetStatus):
            status = Status(self.battery_mv, self.battery_percent, self._faults, self.active_mask)
            self._faults = Fault.NONE
            return status
        if isinstance(message, Stop):
            self._drives = [None] * self.motor_count
            self.acted += 1
            return Ack()
        if isinstance(message, Set):
            if any(s.motor >= self.motor_count for s in message.settings):
                return Nack(NackCode.BAD_MOTOR)
            for s in message.settings:
                self._drives[s.motor] = (
                    None
                    if s.intensity == 0
                    else _Drive(
                        s.intensity,
                        now_s,
                        until_s=now_s + s.duration_ms * _MS if s.duration_ms else None,
                    )
                )
            self.acted += 1
            return Ack()
        if isinstance(message, Pattern):
            if message.motor_mask >> self.motor_count:
                return Nack(NackCode.BAD_MOTOR)
            for motor in message.motors:
                self._drives[motor] = _Drive(
                    message.intensity,
                    now_s,
                    on_s=message.on_ms * _MS,
                    off_s=message.off_ms * _MS,
                    count=message.count,
                    is_pattern=True,
                )
            self.acted += 1
            return Ack()
        # HELLO answers, STATUS, ACK and NACK only ever travel from the firmware to the host.
        return Nack(NackCode.UNKNOWN_TYPE)


@dataclass(frozen=True)
class Faults:
    """Misbehaviour to inject (for fault tests).

    Attributes
    ----------
    drop : probability that an incoming frame is lost
    drop_frames : incoming frames lost for sure, by number (1 = the first non-empty frame)
    corrupt : probability that one bit of an incoming frame is flipped
    delay_s : every answer is sent this late
    disconnect_after_s : close the pty and exit after this long (None: never)
    reboot_after_s : lose the firmware's state once after this long, keeping the pty (a
        brownout while USB stays up); None: never
    seed : of the random faults
    """

    drop: float = 0.0
    drop_frames: frozenset[int] = frozenset()
    corrupt: float = 0.0
    delay_s: float = 0.0
    disconnect_after_s: float | None = None
    reboot_after_s: float | None = None
    seed: int = 0


class _FaultyLine:
    """Splits incoming bytes into frames and drops or corrupts some, as a noisy line would."""

    def __init__(self, faults: Faults) -> None:
        self._faults = faults
        self._rng = random.Random(faults.seed)
        self._partial = bytearray()
        self._frames = 0

    def pass_through(self, data: bytes) -> bytes:
        if not (self._faults.drop or self._faults.corrupt or self._faults.drop_frames):
            return data
        out = bytearray()
        for byte in data:
            self._partial.append(byte)
            if byte != DELIMITER:
                continue
            frame = self._partial.copy()
            self._partial.clear()
            if len(frame) == 1:
                out += frame  # an empty frame (the host's leading delimiter)
                continue
            self._frames += 1
            if self._frames in self._faults.drop_frames:
                continue
            if self._rng.random() < self._faults.drop:
                continue
            if self._rng.random() < self._faults.corrupt:
                at = self._rng.randrange(len(frame) - 1)
                frame[at] ^= 1 << self._rng.randrange(8)
            out += frame
        return bytes(out)


def _print_line(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def _set_link(link: Path, device: str) -> None:
    tmp = link.with_name(f".{link.name}.{os.getpid()}")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    os.symlink(device, tmp)
    os.replace(tmp, link)


def _remove_link(link: Path, device: str) -> None:
    with contextlib.suppress(OSError):
        if os.readlink(link) == device:
            link.unlink()


def run_pty(
    firmware: BeltFirmware,
    *,
    faults: Faults = Faults(),
    link: Path | None = None,
    emit: Callable[[str], None] = _print_line,
) -> int:
    """Serve ``firmware`` on a new pty until SIGTERM/SIGINT or the injected disconnect.

    Prints the slave path first, then a JSON line per motor-state change; returns 0.
    """
    master, slave = os.openpty()
    # Raw mode before any host opens it: no echo, no line discipline between host and firmware.
    tty.setraw(slave)
    os.set_blocking(master, False)
    device = os.ttyname(slave)
    stopping = False

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        nonlocal stopping
        stopping = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    line = _FaultyLine(faults)
    reboot_due = faults.reboot_after_s is not None
    pending: list[tuple[float, bytes]] = []
    start = time.monotonic()
    try:
        if link is not None:
            _set_link(link, device)
        emit(device)
        now = time.monotonic()
        levels = firmware.levels(now)
        emit(json.dumps({"t": round(now, 6), "motors": list(levels)}))
        while not stopping:
            now = time.monotonic()
            if faults.disconnect_after_s is not None and now - start >= faults.disconnect_after_s:
                print("disconnect: closing the pty (injected fault)", file=sys.stderr, flush=True)
                break
            if reboot_due and now - start >= (faults.reboot_after_s or 0.0):
                reboot_due = False
                firmware.reboot()
            wait = _MAX_WAIT_S
            deadline = firmware.next_deadline_s(now)
            if deadline is not None:
                wait = min(wait, max(0.0, deadline - now))
            if pending:
                wait = min(wait, max(0.0, pending[0][0] - now))
            readable, _, _ = select.select([master], [], [], wait)
            now = time.monotonic()
            reply = b""
            if readable:
                try:
                    data = os.read(master, _READ_CHUNK)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    if exc.errno != errno.EIO:
                        raise
                    data = b""  # no host holds the slave open right now
                reply = firmware.receive(line.pass_through(data), now)
            else:
                firmware.tick(now)
            if reply:
                pending.append((now + faults.delay_s, reply))
            while pending and pending[0][0] <= now:
                with contextlib.suppress(BlockingIOError, OSError):
                    os.write(master, pending[0][1])  # a full buffer drops it, like a UART
                pending.pop(0)
            new_levels = firmware.levels(now)
            if new_levels != levels:
                levels = new_levels
                emit(json.dumps({"t": round(now, 6), "motors": list(levels)}))
        now = time.monotonic()
        if any(levels):
            emit(json.dumps({"t": round(now, 6), "motors": [0] * firmware.motor_count}))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if link is not None:
            _remove_link(link, device)
        os.close(master)
        os.close(slave)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The emulator's command line (also used by ``wearaid belt emulate``)."""
    parser = argparse.ArgumentParser(
        prog="python -m firmware_bridge.emulator",
        description="Emulate the haptic belt's firmware on a pseudo-terminal.",
    )
    add_arguments(parser)
    return parser


def _frame_numbers(text: str) -> frozenset[int]:
    try:
        numbers = frozenset(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected frame numbers like 2,5, got {text!r}") from None
    if any(n < 1 for n in numbers):
        raise argparse.ArgumentTypeError(f"expected frame numbers >= 1, got {text!r}")
    return numbers


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the emulator's options to ``parser``."""
    parser.add_argument(
        "--pty",
        action="store_true",
        help="serve on a new pseudo-terminal (the only transport; the default)",
    )
    parser.add_argument("--motors", type=int, default=8, help="motors on the belt (1..32)")
    parser.add_argument(
        "--link", type=Path, default=None, help="keep a symlink at this path to the pty"
    )
    parser.add_argument(
        "--failsafe-ms",
        type=float,
        default=DEFAULT_FAILSAFE_S / _MS,
        help="motors off this long after the last valid frame (at most 500)",
    )
    parser.add_argument("--firmware-id", default="wearaid-emulator 0.1", help="sent in HELLO")
    parser.add_argument("--drop", type=float, default=0.0, help="probability to lose a frame")
    parser.add_argument(
        "--drop-frames",
        type=_frame_numbers,
        default=frozenset(),
        metavar="N,M,...",
        help="lose these incoming frames for sure (1 = the first)",
    )
    parser.add_argument(
        "--corrupt", type=float, default=0.0, help="probability to flip a bit of a frame"
    )
    parser.add_argument("--delay-ms", type=float, default=0.0, help="answer this late")
    parser.add_argument(
        "--disconnect-after",
        type=float,
        default=None,
        metavar="S",
        help="close the pty and exit after S seconds",
    )
    parser.add_argument(
        "--reboot-after",
        type=float,
        default=None,
        metavar="S",
        help="lose the firmware state once after S seconds, keeping the pty (brownout)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random faults")
    parser.add_argument("--quiet", action="store_true", help="no event lines on stderr")


def run_from_args(args: argparse.Namespace) -> int:
    """Run the emulator as the parsed command line says."""

    def on_event(text: str) -> None:
        if not args.quiet:
            print(f"{time.monotonic():.6f} {text}", file=sys.stderr, flush=True)

    firmware = BeltFirmware(
        args.motors,
        firmware_id=args.firmware_id,
        failsafe_s=args.failsafe_ms * _MS,
        on_event=on_event,
    )
    faults = Faults(
        drop=args.drop,
        drop_frames=args.drop_frames,
        corrupt=args.corrupt,
        delay_s=args.delay_ms * _MS,
        disconnect_after_s=args.disconnect_after,
        reboot_after_s=args.reboot_after,
        seed=args.seed,
    )
    return run_pty(firmware, faults=faults, link=args.link)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m firmware_bridge.emulator``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return run_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))


if __name__ == "__main__":
    sys.exit(main())
