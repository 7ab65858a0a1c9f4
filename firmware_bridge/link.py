"""The host side of the belt link: HELLO, heartbeats, ACK waiting, retries and reconnection.

One background thread owns the serial port: it negotiates with HELLO, sends a HEARTBEAT
whenever the line has been idle for a heartbeat period, carries the callers' requests one at a
time (each waits for its ACK, retried a bounded number of times), and on loss closes the port and
reopens it with exponential backoff. Callers on any thread use :meth:`BeltLink.set_motors`,
:meth:`BeltLink.pattern`, :meth:`BeltLink.stop_all` and :meth:`BeltLink.status`, which block
until the belt answered (or raise :class:`LinkError`).
"""

from __future__ import annotations

import contextlib
import enum
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

import serial

from firmware_bridge.protocol import (
    MIN_PROTOCOL_VERSION,
    PROTOCOL_VERSION,
    Ack,
    BridgeError,
    FrameReader,
    GetStatus,
    Heartbeat,
    Hello,
    Message,
    MotorSetting,
    Nack,
    NackCode,
    Packet,
    Pattern,
    Set,
    Status,
    Stop,
    encode_frame,
)

#: What a failing port raises. On POSIX, pyserial lets termios.error (not an OSError) out of
#: flush() and reset_input_buffer() when the device vanishes mid-call.
_PORT_ERRORS: tuple[type[Exception], ...] = (OSError, serial.SerialException)
if sys.platform != "win32":
    import termios

    _PORT_ERRORS = (*_PORT_ERRORS, termios.error)
#: What opening a port raises: the above, or ValueError for a malformed URL or setting.
_OPEN_ERRORS: tuple[type[Exception], ...] = (*_PORT_ERRORS, ValueError)

#: Longest a read blocks while an answer is awaited (the wait itself is ``ack_timeout_s``).
_READ_POLL_S = 0.01
#: A write that cannot drain for this long means the device is gone.
_WRITE_TIMEOUT_S = 1.0
#: Slack for the link thread's own scheduling when a caller waits for a sent request.
_EXCHANGE_MARGIN_S = 0.5


def _close_port(port: serial.Serial) -> None:
    with contextlib.suppress(*_PORT_ERRORS):
        port.close()
    # pyserial's spy:// handler opens its ?file= log and never closes it (pyserial 3.5).
    output = getattr(getattr(port, "formatter", None), "output", None)
    if output is not None and output not in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError):
            output.close()


class LinkState(enum.StrEnum):
    """How well the belt is reachable."""

    #: HELLO done and the latest exchanges were answered first time.
    CONNECTED = "connected"
    #: Still talking, but a recent frame needed retransmission (a NACK is an answer).
    DEGRADED = "degraded"
    #: No answer: the port is closed and being reopened with backoff.
    LOST = "lost"


class LinkError(BridgeError, OSError):
    """The belt did not accept a request: link lost, no answer after retries, or a NACK."""


class NackError(LinkError):
    """The belt refused a request with a NACK.

    Attributes
    ----------
    code : the belt's reason
    """

    def __init__(self, code: NackCode, request: Message) -> None:
        self.code = code
        super().__init__(f"the belt refused {request.TYPE.name}: NACK {code.name}")


