"""PLC data types, symbols and the process image they live in (pure).

Every symbol has a fixed place in one byte image (index group 0x4040, the TwinCAT 3 PLC data
area; its index offset is its place), an IEC 61131-3 type (BOOL, INT, UINT, UDINT, LINT,
LREAL, STRING(n), ARRAY [lo..hi(, lo..hi)*] OF <scalar>) and an access (read-only for what
the PLC reports, read-write for inputs and command bits). Names are matched without regard
to case, as TwinCAT does. `SymbolTable.set` encodes a Python value into the image;
`check_write` says whether client bytes fit a symbol (size, and the value's type).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field

from microvib.ads.core.ams import Err

DATA_GROUP = 0x4040
FLAG_TYPEGUID = 0x0008
FLAG_READONLY = 0x0020  # ADSSYMBOLFLAG_READONLY (1 << 5 in TcAdsDef.h)

# scalar name -> (struct code, ADS data type id)
SCALARS: dict[str, tuple[str, int]] = {
    "BOOL": ("?", 33), "INT": ("h", 2), "UINT": ("H", 18), "DINT": ("i", 3),
    "UDINT": ("I", 19), "LINT": ("q", 20), "LREAL": ("d", 5),
}
ADST_STRING = 30


class WriteRefused(ValueError):
    """Bytes that do not fit a symbol; `code` is the ADS error (ams.Err value)."""

    def __init__(self, code: int, why: str) -> None:
        super().__init__(why)
        self.code = code


@dataclass(frozen=True)
class PlcType:
    """One IEC type: a scalar, a STRING(n) (n characters plus NUL) or an array of scalars.

    dims: the array's bounds, e.g. ((1, 16), (1, 6)); () for a scalar or a string.
    """

    scalar: str
    dims: tuple[tuple[int, int], ...] = ()
    strlen: int = 0

    @property
    def count(self) -> int:
        return math.prod(hi - lo + 1 for lo, hi in self.dims) if self.dims else 1

    @property
    def size(self) -> int:
        if self.scalar == "STRING":
            return self.strlen + 1
        return struct.calcsize("<" + SCALARS[self.scalar][0]) * self.count

    @property
    def ads_type(self) -> int:
        return ADST_STRING if self.scalar == "STRING" else SCALARS[self.scalar][1]

    @property
    def name(self) -> str:
        base = f"STRING({self.strlen})" if self.scalar == "STRING" else self.scalar
        if not self.dims:
            return base
        return "ARRAY [" + ",".join(f"{lo}..{hi}" for lo, hi in self.dims) + f"] OF {base}"

    def encode(self, value: object) -> bytes:
        """bytes of `value` (str; bool/int/float; a flat sequence for an array, zero-padded
        to the array's length, cut to it when longer)."""
        if self.scalar == "STRING":
            raw = str(value).encode("utf-8", "replace")[: self.strlen]
            return raw + bytes(self.size - len(raw))
        code = SCALARS[self.scalar][0]
        if not self.dims:
            return struct.pack("<" + code, value)
        if not isinstance(value, Iterable):
            raise TypeError(f"{self.name}: {type(value).__name__} for an array")
        items = list(value)[: self.count]
        items += [0] * (self.count - len(items))
        return struct.pack(f"<{self.count}{code}", *items)

    def decode(self, raw: bytes) -> object:
        if self.scalar == "STRING":
            return raw.split(b"\0", 1)[0].decode("utf-8", "replace")
        code = SCALARS[self.scalar][0]
        if not self.dims:
            return struct.unpack("<" + code, raw)[0]
        return list(struct.unpack(f"<{self.count}{code}", raw))


def t(scalar: str, *dims: int, strlen: int = 0) -> PlcType:
    """A type: t("LREAL"); t("LREAL", 16, 6) = ARRAY [1..16,1..6] OF LREAL."""
    return PlcType(scalar, tuple((1, n) for n in dims), strlen)


@dataclass(frozen=True)
class SymbolDef:
    name: str
    type: PlcType
    writable: bool = False
    comment: str = ""
    command: bool = False  # a handshake bit: a rising edge sends a controller command


@dataclass(frozen=True)
class Symbol:
    name: str
    type: PlcType
    offset: int
    writable: bool
    comment: str
    command: bool

    @property
    def size(self) -> int:
        return self.type.size

    def info_entry(self) -> bytes:
        """The SYM_INFOBYNAMEEX / SYM_UPLOAD entry (AdsSymbolEntry), padded to 4 bytes."""
        name, tname, comment = (s.encode() for s in (self.name, self.type.name, self.comment))
        flags = FLAG_TYPEGUID | (0 if self.writable else FLAG_READONLY)
        strings = name + b"\0" + tname + b"\0" + comment + b"\0"
        length = 30 + len(strings)
        length += -length % 4
        head = struct.pack("<IIIIIIHHH", length, DATA_GROUP, self.offset, self.size,
                           self.type.ads_type, flags, len(name), len(tname), len(comment))
        return (head + strings).ljust(length, b"\0")


@dataclass
class SymbolTable:
    """The symbols and the image holding their values. Offsets are 8-byte aligned."""

    symbols: list[Symbol] = field(default_factory=list)
    image: bytearray = field(default_factory=bytearray)
    _by_name: dict[str, Symbol] = field(default_factory=dict)

    @classmethod
    def build(cls, defs: Iterable[SymbolDef]) -> SymbolTable:
        table = cls()
        offset = 0
        for d in defs:
            sym = Symbol(d.name, d.type, offset, d.writable, d.comment, d.command)
            if sym.name.lower() in table._by_name:
                raise ValueError(f"symbol {sym.name} twice")
            table.symbols.append(sym)
            table._by_name[sym.name.lower()] = sym
            offset += sym.size + (-sym.size % 8)
        table.image = bytearray(offset)
        return table

    def find(self, name: str) -> Symbol | None:
        return self._by_name.get(name.strip().rstrip("\0").lower())

    def at_offset(self, offset: int) -> Symbol | None:
        for sym in self.symbols:
            if sym.offset == offset:
                return sym
        return None

    def raw(self, sym: Symbol) -> bytes:
        return bytes(self.image[sym.offset: sym.offset + sym.size])

    def get(self, name: str) -> object:
        sym = self._by_name[name.lower()]
        return sym.type.decode(self.raw(sym))

    def get_int(self, name: str) -> int:
        """A numeric symbol's value as an int (BOOL, integer types; an LREAL truncated)."""
        value = self.get(name)
        if not isinstance(value, int | float):
            raise TypeError(f"{name} is not a scalar number")
        return int(value)

    def get_float(self, name: str) -> float:
        value = self.get(name)
        if not isinstance(value, int | float):
            raise TypeError(f"{name} is not a scalar number")
        return float(value)

    def get_numbers(self, name: str) -> list[float]:
        """An array symbol's values (flattened)."""
        value = self.get(name)
        if not isinstance(value, list):
            raise TypeError(f"{name} is not an array")
        return value

    def set(self, name: str, value: object) -> None:
        sym = self._by_name[name.lower()]
        self.image[sym.offset: sym.offset + sym.size] = sym.type.encode(value)

    def store(self, sym: Symbol, data: bytes) -> None:
        """Client bytes already checked (check_write); a short string is NUL-filled."""
        self.image[sym.offset: sym.offset + sym.size] = data.ljust(sym.size, b"\0")

    def upload(self) -> bytes:
        return b"".join(s.info_entry() for s in self.symbols)


def check_write(sym: Symbol, data: bytes) -> None:
    """WriteRefused (with the ADS code) unless `data` may be written to `sym`: writable,
    the symbol's size (a STRING: up to it), BOOLs 0 or 1, LREALs finite, strings UTF-8."""
    if not sym.writable:
        raise WriteRefused(Err.INVALID_ACCESS, f"{sym.name} is read-only")
    ty = sym.type
    if ty.scalar == "STRING":
        if not 0 < len(data) <= sym.size:
            raise WriteRefused(Err.INVALID_SIZE, f"{sym.name}: {len(data)} bytes, a "
                               f"{ty.name} takes 1..{sym.size}")
        try:
            data.split(b"\0", 1)[0].decode("utf-8")
        except UnicodeDecodeError:
            raise WriteRefused(Err.INVALID_DATA, f"{sym.name}: not UTF-8") from None
        return
    if len(data) != sym.size:
        raise WriteRefused(Err.INVALID_SIZE, f"{sym.name}: {len(data)} bytes, a {ty.name} "
                           f"is {sym.size}")
    if ty.scalar == "BOOL" and any(b > 1 for b in data):
        raise WriteRefused(Err.INVALID_DATA, f"{sym.name}: a BOOL is 0 or 1")
    if ty.scalar == "LREAL":
        values = struct.unpack(f"<{ty.count}d", data)
        if not all(math.isfinite(v) for v in values):
            raise WriteRefused(Err.INVALID_DATA, f"{sym.name}: not a finite number")
