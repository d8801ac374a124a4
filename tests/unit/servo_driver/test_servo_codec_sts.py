"""Feetech STS codec: golden vectors, round trips, and robustness on arbitrary bytes."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from servo_driver.protocol import (
    ChecksumError,
    EncodeError,
    Instruction,
    ProtocolError,
    Status,
    sts,
)

ids = st.integers(0, sts.MAX_ID)
params = st.binary(max_size=60)


def test_golden_vectors_from_the_protocol_reference():
    assert sts.ping(1) == bytes.fromhex("FFFF010201FB")
    assert sts.read(1, 0x38, 2) == bytes.fromhex("FFFF01040238 02BE".replace(" ", ""))
    status, used = sts.decode_status(bytes.fromhex("FFFF0104001805DD"))
    assert status == Status(1, 0, b"\x18\x05") and used == 8


def test_sync_read_and_write_layout():
    frame = sts.sync_write(42, 2, {1: b"\x00\x08", 2: b"\x10\x08"})
    assert frame[:5] == bytes.fromhex("FFFFFE0A83")  # LEN = (2+1)*2 + 4
    assert frame[5:7] == bytes((42, 2))
    assert sts.sync_read(56, 4, [1, 2, 3]) == sts.encode_instruction(
        Instruction(0xFE, sts.SYNC_READ, bytes((56, 4, 1, 2, 3)))
    )


def test_encode_rejects_impossible_frames():
    with pytest.raises(EncodeError):
        sts.ping(255)
    with pytest.raises(EncodeError):
        sts.sync_write(42, 2, {1: b"\x00"})
    with pytest.raises(EncodeError):
        sts.write(1, 300, b"\x00")


@given(ids, st.integers(0, 255), params)
def test_status_round_trip(dev_id, err, data):
    frame = sts.encode_status(Status(dev_id, err, data))
    assert sts.decode_status(frame) == (Status(dev_id, err, data), len(frame))


@given(st.integers(0, 0xFE), st.integers(0, 255), params)
def test_instruction_round_trip(dev_id, inst, data):
    frame = sts.encode_instruction(Instruction(dev_id, inst, data))
    assert sts.decode_instruction(frame) == (Instruction(dev_id, inst, data), len(frame))


@given(st.binary(max_size=12), ids, params, st.integers(1, 8))
def test_garbage_before_and_chunked_feeding(junk, dev_id, data, chunk):
    """Whatever precedes a frame and however the bytes are split, the frame comes out: even
    junk like FF FF 00 30 (a false header announcing a long frame) must not swallow it."""
    frame = sts.encode_status(Status(dev_id, 0, data))
    stream, buf, out = junk + frame, bytearray(), []
    for k in range(0, len(stream), chunk):
        buf += stream[k : k + chunk]
        while True:
            try:
                pkt, used = sts.decode_status(buf, max_params=60)
            except ProtocolError as exc:
                del buf[: exc.consumed]
                continue
            del buf[:used]
            if pkt:
                out.append(pkt)
            elif not used:
                break
    assert out[-1] == Status(dev_id, 0, data)


@given(st.binary(max_size=300))
def test_arbitrary_bytes_raise_only_codec_errors(blob):
    buf = bytearray(blob)
    while buf:
        try:
            _, used = sts.decode_status(buf)
        except ProtocolError as exc:
            assert exc.consumed > 0
            del buf[: exc.consumed]
            continue
        if not used:
            break
        del buf[:used]


@given(ids, params, st.data())
def test_any_single_bit_flip_is_detected(dev_id, data, draw):
    frame = bytearray(sts.encode_status(Status(dev_id, 0, data)))
    k = draw.draw(st.integers(2, len(frame) - 1))  # past the header
    frame[k] ^= 1 << draw.draw(st.integers(0, 7))
    try:
        pkt, _ = sts.decode_status(frame)
    except ProtocolError:
        return
    assert pkt != Status(dev_id, 0, data)  # a flip in LEN leaves it incomplete or different


def test_checksum_error_reports_how_far_to_skip():
    frame = bytearray(sts.encode_status(Status(1, 0, b"\x01\x02")))
    frame[-1] ^= 0xFF
    with pytest.raises(ChecksumError) as info:
        sts.decode_status(frame)
    assert info.value.consumed == 1  # resync searches again from the next byte


def test_fault_names():
    assert sts.faults(0) == frozenset()
    assert sts.faults(0x21) == {"input_voltage", "overload"}
    assert sts.faults(0x04) == {"overheat"}
