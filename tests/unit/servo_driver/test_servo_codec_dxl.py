"""Dynamixel 2.0 codec: CRC, stuffing both ways, fast sync read, robustness."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from servo_driver.protocol import Instruction, MalformedPacket, ProtocolError, Status, dxl

ids = st.integers(0, dxl.MAX_ID)
# payloads biased to the bytes that build headers, so stuffing really happens
risky = st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x01]) | st.integers(0, 255),
                 max_size=40).map(bytes)


def test_crc_check_value_and_ping_golden():
    assert dxl.crc16(b"123456789") == 0xFEE8  # CRC-16/BUYPASS
    assert dxl.ping(1) == bytes.fromhex("FFFFFD0001030001194E")


def test_write_with_header_pattern_is_stuffed_per_spec():
    # e-Manual rule: FF FF FD in the payload becomes FF FF FD FD, LEN counts the extra byte
    frame = dxl.write(1, 116, bytes.fromhex("FFFFFD00"))
    assert frame == bytes.fromhex("FFFFFD00010A0003740 0FFFFFDFD0021E7".replace(" ", ""))
    assert dxl.decode(frame) == (Instruction(1, dxl.WRITE, bytes.fromhex("7400FFFFFD00")), 17)


@given(risky)
def test_stuffing_round_trip_and_no_header_inside(body):
    stuffed = dxl.stuff(body)
    assert dxl.unstuff(stuffed) == body
    assert dxl.HEADER not in bytes((0x55,)) + stuffed  # the header can't appear in a frame


@given(ids, st.integers(0, 255), risky)
def test_status_round_trip_with_ff_ff_fd_payloads(dev_id, err, data):
    frame = dxl.encode_status(Status(dev_id, err, data))
    assert dxl.decode(frame) == (Status(dev_id, err, data), len(frame))


def test_realistic_stuffing_current_minus_one_velocity_minus_three():
    # present current = -1 (FF FF) followed by velocity = -3 (FD FF FF FF) gives FF FF FD
    data = (-1).to_bytes(2, "little", signed=True) + (-3).to_bytes(4, "little", signed=True)
    frame = dxl.encode_status(Status(3, 0, data + bytes(4)))
    assert b"\xff\xff\xfd\xfd" in frame
    assert dxl.decode_status(frame)[0].params == data + bytes(4)


@given(st.integers(0, 0xFE).filter(lambda i: i != 0xFD), st.integers(0, 255).filter(
    lambda i: i != dxl.STATUS), risky)
def test_instruction_round_trip(dev_id, inst, data):
    frame = dxl.encode_instruction(Instruction(dev_id, inst, data))
    assert dxl.decode(frame) == (Instruction(dev_id, inst, data), len(frame))


@given(st.binary(max_size=12), ids, risky, st.integers(1, 8))
def test_garbage_before_and_chunked_feeding(junk, dev_id, data, chunk):
    frame = dxl.encode_status(Status(dev_id, 0, data))
    stream, buf, out = junk + frame, bytearray(), []
    for k in range(0, len(stream), chunk):
        buf += stream[k : k + chunk]
        while True:
            try:
                pkt, used = dxl.decode_status(buf, max_params=40)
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
            _, used = dxl.decode(buf)
        except ProtocolError as exc:
            assert exc.consumed > 0
            del buf[: exc.consumed]
            continue
        if not used:
            break
        del buf[:used]


@given(st.lists(st.tuples(ids, st.integers(0, 255), st.binary(min_size=4, max_size=4)),
                min_size=1, max_size=6))
def test_fast_sync_read_status_round_trip(entries):
    frame = dxl.fast_sync_status(entries)
    assert len(frame) == dxl.fast_status_size(len(entries), 4)
    status, used = dxl.decode_status(frame)
    assert used == len(frame)
    assert dxl.split_fast_sync(status, 4) == [Status(i, e, d) for i, e, d in entries]


def test_bad_stuffing_is_malformed():
    body = bytes((dxl.WRITE,)) + b"\x74\x00\xff\xff\xfd\x00"  # unstuffed on purpose
    head = dxl.HEADER + bytes((1, len(body) + 2, 0)) + body
    crc = dxl.crc16(head)
    with pytest.raises(MalformedPacket):
        dxl.decode(head + bytes((crc & 0xFF, crc >> 8)))


def test_error_byte_decoding():
    assert dxl.faults(0x00) == frozenset()
    assert dxl.faults(0x80) == {"alert"}
    assert dxl.faults(0x84) == {"alert", "data_range"}
    assert dxl.hardware_faults(0x24) == {"overheating", "overload"}