@dataclass(frozen=True)
class LinkSettings:
    """Timing of the link (PROTOCOL.md, "Timing").

    Attributes
    ----------
    baudrate : of a real UART (ignored by a pty)
    heartbeat_period_s : a HEARTBEAT is sent after this long without any other frame; must
        stay well under the firmware's 500 ms fail-safe
    ack_timeout_s : wait this long for the answer to one transmission
    retries : retransmissions after the first attempt before the link is declared lost
    connect_timeout_s : :meth:`BeltLink.open` waits this long for the first HELLO answer
    reconnect_initial_s, reconnect_max_s : backoff between reopen attempts, doubling
    recover_after : clean exchanges that bring a degraded link back to connected
    host_id : the host's name in its HELLO
    """

    baudrate: int = 115200
    heartbeat_period_s: float = 0.1
    ack_timeout_s: float = 0.1
    retries: int = 2
    connect_timeout_s: float = 3.0
    reconnect_initial_s: float = 0.05
    reconnect_max_s: float = 0.8
    recover_after: int = 3
    host_id: str = "wearaid-host"

    def __post_init__(self) -> None:
        checks = {
            "heartbeat_period_s": 0 < self.heartbeat_period_s < 0.5,
            "ack_timeout_s": self.ack_timeout_s > 0,
            "retries": 0 <= self.retries <= 10,
            "connect_timeout_s": self.connect_timeout_s > 0,
            "reconnect_initial_s": 0 < self.reconnect_initial_s <= self.reconnect_max_s,
            "recover_after": self.recover_after >= 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"LinkSettings.{name}: out of range, got {getattr(self, name)!r}")

    @property
    def request_timeout_s(self) -> float:
        """How long a request may wait in the queue before its caller gives up on it unsent.

        Room for two exchanges ahead of it at their worst (all attempts) and a heartbeat gap.
        """
        return 2 * (self.retries + 1) * self.ack_timeout_s + self.heartbeat_period_s


@dataclass(frozen=True)
class FirmwareInfo:
    """What the belt said in its HELLO answer."""

    version: int
    motor_count: int
    firmware_id: str


@dataclass
class LinkStats:
    """Counters since the link was created (updated by the link thread; read, do not write)."""

    frames_sent: int = 0
    retransmissions: int = 0
    nacks: int = 0
    connects: int = 0
    losses: int = 0
    loss_reasons: list[str] = field(default_factory=list)
    callback_errors: list[str] = field(default_factory=list)
    state_changes: list[tuple[float, LinkState]] = field(default_factory=list)


@dataclass
class _Request:
    message: Message
    done: threading.Event = field(default_factory=threading.Event)
    lock: threading.Lock = field(default_factory=threading.Lock)
    started: bool = False
    cancelled: bool = False
    reply: Message | None = None
    error: LinkError | None = None

    def start(self) -> bool:
        """Claim the request for sending; False if its caller gave up waiting."""
        with self.lock:
            self.started = not self.cancelled
            return self.started

    def cancel(self) -> bool:
        """Give up on a request not yet sent; False if it is already on the wire."""
        with self.lock:
            self.cancelled = not self.started
            return self.cancelled


class _LostError(Exception):
    """The port failed or the belt stopped answering: close and reconnect."""


