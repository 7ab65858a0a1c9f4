"""The belt's wire protocol, implemented once for the host link and the firmware emulator.

PROTOCOL.md in this folder is the specification; this module is its reference implementation
and ``vectors.json`` holds the published test vectors it is checked against.

A frame on the wire is ``COBS(packet) 0x00``; a packet is ``type u8 | seq u8 | body | crc u16``
(big-endian CRC-16/CCITT-FALSE over type, seq and body). Decoding never raises anything but
:class:`DecodeError`, whatever bytes it is given.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import ClassVar

#: The protocol versions this implementation speaks (HELLO negotiates the highest common one).
PROTOCOL_VERSION = 1
MIN_PROTOCOL_VERSION = 1

#: Frame delimiter: COBS guarantees it never occurs inside a frame.
DELIMITER = 0x00
#: Most motors a belt may have: PATTERN addresses them with a 32-bit mask.
MAX_MOTORS = 32
#: Longest firmware or host identifier in a HELLO, in ASCII characters.
MAX_ID_LEN = 32
#: Longest packet (type, seq, body, crc): a SET of every motor is 2 + 1 + 32·4 + 2 = 133 bytes.
MAX_PACKET_LEN = 160
#: Longest COBS-encoded frame without its delimiter (one overhead byte per 254 data bytes).
MAX_ENCODED_LEN = MAX_PACKET_LEN + 1 + MAX_PACKET_LEN // 254
#: Bytes around the body: type, seq before; CRC after.
_HEADER_LEN = 2
_CRC_LEN = 2
_U8_MAX = 0xFF
_U16_MAX = 0xFFFF
_ASCII_PRINTABLE = range(0x20, 0x7F)


class MessageType(IntEnum):
    """The type byte of a packet."""

    HELLO = 0x01
    SET = 0x02
    PATTERN = 0x03
    STOP = 0x04
    HEARTBEAT = 0x05
    GET_STATUS = 0x06
    STATUS = 0x07
    ACK = 0x10
    NACK = 0x11


class NackCode(IntEnum):
    """Why the firmware refused a frame (body of a NACK)."""

    BAD_CRC = 1
    UNKNOWN_TYPE = 2
    BAD_LENGTH = 3
    BAD_VALUE = 4
    BAD_MOTOR = 5
    NO_SESSION = 6
    UNSUPPORTED_VERSION = 7


class Fault(IntFlag):
    """Fault bits of a STATUS (latched since the previous STATUS was sent)."""

    NONE = 0
    FAILSAFE_TRIPPED = 1 << 0
    MOTOR_FAULT = 1 << 1
    LOW_BATTERY = 1 << 2
    RX_ERRORS = 1 << 3
    OVERTEMP = 1 << 4


class BridgeError(Exception):
    """Root of every error firmware_bridge raises on purpose."""


class DecodeError(BridgeError, ValueError):
    """Bytes that are not a valid frame.

    Attributes
    ----------
    reason : one of ``cobs``, ``short``, ``crc``, ``unknown_type``, ``length``, ``value``,
        ``too_long`` (PROTOCOL.md, "Rejections")
    seq : the packet's sequence number when its CRC was valid (so it may be NACKed), else None
    unverified_seq : on a CRC failure, the sequence byte as received (may itself be damaged):
        the firmware NACKs BAD_CRC with it so that the host retransmits at once
    """

    REASONS: ClassVar[tuple[str, ...]] = (
        "cobs",
        "short",
        "crc",
        "unknown_type",
        "length",
        "value",
        "too_long",
    )

    def __init__(
        self, reason: str, detail: str, seq: int | None = None, unverified_seq: int | None = None
    ) -> None:
        if reason not in self.REASONS:
            raise ValueError(f"DecodeError reason: expected one of {self.REASONS}, got {reason!r}")
        self.reason = reason
        self.detail = detail
        self.seq = seq
        self.unverified_seq = unverified_seq
        super().__init__(f"{reason}: {detail}")

    @property
    def nack_code(self) -> NackCode | None:
        """The NACK a firmware answers with, or None when the frame must be dropped silently."""
        if self.reason == "crc":
            return NackCode.BAD_CRC
        if self.seq is None:
            return None
        return {
            "unknown_type": NackCode.UNKNOWN_TYPE,
            "length": NackCode.BAD_LENGTH,
            "value": NackCode.BAD_VALUE,
        }.get(self.reason)


# ---------------------------------------------------------------------------------------------
# CRC-16/CCITT-FALSE and COBS


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & _U16_MAX)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor.

    Its check value (the CRC of ``b"123456789"``) is 0x29B1.
    """
    crc = 0xFFFF
    for byte in data:
        crc = ((crc << 8) & _U16_MAX) ^ _CRC_TABLE[((crc >> 8) ^ byte) & _U8_MAX]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result contains no zero byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 0xFE:
                out.append(0xFF)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Invert :func:`cobs_encode`; raise DecodeError("cobs") on a malformed stuffing."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise DecodeError("cobs", f"zero byte inside a frame at offset {i}")
        end = i + code
        if end > n:
            raise DecodeError("cobs", f"code byte {code} at offset {i} runs past the frame end")
        block = data[i + 1 : end]
        if 0 in block:
            raise DecodeError("cobs", f"zero byte inside a frame after offset {i}")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# ---------------------------------------------------------------------------------------------
