"""PLC types, symbol entries and the table (services/ads/core/symbols.py, table.py)."""

from __future__ import annotations

import ctypes
import itertools
import math
import struct

import pyads
import pytest
from pyads.structs import SAdsSymbolEntry

from microvib.ads.core.ams import Err
from microvib.ads.core.symbols import DATA_GROUP, WriteRefused, check_write, t
from microvib.ads.core.table import COMMANDS, build_table


def test_types_have_twincat_names_and_sizes() -> None:
    assert (t("BOOL").size, t("INT").size, t("UDINT").size, t("LREAL").size) == (1, 2, 4, 8)
    assert (t("STRING", strlen=63).name, t("STRING", strlen=63).size) == ("STRING(63)", 64)
    arr = t("LREAL", 16, 6)
    assert (arr.name, arr.size, arr.count) == ("ARRAY [1..16,1..6] OF LREAL", 768, 96)
    assert t("LREAL", 16).decode(t("LREAL", 16).encode([1.5, 2.5]))[:3] == [1.5, 2.5, 0.0]
    assert t("STRING", strlen=5).decode(t("STRING", strlen=5).encode("abcdefgh")) == "abcde"


def test_a_symbol_entry_reads_back_through_pyads_own_structure() -> None:
    table = build_table()
    sym = table.find("gvl_result.aactual")  # names are case-insensitive
    assert sym is not None
    raw = sym.info_entry()
    entry = SAdsSymbolEntry()
    ctypes.memmove(ctypes.addressof(entry), raw, len(raw))
    assert (entry.iGroup, entry.iOffs, entry.size, entry.dataType) == \
        (DATA_GROUP, sym.offset, 768, pyads.constants.ADST_REAL64)
    assert (entry.name, entry.symbol_type) == ("GVL_Result.aActual", "ARRAY [1..16,1..6] OF LREAL")
    assert entry.entryLength == len(raw) and len(raw) % 4 == 0


def test_symbols_do_not_overlap_and_commands_are_writable_bools() -> None:
    table = build_table()
    ends = [(s.offset, s.offset + s.size) for s in table.symbols]
    assert all(a[1] <= b[0] for a, b in itertools.pairwise(ends))
    assert ends[-1][1] <= len(table.image)
    for name in COMMANDS:
        sym = table.find(f"GVL_Cmd.{name}")
        assert sym is not None and sym.command and sym.writable and sym.type.name == "BOOL"
    assert table.get("GVL_Cmd.nIterations") == -1  # the test's own by default


@pytest.mark.parametrize("name,data,code", [
    ("GVL_State.sIo", b"OP\0", Err.INVALID_ACCESS),
    ("GVL_Cmd.bLoad", b"\x02", Err.INVALID_DATA),
    ("GVL_Cmd.bLoad", b"\x01\x00", Err.INVALID_SIZE),
    ("GVL_Cmd.fRamp_s", struct.pack("<d", math.nan), Err.INVALID_DATA),
    ("GVL_Cmd.fRamp_s", struct.pack("<f", 1.0), Err.INVALID_SIZE),
    ("GVL_Cmd.sPreset", b"x" * 65, Err.INVALID_SIZE),
    ("GVL_Cmd.sPreset", b"\xff\xfe\0", Err.INVALID_DATA),
])
def test_bad_writes_are_refused_with_their_code(name: str, data: bytes, code: int) -> None:
    sym = build_table().find(name)
    assert sym is not None
    with pytest.raises(WriteRefused) as exc:
        check_write(sym, data)
    assert exc.value.code == code


def test_good_writes_pass() -> None:
    table = build_table()
    for name, data in (("GVL_Cmd.sPreset", b"paper-table5"), ("GVL_Cmd.bStart", b"\x01"),
                       ("GVL_Cmd.nLines", b"\x03\x00")):
        sym = table.find(name)
        assert sym is not None
        check_write(sym, data)
        table.store(sym, data)
    assert table.get("GVL_Cmd.sPreset") == "paper-table5"
    assert table.get("GVL_Cmd.nLines") == 3
