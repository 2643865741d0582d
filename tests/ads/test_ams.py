"""AMS/TCP framing and ADS payloads (services/ads/core/ams.py)."""

from __future__ import annotations

import struct

import pytest

from microvib.ads.core import ams

NET = ams.net_id_bytes("127.0.0.1.1.1")
CLIENT = ams.net_id_bytes("10.0.0.2.1.1")


def _frame(cmd: int = ams.Cmd.READ_STATE, data: bytes = b"", invoke: int = 7) -> bytes:
    return ams.encode_packet((NET, 851), (CLIENT, 30000), cmd, ams.FLAG_REQUEST, data, invoke)


def test_net_ids_parse_and_print() -> None:
    assert ams.net_id_text(ams.net_id_bytes("5.6.7.8.1.1")) == "5.6.7.8.1.1"
    for bad in ("1.2.3.4.1", "1.2.3.4.1.256", "a.b.c.d.e.f", ""):
        with pytest.raises(ValueError, match="AMS Net ID"):
            ams.net_id_bytes(bad)


def test_a_frame_has_the_documented_layout() -> None:
    raw = _frame(data=b"\x01\x02")
    reserved, length = struct.unpack_from("<HI", raw)
    assert (reserved, length, len(raw)) == (0, 34, 40)
    hdr, data = ams.parse_header(raw[6:])
    assert (hdr.target_net_id, hdr.target_port, hdr.source_net_id, hdr.source_port) == \
        (NET, 851, CLIENT, 30000)
    assert (hdr.cmd, hdr.flags, hdr.length, hdr.error, hdr.invoke_id, data) == \
        (4, 4, 2, 0, 7, b"\x01\x02")


def test_the_reader_reassembles_a_stream_cut_anywhere() -> None:
    stream = _frame(invoke=1) + _frame(ams.Cmd.READ, b"x" * 12, 2) + _frame(invoke=3)
    for cut in range(1, len(stream)):
        reader = ams.FrameReader()
        packets = reader.feed(stream[:cut]) + reader.feed(stream[cut:])
        assert [ams.parse_header(p)[0].invoke_id for p in packets] == [1, 2, 3]


@pytest.mark.parametrize("head", [struct.pack("<HI", 1, 32), struct.pack("<HI", 0, 31),
                                  struct.pack("<HI", 0, ams.MAX_DATA_BYTES + 33)])
def test_the_reader_refuses_what_no_ams_peer_sends(head: bytes) -> None:
    with pytest.raises(ams.FrameError):
        ams.FrameReader().feed(head)


def test_a_header_whose_length_disagrees_is_refused() -> None:
    raw = bytearray(_frame(data=b"abc")[6:])
    struct.pack_into("<I", raw, 20, 5)
    with pytest.raises(ams.FrameError, match="5 data bytes"):
        ams.parse_header(bytes(raw))


def test_a_response_swaps_the_addresses_and_keeps_the_invoke_id() -> None:
    hdr, _ = ams.parse_header(_frame(invoke=99)[6:])
    resp, data = ams.parse_header(ams.encode_response(hdr, b"\0" * 8, 0x6)[6:])
    assert (resp.target_net_id, resp.target_port, resp.source_net_id, resp.source_port) == \
        (CLIENT, 30000, NET, 851)
    assert (resp.flags, resp.invoke_id, resp.error, len(data)) == (5, 99, 6, 8)


def test_request_payloads_decode_and_wrong_sizes_are_payload_errors() -> None:
    assert ams.decode_read(struct.pack("<III", 1, 2, 3)) == ams.ReadReq(1, 2, 3)
    assert ams.decode_write(struct.pack("<III", 1, 2, 2) + b"ab").data == b"ab"
    rw = ams.decode_read_write(struct.pack("<IIII", 1, 2, 4, 1) + b"z")
    assert (rw.read_length, rw.data) == (4, b"z")
    note = ams.decode_add_note(struct.pack("<IIIIII16x", 1, 2, 4, 4, 0, 100_000))
    assert (note.mode, note.cycle_100ns) == (4, 100_000)
    for fn, data in ((ams.decode_read, b"\0" * 11),
                     (ams.decode_write, struct.pack("<III", 1, 2, 3)),
                     (ams.decode_read_write, b"\0" * 15), (ams.decode_add_note, b"\0" * 39),
                     (ams.decode_handle, b"\0" * 3)):
        with pytest.raises(ams.PayloadError):
            fn(data)


def test_a_notification_carries_one_stamp_of_samples() -> None:
    data = ams.notification(123, [(1, b"\x05\0"), (2, b"abcd")])
    length, stamps, filetime, n = struct.unpack_from("<IIQI", data)
    assert (length, stamps, filetime, n) == (len(data) - 4, 1, 123, 2)
    assert struct.unpack_from("<II", data, 20) == (1, 2)
    assert data[28:30] == b"\x05\0"


def test_device_info_names_the_emulation() -> None:
    data = ams.device_info("microvib PLC", 0, 1, 2)
    assert struct.unpack_from("<IBBH", data) == (0, 0, 1, 2)
    assert data[8:].rstrip(b"\0") == b"microvib PLC"