# Messages


def _check_range(name: str, value: int, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name}: expected an integer {lo}..{hi}, got {value!r}")


@dataclass(frozen=True)
class Hello:
    """Version negotiation, both ways: the host offers its version, the firmware answers.

    Attributes
    ----------
    version : the sender's highest protocol version (in the firmware's answer: the chosen one)
    motor_count : motors on the belt (0 from the host)
    firmware_id : printable ASCII, at most 32 characters (from the host: the host's name)
    """

    TYPE: ClassVar[MessageType] = MessageType.HELLO
    version: int
    motor_count: int
    firmware_id: str

    def __post_init__(self) -> None:
        _check_range("Hello.version", self.version, 1, _U8_MAX)
        _check_range("Hello.motor_count", self.motor_count, 0, MAX_MOTORS)
        if len(self.firmware_id) > MAX_ID_LEN or any(
            ord(c) not in _ASCII_PRINTABLE for c in self.firmware_id
        ):
            raise ValueError(
                f"Hello.firmware_id: expected printable ASCII of at most {MAX_ID_LEN} "
                f"characters, got {self.firmware_id!r}"
            )

    def encode_body(self) -> bytes:
        return bytes([self.version, self.motor_count]) + self.firmware_id.encode("ascii")

    @classmethod
    def decode_body(cls, body: bytes) -> Hello:
        if not 2 <= len(body) <= 2 + MAX_ID_LEN:
            raise DecodeError("length", f"HELLO body is {len(body)} bytes, expected 2..34")
        ident = body[2:]
        if any(b not in _ASCII_PRINTABLE for b in ident):
            raise DecodeError("value", f"HELLO firmware id {ident!r} is not printable ASCII")
        if body[0] == 0:
            raise DecodeError("value", "HELLO version 0 does not exist")
        if body[1] > MAX_MOTORS:
            raise DecodeError("value", f"HELLO motor count {body[1]} exceeds {MAX_MOTORS}")
        return cls(body[0], body[1], ident.decode("ascii"))


@dataclass(frozen=True)
class MotorSetting:
    """One motor of a SET.

    Attributes
    ----------
    motor : index, 0 at the front centre, increasing clockwise seen from above
    intensity : 0 (off) .. 255 (full)
    duration_ms : how long the firmware keeps it on, 1..65535 ms; 0 holds it until changed
    """

    motor: int
    intensity: int
    duration_ms: int = 0

    def __post_init__(self) -> None:
        _check_range("MotorSetting.motor", self.motor, 0, MAX_MOTORS - 1)
        _check_range("MotorSetting.intensity", self.intensity, 0, _U8_MAX)
        _check_range("MotorSetting.duration_ms", self.duration_ms, 0, _U16_MAX)