class BeltLink:
    """A supervised link to a haptic belt over any pyserial URL or device path.

    Parameters
    ----------
    url : ``/dev/ttyACM0``, a pty path, ``loop://``, ``spy://PATH?file=log.txt`` ...
    settings : timing
    expected_motors : refuse a belt reporting another motor count (None: accept any)
    on_state_change : called on the link thread with each new state; must not block

    The background thread starts at once; :meth:`open` also waits for the first HELLO.
    """

    def __init__(
        self,
        url: str,
        *,
        settings: LinkSettings = LinkSettings(),
        expected_motors: int | None = None,
        on_state_change: Callable[[LinkState], None] | None = None,
    ) -> None:
        self.url = url
        self.settings = settings
        self.expected_motors = expected_motors
        self._on_state_change = on_state_change
        self._state = LinkState.LOST
        self._cond = threading.Condition()
        self._info: FirmwareInfo | None = None
        self._last_error = "not connected yet"
        self._refusal: str | None = None
        self._requests: queue.Queue[_Request | None] = queue.Queue()
        self._closing = threading.Event()
        self._closed = False
        self._close_lock = threading.Lock()
        self._port: serial.Serial | None = None
        self._reader = FrameReader()
        self._seq = 0
        self._clean_in_a_row = 0
        self.stats = LinkStats()
        self._thread = threading.Thread(target=self._run, name="belt-link", daemon=True)
        self._thread.start()

    @classmethod
    def open(
        cls,
        url: str,
        *,
        settings: LinkSettings = LinkSettings(),
        expected_motors: int | None = None,
        on_state_change: Callable[[LinkState], None] | None = None,
    ) -> BeltLink:
        """Create the link and wait for the belt's HELLO answer.

        Raises
        ------
        LinkError
            No belt answered within ``settings.connect_timeout_s`` (the reason is included).
        """
        link = cls(
            url,
            settings=settings,
            expected_motors=expected_motors,
            on_state_change=on_state_change,
        )
        with link._cond:
            link._cond.wait_for(
                lambda: link._state is not LinkState.LOST or link._refusal is not None,
                settings.connect_timeout_s,
            )
            ok = link._state is not LinkState.LOST
        if not ok:
            refusal, reason = link._refusal, link.last_error
            link.close()
            if refusal is not None:
                raise LinkError(f"{url}: the belt has {refusal}")
            raise LinkError(
                f"{url}: no belt answered HELLO within {settings.connect_timeout_s} s ({reason})"
            )
        return link

    # -- state ----------------------------------------------------------------------------

    @property
    def state(self) -> LinkState:
        """The current state."""
        with self._cond:
            return self._state

    @property
    def info(self) -> FirmwareInfo | None:
        """The belt's HELLO answer on the current connection (None while lost)."""
        with self._cond:
            return self._info

    @property
    def last_error(self) -> str:
        """Why the link was last lost or could not connect."""
        with self._cond:
            return self._last_error

    def wait_for_state(self, states: LinkState | Iterable[LinkState], timeout_s: float) -> bool:
        """Block until the state is one of ``states``; False after ``timeout_s``."""
        wanted = {LinkState(states)} if isinstance(states, str) else set(states)
        with self._cond:
            return self._cond.wait_for(lambda: self._state in wanted, timeout_s)

    # -- commands (any thread) ------------------------------------------------------------

    def set_motors(self, settings: Sequence[MotorSetting]) -> None:
        """Set some motors' intensity, each for its own duration (SET)."""
        self._expect_ack(Set(tuple(settings)))

    def pattern(
        self, motors: Iterable[int], intensity: int, on_ms: int, off_ms: int, count: int
    ) -> None:
        """Pulse ``motors`` ``count`` times (0: until replaced), timed by the firmware."""
        mask = 0
        for motor in motors:
            mask |= 1 << motor
        self._expect_ack(Pattern(mask, intensity, on_ms, off_ms, count))

    def stop_all(self) -> None:
        """Every motor off now (STOP)."""
        self._expect_ack(Stop())

    def status(self) -> Status:
        """The belt's battery, faults and active motors (GET_STATUS)."""
        reply = self.request(GetStatus())
        if not isinstance(reply, Status):
            raise LinkError(f"GET_STATUS answered by {reply.TYPE.name}, expected STATUS")
        return reply

    def request(self, message: Message) -> Message:
        """Send ``message`` and return the belt's answer (ACK, STATUS, HELLO).

        Raises
        ------
        NackError
            The belt refused it.
        LinkError
            The link is lost or closed, or no answer came after the retries.
        """
        if self._closing.is_set():
            raise LinkError(f"{self.url}: the link is closed")
        if self.state is LinkState.LOST:
            raise LinkError(f"{self.url}: the belt link is lost ({self.last_error})")
        req = _Request(message)
        self._requests.put(req)
        if not req.done.wait(self.settings.request_timeout_s) and req.cancel():
            # Never sent: other requests held the line. It will not be sent late.
            raise LinkError(f"{self.url}: {message.TYPE.name} not sent in time (link busy)")
        # On the wire: its exchange ends within the bounded attempts (or the link is lost).
        exchange_s = (self.settings.retries + 1) * self.settings.ack_timeout_s
        if not req.done.wait(exchange_s + _EXCHANGE_MARGIN_S):
            raise LinkError(f"{self.url}: no answer to {message.TYPE.name} in time")
        if req.error is not None:
            raise req.error
        if isinstance(req.reply, Nack):
            raise NackError(req.reply.code, message)
        if req.reply is None:
            raise LinkError(f"{self.url}: {message.TYPE.name} got no answer")
        return req.reply

    def _expect_ack(self, message: Message) -> None:
        reply = self.request(message)
        if not isinstance(reply, Ack):
            raise LinkError(f"{message.TYPE.name} answered by {reply.TYPE.name}, expected ACK")

    # -- closing --------------------------------------------------------------------------

    def close(self) -> None:
        """Send STOP when the belt is reachable, close the port and join the thread (idempotent)."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._closing.set()
        self._requests.put(None)
        self._thread.join()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- the link thread ------------------------------------------------------------------

    def _set_state(self, state: LinkState, reason: str | None = None) -> None:
        with self._cond:
            if reason is not None:
                self._last_error = reason
            if state is self._state:
                return
            self._state = state
            if state is LinkState.LOST:
                self._info = None
            self.stats.state_changes.append((time.monotonic(), state))
            self._cond.notify_all()
        if self._on_state_change is not None:
            try:
                self._on_state_change(state)
            except Exception as exc:  # a faulty observer must not take the link down with it
                self.stats.callback_errors.append(repr(exc))

    def _run(self) -> None:
        backoff = self.settings.reconnect_initial_s
        try:
            while not self._closing.is_set():
                if self._port is None:
                    try:
                        self._connect()
                        backoff = self.settings.reconnect_initial_s
                    except _LostError as exc:
                        self._drop_port(str(exc))
                        self._closing.wait(backoff)
                        backoff = min(backoff * 2, self.settings.reconnect_max_s)
                    continue
                try:
                    self._serve_one()
                except _LostError as exc:
                    self.stats.losses += 1
                    self.stats.loss_reasons.append(str(exc))
                    self._drop_port(str(exc))
        except BaseException as exc:
            # A bug must not leave callers waiting on a link that looks alive.
            self._drop_port(f"link thread failed: {exc!r}")
            raise
        finally:
            self._shutdown()

    def _connect(self) -> None:
        try:
            port = serial.serial_for_url(
                self.url,
                baudrate=self.settings.baudrate,
                timeout=_READ_POLL_S,
                write_timeout=_WRITE_TIMEOUT_S,
            )
        except _OPEN_ERRORS as exc:
            raise _LostError(f"cannot open {self.url}: {exc}") from None
        self._port = port
        self._reader.reset()
        with contextlib.suppress(*_PORT_ERRORS):
            port.reset_input_buffer()
        reply = self._exchange(Hello(PROTOCOL_VERSION, 0, self.settings.host_id))
        if isinstance(reply, Nack):
            raise _LostError(f"the belt refused HELLO: {reply.code.name}")
        if not isinstance(reply, Hello) or reply.motor_count == 0:
            # e.g. loop:// echoes our own HELLO back: that is not a belt.
            raise _LostError(f"HELLO answered by {reply!r}, not by a belt")
        if not MIN_PROTOCOL_VERSION <= reply.version <= PROTOCOL_VERSION:
            raise _LostError(
                f"the belt chose protocol version {reply.version}, we speak "
                f"{MIN_PROTOCOL_VERSION}..{PROTOCOL_VERSION}"
            )
        if self.expected_motors is not None and reply.motor_count != self.expected_motors:
            with self._cond:
                # Not a glitch: the wrong belt (or the wrong config). open() gives up at once;
                # the thread keeps retrying in case the right belt is plugged in.
                self._refusal = f"{reply.motor_count} motors, expected {self.expected_motors}"
                self._cond.notify_all()
            raise _LostError(
                f"the belt has {reply.motor_count} motors, expected {self.expected_motors}"
            )
        with self._cond:
            self._info = FirmwareInfo(reply.version, reply.motor_count, reply.firmware_id)
        self.stats.connects += 1
        self._clean_in_a_row = 0
        self._set_state(LinkState.CONNECTED, "")

    def _serve_one(self) -> None:
        try:
            req = self._requests.get(timeout=self.settings.heartbeat_period_s)
        except queue.Empty:
            req = _Request(Heartbeat())
        if req is None or not req.start():
            return
        try:
            req.reply = self._exchange(req.message)
        except _LostError as exc:
            req.error = LinkError(f"{self.url}: {exc}")
            raise
        finally:
            req.done.set()
        if isinstance(req.reply, Nack):
            self.stats.nacks += 1
            if req.reply.code is NackCode.NO_SESSION:
                raise _LostError("the belt restarted (NACK NO_SESSION): HELLO again")

    def _exchange(self, message: Message, *, attempts: int | None = None) -> Message:
        """Send with bounded retries; return the answer with our sequence number."""
        port = self._port
        if port is None:
            raise _LostError("no port")
        if attempts is None:
            attempts = self.settings.retries + 1
        self._seq = (self._seq + 1) % 256
        seq = self._seq
        frame = encode_frame(Packet(seq, message), lead=True)
        for attempt in range(attempts):
            if attempt:
                self.stats.retransmissions += 1
                self._clean_in_a_row = 0
                if self.state is LinkState.CONNECTED:
                    self._set_state(LinkState.DEGRADED, f"{message.TYPE.name} retransmitted")
            try:
                port.write(frame)
                port.flush()
            except _PORT_ERRORS as exc:
                raise _LostError(f"write failed: {exc}") from None
            self.stats.frames_sent += 1
            reply = self._await_reply(port, seq)
            if reply is None:
                continue
            if isinstance(reply, Nack) and reply.code is NackCode.BAD_CRC:
                continue  # the belt saw our frame damaged: send it again at once
            self._note_answered(first_time=attempt == 0)
            return reply
        raise _LostError(f"no answer to {message.TYPE.name} after {attempts} attempts")

    def _note_answered(self, first_time: bool) -> None:
        """Count exchanges answered at the first attempt; enough in a row end a degradation."""
        if not first_time:
            self._clean_in_a_row = 0
            return
        self._clean_in_a_row += 1
        if self.state is LinkState.DEGRADED and self._clean_in_a_row >= self.settings.recover_after:
            self._set_state(LinkState.CONNECTED, "")

    def _await_reply(self, port: serial.Serial, seq: int) -> Message | None:
        deadline = time.monotonic() + self.settings.ack_timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                data = port.read(max(1, port.in_waiting))
            except _PORT_ERRORS as exc:
                raise _LostError(f"read failed: {exc}") from None
            for item in self._reader.feed(data):
                # Damaged answers and stale answers to earlier attempts are ignored: the
                # retry of this request is what recovers.
                if isinstance(item, Packet) and item.seq == seq:
                    return item.message

    def _drop_port(self, reason: str) -> None:
        if self._port is not None:
            _close_port(self._port)
            self._port = None
        self._set_state(LinkState.LOST, reason)
        self._fail_pending(LinkError(f"{self.url}: the belt link is lost ({reason})"))

    def _fail_pending(self, error: LinkError) -> None:
        while True:
            try:
                req = self._requests.get_nowait()
            except queue.Empty:
                return
            if req is not None:
                req.error = error
                req.done.set()

    def _shutdown(self) -> None:
        if self._port is not None and self.state is not LinkState.LOST:
            # One attempt only: closing must not hang on a belt that stopped answering, and the
            # firmware's fail-safe turns the motors off anyway.
            with contextlib.suppress(_LostError):
                self._exchange(Stop(), attempts=1)
        self._drop_port("closed")
