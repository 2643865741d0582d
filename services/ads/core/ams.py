"""AMS/TCP framing and ADS command payloads: parse and encode, no I/O.

An AMS/TCP frame is a 6-byte AMS/TCP header (reserved UINT = 0, length UDINT of what
follows), a 32-byte AMS header (target Net ID and port, source Net ID and port, command id,
state flags, data length, error code, invoke id) and the command's data. All integers are
little-endian. `FrameReader` cuts a TCP byte stream into frames; `parse_header` checks one;
`Request.*` decode the request payloads of the commands this device serves and the
`encode_*` functions build the answers (a response echoes the invoke id and swaps the
addresses).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

AMS_TCP_PORT = 48898
PLC_PORT = 851  # the TwinCAT 3 PLC runtime's first ADS port
TCP_HEADER = struct.Struct("<HI")
AMS_HEADER = struct.Struct("<6sH6sHHHIII")
HEADER_BYTES = TCP_HEADER.size + AMS_HEADER.size  # 38
MAX_DATA_BYTES = 1 << 20  # a larger announced frame is garbage: the connection closes
FLAG_REQUEST = 0x0004  # ADS command, TCP
FLAG_RESPONSE = 0x0005


class Cmd(IntEnum):
    READ_DEVICE_INFO = 1
    READ = 2
    WRITE = 3
    READ_STATE = 4
    WRITE_CONTROL = 5
    ADD_NOTIFICATION = 6
    DEL_NOTIFICATION = 7
    NOTIFICATION = 8
    READ_WRITE = 9


class Err(IntEnum):
    """The ADS error codes this device answers with (TwinCAT's numbering)."""

    OK = 0
    PORT_NOT_FOUND = 0x6  # router: target port not found
    UNKNOWN_CMD = 0x8  # router: unknown command id
    DEVICE_ERROR = 0x700
    SRV_NOT_SUPP = 0x701
    INVALID_GRP = 0x702
    INVALID_OFFSET = 0x703
    INVALID_ACCESS = 0x704
    INVALID_SIZE = 0x705
    INVALID_DATA = 0x706
    NOT_READY = 0x707
    BUSY = 0x708
    INVALID_PARM = 0x70B
    SYMBOL_NOT_FOUND = 0x710
    INVALID_STATE = 0x712
    TRANS_MODE_NOT_SUPP = 0x713
    NOTIFY_HND_INVALID = 0x714
    NO_MORE_HDLS = 0x716
    TIMEOUT = 0x719


class AdsState(IntEnum):
    INVALID = 0
    RUN = 5
    STOP = 6
    CONFIG = 15


class FrameError(ValueError):
    """A byte stream that is not AMS/TCP: the connection is closed (as TwinCAT does)."""


@dataclass(frozen=True)
class AmsHeader:
    target_net_id: bytes
    target_port: int
    source_net_id: bytes
    source_port: int
    cmd: int
    flags: int
    length: int
    error: int
    invoke_id: int


def net_id_bytes(text: str) -> bytes:
    """'127.0.0.1.1.1' -> 6 bytes; ValueError unless six integers 0-255."""
    parts = text.strip().split(".")
    if len(parts) != 6 or not all(p.isdigit() and int(p) < 256 for p in parts):
        raise ValueError(f"AMS Net ID {text!r}: expected six numbers 0-255 like 127.0.0.1.1.1")
    return bytes(int(p) for p in parts)


def net_id_text(raw: bytes) -> str:
    return ".".join(str(b) for b in raw)


class FrameReader:
    """Cuts a TCP byte stream into AMS packets (header + data, without the TCP header)."""

    def __init__(self, max_data_bytes: int = MAX_DATA_BYTES) -> None:
        self._buf = bytearray()
        self.max_data_bytes = max_data_bytes

    def feed(self, data: bytes) -> list[bytes]:
        """The complete packets so far; FrameError on a reserved field or length that no
        AMS/TCP peer sends (the rest of the stream cannot be trusted then)."""
        self._buf += data
        out = []
        while len(self._buf) >= TCP_HEADER.size:
            reserved, length = TCP_HEADER.unpack_from(self._buf)
            if reserved != 0:
                raise FrameError(f"AMS/TCP reserved field {reserved:#06x}, expected 0")
            if length < AMS_HEADER.size or length > AMS_HEADER.size + self.max_data_bytes:
                raise FrameError(f"AMS/TCP length {length} outside 32..{self.max_data_bytes}")
            end = TCP_HEADER.size + length
            if len(self._buf) < end:
                break
            out.append(bytes(self._buf[TCP_HEADER.size:end]))
            del self._buf[:end]
        return out


def parse_header(packet: bytes) -> tuple[AmsHeader, bytes]:
    """(header, data) of one AMS packet; FrameError when the lengths disagree."""
    if len(packet) < AMS_HEADER.size:
        raise FrameError(f"AMS packet of {len(packet)} bytes, the header alone is 32")
    hdr = AmsHeader(*AMS_HEADER.unpack_from(packet))
    data = packet[AMS_HEADER.size:]
    if hdr.length != len(data):
        raise FrameError(f"AMS header says {hdr.length} data bytes, the frame has {len(data)}")
    return hdr, data


def encode_packet(target: tuple[bytes, int], source: tuple[bytes, int], cmd: int, flags: int,
                  data: bytes, invoke_id: int, error: int = 0) -> bytes:
    """One AMS/TCP frame."""
    ams = AMS_HEADER.pack(target[0], target[1], source[0], source[1], cmd, flags, len(data),
                          error, invoke_id)
    return TCP_HEADER.pack(0, len(ams) + len(data)) + ams + data


def encode_response(req: AmsHeader, data: bytes, error: int = 0) -> bytes:
    """The response frame to `req`: addresses swapped, same command and invoke id."""
    return encode_packet((req.source_net_id, req.source_port),
                         (req.target_net_id, req.target_port), req.cmd, FLAG_RESPONSE, data,
                         req.invoke_id, error)


# --- request payloads ----------------------------------------------------------------------

_U32 = struct.Struct("<I")
_RW = struct.Struct("<III")  # index group, index offset, length
_RDWR = struct.Struct("<IIII")  # index group, index offset, read length, write length
_ADDNOTE = struct.Struct("<IIIIII16x")  # group, offset, length, mode, max delay, cycle
_CTRL = struct.Struct("<HHI")  # ADS state, device state, length


class PayloadError(ValueError):
    """A request payload of the wrong size: answered with INVALID_SIZE."""


@dataclass(frozen=True)
class ReadReq:
    group: int
    offset: int
    length: int


@dataclass(frozen=True)
class WriteReq:
    group: int
    offset: int
    data: bytes


@dataclass(frozen=True)
class ReadWriteReq:
    group: int
    offset: int
    read_length: int
    data: bytes


@dataclass(frozen=True)
class AddNoteReq:
    group: int
    offset: int
    length: int
    mode: int
    max_delay_100ns: int
    cycle_100ns: int


def _fixed(st: struct.Struct, data: bytes, what: str) -> tuple[Any, ...]:
    if len(data) < st.size:
        raise PayloadError(f"{what}: {len(data)} bytes, needs {st.size}")
    return st.unpack_from(data)


def decode_read(data: bytes) -> ReadReq:
    if len(data) != _RW.size:
        raise PayloadError(f"Read: {len(data)} bytes, needs {_RW.size}")
    return ReadReq(*_RW.unpack(data))


def decode_write(data: bytes) -> WriteReq:
    group, offset, length = _fixed(_RW, data, "Write")
    body = data[_RW.size:]
    if len(body) != length:
        raise PayloadError(f"Write: says {length} bytes, carries {len(body)}")
    return WriteReq(group, offset, body)


def decode_read_write(data: bytes) -> ReadWriteReq:
    group, offset, rlen, wlen = _fixed(_RDWR, data, "ReadWrite")
    body = data[_RDWR.size:]
    if len(body) != wlen:
        raise PayloadError(f"ReadWrite: says {wlen} bytes to write, carries {len(body)}")
    return ReadWriteReq(group, offset, rlen, body)


def decode_add_note(data: bytes) -> AddNoteReq:
    if len(data) != _ADDNOTE.size:
        raise PayloadError(f"AddDeviceNotification: {len(data)} bytes, needs {_ADDNOTE.size}")
    return AddNoteReq(*_ADDNOTE.unpack(data))


def decode_handle(data: bytes) -> int:
    if len(data) != 4:
        raise PayloadError(f"DelDeviceNotification: {len(data)} bytes, needs 4")
    return int(_U32.unpack(data)[0])


def decode_write_control(data: bytes) -> tuple[int, int, bytes]:
    state, device_state, length = _fixed(_CTRL, data, "WriteControl")
    if len(data) - _CTRL.size != length:
        raise PayloadError("WriteControl: length does not match")
    return state, device_state, data[_CTRL.size:]


# --- response payloads ---------------------------------------------------------------------


def result_only(err: int) -> bytes:
    return _U32.pack(err)


def result_data(err: int, data: bytes = b"") -> bytes:
    """Read / ReadWrite answer: result, length, data."""
    return struct.pack("<II", err, len(data)) + data


def device_info(name: str, major: int, minor: int, build: int) -> bytes:
    return struct.pack("<IBBH16s", 0, major, minor, build, name.encode()[:15])


def read_state(ads_state: int, device_state: int = 0) -> bytes:
    return struct.pack("<IHH", 0, ads_state, device_state)


def note_handle(err: int, handle: int = 0) -> bytes:
    return struct.pack("<II", err, handle)


def notification(filetime: int, samples: list[tuple[int, bytes]]) -> bytes:
    """DeviceNotification data: one stamp (a FILETIME, 100 ns since 1601) with samples
    (notification handle, value bytes)."""
    body = b"".join(struct.pack("<II", h, len(v)) + v for h, v in samples)
    stamp = struct.pack("<QI", filetime, len(samples)) + body
    return struct.pack("<II", len(stamp) + 4, 1) + stamp