@dataclass(frozen=True)
class Set:
    """Set some motors' intensity (others keep theirs); cancels a PATTERN on those motors."""

    TYPE: ClassVar[MessageType] = MessageType.SET
    settings: tuple[MotorSetting, ...]

    def __post_init__(self) -> None:
        if not 1 <= len(self.settings) <= MAX_MOTORS:
            raise ValueError(
                f"Set.settings: expected 1..{MAX_MOTORS} motors, got {len(self.settings)}"
            )
        motors = [s.motor for s in self.settings]
        if len(set(motors)) != len(motors):
            raise ValueError(f"Set.settings: each motor at most once, got {motors!r}")

    def encode_body(self) -> bytes:
        out = bytearray([len(self.settings)])
        for s in self.settings:
            out += struct.pack(">BBH", s.motor, s.intensity, s.duration_ms)
        return bytes(out)

    @classmethod
    def decode_body(cls, body: bytes) -> Set:
        if not body:
            raise DecodeError("length", "SET body is empty, expected a motor count")
        count = body[0]
        if not 1 <= count <= MAX_MOTORS:
            raise DecodeError("value", f"SET motor count {count}, expected 1..{MAX_MOTORS}")
        if len(body) != 1 + 4 * count:
            raise DecodeError(
                "length", f"SET of {count} motors is {len(body)} bytes, expected {1 + 4 * count}"
            )
        settings = []
        for k in range(count):
            motor, intensity, duration = struct.unpack_from(">BBH", body, 1 + 4 * k)
            if motor >= MAX_MOTORS:
                raise DecodeError("value", f"SET motor index {motor} >= {MAX_MOTORS}")
            settings.append(MotorSetting(motor, intensity, duration))
        if len({s.motor for s in settings}) != count:
            raise DecodeError("value", "SET names a motor twice")
        return cls(tuple(settings))


@dataclass(frozen=True)
class Pattern:
    """Pulse the masked motors, timed by the firmware: ``count`` times on ``on_ms``, off ``off_ms``.

    Attributes
    ----------
    motor_mask : bit i set = motor i; at least one bit
    intensity : 1..255 during the on phase
    on_ms : 1..65535 ms
    off_ms : 0..65535 ms
    count : pulses, 1..255; 0 repeats until replaced, STOP or the fail-safe
    """

    TYPE: ClassVar[MessageType] = MessageType.PATTERN
    motor_mask: int
    intensity: int
    on_ms: int
    off_ms: int
    count: int

    def __post_init__(self) -> None:
        _check_range("Pattern.motor_mask", self.motor_mask, 1, 0xFFFFFFFF)
        _check_range("Pattern.intensity", self.intensity, 1, _U8_MAX)
        _check_range("Pattern.on_ms", self.on_ms, 1, _U16_MAX)
        _check_range("Pattern.off_ms", self.off_ms, 0, _U16_MAX)
        _check_range("Pattern.count", self.count, 0, _U8_MAX)

    @property
    def motors(self) -> tuple[int, ...]:
        """The indices in the mask, ascending."""
        return tuple(i for i in range(MAX_MOTORS) if self.motor_mask >> i & 1)

    def encode_body(self) -> bytes:
        return struct.pack(
            ">IBHHB", self.motor_mask, self.intensity, self.on_ms, self.off_ms, self.count
        )

    @classmethod
    def decode_body(cls, body: bytes) -> Pattern:
        if len(body) != 10:
            raise DecodeError("length", f"PATTERN body is {len(body)} bytes, expected 10")
        mask, intensity, on_ms, off_ms, count = struct.unpack(">IBHHB", body)
        if mask == 0:
            raise DecodeError("value", "PATTERN motor mask is empty")
        if intensity == 0:
            raise DecodeError("value", "PATTERN intensity 0 (use SET or STOP to turn off)")
        if on_ms == 0:
            raise DecodeError("value", "PATTERN on time 0 ms")
        return cls(mask, intensity, on_ms, off_ms, count)


@dataclass(frozen=True)
class _Empty:
    def encode_body(self) -> bytes:
        return b""

    @classmethod
    def _check_empty(cls, body: bytes, name: str) -> None:
        if body:
            raise DecodeError("length", f"{name} body is {len(body)} bytes, expected 0")


@dataclass(frozen=True)
class Stop(_Empty):
    """Every motor off at once; patterns cancelled."""

    TYPE: ClassVar[MessageType] = MessageType.STOP

    @classmethod
    def decode_body(cls, body: bytes) -> Stop:
        cls._check_empty(body, "STOP")
        return cls()


@dataclass(frozen=True)
class Heartbeat(_Empty):
    """The host is alive: keeps the firmware's 500 ms fail-safe from tripping."""

    TYPE: ClassVar[MessageType] = MessageType.HEARTBEAT

    @classmethod
    def decode_body(cls, body: bytes) -> Heartbeat:
        cls._check_empty(body, "HEARTBEAT")
        return cls()


