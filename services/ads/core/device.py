"""The ADS device: one AMS request in, its answer out (pure; the shell does the I/O).

`Device` is shared by all connections (the symbol table, the identity, the loaded test);
`Session` is one TCP connection's state (its symbol handles and notifications), as on a
TwinCAT runtime, where handles belong to the client that asked for them.

Served: ReadDeviceInfo, ReadState, Read, Write, ReadWrite, Add/DelDeviceNotification.
Index groups: 0x4040 (the PLC data area, by offset), 0xF003 handle by name, 0xF004 value by
name, 0xF005 value by handle, 0xF006 release handle, 0xF009 symbol info by name, 0xF00B /
0xF00C / 0xF00F symbol upload, 0xF080 / 0xF081 / 0xF082 sum read / write / read-write.
A write of a command bit's rising edge is `Pending`: the shell asks the controller and
`Session.complete` answers with its verdict.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from microvib.ads.core import ams
from microvib.ads.core.ams import Cmd, Err
from microvib.ads.core.handshake import InputError, PresetLoader, command_for, record, refusal_code
from microvib.ads.core.image import apply_test
from microvib.ads.core.symbols import DATA_GROUP, Symbol, SymbolTable, WriteRefused, check_write
from microvib.proto import messages as m
from microvib.proto.testspec import TestSpec

HNDBYNAME, VALBYNAME, VALBYHND, RELEASEHND, INFOBYNAMEEX = 0xF003, 0xF004, 0xF005, 0xF006, 0xF009
UPLOAD, UPLOADINFO, UPLOADINFO2 = 0xF00B, 0xF00C, 0xF00F
SUM_READ, SUM_WRITE, SUM_READWRITE = 0xF080, 0xF081, 0xF082
MAX_SUM = 500  # sub-requests of one sum command (TwinCAT's documented limit)
MAX_HANDLES = 4096
MAX_NOTES = 256
MIN_CYCLE_S = 0.01  # notifications are sampled at most every 10 ms
ALIVE_S = 2.0  # a controller status within this: the runtime is there
CYCLIC, ON_CHANGE = frozenset({3, 5}), frozenset({4, 6})
_U32 = struct.Struct("<I")
Addr = tuple[bytes, int]


@dataclass(frozen=True)
class Identity:
    net_id: bytes
    port: int = ams.PLC_PORT
    name: str = "microvib PLC"
    version: tuple[int, int, int] = (0, 1, 0)


@dataclass
class Device:
    """What every connection shares. `status_at_s` is when the last controller status
    arrived (the shell's monotonic clock); `wants_drive` turns true once a client uses a
    GVL_Io symbol (the shell then follows the drive blocks)."""

    identity: Identity
    table: SymbolTable
    presets: PresetLoader
    loaded: TestSpec | None = None
    status_at_s: float | None = None
    wants_drive: bool = False

    def alive(self, now_s: float) -> bool:
        return self.status_at_s is not None and now_s - self.status_at_s < ALIVE_S

    def ads_state(self, now_s: float) -> int:
        if self.status_at_s is None:
            return int(ams.AdsState.CONFIG)
        if not self.alive(now_s):
            return int(ams.AdsState.STOP)
        return self.table.get_int("GVL_State.nAdsState")


@dataclass
class Pending:
    """A command edge to send to the controller; answer with Session.complete."""

    request: ams.AmsHeader
    symbol: Symbol
    command: Any
    spec: TestSpec | None


@dataclass
class Note:
    handle: int
    symbol: Symbol
    length: int
    cyclic: bool
    cycle_s: float
    target: Addr  # the client's address (the notification's destination)
    source: Addr
    next_s: float = 0.0
    last: bytes | None = None


@dataclass
class Session:
    device: Device
    handles: dict[int, Symbol] = field(default_factory=dict)
    notes: dict[int, Note] = field(default_factory=dict)
    _next_handle: int = 0x1000
    _next_note: int = 1

    # --- entry points ------------------------------------------------------------------
    def handle(self, hdr: ams.AmsHeader, data: bytes, now_s: float) -> bytes | Pending | None:
        """The response frame to one request, a Pending command, or None (no answer)."""
        ident = self.device.identity
        if hdr.flags & 0x0001:
            return None  # a response sent to us: nothing to answer
        if hdr.target_net_id != ident.net_id:
            return ams.encode_response(hdr, b"", 0x7)  # target machine not found
        if hdr.target_port != ident.port:
            return ams.encode_response(hdr, b"", Err.PORT_NOT_FOUND)
        try:
            out = self._dispatch(hdr, data, now_s)
        except ams.PayloadError:
            out = _error_payload(hdr.cmd, Err.INVALID_SIZE)
        if out is None:
            return ams.encode_response(hdr, b"", Err.SRV_NOT_SUPP)
        if isinstance(out, Pending):
            return out
        return ams.encode_response(hdr, out)

    def complete(self, p: Pending, reply: m.CmdReply | None, error: str = "") -> bytes:
        """The answer to a Pending edge once the controller replied (None: it did not)."""
        table = self.device.table
        code: int
        if reply is None:
            code = Err.TIMEOUT if not error else Err.NOT_READY
            why = error or "the controller did not answer"
        elif reply.ok:
            code, why = Err.OK, ""
            table.store(p.symbol, b"\x01")
            if p.spec is not None:
                self.device.loaded = p.spec
                apply_test(table, p.spec)
        else:
            code, why = refusal_code(reply), reply.error or "refused"
        record(table, p.symbol.name.split(".")[-1], code, why, reply)
        return ams.encode_response(p.request, ams.result_only(code))

    def due(self, now_s: float) -> dict[tuple[Addr, Addr], list[tuple[int, bytes]]]:
        """Notification samples due now, by (client address, our address)."""
        out: dict[tuple[Addr, Addr], list[tuple[int, bytes]]] = {}
        table = self.device.table
        for note in self.notes.values():
            if now_s < note.next_s:
                continue
            note.next_s = max(note.next_s + note.cycle_s, now_s) if note.next_s else \
                now_s + note.cycle_s
            value = table.raw(note.symbol)[: note.length]
            if note.cyclic or value != note.last:
                note.last = value
                out.setdefault((note.target, note.source), []).append((note.handle, value))
        return out

    # --- commands ----------------------------------------------------------------------
    def _dispatch(self, hdr: ams.AmsHeader, data: bytes, now_s: float
                  ) -> bytes | Pending | None:
        dev = self.device
        match hdr.cmd:
            case Cmd.READ_DEVICE_INFO:
                return ams.device_info(dev.identity.name, *dev.identity.version)
            case Cmd.READ_STATE:
                return ams.read_state(dev.ads_state(now_s))
            case Cmd.READ:
                req = ams.decode_read(data)
                err, value = self.read(req.group, req.offset, req.length)
                return ams.result_data(err, value)
            case Cmd.WRITE:
                w = ams.decode_write(data)
                res = self.write(w.group, w.offset, w.data, hdr, now_s)
                return res if isinstance(res, Pending) else ams.result_only(res)
            case Cmd.READ_WRITE:
                rw = ams.decode_read_write(data)
                err, value = self.read_write(rw.group, rw.offset, rw.read_length, rw.data)
                return ams.result_data(err, value)
            case Cmd.ADD_NOTIFICATION:
                err, handle = self.add_note(ams.decode_add_note(data), hdr, now_s)
                return ams.note_handle(err, handle)
            case Cmd.DEL_NOTIFICATION:
                handle = ams.decode_handle(data)
                ok = self.notes.pop(handle, None) is not None
                return ams.result_only(Err.OK if ok else Err.NOTIFY_HND_INVALID)
            case Cmd.WRITE_CONTROL:
                ams.decode_write_control(data)
                return ams.result_only(Err.SRV_NOT_SUPP)  # the runtime follows the plant
        return None

    def _symbol(self, group: int, offset: int) -> tuple[int, Symbol | None]:
        if group == VALBYHND:
            sym = self.handles.get(offset)
            return (Err.OK, sym) if sym else (Err.SYMBOL_NOT_FOUND, None)
        if group == DATA_GROUP:
            sym = self.device.table.at_offset(offset)
            return (Err.OK, sym) if sym else (Err.INVALID_OFFSET, None)
        return Err.INVALID_GRP, None

    def read(self, group: int, offset: int, length: int) -> tuple[int, bytes]:
        table = self.device.table
        if group == DATA_GROUP:  # raw image ranges may span symbols
            if offset + length > len(table.image):
                return Err.INVALID_OFFSET, b""
            return Err.OK, bytes(table.image[offset: offset + length])
        if group in (UPLOAD, UPLOADINFO, UPLOADINFO2):
            upload = table.upload()
            value = {UPLOAD: upload,
                     UPLOADINFO: struct.pack("<II", len(table.symbols), len(upload)),
                     UPLOADINFO2: struct.pack("<6I", len(table.symbols), len(upload),
                                              0, 0, 0, 0)}[group]
            return (Err.OK, value) if length >= len(value) else (Err.INVALID_SIZE, b"")
        err, sym = self._symbol(group, offset)
        if sym is None:
            return err, b""
        return Err.OK, table.raw(sym)[:length]  # longer asks get the symbol (as TwinCAT)

    def write(self, group: int, offset: int, data: bytes, hdr: ams.AmsHeader | None,
              now_s: float) -> int | Pending:
        if group == RELEASEHND:
            if len(data) != 4:
                return Err.INVALID_SIZE
            return Err.OK if self.handles.pop(_U32.unpack(data)[0], None) else \
                Err.SYMBOL_NOT_FOUND
        err, sym = self._symbol(group, offset)
        if sym is None:
            return err
        try:
            check_write(sym, data)
        except WriteRefused as exc:
            return exc.code
        if not sym.command:
            self.device.table.store(sym, data)
            return Err.OK
        if not data[0] or self.device.table.get(sym.name):
            self.device.table.store(sym, data)  # a falling edge, or TRUE over TRUE
            return Err.OK
        if hdr is None:  # inside a sum write: its verdict could not be answered alone
            return Err.INVALID_ACCESS
        return self._edge(hdr, sym, now_s)

    def _edge(self, hdr: ams.AmsHeader, sym: Symbol, now_s: float) -> int | Pending:
        dev, bit = self.device, sym.name.split(".")[-1]
        try:
            cmd, spec = command_for(bit, dev.table, dev.loaded, dev.presets)
        except InputError as exc:
            record(dev.table, bit, Err.INVALID_DATA, str(exc), None)
            return Err.INVALID_DATA
        if not dev.alive(now_s):
            record(dev.table, bit, Err.NOT_READY, "no controller status (is it running?)", None)
            return Err.NOT_READY
        return Pending(hdr, sym, cmd, spec)

    def read_write(self, group: int, offset: int, rlen: int, data: bytes) -> tuple[int, bytes]:
        table = self.device.table
        if group in (HNDBYNAME, VALBYNAME, INFOBYNAMEEX):
            sym = table.find(data.split(b"\0", 1)[0].decode("latin-1"))
            if sym is None:
                return Err.SYMBOL_NOT_FOUND, b""
            if group == HNDBYNAME:
                return self._new_handle(sym, rlen)
            if group == VALBYNAME:
                return Err.OK, table.raw(sym)[:rlen]
            entry = sym.info_entry()
            return (Err.OK, entry) if rlen >= len(entry) else (Err.INVALID_SIZE, b"")
        if group in (SUM_READ, SUM_WRITE, SUM_READWRITE):
            if not 1 <= offset <= MAX_SUM:
                return Err.INVALID_PARM, b""
            fn: Callable[[int, bytes], tuple[int, bytes]] = {
                SUM_READ: self._sum_read, SUM_WRITE: self._sum_write,
                SUM_READWRITE: self._sum_read_write}[group]
            err, value = fn(offset, data)
            if err == Err.OK and len(value) > rlen:
                return Err.INVALID_SIZE, b""
            return err, value
        return Err.INVALID_GRP, b""

    def _new_handle(self, sym: Symbol, rlen: int) -> tuple[int, bytes]:
        if rlen < 4:
            return Err.INVALID_SIZE, b""
        if len(self.handles) >= MAX_HANDLES:
            return Err.NO_MORE_HDLS, b""
        handle = self._next_handle
        self._next_handle += 1
        self.handles[handle] = sym
        if sym.name.startswith("GVL_Io."):
            self.device.wants_drive = True
        return Err.OK, _U32.pack(handle)

    def _sum_read(self, n: int, data: bytes) -> tuple[int, bytes]:
        if len(data) != 12 * n:
            return Err.INVALID_SIZE, b""
        heads = list(struct.iter_unpack("<III", data))
        if sum(h[2] for h in heads) > ams.MAX_DATA_BYTES:  # an answer no frame can carry
            return Err.INVALID_SIZE, b""
        errs, values = [], []
        for group, offset, length in heads:
            err, value = self.read(group, offset, length)
            errs.append(err)
            values.append(value.ljust(length, b"\0"))  # each sub-read keeps its room
        return Err.OK, struct.pack(f"<{n}I", *errs) + b"".join(values)

    def _sum_write(self, n: int, data: bytes) -> tuple[int, bytes]:
        heads = list(struct.iter_unpack("<III", data[: 12 * n])) if len(data) >= 12 * n else []
        if not heads or 12 * n + sum(h[2] for h in heads) != len(data):
            return Err.INVALID_SIZE, b""
        errs, pos = [], 12 * n
        for group, offset, length in heads:
            res = self.write(group, offset, data[pos: pos + length], None, 0.0)
            errs.append(int(res) if not isinstance(res, Pending) else Err.INVALID_ACCESS)
            pos += length
        return Err.OK, struct.pack(f"<{n}I", *errs)

    def _sum_read_write(self, n: int, data: bytes) -> tuple[int, bytes]:
        heads = list(struct.iter_unpack("<IIII", data[: 16 * n])) if len(data) >= 16 * n else []
        if not heads or 16 * n + sum(h[3] for h in heads) != len(data):
            return Err.INVALID_SIZE, b""
        results, values, pos = [], [], 16 * n
        for group, offset, rlen, wlen in heads:
            err: int
            if group in (SUM_READ, SUM_WRITE, SUM_READWRITE):
                err, value = Err.INVALID_GRP, b""
            else:
                err, value = self.read_write(group, offset, rlen, data[pos: pos + wlen])
            results.append(struct.pack("<II", err, len(value)))
            values.append(value)
            pos += wlen
        return Err.OK, b"".join(results) + b"".join(values)

    def add_note(self, req: ams.AddNoteReq, hdr: ams.AmsHeader, now_s: float
                 ) -> tuple[int, int]:
        err, sym = self._symbol(req.group, req.offset)
        if sym is None:
            return err, 0
        if not 0 < req.length <= sym.size:
            return Err.INVALID_SIZE, 0
        if req.mode not in CYCLIC | ON_CHANGE:
            return Err.TRANS_MODE_NOT_SUPP, 0
        if len(self.notes) >= MAX_NOTES:
            return Err.NO_MORE_HDLS, 0
        handle = self._next_note
        self._next_note += 1
        self.notes[handle] = Note(handle, sym, req.length, req.mode in CYCLIC,
                                  max(req.cycle_100ns * 1e-7, MIN_CYCLE_S),
                                  (hdr.source_net_id, hdr.source_port),
                                  (hdr.target_net_id, hdr.target_port))
        if sym.name.startswith("GVL_Io."):
            self.device.wants_drive = True
        return Err.OK, handle


def _error_payload(cmd: int, err: int) -> bytes | None:
    """The answer of `cmd` carrying only an error code (its own layout)."""
    if cmd in (Cmd.READ, Cmd.READ_WRITE):
        return ams.result_data(err)
    if cmd == Cmd.ADD_NOTIFICATION:
        return ams.note_handle(err)
    if cmd in (Cmd.WRITE, Cmd.DEL_NOTIFICATION, Cmd.WRITE_CONTROL):
        return ams.result_only(err)
    return None
