"""The wire protocol against its published test vectors, and its decoder against garbage."""

from __future__ import annotations

import contextlib
import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_bridge import SPEC_PATH, VECTORS_PATH
from firmware_bridge.protocol import (
    MAX_ENCODED_LEN,
    DecodeError,
    FrameReader,
    Heartbeat,
    Hello,
    MotorSetting,
    Packet,
    Pattern,
    Set,
    Stop,
    cobs_decode,
    cobs_encode,
    crc16_ccitt_false,
    decode_frame,
    decode_packet,
    encode_frame,
    encode_packet,
    message_fields,
)

VECTORS: dict[str, Any] = json.loads(VECTORS_PATH.read_text(encoding="utf-8"))


def test_crc_is_ccitt_false_with_its_published_check_value() -> None:
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert VECTORS["crc"]["check"] == "0x29B1"
    assert crc16_ccitt_false(b"") == 0xFFFF  # init, no final xor


def test_spec_names_the_crc_and_its_check_value() -> None:
    spec = SPEC_PATH.read_text(encoding="utf-8")
    assert "CRC-16/CCITT-FALSE" in spec
    assert "0x29B1" in spec


def test_worked_example_of_the_spec_by_hand() -> None:
    # PROTOCOL.md: HEARTBEAT seq 7 is 05 07 92 1D, stuffed 05 05 07 92 1D, then 00.
    assert encode_packet(Packet(7, Heartbeat())) == bytes.fromhex("0507921d")
    assert encode_frame(Packet(7, Heartbeat())) == bytes.fromhex("050507921d00")
    assert encode_frame(Packet(7, Heartbeat()), lead=True) == bytes.fromhex("00050507921d00")


@pytest.mark.parametrize("vector", VECTORS["valid"], ids=lambda v: v["name"])
def test_valid_vectors_decode_and_encode_exactly(vector: dict[str, Any]) -> None:
    frame = bytes.fromhex(vector["frame"])
    packet = decode_frame(frame)
    assert packet.seq == vector["seq"]
    assert message_fields(packet.message) == vector["message"]
    assert encode_packet(packet).hex() == vector["packet"]
    assert encode_frame(packet) == frame
    assert cobs_decode(frame[:-1]).hex() == vector["packet"]


@pytest.mark.parametrize("vector", VECTORS["rejected"], ids=lambda v: v["name"])
def test_rejected_vectors_fail_for_the_published_reason(vector: dict[str, Any]) -> None:
    frame = bytes.fromhex(vector["frame"])
    items = FrameReader().feed(frame)
    assert len(items) == 1
    error = items[0]
    assert isinstance(error, DecodeError)
    assert error.reason == vector["reason"]
    assert error.seq == vector["seq"]
    assert error.unverified_seq == vector["unverified_seq"]
    assert (error.nack_code.name if error.nack_code else None) == vector["nack"]


@pytest.mark.parametrize("stream", VECTORS["streams"], ids=lambda v: v["name"])
def test_stream_vectors_resynchronise(stream: dict[str, Any]) -> None:
    items = FrameReader().feed(bytes.fromhex(stream["bytes"]))
    got = [
        {"rejected": i.reason}
        if isinstance(i, DecodeError)
        else message_fields(i.message) | {"seq": i.seq}
        for i in items
    ]
    assert got == stream["expect"]


def test_vectors_cover_every_message_type_and_every_reason() -> None:
    types = {v["message"]["type"] for v in VECTORS["valid"]}
    assert types == {
        "HELLO", "SET", "PATTERN", "STOP", "HEARTBEAT", "GET_STATUS", "STATUS", "ACK", "NACK"
    }  # fmt: skip
    assert {v["reason"] for v in VECTORS["rejected"]} == set(DecodeError.REASONS)


def test_encoder_refuses_out_of_range_fields_naming_them() -> None:
    with pytest.raises(ValueError, match=r"MotorSetting\.intensity: expected an integer 0\.\.255"):
        MotorSetting(0, 256)
    with pytest.raises(ValueError, match=r"Pattern\.on_ms"):
        Pattern(1, 100, 0, 10, 1)
    with pytest.raises(ValueError, match=r"each motor at most once"):
        Set((MotorSetting(1, 5), MotorSetting(1, 6)))
    with pytest.raises(ValueError, match=r"Hello\.firmware_id"):
        Hello(1, 8, "é")


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_cobs_round_trip_never_contains_the_delimiter(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_garbage_raises_only_decode_error(data: bytes) -> None:
    try:
        packet = decode_frame(data)
    except DecodeError as exc:
        assert exc.reason in DecodeError.REASONS
    else:
        # Only a frame that re-encodes to exactly these bytes may be accepted.
        assert encode_frame(packet).rstrip(b"\x00") == data.rstrip(b"\x00")
    with contextlib.suppress(DecodeError):
        decode_packet(data)


messages = st.one_of(
    st.builds(
        lambda m, i, d: Set((MotorSetting(m, i, d),)),
        st.integers(0, 31),
        st.integers(0, 255),
        st.integers(0, 0xFFFF),
    ),
    st.builds(
        Pattern,
        st.integers(1, 0xFFFFFFFF),
        st.integers(1, 255),
        st.integers(1, 0xFFFF),
        st.integers(0, 0xFFFF),
        st.integers(0, 255),
    ),
    st.just(Stop()),
    st.just(Heartbeat()),
)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 255), messages), max_size=6), st.data())
def test_reader_gets_the_same_packets_however_the_stream_is_chunked(
    packets: list[tuple[int, Any]], data: st.DataObject
) -> None:
    stream = b"".join(encode_frame(Packet(seq, m), lead=True) for seq, m in packets)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    reader = FrameReader()
    got: list[Packet | DecodeError] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += reader.feed(stream[a:b])
    assert got == [Packet(seq, m) for seq, m in packets]
    assert reader.pending == 0


def test_overlong_run_is_dropped_once_and_the_next_frame_decodes() -> None:
    reader = FrameReader()
    items = reader.feed(b"\x01" * (3 * MAX_ENCODED_LEN) + b"\x00" + encode_frame(Packet(9, Stop())))
    assert len(items) == 2
    assert isinstance(items[0], DecodeError) and items[0].reason == "too_long"
    assert items[1] == Packet(9, Stop())