@dataclass(frozen=True)
class GetStatus(_Empty):
    """Ask for a STATUS."""

    TYPE: ClassVar[MessageType] = MessageType.GET_STATUS

    @classmethod
    def decode_body(cls, body: bytes) -> GetStatus:
        cls._check_empty(body, "GET_STATUS")
        return cls()


@dataclass(frozen=True)
class Status:
    """The firmware's answer to GET_STATUS.

    Attributes
    ----------
    battery_mv : battery voltage in millivolts (0 when unknown)
    battery_percent : 0..100, or 255 when unknown
    faults : :class:`Fault` bits latched since the previous STATUS
    active_mask : bit i set = motor i is on or running a pattern now
    """

    TYPE: ClassVar[MessageType] = MessageType.STATUS
    battery_mv: int
    battery_percent: int
    faults: Fault
    active_mask: int

    def __post_init__(self) -> None:
        _check_range("Status.battery_mv", self.battery_mv, 0, _U16_MAX)
        if self.battery_percent != _U8_MAX:
            _check_range("Status.battery_percent", self.battery_percent, 0, 100)
        _check_range("Status.faults", int(self.faults), 0, _U16_MAX)
        _check_range("Status.active_mask", self.active_mask, 0, 0xFFFFFFFF)

    def encode_body(self) -> bytes:
        return struct.pack(
            ">HBHI", self.battery_mv, self.battery_percent, int(self.faults), self.active_mask
        )

    @classmethod
    def decode_body(cls, body: bytes) -> Status:
        if len(body) != 9:
            raise DecodeError("length", f"STATUS body is {len(body)} bytes, expected 9")
        mv, pct, faults, mask = struct.unpack(">HBHI", body)
        if pct > 100 and pct != _U8_MAX:
            raise DecodeError("value", f"STATUS battery percent {pct}, expected 0..100 or 255")
        return cls(mv, pct, Fault(faults), mask)


@dataclass(frozen=True)
class Ack(_Empty):
    """The frame with this sequence number was accepted and acted on."""

    TYPE: ClassVar[MessageType] = MessageType.ACK

    @classmethod
    def decode_body(cls, body: bytes) -> Ack:
        cls._check_empty(body, "ACK")
        return cls()


@dataclass(frozen=True)
class Nack:
    """The frame with this sequence number was refused, and why."""

    TYPE: ClassVar[MessageType] = MessageType.NACK
    code: NackCode

    def encode_body(self) -> bytes:
        return bytes([int(self.code)])

    @classmethod
    def decode_body(cls, body: bytes) -> Nack:
        if len(body) != 1:
            raise DecodeError("length", f"NACK body is {len(body)} bytes, expected 1")
        try:
            return cls(NackCode(body[0]))
        except ValueError:
            raise DecodeError("value", f"NACK code {body[0]} is not defined") from None


Message = Hello | Set | Pattern | Stop | Heartbeat | GetStatus | Status | Ack | Nack

_DECODERS = {
    cls.TYPE: cls.decode_body
    for cls in (Hello, Set, Pattern, Stop, Heartbeat, GetStatus, Status, Ack, Nack)
}


@dataclass(frozen=True)
class Packet:
    """A message with its sequence number (0..255; a reply carries the request's)."""

    seq: int
    message: Message

    def __post_init__(self) -> None:
        _check_range("Packet.seq", self.seq, 0, _U8_MAX)


# ---------------------------------------------------------------------------------------------
# Frames


def encode_packet(packet: Packet) -> bytes:
    """The raw packet (type, seq, body, CRC) before COBS stuffing."""
    raw = bytes([int(packet.message.TYPE), packet.seq]) + packet.message.encode_body()
    return raw + crc16_ccitt_false(raw).to_bytes(2, "big")


def encode_frame(packet: Packet, *, lead: bool = False) -> bytes:
    """The bytes to put on the wire: ``[0x00] COBS(packet) 0x00``.

    Parameters
    ----------
    lead : also send a delimiter first, so that a partial frame left on the line by noise is
        terminated before this one starts (the host always does; PROTOCOL.md, "Framing")
    """
    body = cobs_encode(encode_packet(packet)) + bytes([DELIMITER])
    return bytes([DELIMITER]) + body if lead else body


