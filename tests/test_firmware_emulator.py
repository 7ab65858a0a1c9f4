"""The belt firmware's behaviour: commands, timers, fail-safe, and corrupted input.

Most tests drive :class:`BeltFirmware` with explicit times; the last one sends damaged frames
to the real emulator subprocess through real pyserial on its pty.
"""

from __future__ import annotations

import time

import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_bridge.emulator import FAILSAFE_LIMIT_S, BeltFirmware
from firmware_bridge.protocol import (
    Ack,
    Fault,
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
from firmware_bridge.spawn import spawn_emulator

MOTORS = 8


def answers(data: bytes) -> list[Packet]:
    items = FrameReader().feed(data)
    packets = [i for i in items if isinstance(i, Packet)]
    assert len(packets) == len(items), f"the firmware sent a damaged frame: {items!r}"
    return packets


def send(fw: BeltFirmware, seq: int, message: Message, now_s: float) -> Message:
    """Send one frame; return its answer (NACKs of damage still pending before it allowed)."""
    replies = answers(fw.receive(encode_frame(Packet(seq, message), lead=True), now_s))
    assert replies and replies[-1].seq == seq
    assert all(isinstance(r.message, Nack) for r in replies[:-1]), replies
    return replies[-1].message


def ready_firmware(now_s: float = 0.0) -> BeltFirmware:
    fw = BeltFirmware(MOTORS)
    assert send(fw, 1, Hello(1, 0, "test"), now_s) == Hello(1, MOTORS, fw.firmware_id)
    return fw


def test_commands_before_hello_are_refused_and_not_acted_on() -> None:
    fw = BeltFirmware(MOTORS)
    assert send(fw, 1, Set((MotorSetting(0, 200),)), 0.0) == Nack(NackCode.NO_SESSION)
    assert fw.levels(0.0) == (0,) * MOTORS


def test_hello_negotiates_down_to_the_firmware_version() -> None:
    fw = BeltFirmware(MOTORS)
    reply = send(fw, 1, Hello(7, 0, "future host"), 0.0)
    assert isinstance(reply, Hello)
    assert reply.version == 1 and reply.motor_count == MOTORS


def test_set_is_timed_by_the_firmware() -> None:
    fw = ready_firmware()
    assert send(fw, 2, Set((MotorSetting(3, 180, 250),)), 1.0) == Ack()
    fw.tick(1.249)
    assert fw.levels(1.249)[3] == 180
    fw.tick(1.251)
    assert fw.levels(1.251) == (0,) * MOTORS


def test_pattern_pulses_count_times_then_stops() -> None:
    fw = ready_firmware()
    send(fw, 2, Pattern(0b110, 90, 100, 50, 2), 0.0)
    heartbeat_every = 0.1  # keep the fail-safe fed, as the host does
    expected = {0.05: 90, 0.12: 0, 0.2: 90, 0.26: 0, 0.31: 0, 0.5: 0}
    seq = 3
    for t, level in expected.items():
        while seq * heartbeat_every < t:
            send(fw, seq, Heartbeat(), seq * heartbeat_every)
            seq += 1
        fw.tick(t)
        assert fw.levels(t)[1:3] == (level, level), t
    assert fw.active_mask == 0


def test_failsafe_turns_everything_off_within_500_ms_of_the_last_valid_frame() -> None:
    fw = ready_firmware()
    send(fw, 2, Set((MotorSetting(0, 255), MotorSetting(4, 100))), 0.0)
    send(fw, 3, Pattern(0b10, 50, 1000, 0, 0), 0.0)
    fw.tick(fw.failsafe_s - 0.001)
    assert fw.levels(fw.failsafe_s - 0.001) == (255, 50, 0, 0, 100, 0, 0, 0)
    deadline = fw.next_deadline_s(0.1)
    assert deadline is not None and deadline <= FAILSAFE_LIMIT_S
    fw.tick(FAILSAFE_LIMIT_S)
    assert fw.levels(FAILSAFE_LIMIT_S) == (0,) * MOTORS
    status = send(fw, 4, GetStatus(), 0.6)
    assert isinstance(status, Status)
    assert Fault.FAILSAFE_TRIPPED in status.faults
    assert status.active_mask == 0


def test_heartbeats_keep_the_motors_on() -> None:
    fw = ready_firmware()
    send(fw, 2, Set((MotorSetting(5, 120),)), 0.0)
    for k in range(1, 30):
        send(fw, (2 + k) % 256, Heartbeat(), k * 0.1)
        fw.tick(k * 0.1 + 0.05)
        assert fw.levels(k * 0.1 + 0.05)[5] == 120


def test_retransmission_is_answered_again_but_not_acted_on_twice() -> None:
    fw = ready_firmware()
    frame = encode_frame(Packet(2, Pattern(0b1, 200, 100, 100, 3)), lead=True)
    assert answers(fw.receive(frame, 0.0))[0].message == Ack()
    acted = fw.acted
    # The same frame again 150 ms later (its ACK was lost): the pattern must not restart.
    assert answers(fw.receive(frame, 0.15))[0].message == Ack()
    assert fw.acted == acted
    fw.tick(0.15)
    assert fw.levels(0.15)[0] == 0  # still in the first gap, not restarted in an on phase


def test_out_of_range_motor_is_refused_and_nothing_changes() -> None:
    fw = ready_firmware()
    assert send(fw, 2, Set((MotorSetting(1, 9), MotorSetting(MOTORS, 9))), 0.0) == Nack(
        NackCode.BAD_MOTOR
    )
    assert send(fw, 3, Pattern(1 << MOTORS, 9, 10, 10, 1), 0.0) == Nack(NackCode.BAD_MOTOR)
    assert fw.levels(0.0) == (0,) * MOTORS


def test_stop_turns_everything_off() -> None:
    fw = ready_firmware()
    send(fw, 2, Set(tuple(MotorSetting(m, 30 + m) for m in range(MOTORS))), 0.0)
    assert fw.levels(0.0) == tuple(30 + m for m in range(MOTORS))
    assert send(fw, 3, Stop(), 0.01) == Ack()
    assert fw.levels(0.01) == (0,) * MOTORS


# -- corrupted, truncated and spliced frames ----------------------------------------------------

#: Frames the property tests damage: each would change motor 1 or 3 if it were acted on.
damage_targets = st.one_of(
    st.builds(
        lambda i, d: Set((MotorSetting(1, i, d), MotorSetting(3, i, 0))),
        st.integers(1, 255),
        st.integers(0, 5000),
    ),
    st.builds(
        lambda i, on, off: Pattern(0b1010, i, on, off, 0),
        st.integers(1, 255),
        st.integers(1, 2000),
        st.integers(0, 2000),
    ),
    st.builds(lambda i: Set((MotorSetting(3, i, 0),)), st.integers(1, 255)),
)


@st.composite
def damaged_bytes(draw: st.DrawFn) -> bytes:
    """A damaged frame: bits flipped, cut short (no delimiter) or two frames spliced."""
    frame = encode_frame(Packet(draw(st.integers(0, 255)), draw(damage_targets)))
    body = bytearray(frame[:-1])  # without its delimiter
    kind = draw(st.sampled_from(["flip", "truncate", "splice"]))
    if kind == "flip":
        for at in draw(st.lists(st.integers(0, len(body) * 8 - 1), min_size=1, max_size=3,
                                unique=True)):  # fmt: skip
            body[at // 8] ^= 1 << (at % 8)
        return bytes(body) + b"\x00"
    if kind == "truncate":
        return bytes(body[: draw(st.integers(1, len(body) - 1))])
    other = encode_frame(Packet(draw(st.integers(0, 255)), draw(damage_targets)))
    head = bytes(body[: draw(st.integers(1, len(body) - 1))])
    tail = other[draw(st.integers(1, len(other) - 2)) :]
    spliced = head + tail
    if spliced in (frame, other):
        return bytes(body[:1])  # the splice rebuilt a whole frame: damage it differently
    return spliced


@settings(max_examples=400, deadline=None, derandomize=True)
@given(damaged=damaged_bytes(), marker=st.integers(1, 255))
def test_damaged_frames_are_never_acted_on_and_the_next_frame_is(
    damaged: bytes, marker: int
) -> None:
    fw = ready_firmware()
    send(fw, 2, Set((MotorSetting(5, 66),)), 0.0)
    acted, before = fw.acted, fw.levels(0.0)
    replies = answers(fw.receive(damaged, 0.01))
    assert all(isinstance(r.message, Nack) for r in replies), replies
    fw.tick(0.01)
    assert fw.levels(0.01) == before
    assert fw.acted == acted
    # Recovery within one frame: the very next frame is acted on.
    assert send(fw, 200, Set((MotorSetting(0, marker),)), 0.02) == Ack()
    assert fw.levels(0.02)[0] == marker and fw.levels(0.02)[5] == 66


def test_damaged_frames_over_a_real_pty_are_never_acted_on() -> None:
    """The same property end to end: real pyserial writes into the emulator's pty."""
    with spawn_emulator(motors=MOTORS, extra_args=("--quiet",)) as emu:
        port = serial.serial_for_url(emu.port, timeout=0.5)
        reader = FrameReader()
        seq = 0

        def exchange(message: Message, prefix: bytes = b"") -> Message:
            nonlocal seq
            seq = (seq + 1) % 256
            port.write(prefix + encode_frame(Packet(seq, message), lead=True))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                for item in reader.feed(port.read(max(1, port.in_waiting))):
                    # A BAD_CRC NACK answers the damaged bytes (its seq is unverified and may
                    # equal ours by chance); the host link would retransmit, we keep waiting.
                    if (
                        isinstance(item, Packet)
                        and item.seq == seq
                        and item.message != Nack(NackCode.BAD_CRC)
                    ):
                        return item.message
            raise AssertionError(f"no answer to {message!r}")

        try:
            assert isinstance(exchange(Hello(1, 0, "test")), Hello)
            markers: list[int] = []

            @settings(
                max_examples=40,
                deadline=None,
                derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture],
            )
            @given(damaged=damaged_bytes())
            def check(damaged: bytes) -> None:
                marker = len(markers) % 254 + 1
                markers.append(marker)
                assert exchange(Set((MotorSetting(0, marker),)), prefix=damaged) == Ack()

            check()
            assert exchange(Stop()) == Ack()
        finally:
            port.close()
        last = emu.wait_for(lambda s: not any(s.motors), 2.0, after=1)
        assert last is not None
        log = emu.log
    # Motors 1 and 3 are what every damaged frame would have changed: never on.
    assert all(s.motors[1] == 0 and s.motors[3] == 0 for s in log)
    # Every marker (all distinct) reached motor 0, in order: the frame after each damaged one
    # was acted on.
    assert len(markers) == 40
    assert [s.motors[0] for s in log if s.motors[0]] == markers
