"""The J1939 logger CSV (``,time,pgn,priority,source,destination,data,description``).

Written by the J1939 logger of the Tractor Hacking project (``jd5055e-highRPM2.csv``): one row per
frame, ``time`` in milliseconds, ``data`` as space-separated hex bytes. The logger stores the J1939
fields, not the identifier, so the 29-bit identifier is rebuilt (J1939-21, see
``docs/formats.md``): priority in bits 26-28, the PGN's data page bits in 24-25, PDU format PF in
16-23, PDU specific PS in 8-15 (PDU1, PF < 240: the destination address; PDU2, PF >= 240: the
PGN's low byte, the destination being global), source address in 0-7. Columns are found by their
header names, so an extra or reordered column is fine. Parsed with numpy over byte blocks.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import BinaryIO

import numpy as np
from jaxtyping import Int64

from ..frames import FrameTable
from ..j1939 import make_ids
from .base import ReadContext
from .text import HEX_LUT, first_lines, iter_text_blocks, line_bounds, parse_decimal, split_fields

__all__ = ["looks_like", "read_chunks"]

_REQUIRED = ("time", "pgn", "priority", "source", "destination", "data")
_MS_PER_S = 1000.0  # the logger's time column is in milliseconds


def _names(line: bytes) -> list[str]:
    return [c.strip().strip(b'"').decode("ascii", "replace").lower() for c in line.rstrip(b"\r\n").split(b",")]


def looks_like(head: bytes) -> bool:
    """The J1939 logger's CSV header names (at least) ``time, pgn, priority, source, destination, data``."""
    lines = first_lines(head, 1)
    return bool(lines) and all(c in _names(lines[0]) for c in _REQUIRED)


def _header_columns(line: bytes, ctx: ReadContext) -> dict[str, int]:
    names = _names(line)
    missing = [c for c in _REQUIRED if c not in names]
    if missing:
        raise ctx.error(
            "line 1",
            f"not a J1939 logger CSV header (missing column(s) {', '.join(missing)}; found {names})",
        )
    return {c: names.index(c) for c in _REQUIRED}


def _number(buf: np.ndarray, fs: np.ndarray, fe: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Field ``k`` of every row as a decimal number, and whether it is one."""
    v, good = parse_decimal(buf, np.maximum(fs[:, k], 0), np.maximum(fe[:, k], 0))
    return v, good & (fs[:, k] >= 0)


def _header_fields(
    buf: np.ndarray, fs: np.ndarray, fe: np.ndarray, cols: dict[str, int]
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Time (ms), PGN, priority, source and destination of every row, and whether they are valid numbers."""
    values, ok = {}, np.ones(fs.shape[0], bool)
    for name in ("time", "pgn", "priority", "source", "destination"):
        values[name], good = _number(buf, fs, fe, cols[name])
        ok &= good
    for name, top in (("pgn", 0x3FFFF), ("priority", 7), ("source", 255), ("destination", 255)):
        v = values[name]
        ok &= (v == np.floor(v)) & (v >= 0) & (v <= top)
    return values, ok


def _data_bytes(buf: np.ndarray, ds: np.ndarray, de: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``4D 74 30 ..``: byte j at offset 3j, spaces between, optional trailing spaces; (data, count, ok)."""
    width = 8
    room = 3 * width + 8
    span = np.clip(de - ds, 0, room)
    idx = ds[:, None] + np.arange(room)[None, :]
    chars = np.where(np.arange(room)[None, :] < span[:, None], buf[np.minimum(idx, buf.size - 1)], 32)
    chars = chars.astype(np.uint8)
    # trailing spaces stripped: the length is the last non-space + 1
    nonspace = chars != 32
    used = np.where(nonspace.any(axis=1), room - np.argmax(nonspace[:, ::-1], axis=1), 0)
    nbytes = (used + 1) // 3
    hi = HEX_LUT[chars[:, 0 : 3 * width : 3]]
    lo = HEX_LUT[chars[:, 1 : 3 * width : 3]]
    gap = chars[:, 2 : 3 * width : 3]
    active = np.arange(width)[None, :] < nbytes[:, None]
    inner = np.arange(width)[None, :] < (nbytes - 1)[:, None]
    ok = ((used + 1) % 3 == 0) & (nbytes <= width) & (span <= room - 1)
    ok &= ~(active & ((hi == 255) | (lo == 255))).any(axis=1)
    ok &= ~(inner & (gap != 32)).any(axis=1)
    return np.where(active, (hi << 4) | lo, 0).astype(np.uint8), nbytes, ok


def _parse_block(
    buf: np.ndarray, first_line: int, cols: dict[str, int], nfields: int, ctx: ReadContext
) -> tuple[FrameTable, Int64[np.ndarray, " n"]]:
    """The rows of one block: fields by commas, the numbers, the data bytes, the identifier from them."""
    starts, ends = line_bounds(buf)
    line_no = first_line + np.arange(starts.size, dtype=np.int64)
    nonblank = ends > starts
    starts, ends, line_no = starts[nonblank], ends[nonblank], line_no[nonblank]
    fs, fe, count = split_fields(buf, starts, ends, 44, nfields)
    ok = count >= nfields - 1
    reason = np.where(ok, "", f"fewer than {nfields} comma-separated fields").astype(object)
    v, ok_n = _header_fields(buf, fs, fe, cols)
    reason = np.where(ok & ~ok_n, "bad time, pgn, priority, source or destination", reason)
    ok &= ok_n
    kd = cols["data"]
    data, nbytes, data_ok = _data_bytes(buf, np.maximum(fs[:, kd], 0), np.maximum(fe[:, kd], 0))
    reason = np.where(ok & ~data_ok, "data is not up to 8 space-separated hex bytes", reason)
    ok &= data_ok
    bad = np.flatnonzero(~ok)
    if bad.size:
        i = int(bad[0])
        ctx.bad(f"line {int(line_no[i])}", str(reason[i]), count=bad.size)
    arb = make_ids(v["pgn"][ok], v["source"][ok], v["priority"][ok], v["destination"][ok])
    table = FrameTable.from_columns(
        timestamp=v["time"][ok] / _MS_PER_S,
        arbitration_id=arb,
        is_extended=np.ones(arb.size, bool),
        dlc=nbytes[ok].astype(np.uint8),
        data=data[ok],
    )
    return table, line_no[ok]


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and line numbers) of a J1939 logger CSV."""
    header = stream.readline()
    ctx.bytes_read += len(header)
    cols = _header_columns(header, ctx)
    nfields = max(cols.values()) + 2  # the field after the last needed one takes the rest of the line
    ctx.report.skipped += 1
    for buf, first in iter_text_blocks(stream, ctx):
        yield _parse_block(buf, first + 1, cols, nfields, ctx)