def decode_packet(raw: bytes) -> Packet:
    """Parse an unstuffed packet; raise DecodeError for anything that is not a valid one."""
    if len(raw) < _HEADER_LEN + _CRC_LEN:
        raise DecodeError("short", f"packet of {len(raw)} bytes, expected at least 4")
    if len(raw) > MAX_PACKET_LEN:
        raise DecodeError("too_long", f"packet of {len(raw)} bytes, at most {MAX_PACKET_LEN}")
    want = int.from_bytes(raw[-_CRC_LEN:], "big")
    got = crc16_ccitt_false(raw[:-_CRC_LEN])
    if want != got:
        raise DecodeError(
            "crc", f"CRC 0x{got:04X} computed, 0x{want:04X} in the frame", unverified_seq=raw[1]
        )
    type_byte, seq = raw[0], raw[1]
    body = raw[_HEADER_LEN:-_CRC_LEN]
    try:
        decoder = _DECODERS[MessageType(type_byte)]
    except ValueError:
        raise DecodeError("unknown_type", f"type 0x{type_byte:02X}", seq) from None
    try:
        message = decoder(body)
    except DecodeError as exc:
        raise DecodeError(exc.reason, exc.detail, seq) from None
    return Packet(seq, message)


def decode_frame(frame: bytes) -> Packet:
    """Decode one frame given with or without its trailing delimiter."""
    if frame.endswith(bytes([DELIMITER])):
        frame = frame[:-1]
    if not frame:
        raise DecodeError("short", "empty frame")
    if len(frame) > MAX_ENCODED_LEN:
        raise DecodeError("too_long", f"frame of {len(frame)} bytes, at most {MAX_ENCODED_LEN}")
    return decode_packet(cobs_decode(frame))


class FrameReader:
    """Split a byte stream at delimiters and decode each frame.

    Resynchronises at the next delimiter after any error; an over-long run of bytes without
    a delimiter is discarded (one ``too_long`` error) up to the next delimiter. Empty frames
    (consecutive delimiters) are ignored: senders use them to flush line noise.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[Packet | DecodeError]:
        """Consume ``data``; return each complete frame's packet or the reason it was rejected."""
        out: list[Packet | DecodeError] = []
        for byte in data:
            if byte != DELIMITER:
                if self._overflow:
                    continue
                self._buffer.append(byte)
                if len(self._buffer) > MAX_ENCODED_LEN:
                    self._overflow = True
                    self._buffer.clear()
                    out.append(
                        DecodeError("too_long", f"no delimiter within {MAX_ENCODED_LEN} bytes")
                    )
                continue
            if self._overflow:
                self._overflow = False
                continue
            if not self._buffer:
                continue
            frame = bytes(self._buffer)
            self._buffer.clear()
            try:
                out.append(decode_frame(frame))
            except DecodeError as exc:
                out.append(exc)
        return out

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held back (0 after a delimiter)."""
        return len(self._buffer)

    def reset(self) -> None:
        """Forget any partial frame (after a reconnect)."""
        self._buffer.clear()
        self._overflow = False


def message_fields(message: Message) -> dict[str, object]:
    """A message as plain JSON-able fields (the ``message`` of a test vector)."""
    out: dict[str, object] = {"type": message.TYPE.name}
    if isinstance(message, Hello):
        out |= {
            "version": message.version,
            "motor_count": message.motor_count,
            "firmware_id": message.firmware_id,
        }
    elif isinstance(message, Set):
        out["settings"] = [
            {"motor": s.motor, "intensity": s.intensity, "duration_ms": s.duration_ms}
            for s in message.settings
        ]
    elif isinstance(message, Pattern):
        out |= {
            "motor_mask": message.motor_mask,
            "intensity": message.intensity,
            "on_ms": message.on_ms,
            "off_ms": message.off_ms,
            "count": message.count,
        }
    elif isinstance(message, Status):
        out |= {
            "battery_mv": message.battery_mv,
            "battery_percent": message.battery_percent,
            "faults": int(message.faults),
            "active_mask": message.active_mask,
        }
    elif isinstance(message, Nack):
        out["code"] = message.code.name
    return out
